"""The closed loop's run (:class:`~mooring.preview.cellrun.CellRun`) drawn and animated in the preview.

Everything is in the arm's base frame, which moves with the ship. One Meshcat animation at the preview's
``fps`` (the 4 ms samples resampled): the arm along its commanded joints; the rope's eye (a ring of the
eye's inner radius) at ``tool0 · T_tool0_eye`` until the release sample, then left where it was on the
head, riding with it; the whole bollard (the scaled CAD mesh the detector uses: head, post and base; given
no model, only a cylinder of the head's radius and depth below its top) on its axis at the true pose
(simulator) or, without a truth, at the tracker's estimates; the quay carried along
with the head (the ship's motion seen from the base). Drawn once: the eye's path, the tracker's estimates
and the measurements (each frame's, where the bollard was found), the base frame. The camera is framed as
:func:`mooring.preview.scene.build_scene` frames a plan's preview.
"""

from __future__ import annotations

import meshcat
import meshcat.geometry as mg
import numpy as np

from mooring.cell.evaluate import Judgement, judge_eye
from mooring.pipeline import axis_top_bollard
from mooring.preview import paths
from mooring.preview.arm import ArmView, resample
from mooring.preview.camera import apply_camera, frame_points
from mooring.preview.cellrun import CellRun, LogError, check_robot
from mooring.preview.cellview import quay_box
from mooring.preview.config import PreviewConfig
from mooring.preview.draw import apply_view, arm_animation, draw_message, draw_tcp_path, draw_triad, hex_colour
from mooring.preview.html import decorate, panel_html
from mooring.preview.scene import SceneSummary
from mooring.preview.server import LoopbackViewer
from mooring.preview.shapes import torus_mesh
from perception.model import BollardModel
from planning.types import Trajectory
from robots.batch_fk import frame_transforms
from robots.cell import Cell
from robots.kinematics import Kinematics
from robots.robot import Robot

BOLLARD = "bollard"  # transform: the head top on the axis, z along the axis
BOLLARD_HEAD = "bollard/head"  # without a model: the head alone
BOLLARD_MODEL = "bollard/model"  # the whole bollard, from the CAD mesh
MATCH_TOL_M = 1e-6  # the log's head and the model's: the same numbers (the log writes the model's geometry)
R_TOP_BOLLARD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # bollard frame (+y up) -> z up
ESTIMATES = "tracker/estimates"
MEASUREMENTS = "tracker/measurements"


def T_axis(p_top_base: np.ndarray, up_base: np.ndarray) -> np.ndarray:
    """``T_base_bollard`` (K, 4, 4): origin at the head tops ``p_top_base`` (K, 3) [m], z along the axes
    ``up_base`` (K, 3) (the smallest rotation from the base's z: the turn about the axis is not known)."""
    u = up_base / np.linalg.norm(up_base, axis=1, keepdims=True)
    v = np.stack([-u[:, 1], u[:, 0], np.zeros(len(u))], axis=1)  # z x u
    c = np.clip(u[:, 2], -1.0 + 1e-9, None)
    V = np.zeros((len(u), 3, 3))
    V[:, 0, 2], V[:, 1, 2], V[:, 2, 0], V[:, 2, 1] = v[:, 1], -v[:, 0], -v[:, 1], v[:, 0]
    V[:, 0, 1], V[:, 1, 0] = -v[:, 2], v[:, 2]
    T = np.broadcast_to(np.eye(4), (len(u), 4, 4)).copy()
    T[:, :3, :3] = np.eye(3) + V + (V @ V) / (1.0 + c)[:, None, None]
    T[:, :3, 3] = p_top_base
    return T


