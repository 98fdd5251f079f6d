"""Straight Cartesian lines: a jerk-limited path parameter, tracked by warm-started IK at every sample.

The path parameter s in [0, L] [m] gets a 1-DoF Ruckig profile under the Cartesian v/a/j limits, sampled
at dt, and IK puts the TCP at p(s) with the line's fixed orientation at every sample (``planning.line_ik``).
If the joint velocities, accelerations or jerks of the sampled line exceed the joint limits, the path
limits are scaled down by the worst ratio (a time stretch c: v/c, a/c^2, j/c^3) and the line is redone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from planning.config import LineConfig
from planning.differences import UNITS, WorstRatio, worst_ratios
from planning.errors import LimitViolation
from planning.line_ik import track_line
from planning.segments import TimedSegment, rest_to_rest
from robots.robot import Robot


@dataclass(frozen=True)
class LineMotion:
    """A sampled straight line of the TCP: joint samples and the path profile behind them.

    ``q``/``qd``/``qdd`` (n, nq) [rad], [rad/s], [rad/s^2]; ``path`` the 1-DoF profile of s [m];
    ``p_base_from``/``p_base_to`` (3,) the line's ends [m]; ``R_base_tcp`` its fixed orientation;
    ``time_stretch`` the factor c >= 1 the path limits were slowed by (1 = none).
    """

    name: str
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    path: TimedSegment
    p_base_from: np.ndarray
    p_base_to: np.ndarray
    R_base_tcp: np.ndarray
    time_stretch: float
    slowdowns: int


def _worst(q: np.ndarray, robot: Robot, dt_s: float) -> tuple[WorstRatio, WorstRatio, WorstRatio]:
    lim = robot.limits
    return worst_ratios(q, lim.v_max, lim.a_max, lim.j_max, dt_s)


def plan_line(
    name: str,
    robot: Robot,
    q_start: np.ndarray,
    T_base_from: pin.SE3,
    p_base_to: np.ndarray,
    config: LineConfig,
    dt_s: float,
) -> LineMotion:
    """The TCP from rest at ``T_base_from`` in a straight line to rest at ``p_base_to``, orientation fixed.

    ``q_start`` must put the TCP at ``T_base_from``. Raises ``LimitViolation`` (naming the joint) if the
    joint limits are still exceeded after ``config.max_slowdowns`` slowdowns, ``LineTrackingFailed`` if IK
    fails along the line.
    """
    p_from = np.array(T_base_from.translation, dtype=float)
    R = np.array(T_base_from.rotation, dtype=float)
    delta = np.asarray(p_base_to, dtype=float) - p_from
    length = float(np.linalg.norm(delta))
    direction = delta / length if length > 0.0 else np.zeros(3)
    stretch = 1.0
    for slowdowns in range(config.max_slowdowns + 1):
        path = rest_to_rest(
            name,
            np.zeros(1),
            np.array([length]),
            np.array([config.v_mps / stretch]),
            np.array([config.a_mps2 / stretch**2]),
            np.array([config.j_mps3 / stretch**3]),
            dt_s,
        )
        s, sd, sdd = path.pos[:, 0], path.vel[:, 0], path.acc[:, 0]
        q, u = track_line(robot, q_start, p_from + s[:, None] * direction, R, direction, s, config, name)
        worst = _worst(q, robot, dt_s)
        needed = max(worst[0].ratio, worst[1].ratio ** 0.5, worst[2].ratio ** (1.0 / 3.0))
        if needed <= 1.0:
            qd = u * sd[:, None]
            qdd = u * sdd[:, None] + np.gradient(u, dt_s, axis=0) * sd[:, None]
            return LineMotion(name, q, qd, qdd, path, p_from, p_from + delta, R, stretch, slowdowns)
        stretch *= needed * config.slowdown_margin
    bad = max(worst, key=lambda w: w.ratio)
    raise LimitViolation(robot.joint_names[bad.joint], bad.quantity, bad.t_s, bad.value, bad.limit, UNITS[bad.quantity])
