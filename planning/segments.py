"""Rest-to-rest Ruckig segments: jerk-limited, time-optimal, sampled at the controller period.

The community Ruckig has no intermediate waypoints, so a motion is a chain of state-to-state segments that
each start and end at rest. Every segment is computed twice: once with continuous duration (Ruckig's
time-optimal minimum, kept for the report) and once with its duration discretised to a multiple of ``dt``
(so that chained segments meet exactly on the sample grid). The discretised one is what gets sampled.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ruckig import (
    DurationDiscretization,
    InputParameter,
    Result,
    Ruckig,
    RuckigError,
    Synchronization,
    Trajectory,
)

from planning.errors import TrajectoryGenerationFailed

_SYNCHRONIZATION = {"phase": Synchronization.Phase, "time": Synchronization.Time}
_COLLINEAR_RTOL = 1e-9  # phase-synchronised samples lie on the start-goal line to rounding


@dataclass(frozen=True)
class TimedSegment:
    """A sampled rest-to-rest segment.

    ``t`` [s] (n,) from 0 to ``duration_s`` inclusive in steps of ``dt_s``; ``pos``/``vel``/``acc`` (n, dofs)
    in the segment's units (joints: [rad], [rad/s], [rad/s^2]; a path parameter: [m], [m/s], [m/s^2]).
    ``min_duration_s`` is Ruckig's continuous time-optimal duration; ``duration_s`` its round-up to ``dt``.
    ``synchronization`` is the one actually obtained: "phase", "time", or "none" (one DoF, no motion).
    """

    name: str
    t: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    dt_s: float
    duration_s: float
    min_duration_s: float
    synchronization: str


def _input(
    p0: np.ndarray, p1: np.ndarray, v_max: np.ndarray, a_max: np.ndarray, j_max: np.ndarray, sync: str
) -> InputParameter:
    dofs = len(p0)
    inp = InputParameter(dofs)
    inp.current_position = p0.tolist()
    inp.current_velocity = [0.0] * dofs
    inp.current_acceleration = [0.0] * dofs
    inp.target_position = p1.tolist()
    inp.target_velocity = [0.0] * dofs
    inp.target_acceleration = [0.0] * dofs
    inp.max_velocity = v_max.tolist()
    inp.max_acceleration = a_max.tolist()
    inp.max_jerk = j_max.tolist()
    inp.synchronization = _SYNCHRONIZATION[sync]
    return inp


def _calculate(name: str, otg: Ruckig, inp: InputParameter) -> Trajectory:
    trajectory = Trajectory(inp.degrees_of_freedom)
    try:
        result = otg.calculate(inp, trajectory)
    except RuckigError as exc:
        raise TrajectoryGenerationFailed(name, str(exc).strip().replace("\n", " ")) from exc
    if result not in (Result.Working, Result.Finished):
        raise TrajectoryGenerationFailed(name, f"calculate returned {result.name}")
    return trajectory


def _sample(trajectory: Trajectory, n: int, dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions, velocities, accelerations (n, dofs) at t = k * dt; the last sample is the end state."""
    states = [trajectory.at_time(k * dt_s) for k in range(n - 1)]
    states.append(trajectory.at_time(trajectory.duration))
    pos, vel, acc = (np.array([s[i] for s in states], dtype=float) for i in range(3))
    return pos, vel, acc


def _obtained_synchronization(pos: np.ndarray, p0: np.ndarray, p1: np.ndarray) -> str:
    """ "phase" if every sample lies on the straight line p0 -> p1, else "time"."""
    direction = p1 - p0
    length = float(np.linalg.norm(direction))
    if pos.shape[1] == 1 or length == 0.0:
        return "none"
    rel = pos - p0
    along = rel @ direction / length**2
    off_line = rel - along[:, None] * direction
    return "phase" if float(np.abs(off_line).max()) <= _COLLINEAR_RTOL * max(1.0, length) else "time"


def rest_to_rest(
    name: str,
    p0: np.ndarray,
    p1: np.ndarray,
    v_max: np.ndarray,
    a_max: np.ndarray,
    j_max: np.ndarray,
    dt_s: float,
    synchronization: str = "phase",
) -> TimedSegment:
    """Time-optimal jerk-limited motion from rest at ``p0`` to rest at ``p1``, sampled every ``dt_s``.

    Limits are per DoF, in the units of ``p0``. With ``synchronization="phase"`` a refusal is retried with
    time synchronisation; the returned segment reports which one its samples actually show. Raises
    ``TrajectoryGenerationFailed`` naming ``name`` if Ruckig refuses the input.
    """
    p0 = np.asarray(p0, dtype=float).ravel()
    p1 = np.asarray(p1, dtype=float).ravel()
    v_max, a_max, j_max = (np.broadcast_to(np.asarray(x, dtype=float), p0.shape) for x in (v_max, a_max, j_max))
    otg = Ruckig(len(p0), dt_s)
    inp = _input(p0, p1, v_max, a_max, j_max, synchronization)
    try:
        min_duration = _calculate(name, otg, inp).duration
    except TrajectoryGenerationFailed:
        if synchronization != "phase":
            raise
        inp = _input(p0, p1, v_max, a_max, j_max, "time")  # phase not possible: fall back to time
        min_duration = _calculate(name, otg, inp).duration
    inp.duration_discretization = DurationDiscretization.Discrete
    trajectory = _calculate(name, otg, inp)
    n = int(round(trajectory.duration / dt_s)) + 1
    pos, vel, acc = _sample(trajectory, n, dt_s)
    return TimedSegment(
        name=name,
        t=np.arange(n) * dt_s,
        pos=pos,
        vel=vel,
        acc=acc,
        dt_s=dt_s,
        duration_s=(n - 1) * dt_s,
        min_duration_s=float(min_duration),
        synchronization=_obtained_synchronization(pos, p0, p1),
    )


def dwell(name: str, p: np.ndarray, duration_s: float, dt_s: float) -> TimedSegment:
    """Standing still at ``p`` for ``duration_s`` (rounded up to whole periods)."""
    p = np.asarray(p, dtype=float).ravel()
    n = int(np.ceil(duration_s / dt_s - 1e-9)) + 1
    pos = np.tile(p, (n, 1))
    zeros = np.zeros_like(pos)
    return TimedSegment(name, np.arange(n) * dt_s, pos, zeros, zeros.copy(), dt_s, (n - 1) * dt_s, duration_s, "none")
