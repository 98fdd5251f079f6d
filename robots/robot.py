"""The robot as the rest of the stack sees it: a Pinocchio model plus the frames and limits the task needs."""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin


@dataclass(frozen=True)
class JointLimits:
    """Per-joint limits, in the model's joint order.

    ``q_min``/``q_max`` [rad] and ``v_max`` [rad/s] may only be stricter than the URDF's (MoveIt's
    joint_limits convention); ``a_max`` [rad/s^2] and ``j_max`` [rad/s^3] come from configuration only.
    """

    q_min: np.ndarray
    q_max: np.ndarray
    v_max: np.ndarray
    a_max: np.ndarray
    j_max: np.ndarray


@dataclass(frozen=True)
class Reach:
    """A sphere the wrist centre can never leave: IK's quick reachability test.

    ``wrist_frame`` is fixed relative to the tool frames (so its target position follows from a tool
    target), and stays within ``radius_m`` [m] of ``center_m`` [m] (base frame) in every configuration.
    """

    wrist_frame: str
    center_m: np.ndarray
    radius_m: float


@dataclass(frozen=True)
class Robot:
    """A loaded arm: kinematic, collision and visual models, named frames and limits.

    Frames are named, not numbered: ``tool_frame`` (the flange's ``tool0``), ``lidar_frame`` (the scan's
    own frame: +x right, +y up, +z out of the sensor's plane) and ``tcp_frame`` (the rope gripper's TCP,
    the centre of the rope's eye). ``q_observe`` is the documented observation pose [rad]. ``reach``
    (optional) bounds where the wrist can go, for a quick out-of-reach test before IK iterates.
    ``observe_cell`` names the cell (``robots/cells/<name>.toml``) that ``q_observe`` was computed for.
    Its kinematics are ``robots.kinematics``' (FK, Jacobians, the joint-limits check) and IK ``robots.ik``'.
    """

    name: str
    model: pin.Model
    collision_model: pin.GeometryModel
    visual_source: Callable[[], pin.GeometryModel] = field(compare=False, repr=False)  # see visual_model
    limits: JointLimits
    tool_frame: str
    lidar_frame: str
    tcp_frame: str
    q_observe: np.ndarray
    urdf_path: Path
    package_dirs: tuple[str, ...] = ()
    reach: Reach | None = None
    observe_cell: str = "default"
    disabled_collision_pairs: tuple[tuple[str, str], ...] = ()  # link pairs not checked for self-collision

    @functools.cached_property
    def visual_model(self) -> pin.GeometryModel:
        """The visual geometry, built by ``visual_source`` when first read (the preview and the URDF export
        draw it; planning never does, and an example-robot-data arm's meshes take 0.4-0.6 s to load)."""
        return self.visual_source()

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the actuated joints, in configuration order."""
        return tuple(self.model.names[1:])

    @property
    def nq(self) -> int:
        """Number of joint coordinates (one per actuated joint for every arm here)."""
        return int(self.model.nq)

    def frame_id(self, name: str) -> int:
        """Pinocchio id of frame ``name``; ``KeyError`` naming the robot and the frame if it has none."""
        if not self.model.existFrame(name):
            raise KeyError(f"robot {self.name!r} has no frame {name!r}")
        return int(self.model.getFrameId(name))
