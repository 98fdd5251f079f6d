"""What the preview shows, and drawing it into a Meshcat visualizer.

Everything is drawn in the robot's base frame (Meshcat's world, z up). The scan and everything perception
reports live under the ``lidar`` node, whose transform is ``T_base_lidar``, so they are drawn in their own
lidar-frame coordinates. With no robot the base frame is the lidar frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import meshcat
import numpy as np

from mooring.preview import paths
from mooring.preview.arm import ArmView, check_trajectory, resample
from mooring.preview.camera import CameraPose, apply_camera, frame_points
from mooring.preview.config import PreviewConfig
from mooring.preview.draw import (
    animate_arm,
    apply_view,
    draw_detection,
    draw_eye,
    draw_message,
    draw_occupants,
    draw_quay,
    draw_scan,
    draw_tcp_path,
    draw_triad,
)
from mooring.preview.errors import SceneError
from perception.scan import Scan
from perception.types import Detection
from planning.types import Trajectory
from robots.batch_fk import frame_transforms
from robots.cell import Cell
from robots.kinematics import Kinematics
from robots.robot import Robot


@dataclass(frozen=True)
class PreviewScene:
    """The inputs of one preview; all but the scan are optional (draw what is known).

    ``q_scan`` [rad]: the arm's joint angles when the scan was taken (default: its observation pose); the
    arm is drawn there when there is no trajectory. ``T_base_lidar`` (4, 4): the scan's pose in the base
    frame; when None, the robot's lidar frame at ``q_scan``, or identity with no robot.
    ``bollard_mesh_lidar``: ``(vertices (N, 3) [m], faces (M, 3))`` of the bollard model at its estimated
    pose, in the lidar frame. ``eye_diameter_m``: the rope's eye [m] (the configured default when None).
    ``message``: shown to the operator; when None and the detection failed, its reason is shown.
    """

    scan: Scan
    detection: Detection | None = None
    robot: Robot | None = None
    trajectory: Trajectory | None = None
    T_base_lidar: np.ndarray | None = None
    bollard_mesh_lidar: tuple[np.ndarray, np.ndarray] | None = None
    eye_diameter_m: float | None = None
    cell: Cell | None = None
    message: str | None = None
    q_scan: np.ndarray | None = None

    def resolved_q_scan(self) -> np.ndarray:
        """``q_scan`` as given, else the robot's observation pose [rad] (``SceneError`` without a robot)."""
        if self.robot is None:
            raise SceneError("q_scan", "joint angles need the robot they belong to")
        q = self.robot.q_observe if self.q_scan is None else self.q_scan
        q = np.asarray(q, dtype=np.float64).reshape(-1)
        if q.shape != (self.robot.nq,):
            robot = f"robot {self.robot.name!r} has {self.robot.nq} joints"
            raise SceneError("q_scan", f"it has {q.size} values but {robot}")
        return q

    def resolved_T_base_lidar(self) -> np.ndarray:
        """``T_base_lidar`` as given, else the robot's lidar frame at ``q_scan``, else identity."""
        if self.T_base_lidar is not None:
            T = np.asarray(self.T_base_lidar, dtype=np.float64)
            if T.shape != (4, 4):
                raise SceneError("T_base_lidar", f"it has shape {T.shape}, not (4, 4)")
            return T
        if self.robot is not None:
            return Kinematics(self.robot).fk(self.resolved_q_scan(), self.robot.lidar_frame)
        return np.eye(4)

    def operator_message(self) -> str | None:
        """The message to show: the given one, else a failed detection's reason, else None."""
        if self.message:
            return self.message
        if self.detection is not None and not self.detection.found:
            return f"Bollard not found: {self.detection.reason or 'no reason given'}"
        return None


@dataclass(frozen=True)
class SceneSummary:
    """What :func:`build_scene` drew: the camera, the lidar pose, the node paths, counts and the message."""

    camera: CameraPose
    T_base_lidar: np.ndarray
    nodes: tuple[str, ...]
    n_scan_points: int
    n_animation_frames: int
    message: str | None
    title: str
    arm_pose_q: np.ndarray | None = None  # the configuration the arm is shown in [rad]
    tcp_path_base: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # [m], one per frame


