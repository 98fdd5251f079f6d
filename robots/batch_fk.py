"""``robots.kinematics``' FK and Jacobians for many joint samples at once, vectorised in numpy.

An optimisation, not a second definition: the tests hold it to ``robots.kinematics.Kinematics``
(Pinocchio) to 1e-12. Written from the model's joint placements and axes rather than by looping over
Pinocchio, so that a whole sampled trajectory (thousands of samples) costs a few numpy operations per
joint; the checks that use it are also independent of the solver that produced the samples. Supports
serial chains of 1-DoF revolute joints (``JointModelRX/RY/RZ`` and ``JointModelRevoluteUnaligned``),
which is every arm of this stack.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from robots.robot import Robot

_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}


class UnsupportedJoint(ValueError):
    """The model has a joint that batch FK does not handle."""

    def __init__(self, joint: str, kind: str) -> None:
        self.joint = joint
        self.kind = kind
        super().__init__(f"batch FK handles 1-DoF revolute joints only, but joint {joint!r} is a {kind}.")


def _axis(model: pin.Model, joint: int) -> np.ndarray:
    jm = model.joints[joint]
    kind = jm.shortname()
    if kind in _AXES:
        return np.array(_AXES[kind])
    if kind == "JointModelRevoluteUnaligned":
        return np.asarray(jm.extract().axis, dtype=float)
    raise UnsupportedJoint(model.names[joint], kind)


def _rotations(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues: rotations (n, 3, 3) by ``angle`` (n,) [rad] about the unit ``axis`` (3,)."""
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def frame_placements(robot: Robot, q: np.ndarray, frame: str) -> tuple[np.ndarray, np.ndarray]:
    """Rotations (n, 3, 3) and positions (n, 3) [m] of ``frame`` in the base frame for samples ``q`` (n, nq)."""
    model = robot.model
    fid = robot.frame_id(frame)
    n = len(q)
    R = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    p = np.zeros((n, 3))
    for joint in _chain(model, int(model.frames[fid].parentJoint)):
        M = model.jointPlacements[joint]
        p = p + R @ np.ascontiguousarray(M.translation)
        R_joint = np.ascontiguousarray(M.rotation) @ _rotations(_axis(model, joint), q[:, model.joints[joint].idx_q])
        R = R @ R_joint
    F = model.frames[fid].placement
    return R @ np.ascontiguousarray(F.rotation), p + R @ np.ascontiguousarray(F.translation)


def frame_transforms(robot: Robot, q: np.ndarray, frame: str) -> np.ndarray:
    """``T_base_frame`` (n, 4, 4) [m] of ``frame`` for samples ``q`` (n, nq) [rad]."""
    R, p = frame_placements(robot, np.atleast_2d(np.asarray(q, dtype=float)), frame)
    T = np.broadcast_to(np.eye(4), (len(p), 4, 4)).copy()
    T[:, :3, :3], T[:, :3, 3] = R, p
    return T


def frame_jacobians(robot: Robot, q: np.ndarray, frame: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rotations (n, 3, 3), positions (n, 3) [m] and LOCAL_WORLD_ALIGNED Jacobians (n, 6, nq) of ``frame``.

    Jacobian rows: the frame origin's linear velocity [m/rad], then the angular velocity [rad/rad], both in
    base axes; column j of a revolute joint is (a_j x (p - o_j), a_j) with a_j its axis and o_j its origin.
    """
    model = robot.model
    fid = robot.frame_id(frame)
    n = len(q)
    R = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    p = np.zeros((n, 3))
    axes, origins, columns = [], [], []
    for joint in _chain(model, int(model.frames[fid].parentJoint)):
        M = model.jointPlacements[joint]
        axis = _axis(model, joint)
        p = p + R @ np.ascontiguousarray(M.translation)
        R = R @ (np.ascontiguousarray(M.rotation) @ _rotations(axis, q[:, model.joints[joint].idx_q]))
        axes.append(R @ axis)  # the joint's rotation does not move its own axis
        origins.append(p)
        columns.append(model.joints[joint].idx_q)
    F = model.frames[fid].placement
    R_frame = R @ np.ascontiguousarray(F.rotation)
    p_frame = p + R @ np.ascontiguousarray(F.translation)
    J = np.zeros((n, 6, model.nq))
    for axis_w, origin, column in zip(axes, origins, columns):
        J[:, :3, column] = np.cross(axis_w, p_frame - origin)
        J[:, 3:, column] = axis_w
    return R_frame, p_frame, J


def _chain(model: pin.Model, joint: int) -> list[int]:
    """Joint ids from the base down to ``joint``."""
    chain = []
    while joint != 0:
        chain.append(joint)
        joint = int(model.parents[joint])
    return chain[::-1]
