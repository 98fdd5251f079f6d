"""The arm in the viewer: its URDF geometry through Pinocchio's MeshcatVisualizer, posed and animated.

Node paths are Pinocchio's: ``<root>/visuals/<geometry name>`` (shown) and ``<root>/collisions/<name>``
(hidden, toggled in the viewer's controls). Both are posed, so the collision view is right too.
"""

from __future__ import annotations

from dataclasses import dataclass

import meshcat
import numpy as np
import pinocchio as pin
from pinocchio.visualize import MeshcatVisualizer

from mooring.preview.config import ArmStyle
from mooring.preview.errors import SceneError
from planning.types import Trajectory
from robots.kinematics import Kinematics
from robots.robot import Robot


@dataclass(frozen=True)
class NodePose:
    """A node's pose in the base frame: rigid transform ``T_base_node`` (4, 4) and the mesh ``scale`` (3,)."""

    T_base_node: np.ndarray
    scale: np.ndarray

    def matrix(self) -> np.ndarray:
        """The transform Meshcat's ``set_transform`` takes (scale folded into the rotation's columns)."""
        M = self.T_base_node.copy()
        M[:3, :3] = M[:3, :3] * self.scale
        return M


class ArmView:
    """The arm loaded into a visualizer; poses its geometry nodes for a configuration ``q`` [rad]."""

    def __init__(self, vis: meshcat.Visualizer, robot: Robot, style: ArmStyle) -> None:
        self.robot = robot
        self._kin = Kinematics(robot)
        self._viz = MeshcatVisualizer(robot.model, robot.collision_model, robot.visual_model)
        self._viz.initViewer(viewer=vis)
        color = None if style.colour is None else list(style.colour)
        self._viz.loadViewerModel(rootNodeName=style.root_node, visual_color=color, collision_color=color)
        self.root = style.root_node
        self._groups = [
            (robot.visual_model, self._viz.visual_data, pin.GeometryType.VISUAL),
            (robot.collision_model, self._viz.collision_data, pin.GeometryType.COLLISION),
        ]

    @property
    def node_paths(self) -> tuple[str, ...]:
        """Viewer paths (relative to the visualizer's root) of every geometry node of the arm."""
        return tuple(
            self._viz.getViewerNodeName(obj, kind)
            for model, _, kind in self._groups
            if model is not None
            for obj in model.geometryObjects
        )

    def poses(self, q: np.ndarray) -> dict[str, NodePose]:
        """Each geometry node's pose at ``q`` [rad], keyed by viewer path."""
        out: dict[str, NodePose] = {}
        for geom_model, geom_data, kind in self._groups:
            if geom_model is None:
                continue
            self._kin.update_geometry(q, geom_model, geom_data)
            for i, obj in enumerate(geom_model.geometryObjects):
                path = self._viz.getViewerNodeName(obj, kind)
                out[path] = NodePose(geom_data.oMg[i].homogeneous.copy(), np.asarray(obj.meshScale, dtype=float))
        return out

    def display(self, vis: meshcat.Visualizer, q: np.ndarray) -> None:
        """Pose every geometry node at ``q`` [rad]."""
        for path, pose in self.poses(q).items():
            vis[path].set_transform(pose.matrix())


def check_trajectory(robot: Robot, trajectory: Trajectory) -> None:
    """``SceneError`` naming the first mismatched joint if ``trajectory`` is not for ``robot``'s joints."""
    names = tuple(trajectory.joint_names)
    if names != robot.joint_names:
        for k, (a, b) in enumerate(zip(names, robot.joint_names)):
            if a != b:
                raise SceneError("trajectory", f"joint {k} is {a!r} but robot {robot.name!r} has {b!r} there")
        raise SceneError(
            "trajectory", f"it has {len(names)} joints but robot {robot.name!r} has {len(robot.joint_names)}"
        )
    q = np.asarray(trajectory.q)
    if q.ndim != 2 or q.shape[1] != robot.nq or len(q) != len(trajectory.t) or len(q) == 0:
        raise SceneError("trajectory", f"q has shape {q.shape}, not (len(t)={len(trajectory.t)}, {robot.nq})")


def resample(trajectory: Trajectory, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Frame times ``t`` [s] (K,), ``k / fps`` from the start, and the configurations ``q`` (K, nq) [rad].

    The last frame is the first at or after the trajectory's end (it shows the final configuration).
    Linear interpolation between samples: the trajectory's own period is far shorter than a frame's.
    """
    t_src = np.asarray(trajectory.t, dtype=np.float64)
    q_src = np.asarray(trajectory.q, dtype=np.float64)
    n_frames = int(np.ceil((t_src[-1] - t_src[0]) * fps - 1e-9)) + 1
    t = t_src[0] + np.arange(n_frames) / fps
    q = np.stack([np.interp(t, t_src, q_src[:, j]) for j in range(q_src.shape[1])], axis=1)
    return t, q
