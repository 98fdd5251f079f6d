"""IK along a straight Cartesian line, at every sample, to a tight residual.

The residual must be tight (``ik_tolerance``, ~1e-9) because the jerk check takes third differences of the
joint samples, which amplify residual noise by 8 / dt^3. Two stages:

1. ``track_sequential``: Gauss-Newton at every ``ik_stride``-th sample, in order, each warm-started from the
   previous one plus a second-order predictor (dq/ds, d2q/ds2) along the path parameter s. This chain is
   what keeps the solution on one IK branch.
2. ``refine_batch``: the samples in between start from the cubic Hermite interpolant (in s) of their two
   neighbouring chain solutions and their dq/ds, already within ~1e-10 rad for knots a few mm apart, and
   are Newton-refined all at once with numpy batch kinematics (``robots.batch_fk``).

``ik_stride = 1`` makes it purely sequential. Both stages check every sample's residual and raise
``LineTrackingFailed`` at the first sample that does not converge.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from eigenpy import PartialPivLU

from planning.config import LineConfig
from planning.errors import LineTrackingFailed
from robots.batch_fk import frame_jacobians
from robots.kinematics import Kinematics
from robots.robot import Robot


def _solve(J: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """``J^+ rhs`` for a 6 x nv Jacobian: LU for a square one, the minimum-norm solution ``J^T (J J^T)^-1 rhs``
    for a redundant arm (nv > 6, e.g. the 7-joint Panda)."""
    if J.shape[0] == J.shape[1]:
        return PartialPivLU(J).solve(rhs)
    return J.T @ np.linalg.solve(J @ J.T, rhs)


def track_sequential(
    robot: Robot,
    q_start: np.ndarray,
    p_base: np.ndarray,
    R_base_tcp: np.ndarray,
    direction: np.ndarray,
    s_m: np.ndarray,
    config: LineConfig,
    name: str,
) -> tuple[np.ndarray, np.ndarray]:
    """IK of the TCP at every point ``p_base`` (n, 3) with orientation ``R_base_tcp``, one after the other,
    each warm-started from the previous solution plus a second-order predictor along s.

    ``direction`` (3,) is the unit line direction, ``s_m`` (n,) the path parameter of each point. Returns
    ``q`` (n, nq) [rad] and ``dq/ds`` (n, nq) [rad/m]. Raises ``LineTrackingFailed`` at the first sample
    whose Newton iteration does not reach ``config.ik_tolerance``.
    """
    kin = Kinematics(robot)
    fid = robot.frame_id(robot.tcp_frame)
    n, nq = len(p_base), robot.nq
    q_out = np.empty((n, nq))
    u_out = np.empty((n, nq))
    rhs = np.zeros((6, 2))  # columns: pose error, d(pose)/ds in LOCAL_WORLD_ALIGNED
    rhs[:3, 1] = direction
    tol2 = config.ik_tolerance**2
    q = np.asarray(q_start, dtype=float).copy()
    u = np.zeros(nq)
    du = np.zeros(nq)  # d^2q/ds^2 estimate, for the second-order predictor
    s_prev = s_m[0]
    for k in range(n):
        ds = s_m[k] - s_prev
        q = q + ds * u + 0.5 * ds * ds * du
        s_prev = s_m[k]
        for iteration in range(config.ik_max_iterations + 1):
            kin.update(q)
            oMf = kin.frame_placement(fid)
            J = kin.frame_jacobian(fid, pin.LOCAL_WORLD_ALIGNED)
            rhs[:3, 0] = p_base[k] - oMf.translation
            rhs[3:, 0] = pin.log3(R_base_tcp @ oMf.rotation.T)
            residual2 = float(rhs[:, 0] @ rhs[:, 0])
            sol = _solve(J, rhs)
            if residual2 <= tol2:
                break
            if iteration == config.ik_max_iterations:
                raise LineTrackingFailed(name, robot.tcp_frame, float(s_m[k]), residual2**0.5, iteration)
            q = q + sol[:, 0]
        if k and ds > 0.0:
            du = (sol[:, 1] - u) / ds
        u = sol[:, 1]
        q_out[k] = q
        u_out[k] = u
    return q_out, u_out


def _rotation_error(R_target: np.ndarray, R: np.ndarray) -> np.ndarray:
    """log3(R_target R^T) (n, 3) [rad] for rotations closer than 90 degrees, vectorised."""
    E = R_target @ np.swapaxes(R, 1, 2)
    v = 0.5 * np.stack([E[:, 2, 1] - E[:, 1, 2], E[:, 0, 2] - E[:, 2, 0], E[:, 1, 0] - E[:, 0, 1]], axis=1)
    sin = np.linalg.norm(v, axis=1)
    scale = np.where(sin > 1e-12, np.arcsin(np.clip(sin, 0.0, 1.0)) / np.maximum(sin, 1e-300), 1.0)
    return v * scale[:, None]


def hermite(s: np.ndarray, s_knots: np.ndarray, q_knots: np.ndarray, u_knots: np.ndarray) -> np.ndarray:
    """Cubic Hermite interpolation (n, nq) in s of knot values ``q_knots`` and slopes ``u_knots`` = dq/ds."""
    i = np.clip(np.searchsorted(s_knots, s, side="right") - 1, 0, len(s_knots) - 2)
    h = s_knots[i + 1] - s_knots[i]
    t = np.where(h > 0.0, (s - s_knots[i]) / np.where(h > 0.0, h, 1.0), 0.0)[:, None]
    h = h[:, None]
    h00, h10, h01, h11 = 2 * t**3 - 3 * t**2 + 1, t**3 - 2 * t**2 + t, -2 * t**3 + 3 * t**2, t**3 - t**2
    return h00 * q_knots[i] + h10 * h * u_knots[i] + h01 * q_knots[i + 1] + h11 * h * u_knots[i + 1]


def refine_batch(
    robot: Robot,
    q0: np.ndarray,
    p_base: np.ndarray,
    R_base_tcp: np.ndarray,
    direction: np.ndarray,
    s_m: np.ndarray,
    config: LineConfig,
    name: str,
) -> tuple[np.ndarray, np.ndarray]:
    """Newton-refine all samples ``q0`` (n, nq) at once; returns ``q`` and dq/ds (n, nq)."""
    q = q0.copy()
    twist = np.concatenate([direction, np.zeros(3)])
    for iteration in range(config.ik_max_iterations + 1):
        R, p, J = frame_jacobians(robot, q, robot.tcp_frame)
        error = np.concatenate([p_base - p, _rotation_error(R_base_tcp[None], R)], axis=1)
        residual = np.linalg.norm(error, axis=1)
        rhs = np.stack([error, np.broadcast_to(twist, error.shape)], axis=2)
        try:
            if J.shape[1] == J.shape[2]:
                sol = np.linalg.solve(J, rhs)
            else:  # redundant arm: the minimum-norm step J^T (J J^T)^-1 rhs, per sample
                sol = np.swapaxes(J, 1, 2) @ np.linalg.solve(J @ np.swapaxes(J, 1, 2), rhs)
        except np.linalg.LinAlgError:  # a sample exactly at a singularity
            k = int(np.argmin(np.abs(np.linalg.det(J))))
            raise LineTrackingFailed(name, robot.tcp_frame, float(s_m[k]), float(residual[k]), iteration) from None
        open_ = residual > config.ik_tolerance
        if not open_.any():
            return q, sol[:, :, 1]
        if iteration == config.ik_max_iterations:
            k = int(np.flatnonzero(open_)[0])
            raise LineTrackingFailed(name, robot.tcp_frame, float(s_m[k]), float(residual[k]), iteration)
        q[open_] += sol[open_, :, 0]
    raise AssertionError("unreachable")


def track_line(
    robot: Robot,
    q_start: np.ndarray,
    p_base: np.ndarray,
    R_base_tcp: np.ndarray,
    direction: np.ndarray,
    s_m: np.ndarray,
    config: LineConfig,
    name: str,
) -> tuple[np.ndarray, np.ndarray]:
    """IK (n, nq) [rad] and dq/ds (n, nq) [rad/m] of the TCP at every point ``p_base`` (n, 3) of a line
    with direction ``direction`` (3,) and orientation ``R_base_tcp``, ``s_m`` (n,) the path parameter."""
    n = len(p_base)
    knots = np.unique(np.append(np.arange(0, n, max(1, config.ik_stride)), n - 1))
    q_k, u_k = track_sequential(robot, q_start, p_base[knots], R_base_tcp, direction, s_m[knots], config, name)
    if len(knots) == n:
        return q_k, u_k
    q0 = hermite(s_m, s_m[knots], q_k, u_k)
    q0[knots] = q_k
    return refine_batch(robot, q0, p_base, R_base_tcp, direction, s_m, config, name)


def refine_pose(robot: Robot, q_near: np.ndarray, T_base_tcp: pin.SE3, config: LineConfig) -> np.ndarray:
    """``q_near`` polished by the line tracker's Newton iteration until the TCP is at ``T_base_tcp`` to
    ``config.ik_tolerance`` (so that a joint move ending there joins a line starting there without a jump)."""
    p = np.array(T_base_tcp.translation, dtype=float)[None, :]
    R = np.array(T_base_tcp.rotation, dtype=float)
    q, _ = track_sequential(robot, q_near, p, R, np.zeros(3), np.zeros(1), config, "refine")
    return q[0]
