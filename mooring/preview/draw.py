"""Drawing the preview's objects into a Meshcat visualizer, one function per object.

Each takes the visualizer at the drawing's root (``/meshcat``, the robot's base frame) and the style it
needs; node paths are those of :mod:`mooring.preview.paths`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import meshcat
import meshcat.geometry as mg
import numpy as np
from meshcat.animation import Animation

from mooring.preview import paths
from mooring.preview.arm import ArmView
from mooring.preview.cellview import quay_box
from mooring.preview.config import PreviewConfig, ViewStyle
from mooring.preview.errors import SceneError
from mooring.preview.points import scan_cloud
from mooring.preview.shapes import PlaneGeometry, message_png, torus_mesh

if TYPE_CHECKING:
    from mooring.preview.scene import PreviewScene


def apply_view(vis: meshcat.Visualizer, view: ViewStyle) -> None:
    """The background, the grid's visibility and no default axes (the base triad replaces them)."""
    vis["/Background"].set_property("top_color", list(view.background_top))
    vis["/Background"].set_property("bottom_color", list(view.background_bottom))
    vis["/Grid"].set_property("visible", view.show_grid)
    vis["/Axes"].set_property("visible", False)


def hex_colour(rgb: tuple[float, float, float]) -> int:
    """An RGB triple in [0, 1] as the 0xRRGGBB integer three.js materials take."""
    r, g, b = (int(round(255 * min(max(c, 0.0), 1.0))) for c in rgb)
    return (r << 16) | (g << 8) | b


def draw_triad(vis: meshcat.Visualizer, path: str, scale_m: float) -> None:
    """x, y, z axes (red, green, blue) of length ``scale_m`` [m] at node ``path``."""
    vis[path].set_object(mg.triad(scale_m))


def draw_scan(vis: meshcat.Visualizer, scene: PreviewScene, cfg: PreviewConfig) -> int:
    """The thinned, colour-mapped scan under the lidar node; returns the number of points drawn."""
    p_lidar, rgb = scan_cloud(scene.scan, cfg.scan)
    vis[paths.SCAN].set_object(
        mg.PointCloud(p_lidar.T.astype(np.float32), rgb.T.astype(np.float32), size=cfg.scan.point_size_m)
    )
    return len(p_lidar)


def draw_detection(vis: meshcat.Visualizer, scene: PreviewScene, cfg: PreviewConfig) -> list[str]:
    """The detector's points, its centroid (a sphere) and the bollard model, in lidar coordinates.

    A failed detection's best candidate is drawn faint; returns the paths drawn.
    """
    det, style, drawn = scene.detection, cfg.detection, []
    if det is not None and len(det.points_lidar):
        pts = np.asarray(det.points_lidar, dtype=np.float32).T
        colour = np.repeat(np.asarray(style.points_colour, dtype=np.float32)[:, None], pts.shape[1], axis=1)
        vis[paths.DETECTION_POINTS].set_object(mg.PointCloud(pts, colour, size=style.point_size_m))
        drawn.append(paths.DETECTION_POINTS)
    if det is not None and det.p_lidar is not None:
        opacity = 1.0 if det.found else style.rejected_opacity
        material = mg.MeshLambertMaterial(color=hex_colour(style.centroid_colour), opacity=opacity)
        vis[paths.CENTROID].set_object(mg.Sphere(style.centroid_radius_m), material)
        T = np.eye(4)
        T[:3, 3] = np.asarray(det.p_lidar, dtype=np.float64)
        vis[paths.CENTROID].set_transform(T)
        drawn.append(paths.CENTROID)
    if scene.bollard_mesh_lidar is not None:
        vertices, faces = (np.asarray(a) for a in scene.bollard_mesh_lidar)
        if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
            shapes = f"vertices {vertices.shape} and faces {faces.shape}"
            raise SceneError("bollard_mesh_lidar", f"{shapes} are not (N, 3) and (M, 3)")
        found = det is None or det.found
        opacity = style.bollard_opacity if found else style.rejected_opacity
        material = mg.MeshLambertMaterial(color=hex_colour(style.bollard_colour), opacity=opacity)
        vis[paths.BOLLARD].set_object(mg.TriangularMeshGeometry(vertices, faces), material)
        drawn.append(paths.BOLLARD)
    return drawn


def draw_occupants(vis: meshcat.Visualizer, scene: PreviewScene, cfg: PreviewConfig) -> list[str]:
    """Rope already on the bollard (``detection.occupants``), in lidar coordinates: each eye's returns as
    points, each line leading away as a rod along its seen axis; returns the paths drawn."""
    det, style = scene.detection, cfg.detection
    occ = None if det is None else det.occupants
    if occ is None or occ.T_lidar_bollard is None or not occ.occupied:
        return []
    R, t = occ.T_lidar_bollard[:3, :3], occ.T_lidar_bollard[:3, 3]
    rgb = np.asarray(style.occupant_colour, dtype=np.float32)
    drawn = []
    for k, eye in enumerate(occ.eyes):
        pts = (np.asarray(eye.points_b, dtype=np.float64) @ R.T + t).astype(np.float32).T
        path = f"{paths.OCCUPANTS}/eye_{k}"
        vis[path].set_object(
            mg.PointCloud(pts, np.repeat(rgb[:, None], pts.shape[1], axis=1), size=style.occupant_point_size_m)
        )
        drawn.append(path)
    material = mg.MeshLambertMaterial(color=hex_colour(style.occupant_colour))
    for k, line in enumerate(occ.lines):
        a, b = R @ line.p_from_b + t, R @ line.p_to_b + t
        length = float(np.linalg.norm(b - a))
        if length <= 0.0:
            continue
        y = (b - a) / length  # meshcat's cylinder stands along its y axis
        x = np.cross(y, [0.0, 0.0, 1.0] if abs(y[2]) < 0.9 else [1.0, 0.0, 0.0])
        x /= np.linalg.norm(x)
        T = np.eye(4)
        T[:3, :3] = np.column_stack([x, y, np.cross(x, y)])
        T[:3, 3] = 0.5 * (a + b)
        path = f"{paths.OCCUPANTS}/line_{k}"
        vis[path].set_object(mg.Cylinder(length, style.occupant_line_radius_m), material)
        vis[path].set_transform(T)
        drawn.append(path)
    return drawn


