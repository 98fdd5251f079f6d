"""Finite differences of a sampled joint path, the basis of every limit check on a trajectory."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_PAD = 3  # samples of standstill held before the start and after the end
UNITS = {"position": "rad", "velocity": "rad/s", "acceleration": "rad/s^2", "jerk": "rad/s^3"}


def finite_differences(q: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Velocity [rad/s], acceleration [rad/s^2] and jerk [rad/s^3] by forward differences of ``q`` (n, nq).

    The trajectory is taken as held at rest before its first and after its last sample (three copies of
    each end), so starting and stopping are checked too. For a trajectory within its limits every
    difference is a weighted mean of the true derivative, hence also within them (up to rounding).
    Returns arrays of n + 5, n + 4 and n + 3 rows; row i of the k-th difference spans samples i - 3 ... i - 3 + k.
    """
    padded = np.concatenate([np.repeat(q[:1], _PAD, axis=0), q, np.repeat(q[-1:], _PAD, axis=0)])
    v = np.diff(padded, axis=0) / dt_s
    a = np.diff(v, axis=0) / dt_s
    j = np.diff(a, axis=0) / dt_s
    return v, a, j


def sample_time(row: int, order: int, n: int, dt_s: float) -> float:
    """Time [s] at the centre of the samples spanned by row ``row`` of the ``order``-th difference.

    ``n`` is the number of original samples; the time is clipped to the trajectory's span.
    """
    centre = row - _PAD + 0.5 * order
    return float(np.clip(centre, 0, n - 1)) * dt_s


@dataclass(frozen=True)
class WorstRatio:
    """The largest |derivative| / limit of one order over all samples and joints, and where it occurs."""

    quantity: str  # "velocity", "acceleration" or "jerk"
    ratio: float
    value: float  # the derivative there [rad/s^k]
    limit: float  # that joint's limit [rad/s^k]
    joint: int
    t_s: float


def worst_ratios(
    q: np.ndarray, v_max: np.ndarray, a_max: np.ndarray, j_max: np.ndarray, dt_s: float
) -> tuple[WorstRatio, WorstRatio, WorstRatio]:
    """Worst velocity, acceleration and jerk usage of the sampled path ``q`` (n, nq) against the limits."""
    out = []
    for order, (name, diff, limit) in enumerate(
        zip(("velocity", "acceleration", "jerk"), finite_differences(q, dt_s), (v_max, a_max, j_max)), start=1
    ):
        ratio = np.abs(diff) / limit
        row, joint = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
        out.append(
            WorstRatio(
                quantity=name,
                ratio=float(ratio[row, joint]),
                value=float(diff[row, joint]),
                limit=float(limit[joint]),
                joint=int(joint),
                t_s=sample_time(int(row), order, len(q), dt_s),
            )
        )
    return out[0], out[1], out[2]