def _key_points(
    scene: PreviewScene, T_base_lidar: np.ndarray, tcp_path: np.ndarray, q_shown: np.ndarray | None
) -> np.ndarray:
    """Points [m] in the base frame the camera must see: lidar, base, arm joints, detection, TCP path."""
    pts = [T_base_lidar[:3, 3]]
    if scene.robot is not None and q_shown is not None:
        pts.append(np.zeros(3))
        pts.extend(Kinematics(scene.robot).joint_origins(q_shown))
    det = scene.detection
    if det is not None and det.p_lidar is not None:
        pts.append(T_base_lidar[:3, :3] @ np.asarray(det.p_lidar, dtype=np.float64) + T_base_lidar[:3, 3])
    pts.extend(tcp_path)
    if len(pts) < 3:  # nothing but the lidar: frame the bulk of the scan
        p_base = scene.scan.points_xyz() @ T_base_lidar[:3, :3].T + T_base_lidar[:3, 3]
        if len(p_base):
            pts.extend(np.percentile(p_base, [10.0, 90.0], axis=0))
    return np.asarray(pts)


def build_scene(
    vis: meshcat.Visualizer,
    scene: PreviewScene,
    config: PreviewConfig | None = None,
    *,
    autoplay: bool | None = None,
) -> SceneSummary:
    """Draw ``scene`` into ``vis`` (clearing what was there) and return what was drawn.

    Draws the scan (thinned, colour-mapped), the detector's points and centroid, the bollard model, the
    rope already on it (its eyes' returns, its lines as rods), the
    quay box, the arm at the trajectory's first configuration (or at ``q_scan``), the rope's eye
    at the TCP, the base and lidar frames, the trajectory as a Meshcat animation at ``fps`` (played at
    once if ``autoplay``, default from the configuration) and the operator's message, and fixes the
    camera. ``SceneError`` if the trajectory does not fit the robot, or a trajectory comes without one.
    """
    cfg = config or PreviewConfig()
    if scene.trajectory is not None:
        if scene.robot is None:
            raise SceneError("trajectory", "a trajectory needs the robot it was planned for")
        check_trajectory(scene.robot, scene.trajectory)
    vis.delete()
    vis[paths.MESSAGE].delete()
    nodes: list[str] = []

    T_base_lidar = scene.resolved_T_base_lidar()
    vis[paths.LIDAR].set_transform(T_base_lidar)
    draw_triad(vis, paths.LIDAR_TRIAD, cfg.cell.triad_scale_m)
    draw_triad(vis, paths.BASE_TRIAD, cfg.cell.triad_scale_m)
    n_scan = draw_scan(vis, scene, cfg)
    nodes += [paths.LIDAR, paths.LIDAR_TRIAD, paths.BASE_TRIAD, paths.SCAN]
    nodes += draw_detection(vis, scene, cfg)
    nodes += draw_occupants(vis, scene, cfg)
    nodes += draw_quay(vis, scene, cfg)

    q_shown, tcp_path, n_frames = None, np.zeros((0, 3)), 0
    if scene.robot is not None:
        robot = scene.robot
        arm = ArmView(vis, robot, cfg.arm)
        if scene.trajectory is not None:
            _, q_frames = resample(scene.trajectory, cfg.animation.fps)
        else:
            q_frames = scene.resolved_q_scan()[None, :]
        q_shown = q_frames[0]
        arm.display(vis, q_shown)
        T_base_tcp = frame_transforms(robot, q_frames, robot.tcp_frame)
        draw_eye(vis, scene, cfg, T_base_tcp[0])
        nodes += list(arm.node_paths) + [paths.EYE]
        if scene.trajectory is not None:
            tcp_path = T_base_tcp[:, :3, 3]
            draw_tcp_path(vis, tcp_path, cfg)
            nodes.append(paths.TCP_PATH)
            play = cfg.animation.autoplay_live if autoplay is None else autoplay
            animate_arm(vis, arm, q_frames, T_base_tcp, cfg, play)
            n_frames = len(q_frames)

    camera = frame_points(_key_points(scene, T_base_lidar, tcp_path, q_shown), cfg.camera)
    apply_camera(vis, camera)
    view = cfg.view
    apply_view(vis, view)

    message = scene.operator_message()
    title = view.title if message is None else f"{view.title}: {message}"
    if message is not None:
        draw_message(vis, message, cfg)
        nodes.append(paths.MESSAGE)
    return SceneSummary(
        camera=camera, T_base_lidar=T_base_lidar, nodes=tuple(nodes), n_scan_points=n_scan,
        n_animation_frames=n_frames, message=message, title=title, arm_pose_q=q_shown, tcp_path_base=tcp_path,
    )  # fmt: skip