def draw_quay(vis: meshcat.Visualizer, scene: PreviewScene, cfg: PreviewConfig) -> list[str]:
    """The cell's quay as a translucent box (nothing without a cell); returns the paths drawn."""
    if scene.cell is None:
        return []
    T_base_quay, size_m = quay_box(scene.cell)
    material = mg.MeshLambertMaterial(color=hex_colour(cfg.cell.quay_colour), opacity=cfg.cell.quay_opacity)
    vis[paths.QUAY].set_object(mg.Box([float(s) for s in size_m]), material)
    vis[paths.QUAY].set_transform(T_base_quay)
    return [paths.QUAY]


def draw_eye(vis: meshcat.Visualizer, scene: PreviewScene, cfg: PreviewConfig, T_base_tcp: np.ndarray) -> None:
    """The rope's eye, a torus of the scene's diameter [m], at the TCP pose ``T_base_tcp`` (4, 4)."""
    style = cfg.eye
    diameter = style.default_diameter_m if scene.eye_diameter_m is None else scene.eye_diameter_m
    if diameter <= 0:
        raise SceneError("eye_diameter_m", f"{diameter} m is not a positive diameter")
    vertices, faces = torus_mesh(
        diameter / 2.0, style.tube_radius_m, style.ring_segments, style.tube_segments, style.axis
    )
    vis[paths.EYE].set_object(
        mg.TriangularMeshGeometry(vertices, faces), mg.MeshLambertMaterial(color=hex_colour(style.colour))
    )
    vis[paths.EYE].set_transform(T_base_tcp)


def draw_tcp_path(vis: meshcat.Visualizer, p_base: np.ndarray, cfg: PreviewConfig) -> None:
    """The TCP's path ``p_base`` (K, 3) [m] over the trajectory, as a polyline."""
    line = mg.Line(
        mg.PointsGeometry(p_base.T.astype(np.float32)), mg.LineBasicMaterial(color=hex_colour(cfg.eye.path_colour))
    )
    vis[paths.TCP_PATH].set_object(line)


def draw_message(vis: meshcat.Visualizer, text: str, cfg: PreviewConfig) -> None:
    """``text`` on a panel riding on the camera, above the view's centre, drawn over everything."""
    style = cfg.message
    png, aspect = message_png(text, style)
    texture = mg.ImageTexture(image=mg.PngImage(png))
    material = mg.MeshBasicMaterial(map=texture, transparent=True, opacity=0.95, depthTest=False, depthWrite=False)
    width = style.panel_width
    node = vis[paths.MESSAGE]
    node.set_object(PlaneGeometry(width, width * aspect), material)
    T = np.eye(4)  # in the camera's own frame: x right, y up, looking along -z
    T[:3, 3] = [0.0, style.panel_height_offset, -style.panel_distance]
    node.set_transform(T)
    vis[paths.MESSAGE + "/<object>"].set_property("renderOrder", 1000)


def arm_animation(
    vis: meshcat.Visualizer, arm: ArmView, q_frames: np.ndarray, T_base_eye: np.ndarray, cfg: PreviewConfig
) -> Animation:
    """One animation frame per row of ``q_frames`` [rad]: every arm geometry node and the eye (at
    ``T_base_eye[k]`` (K, 4, 4)) keyed at frame ``k``, at ``fps``; more nodes may be keyed before it is sent."""
    anim = Animation(default_framerate=cfg.animation.fps)
    for k, q in enumerate(q_frames):
        frame = anim.at_frame(vis, k)
        for path, pose in arm.poses(q).items():
            node = frame[path]
            node.set_transform(pose.T_base_node)
            node.set_property("scale", "vector3", [float(s) for s in pose.scale])
        frame[paths.EYE].set_transform(T_base_eye[k])
    return anim


def animate_arm(
    vis: meshcat.Visualizer, arm: ArmView, q_frames: np.ndarray, T_base_tcp: np.ndarray, cfg: PreviewConfig,
    autoplay: bool,
) -> None:  # fmt: skip
    """:func:`arm_animation` with the eye at the TCP, sent to ``vis`` and played at once if ``autoplay``."""
    anim = arm_animation(vis, arm, q_frames, T_base_tcp, cfg)
    vis.set_animation(anim, play=autoplay, repetitions=cfg.animation.repetitions)
