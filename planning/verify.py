"""Independent verification of a SAMPLED trajectory, at the controller period.

Nothing here trusts how the trajectory was made: limits come from finite differences of the joint samples,
line following and eye clearance from forward kinematics of every sample, collisions from coal distances
(see ``planning.collision``). Each failed check raises the matching ``PlanningError``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planning.collision import CollisionScene, CollisionSummary, check_path
from planning.config import PlanningConfig
from planning.differences import UNITS, WorstRatio, worst_ratios
from planning.errors import InsufficientMargin, LimitViolation, LineDeviation
from planning.task import PlacementTask
from planning.types import Trajectory
from robots.batch_fk import frame_placements
from robots.kinematics import outside_limits
from robots.robot import Robot


@dataclass(frozen=True)
class LineSpec:
    """A stretch of samples ``[start, stop)`` on which the TCP must follow ``p_base_from -> p_base_to``
    [m]; ``around_head`` marks stretches where the eye surrounds the bollard's head."""

    name: str
    start: int
    stop: int
    p_base_from: np.ndarray
    p_base_to: np.ndarray
    around_head: bool


@dataclass(frozen=True)
class VerificationReport:
    """The figures of a trajectory that passed every check."""

    limit_usage: tuple[WorstRatio, WorstRatio, WorstRatio]  # worst |derivative| / limit (<= 1)
    max_line_deviation_m: dict[str, float]  # per line
    max_eye_tilt_rad: float  # largest angle between the eye's normal (TCP -z) and the bollard axis on lines
    min_eye_clearance_m: float  # eye radius - head radius - eye centre's offset from the axis [m]
    collision: CollisionSummary


def check_limits(trajectory: Trajectory, robot: Robot, rtol: float) -> tuple[WorstRatio, WorstRatio, WorstRatio]:
    """Position limits of every sample, then finite-difference velocity, acceleration and jerk limits.

    Raises ``LimitViolation`` naming the joint, the quantity, the sample time and the numbers.
    """
    q, lim, dt = trajectory.q, robot.limits, trajectory.dt_s
    names = trajectory.joint_names
    outside = outside_limits(lim, q, rtol * (lim.q_max - lim.q_min))
    if outside is not None:
        k, j = outside.sample, outside.joint
        raise LimitViolation(names[j], "position", k * dt, outside.q_rad, outside.bound_rad, UNITS["position"])
    worst = worst_ratios(q, lim.v_max, lim.a_max, lim.j_max, dt)
    for w in worst:
        if w.ratio > 1.0 + rtol:
            raise LimitViolation(names[w.joint], w.quantity, w.t_s, w.value, w.limit, UNITS[w.quantity])
    return worst


def tcp_poses(robot: Robot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """TCP rotations (n, 3, 3) and positions (n, 3) [m] in the base frame, by batch (numpy) FK."""
    return frame_placements(robot, q, robot.tcp_frame)


def line_deviation(p_base: np.ndarray, p_from: np.ndarray, p_to: np.ndarray) -> np.ndarray:
    """Distance (n,) [m] of each point from the segment ``p_from -> p_to`` (not just the infinite line)."""
    d = p_to - p_from
    length2 = float(d @ d)
    t = np.zeros(len(p_base)) if length2 == 0.0 else np.clip((p_base - p_from) @ d / length2, 0.0, 1.0)
    return np.linalg.norm(p_base - (p_from + t[:, None] * d), axis=1)


def axis_offset(p_base: np.ndarray, p_axis: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Horizontal (perpendicular to ``up``) distance (n,) [m] of each point from the axis through ``p_axis``."""
    rel = p_base - p_axis
    return np.linalg.norm(rel - np.outer(rel @ up, up), axis=1)


def check_lines(
    trajectory: Trajectory, robot: Robot, lines: list[LineSpec], task: PlacementTask, config: PlanningConfig
) -> tuple[dict[str, float], float, float]:
    """Largest TCP deviation [m] from each line, the smallest eye clearance [m] around the head, and the
    eye's largest tilt [rad] from perpendicular to the axis.

    Raises ``LineDeviation`` beyond ``config.line.max_deviation_m``, and ``InsufficientMargin`` where the
    eye's clearance to the head (eye radius - head radius - the eye centre's offset from the bollard's
    axis) drops below k * sigma, perception's uncertainty still to be absorbed.
    """
    dt = trajectory.dt_s
    deviations: dict[str, float] = {}
    min_clearance = np.inf
    max_tilt = 0.0
    required = config.sigma_factor * task.sigma_m
    for line in lines:
        R, p = tcp_poses(robot, trajectory.q[line.start : line.stop])
        cos_tilt = np.clip(-(R[:, :, 2] @ task.up_base), -1.0, 1.0)
        max_tilt = max(max_tilt, float(np.arccos(cos_tilt.min())))
        dev = line_deviation(p, line.p_base_from, line.p_base_to)
        k = int(np.argmax(dev))
        deviations[line.name] = float(dev[k])
        if dev[k] > config.line.max_deviation_m:
            tolerance = config.line.max_deviation_m
            raise LineDeviation(line.name, robot.tcp_frame, (line.start + k) * dt, float(dev[k]), tolerance)
        if line.around_head:
            offset = axis_offset(p, task.p_base_top, task.up_base)
            clearance = config.eye_radius_m - task.bollard.head_radius_m - offset
            k = int(np.argmin(clearance))
            min_clearance = min(min_clearance, float(clearance[k]))
            if clearance[k] < required:
                where = f"eye clearance on the {line.name} line at t = {(line.start + k) * dt:.3f} s:"
                raise InsufficientMargin(float(clearance[k]), required, where=where)
    return deviations, float(min_clearance), max_tilt


def verify(
    trajectory: Trajectory,
    robot: Robot,
    scene: CollisionScene,
    lines: list[LineSpec],
    task: PlacementTask,
    config: PlanningConfig,
) -> VerificationReport:
    """Every check on the sampled ``trajectory``; raises the first failure's ``PlanningError``."""
    usage = check_limits(trajectory, robot, config.checks.limit_rtol)
    deviations, min_clearance, max_tilt = check_lines(trajectory, robot, lines, task, config)
    collision = check_path(scene, trajectory.q, trajectory.dt_s)
    return VerificationReport(usage, deviations, max_tilt, min_clearance, collision)
