"""numpy's median and (linear) percentile of a 1-D array of finite values, to the bit, without the overhead
of their generality (50-100 us a call: axes, NaN checks, methods, weights), which the per-frame path paid
several times a frame. The same order statistics (:func:`numpy.partition`) and the same arithmetic."""

from __future__ import annotations

import numpy as np


def _values(values: np.ndarray) -> np.ndarray:
    a = np.asarray(values, np.float64)
    if a.ndim != 1 or len(a) == 0:
        raise ValueError(f"a median or percentile of {a.shape} values: need a 1-D array of one or more")
    return a


def median(values: np.ndarray) -> float:
    """``np.median(values)``: the middle value, or the mean of the two middle ones."""
    a = _values(values)
    n = len(a)
    m = n // 2
    if n % 2:
        return float(np.partition(a, m)[m])
    part = np.partition(a, [m - 1, m])
    return float((part[m - 1] + part[m]) / 2.0)


def percentile_linear(values: np.ndarray, q: float) -> float:
    """``np.percentile(values, q)`` with its default (linear) method, ``q`` in [0, 100]."""
    a = _values(values)
    n = len(a)
    virtual = (n - 1) * (q / 100.0)
    if virtual >= n - 1:
        return float(a.max())
    i = int(np.floor(virtual))
    part = np.partition(a, [i, i + 1])
    lo, hi = part[i], part[i + 1]
    t = virtual - i
    diff = hi - lo
    return float(hi - diff * (1.0 - t)) if t >= 0.5 else float(lo + diff * t)
