r"""Decimate a 4 ms joint trajectory to MoveAbsJ knots under a joint-space error bound.

A ``MoveAbsJ`` moves every axis along a straight line in joint space between two jointtargets, so the path
the controller runs through the knots is the polyline through them; with ``\T`` each move takes the plan's
time between its knots, at about constant speed when the moves fly by. :func:`decimate` keeps the first and
last sample, every phase boundary and both ends of every standstill (so the plan's stops and dwell keep
their times), and in between picks knots greedily: each segment is the longest one, no shorter than
``min_segment_samples``, whose samples all lie within ``max_deviation_deg`` of the point moving at constant
speed along the segment at the same time (:func:`timed_deviation`). That point lies on the polyline, so the
path bound (:func:`segment_deviation`, every sample's distance from the polyline) holds too.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from controller.errors import RapidExportError


def segment_deviation(q_deg: np.ndarray, a: int, b: int) -> np.ndarray:
    """Euclidean joint-space distance [deg] of samples ``a..b`` (inclusive) from the segment q[a]-q[b]."""
    p = q_deg[a : b + 1] - q_deg[a]
    d = q_deg[b] - q_deg[a]
    length2 = float(d @ d)
    if length2 < 1e-18:
        return np.linalg.norm(p, axis=1)
    s = np.clip(p @ d / length2, 0.0, 1.0)
    return np.linalg.norm(p - s[:, None] * d, axis=1)


def timed_deviation(q_deg: np.ndarray, a: int, b: int) -> np.ndarray:
    """Euclidean distance [deg] of samples ``a..b`` from the constant-speed point of the segment at their
    times (the samples are evenly spaced in time)."""
    s = np.arange(b - a + 1) / (b - a)
    return np.linalg.norm(q_deg[a : b + 1] - (q_deg[a] + s[:, None] * (q_deg[b] - q_deg[a])), axis=1)


def polyline_deviation(q_deg: np.ndarray, knots: np.ndarray, timed: bool = False) -> np.ndarray:
    """Per sample, its distance [deg] from the knot polyline's segment that spans it (``timed``: from the
    constant-speed point at its time)."""
    out = np.zeros(len(q_deg))
    dev = timed_deviation if timed else segment_deviation
    for a, b in zip(knots[:-1], knots[1:]):
        out[a : b + 1] = np.maximum(out[a : b + 1], dev(q_deg, int(a), int(b)))
    return out


def standstill_bounds(qd_deg_s: np.ndarray, tol_deg_s: float = 1e-3) -> list[int]:
    """Indices where a standstill (every joint slower than ``tol_deg_s`` [deg/s]) begins or ends."""
    still = np.max(np.abs(qd_deg_s), axis=1) < tol_deg_s
    edges = np.flatnonzero(np.diff(still.astype(np.int8)))
    out: list[int] = []
    for e in edges:
        out.append(int(e) + 1 if still[e + 1] else int(e))  # first still sample / last still sample
    return out


def decimate(
    q_deg: np.ndarray,
    max_deviation_deg: float,
    min_segment_samples: int,
    forced: Iterable[int] = (),
) -> np.ndarray:
    """Knot indices (sorted, first 0, last N-1) into ``q_deg`` (N, nq) [deg].

    ``RapidExportError`` when a segment of ``min_segment_samples`` already exceeds the bound (the path
    bends too fast for the minimum segment time).
    """
    n = len(q_deg)
    if n < 2:
        raise RapidExportError(f"a trajectory of {n} sample(s) has no motion to export")
    m = max(1, int(min_segment_samples))
    anchors = _anchors(sorted({0, n - 1, *(int(i) for i in forced if 0 < int(i) < n - 1)}), m, n)
    knots = [0]
    for end in anchors[1:]:
        a = knots[-1]
        while a < end:
            b = _longest(q_deg, a, end, m, max_deviation_deg)
            knots.append(b)
            a = b
        _balance_tail(q_deg, knots, m, max_deviation_deg)
    return np.array(knots, dtype=int)


def _balance_tail(q_deg: np.ndarray, knots: list[int], m: int, tol: float) -> None:
    """If the last segment is shorter than ``m``, spread the last few knots evenly over their span so that
    every segment is at least ``m`` long and within the bound (one segment fewer if that holds); in place.
    Left as it is when no such spread is found."""
    if len(knots) < 3 or knots[-1] - knots[-2] >= m:
        return
    end = knots[-1]
    for j in range(2, min(6, len(knots))):
        a = knots[-j - 1]
        for count in (j - 1, j):
            if (end - a) < count * m:
                continue
            inner = [a + round(i * (end - a) / count) for i in range(1, count)]
            points = [a, *inner, end]
            if all(timed_deviation(q_deg, p, r).max() <= tol for p, r in zip(points[:-1], points[1:])):
                knots[-j:] = [*inner, end]
                return


def _anchors(forced: list[int], m: int, n: int) -> list[int]:
    """Forced knots at least ``m`` samples apart (the last one always kept)."""
    kept = [0]
    for i in forced[1:-1]:
        if i - kept[-1] >= m and (n - 1) - i >= m:
            kept.append(i)
    kept.append(n - 1)
    return kept


def _longest(q_deg: np.ndarray, a: int, end: int, m: int, tol: float) -> int:
    """The farthest b in (a, end] with a valid segment a-b, leaving no tail shorter than ``m`` before end."""
    whole = float(timed_deviation(q_deg, a, end).max())
    if whole <= tol:
        return end
    if end - a <= m:
        raise RapidExportError(
            f"the samples {a}..{end} deviate {whole:.3f} deg from one segment, more than {tol:g} deg, and span "
            f"no more than the minimum segment",
            sample=a,
        )
    b_ok = None
    b = a + m
    while b < end:
        if timed_deviation(q_deg, a, b).max() > tol:
            break
        b_ok = b
        b += 1
    if b_ok is None:
        raise RapidExportError(
            f"the path bends by more than {tol} deg within the minimum segment after sample {a}; "
            f"lower rapid_min_segment_s or raise rapid_max_deviation_deg",
            sample=a,
        )
    if end - b_ok < m:  # a short tail would remain: end this segment earlier so that the rest is m long
        for b in range(min(b_ok, end - m), a + m - 1, -1):
            if timed_deviation(q_deg, a, b).max() <= tol:
                return b
        # no such b: the tail segment stays short (it ends on an anchor)
    return b_ok
