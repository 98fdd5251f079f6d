"""What planning hands to the rest of the stack: the sampled trajectory and the plan's typed report."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Trajectory:
    """A joint trajectory sampled at a fixed period.

    ``t`` [s] (N,), ``q`` [rad] (N, nq), ``qd`` [rad/s], ``qdd`` [rad/s^2]; ``dt_s`` the sample period [s];
    ``phases`` maps a phase name (``approach``, ``descend``, ``release``, ``retreat``) to its
    ``(start, stop)`` sample indices (stop exclusive).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    dt_s: float
    joint_names: tuple[str, ...]
    phases: dict[str, tuple[int, int]] = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        return float(self.t[-1]) if len(self.t) else 0.0


@dataclass(frozen=True)
class SegmentFigures:
    """One timed piece of the motion: its sampled ``duration_s`` [s], Ruckig's continuous time-optimal
    ``ruckig_min_duration_s`` [s] (a dwell's own length) and the ``synchronization`` its samples show
    (``phase``, ``time`` or ``none``)."""

    name: str
    duration_s: float
    ruckig_min_duration_s: float
    synchronization: str


@dataclass(frozen=True)
class LimitUsage:
    """The trajectory's worst |derivative| / limit over all samples and joints, per order (<= 1)."""

    velocity: float
    acceleration: float
    jerk: float


@dataclass(frozen=True)
class StageTimes:
    """Wall-clock time of each planning stage [ms]: IK of the poses, the trajectory, the checks, all."""

    ik: float
    trajectory: float
    checks: float
    total: float


@dataclass(frozen=True)
class PlanReport:
    """The figures of a verified plan. ``as_dict()`` is the ``plan.report`` object of the JSON output
    contract (README); its keys are these field names.

    Durations [s]: per phase (``phase_durations_s``), per segment (joint moves, lines, then the dwell),
    the sum of the moves' Ruckig minima, the release dwell and the whole trajectory; ``line_time_stretch``
    is how much each Cartesian line was slowed to keep the joints within their limits (1 = not at all);
    ``synchronization`` the joint moves' obtained synchronisations (``none`` left out).
    Checks [m], [rad]: the TCP's largest deviation from each line, the eye's largest tilt from the bollard
    axis, the closest arm-obstacle and link-link distances measured and their pairs, the guaranteed lower
    bound of the arm-obstacle distance between samples, the distance queries it took over
    ``collision_pairs`` checked pairs, the eye's planned margin around the head against the one required,
    the smallest eye clearance measured on the sampled lines, and the limit usage.
    """

    phase_durations_s: dict[str, float]
    segments: tuple[SegmentFigures, ...]
    line_time_stretch: dict[str, float]
    ruckig_min_duration_sum_s: float
    dwell_s: float
    total_duration_s: float
    synchronization: tuple[str, ...]
    max_line_deviation_m: dict[str, float]
    max_eye_tilt_rad: float
    min_collision_distance_m: float
    closest_pair: tuple[str, str]
    min_distance_lower_bound_m: float
    min_self_distance_m: float
    closest_self_pair: tuple[str, str]
    collision_distance_queries: int
    collision_pairs: int
    eye_margin_m: float
    required_margin_m: float
    min_eye_clearance_m: float
    limit_usage: LimitUsage
    timing_ms: StageTimes

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-ready values: nested figures as dicts, tuples as lists, numbers as Python floats."""
        return _plain(dataclasses.asdict(self))


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


@dataclass(frozen=True)
class Plan:
    """A verified placement: the sampled ``trajectory`` and its ``report`` (refusals are raised instead)."""

    trajectory: Trajectory
    report: PlanReport
