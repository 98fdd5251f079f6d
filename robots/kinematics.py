"""Forward kinematics and Jacobians of a loaded ``Robot``, in its base frame.

``Kinematics`` owns one ``pin.Data`` (make one per thread); the module functions make a fresh one per
call. Transforms are 4x4 homogeneous matrices ``T_base_<frame>`` [m]; Jacobians are 6 x nv in
LOCAL_WORLD_ALIGNED (rows: linear [m/rad], angular [rad/rad]).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from robots.errors import InvalidJointVector
from robots.robot import Robot


def check_q(robot: Robot, q: np.ndarray) -> np.ndarray:
    """``q`` [rad] as a float array of shape (nq,); ``InvalidJointVector`` if the shape is wrong or an
    entry is not finite."""
    q = np.asarray(q, dtype=float)
    finite = bool(np.all(np.isfinite(q)))
    if q.shape != (robot.nq,) or not finite:
        raise InvalidJointVector(robot.name, tuple(q.shape), robot.nq, finite)
    return q


class Kinematics:
    """FK and Jacobians of one robot with a reusable ``pin.Data`` (not thread-safe: one per thread)."""

    def __init__(self, robot: Robot) -> None:
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()

    def placement(self, q: np.ndarray, frame: str) -> pin.SE3:
        """Pose of ``frame`` in the base frame at ``q`` [rad], as a ``pin.SE3``."""
        q = check_q(self.robot, q)
        fid = self.robot.frame_id(frame)
        pin.forwardKinematics(self.model, self.data, q)
        return pin.updateFramePlacement(self.model, self.data, fid).copy()

    def fk(self, q: np.ndarray, frame: str) -> np.ndarray:
        """``T_base_frame`` (4x4) at ``q`` [rad]."""
        return self.placement(q, frame).homogeneous

    def jacobian(self, q: np.ndarray, frame: str) -> np.ndarray:
        """6 x nv Jacobian of ``frame`` at ``q`` [rad], LOCAL_WORLD_ALIGNED: the frame origin's linear
        velocity [m/s] and the frame's angular velocity [rad/s], both in base axes, per joint rate."""
        q = check_q(self.robot, q)
        fid = self.robot.frame_id(frame)
        return pin.computeFrameJacobian(self.model, self.data, q, fid, pin.LOCAL_WORLD_ALIGNED).copy()


def fk(robot: Robot, q: np.ndarray, frame: str) -> np.ndarray:
    """``T_base_frame`` (4x4, [m]) of ``robot`` at ``q`` [rad]."""
    return Kinematics(robot).fk(q, frame)


def T_base_lidar(robot: Robot, q: np.ndarray) -> np.ndarray:
    """``T_base_lidar`` (4x4, [m]): maps points of a scan taken at ``q`` [rad] into the base frame."""
    return Kinematics(robot).fk(q, robot.lidar_frame)


def frame_jacobian(robot: Robot, q: np.ndarray, frame: str) -> np.ndarray:
    """6 x nv Jacobian of ``frame`` at ``q`` [rad] in LOCAL_WORLD_ALIGNED (see ``Kinematics.jacobian``)."""
    return Kinematics(robot).jacobian(q, frame)