def _interp(t_src: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``values`` (n, d) sampled at ``t_src`` (n,) [s], linearly interpolated at ``t`` (held beyond the ends)."""
    return np.stack([np.interp(t, t_src, values[:, j]) for j in range(values.shape[1])], axis=1)


def bollard_track(run: CellRun) -> tuple[np.ndarray, np.ndarray, str] | None:
    """The head top (n, 3) [m] and axis (n, 3) at every sample, and what they are: the truth (simulator),
    else the tracker's estimates (interpolated between frames), else None (the bollard was never found)."""
    if run.p_top_base is not None and run.up_base is not None:
        return run.p_top_base, run.up_base, "true pose"
    if len(run.est_t_s) == 0 or len(run.meas_t_s) == 0:
        return None
    order = np.argsort(run.est_t_s, kind="stable")
    p_top = _interp(run.est_t_s[order], run.p_est_base[order], run.t_s)
    order = np.argsort(run.meas_t_s, kind="stable")
    up = _interp(run.meas_t_s[order], run.up_meas_base[order], run.t_s)
    return p_top, up / np.linalg.norm(up, axis=1, keepdims=True), "estimate"


def eye_poses(
    robot: Robot, run: CellRun, t: np.ndarray, q: np.ndarray, track: tuple[np.ndarray, np.ndarray] | None
) -> np.ndarray:
    """``T_base_eye`` (K, 4, 4) at times ``t`` (K,) [s] with joints ``q`` (K, nq) [rad]: at the gripper
    (``tool0 · T_tool0_eye``) before the release sample, then where it was let go on the head, moving with
    the head's pose ``track`` (head tops and axes per sample) or, without one, fixed in the base frame."""
    T_base_eye = frame_transforms(robot, q, robot.tool_frame) @ run.T_tool0_eye
    ri = run.release_index
    if ri is None:
        return T_base_eye
    T_release = frame_transforms(robot, run.q[ri : ri + 1], robot.tool_frame)[0] @ run.T_tool0_eye
    after = t >= run.t_s[ri]
    if track is None:
        T_base_eye[after] = T_release
        return T_base_eye
    p_top, up = track
    T_bollard_eye = np.linalg.inv(T_axis(p_top[ri : ri + 1], up[ri : ri + 1])[0]) @ T_release
    T_base_bollard = T_axis(_interp(run.t_s, p_top, t[after]), _interp(run.t_s, up, t[after]))
    T_base_eye[after] = T_base_bollard @ T_bollard_eye
    return T_base_eye


def judge_run(robot: Robot, run: CellRun) -> Judgement | None:
    """Miss and contact of the run against the log's truth (:func:`mooring.cell.evaluate.judge_eye`); None
    without a truth (a recorded source)."""
    if run.p_top_base is None or run.up_base is None:
        return None
    p_top, up = run.p_top_base, run.up_base

    def truth(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return _interp(run.t_s, p_top, t), _interp(run.t_s, up, t)

    p_eye = (frame_transforms(robot, run.q, robot.tool_frame) @ run.T_tool0_eye)[:, :3, 3]
    return judge_eye(
        run.t_s, p_eye, run.release_index, truth, run.eye_inner_radius_m, run.head_radius_m, run.head_depth_m
    )


def status_line(run: CellRun, robot: Robot, cell: Cell | None) -> str:
    """One line: the arm, the outcome and its reason, the release, the miss at release, the frames."""
    parts = [robot.name + (f" in cell {cell.name}" if cell is not None else "")]
    parts.append("placed" if run.outcome == "placed" else f"ABORTED: {run.reason or 'no reason given'}")
    ri = run.release_index
    parts.append("release never" if ri is None else f"release t = {run.t_s[ri]:.3f} s (sample {ri})")
    j = judge_run(robot, run)
    if j is None:
        parts.append("miss unknown (recorded frames: no truth; the head is drawn at the tracker's estimates)")
    else:
        miss = "n/a" if j.miss_m is None else f"{1e3 * j.miss_m:.1f} mm"
        parts.append(f"eye-to-axis miss at release {miss}, contact while held: {'YES' if j.contact else 'no'}")
    parts.append(f"{run.n_frames} frames, bollard found in {run.n_found}")
    return " · ".join(parts)


def legend(run: CellRun, cfg: PreviewConfig, whole: bool = True) -> list[tuple[str, tuple[float, float, float]]]:
    """(label, RGB in [0, 1]) of what :func:`build_cell_scene` draws (``whole``: the bollard's model)."""
    head = "the true pose" if run.has_truth else "the tracker's estimate"
    return [
        ("rope's eye (held, then on the head after the release), its path", cfg.eye.colour),
        (f"{'bollard (its CAD model)' if whole else 'bollard head'} at {head}", cfg.detection.bollard_colour),
        ("tracker's estimates of the head top, per frame", cfg.detection.centroid_colour),
        ("measured head tops, per frame", cfg.detection.points_colour),
        ("quay (moving with the ship's motion as seen from the base)", cfg.cell.quay_colour),
        ("base frame: x red, y green, z blue", (0.0, 0.0, 0.0)),
    ]


def draw_head(vis: meshcat.Visualizer, run: CellRun, cfg: PreviewConfig) -> None:
    """The bollard's head under node :data:`BOLLARD` (whose frame is the head top, z along the axis): a
    cylinder of the head's radius from the top down by the head's depth [m]."""
    det = cfg.detection
    material = mg.MeshLambertMaterial(color=hex_colour(det.bollard_colour), opacity=det.bollard_opacity)
    vis[BOLLARD_HEAD].set_object(mg.Cylinder(run.head_depth_m, run.head_radius_m), material)
    T_head = np.eye(4)  # meshcat's cylinder is centred on its own y axis: turn y onto z, hang it below the top
    T_head[:3, :3] = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]
    T_head[2, 3] = -0.5 * run.head_depth_m
    vis[BOLLARD_HEAD].set_transform(T_head)


def bollard_mesh_top(model: BollardModel) -> tuple[np.ndarray, np.ndarray]:
    """The model's mesh ``(vertices (V, 3) [m], faces (F, 3))`` in the frame of node :data:`BOLLARD`: the
    origin on the axis at the head's highest point (what the log's ``p_top_base`` is), z up the axis, x the
    model's x (the simulator's bollard stands with its x along the quay's, as the base's at rest)."""
    p_top_bollard = axis_top_bollard(model)
    return (np.asarray(model.vertices) - p_top_bollard) @ R_TOP_BOLLARD.T, np.asarray(model.faces)


def draw_bollard(vis: meshcat.Visualizer, run: CellRun, cfg: PreviewConfig, model: BollardModel) -> None:
    """The whole bollard under node :data:`BOLLARD`: the scaled CAD mesh, head, post and base.

    ``LogError`` if the log's head (``head_radius_m``, ``head_depth_m``) is not the model's: the log was
    made with another bollard than the configured one, and drawing this one would show a wrong picture."""
    for key, logged, modelled in (
        ("head_radius_m", run.head_radius_m, model.head_radius_m),
        ("head_depth_m", run.head_depth_m, model.head_depth_m),
    ):
        if abs(logged - modelled) > MATCH_TOL_M:
            raise LogError(
                key,
                f"({logged:.4f} m) is not the configured bollard's ({modelled:.4f} m): the run used another bollard "
                "model; view its log with the run's --config",
            )
    det = cfg.detection
    material = mg.MeshLambertMaterial(color=hex_colour(det.bollard_colour), opacity=det.bollard_opacity)
    vis[BOLLARD_MODEL].set_object(mg.TriangularMeshGeometry(*bollard_mesh_top(model)), material)


def ship_quay(cell: Cell, T_base_bollard: np.ndarray | None) -> np.ndarray:
    """``T_base_quay`` (K, 4, 4) of the quay box's centre, carried with the head: the head's pose relative to
    its nominal one (the cell's head top, upright) is the ship's motion seen from the base. Without a head
    pose, the cell's fixed quay (1, 4, 4)."""
    T_base_quay = quay_box(cell)[0]
    if T_base_bollard is None:
        return T_base_quay[None]
    T_nominal = np.eye(4)
    T_nominal[:3, 3] = cell.p_base_head_top
    return T_base_bollard @ np.linalg.inv(T_nominal) @ T_base_quay


def _points(
    vis: meshcat.Visualizer, path: str, p_base: np.ndarray, rgb: tuple[float, float, float], size_m: float
) -> None:
    colour = np.repeat(np.asarray(rgb, dtype=np.float32)[:, None], len(p_base), axis=1)
    vis[path].set_object(mg.PointCloud(p_base.T.astype(np.float32), colour, size=size_m))


def build_cell_scene(
    vis: meshcat.Visualizer,
    run: CellRun,
    robot: Robot,
    cell: Cell | None = None,
    config: PreviewConfig | None = None,
    *,
    bollard: BollardModel | None = None,
    autoplay: bool | None = None,
) -> SceneSummary:
    """Draw and animate ``run`` into ``vis`` (clearing it; see the module docstring); returns what was drawn.

    ``bollard``: the configured bollard's model, drawn whole (None: the head alone, from the log's sizes).
    ``LogError`` if the log is not ``robot``'s or not ``bollard``'s. An aborted run's reason is the
    operator's message.
    """
    cfg = config or PreviewConfig()
    check_robot(run, robot)
    vis.delete()
    vis[paths.MESSAGE].delete()
    draw_triad(vis, paths.BASE_TRIAD, cfg.cell.triad_scale_m)
    nodes = [paths.BASE_TRIAD]

    traj = Trajectory(t=run.t_s, q=run.q, qd=np.zeros_like(run.q), qdd=np.zeros_like(run.q), dt_s=run.dt_s,
                      joint_names=robot.joint_names)  # fmt: skip
    t_frames, q_frames = resample(traj, cfg.animation.fps)
    track = bollard_track(run)
    T_base_eye = eye_poses(robot, run, t_frames, q_frames, None if track is None else track[:2])

    arm = ArmView(vis, robot, cfg.arm)
    arm.display(vis, q_frames[0])
    style = cfg.eye
    ring = torus_mesh(run.eye_inner_radius_m + style.tube_radius_m, style.tube_radius_m, style.ring_segments,
                      style.tube_segments, "z")  # fmt: skip
    vis[paths.EYE].set_object(mg.TriangularMeshGeometry(*ring), mg.MeshLambertMaterial(color=hex_colour(style.colour)))
    vis[paths.EYE].set_transform(T_base_eye[0])
    eye_path = T_base_eye[:, :3, 3]
    draw_tcp_path(vis, eye_path, cfg)
    nodes += list(arm.node_paths) + [paths.EYE, paths.TCP_PATH]

    det = cfg.detection
    if len(run.est_t_s):
        _points(vis, ESTIMATES, run.p_est_base, det.centroid_colour, det.point_size_m)
        nodes.append(ESTIMATES)
    if len(run.meas_t_s):
        _points(vis, MEASUREMENTS, run.p_meas_base, det.points_colour, det.point_size_m)
        nodes.append(MEASUREMENTS)

    anim = arm_animation(vis, arm, q_frames, T_base_eye, cfg)
    key_points = [np.zeros(3), *Kinematics(robot).joint_origins(q_frames[0]), *eye_path]
    T_base_bollard = None
    if track is not None:
        T_base_bollard = T_axis(_interp(run.t_s, track[0], t_frames), _interp(run.t_s, track[1], t_frames))
        if bollard is not None:
            draw_bollard(vis, run, cfg, bollard)
            nodes += [BOLLARD, BOLLARD_MODEL]
            p_base_foot = T_base_bollard[0, :3, :3] @ [0.0, 0.0, -bollard.height_m] + T_base_bollard[0, :3, 3]
            key_points.append(p_base_foot)  # the camera frames the whole bollard, its base too
        else:
            draw_head(vis, run, cfg)
            nodes += [BOLLARD, BOLLARD_HEAD]
        key_points.append(T_base_bollard[0, :3, 3])
    if cell is not None:
        T_base_quay = ship_quay(cell, T_base_bollard)
        material = mg.MeshLambertMaterial(color=hex_colour(cfg.cell.quay_colour), opacity=cfg.cell.quay_opacity)
        vis[paths.QUAY].set_object(mg.Box([float(s) for s in quay_box(cell)[1]]), material)
        nodes.append(paths.QUAY)
    for k in range(len(t_frames)):
        frame = anim.at_frame(vis, k)
        if T_base_bollard is not None:
            frame[BOLLARD].set_transform(T_base_bollard[k])
        if cell is not None and T_base_bollard is not None:
            frame[paths.QUAY].set_transform(T_base_quay[k])
    if T_base_bollard is not None:
        vis[BOLLARD].set_transform(T_base_bollard[0])
    if cell is not None:
        vis[paths.QUAY].set_transform(T_base_quay[0])
    play = cfg.animation.autoplay_live if autoplay is None else autoplay
    vis.set_animation(anim, play=play, repetitions=cfg.animation.repetitions)

    camera = frame_points(np.asarray(key_points), cfg.camera)
    apply_camera(vis, camera)
    view = cfg.view
    apply_view(vis, view)

    message = None if run.outcome == "placed" else f"Aborted: {run.reason or 'no reason given'}"
    title = f"{view.title}: closed loop, {run.outcome}"
    if message is not None:
        draw_message(vis, message, cfg)
        nodes.append(paths.MESSAGE)
    T_base_lidar = Kinematics(robot).fk(q_frames[0], robot.lidar_frame)
    return SceneSummary(
        camera=camera, T_base_lidar=T_base_lidar, nodes=tuple(nodes), n_scan_points=0,
        n_animation_frames=len(t_frames), message=message, title=title, arm_pose_q=q_frames[0],
        tcp_path_base=eye_path,
    )  # fmt: skip


def render_cell_html(
    run: CellRun,
    robot: Robot,
    cell: Cell | None = None,
    config: PreviewConfig | None = None,
    bollard: BollardModel | None = None,
) -> tuple[str, SceneSummary]:
    """The run's preview as one self-contained page (a loopback meshcat server is run briefly to build it),
    with the status line (outcome, reason, miss) and the legend in its panel."""
    cfg = config or PreviewConfig()
    with LoopbackViewer(cfg.server) as viewer:
        summary = build_cell_scene(viewer.vis, run, robot, cell, cfg, bollard=bollard, autoplay=False)  # page plays it
        page = viewer.static_html()
    panel = panel_html(status_line(run, robot, cell), legend(run, cfg, whole=bollard is not None))
    return decorate(page, summary, cfg, panel=panel), summary
