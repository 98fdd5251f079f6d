"""Forward kinematics, Jacobians and the joint-limits check of a loaded ``Robot``, in its base frame.

The stack's one FK: everything that needs a frame's pose or Jacobian at a configuration goes through
``Kinematics`` (Pinocchio); ``robots.batch_fk`` is its vectorised form for many samples at once, held to
this one by the tests. ``Kinematics`` owns one ``pin.Data`` (make one per thread); the module functions
make a fresh one per call. Transforms are 4x4 homogeneous matrices ``T_base_<frame>`` [m]; Jacobians are
6 x nv (rows: linear [m/rad], angular [rad/rad]), LOCAL_WORLD_ALIGNED unless asked otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from robots.errors import InvalidJointVector
from robots.robot import JointLimits, Robot


def check_q(robot: Robot, q: np.ndarray) -> np.ndarray:
    """``q`` [rad] as a float array of shape (nq,); ``InvalidJointVector`` if the shape is wrong or an
    entry is not finite."""
    q = np.asarray(q, dtype=float)
    finite = bool(np.all(np.isfinite(q)))
    if q.shape != (robot.nq,) or not finite:
        raise InvalidJointVector(robot.name, tuple(q.shape), robot.nq, finite)
    return q


@dataclass(frozen=True)
class OutsideLimits:
    """The joint position furthest outside its limits: ``sample`` (0 for a single configuration) and
    ``joint`` indices, its value ``q_rad``, the limits ``q_min_rad``/``q_max_rad`` and the crossed one,
    ``bound_rad`` [rad]."""

    sample: int
    joint: int
    q_rad: float
    q_min_rad: float
    q_max_rad: float

    @property
    def bound_rad(self) -> float:
        return self.q_min_rad if self.q_rad < self.q_min_rad else self.q_max_rad


def outside_limits(limits: JointLimits, q: np.ndarray, tol_rad: float | np.ndarray = 0.0) -> OutsideLimits | None:
    """The joint limits check: ``None`` if every position of ``q`` ((nq,) or (n, nq) [rad]) lies within
    ``[q_min - tol_rad, q_max + tol_rad]`` (``tol_rad`` scalar or per joint [rad]), else the worst excess."""
    q = np.asarray(q, dtype=float)
    samples = np.atleast_2d(q)
    excess = np.maximum(limits.q_min - tol_rad - samples, samples - limits.q_max - tol_rad)
    if not np.any(excess > 0.0) and not np.isnan(excess).any():
        return None
    excess = np.where(np.isnan(excess), np.inf, excess)  # a NaN position is outside every limit
    k, j = np.unravel_index(int(np.argmax(excess)), excess.shape)
    return OutsideLimits(int(k), int(j), float(samples[k, j]), float(limits.q_min[j]), float(limits.q_max[j]))


class Kinematics:
    """FK and Jacobians of one robot with a reusable ``pin.Data`` (not thread-safe: one per thread).

    ``placement``/``fk``/``jacobian`` check ``q``. Solvers iterating on configurations they made
    themselves use the unchecked pair ``update(q)`` then ``frame_placement``/``frame_jacobian`` (one FK,
    several frames or Jacobians read from it).
    """

    def __init__(self, robot: Robot) -> None:
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()

    def update(self, q: np.ndarray) -> None:
        """FK and every joint's Jacobian at ``q`` [rad] (an (nq,) float array, not checked)."""
        pin.computeJointJacobians(self.model, self.data, q)

    def update_placements(self, q: np.ndarray) -> None:
        """FK only at ``q`` [rad] (an (nq,) float array, not checked): the joints' placements, bit for bit
        those of :meth:`update`, without the Jacobians (``frame_jacobian`` is not valid after it)."""
        pin.forwardKinematics(self.model, self.data, q)

    def frame_placement(self, frame_id: int) -> pin.SE3:
        """``T_base_frame`` of frame ``frame_id`` at the configuration of the last ``update`` (a view into
        this object's data: copy it to keep it past the next update)."""
        return pin.updateFramePlacement(self.model, self.data, frame_id)

    def frame_jacobian(self, frame_id: int, reference: pin.ReferenceFrame = pin.LOCAL_WORLD_ALIGNED) -> np.ndarray:
        """6 x nv Jacobian of frame ``frame_id`` in ``reference`` at the configuration of the last ``update``."""
        return pin.getFrameJacobian(self.model, self.data, frame_id, reference)

    def frame_bias_acceleration(self, q: np.ndarray, v: np.ndarray, frame_id: int) -> np.ndarray:
        """The classical acceleration (6,) of frame ``frame_id`` at ``q`` [rad] moving at ``v`` [rad/s] with
        zero joint acceleration, LOCAL_WORLD_ALIGNED: linear [m/s^2] then angular [rad/s^2] (``J qdd`` plus
        this is the frame's acceleration). ``q`` and ``v`` are (nq,) float arrays, not checked."""
        pin.forwardKinematics(self.model, self.data, q, v, np.zeros(self.model.nv))
        a = pin.getFrameClassicalAcceleration(self.model, self.data, frame_id, pin.LOCAL_WORLD_ALIGNED)
        return np.concatenate([a.linear, a.angular])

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

    def update_geometry(self, q: np.ndarray, geometry: pin.GeometryModel, geometry_data: pin.GeometryData) -> None:
        """Place every object of ``geometry`` (the robot's visual or collision model) at ``q`` [rad]: its
        pose in the base frame is then ``geometry_data.oMg[i]``."""
        q = check_q(self.robot, q)
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateGeometryPlacements(self.model, self.data, geometry, geometry_data)

    def joint_origins(self, q: np.ndarray) -> np.ndarray:
        """Positions (njoints, 3) [m] in the base frame of every joint's origin at ``q`` [rad]."""
        q = check_q(self.robot, q)
        pin.forwardKinematics(self.model, self.data, q)
        return np.array([M.translation for M in self.data.oMi[1:]])


def fk(robot: Robot, q: np.ndarray, frame: str) -> np.ndarray:
    """``T_base_frame`` (4x4, [m]) of ``robot`` at ``q`` [rad]."""
    return Kinematics(robot).fk(q, frame)


def T_base_lidar(robot: Robot, q: np.ndarray) -> np.ndarray:
    """``T_base_lidar`` (4x4, [m]): maps points of a scan taken at ``q`` [rad] into the base frame."""
    return Kinematics(robot).fk(q, robot.lidar_frame)


def frame_jacobian(robot: Robot, q: np.ndarray, frame: str) -> np.ndarray:
    """6 x nv Jacobian of ``frame`` at ``q`` [rad] in LOCAL_WORLD_ALIGNED (see ``Kinematics.jacobian``)."""
    return Kinematics(robot).jacobian(q, frame)
