"""numpy's median of a 1-D array of finite values, and its mean of rows and of a mask, to the bit, without
the overhead of their generality (50-100 us a median call: axes, NaN checks, methods, weights; a few us a
mean: ``np.mean``'s Python layers), which the per-frame path paid several times a frame. The same order
statistics (:func:`numpy.partition`), the same sums and the same arithmetic."""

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


def mean_rows(values: np.ndarray) -> np.ndarray:
    """``values.mean(axis=0)`` of a float (n, ...) array with n >= 1: the same sum (``np.add.reduce``) over the
    same count; for a 1-D array a numpy scalar."""
    a = np.asarray(values)
    if len(a) == 0:
        raise ValueError("a mean of no values")
    return np.add.reduce(a, axis=0) / len(a)


def share(mask: np.ndarray) -> float:
    """``float(mask.mean())`` of a boolean array (NaN when empty, as numpy's with its warning): the share
    of its entries that are true."""
    m = np.asarray(mask, np.bool_)
    return np.count_nonzero(m) / m.size if m.size else float("nan")
