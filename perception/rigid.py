"""Rigid transforms of the per-frame path: 4x4 homogeneous matrices ``T_a_b`` (a point in frame ``b`` to
frame ``a``, [m])."""

from __future__ import annotations

import numpy as np

_LAST_ROW = np.array([0.0, 0.0, 0.0, 1.0])


def inverse(T_a_b: np.ndarray) -> np.ndarray:
    """``T_b_a`` of a rigid ``T_a_b`` (rotation and translation [m]): ``[R^T, -R^T t]``, the transpose
    where ``np.linalg.inv`` would solve a general system (its LAPACK call costs three times as much; the
    two agree to the last bits for a rotation)."""
    T_a_b = np.asarray(T_a_b, np.float64)
    out = T_a_b.T.copy()  # the rotation's block is R^T; the last row and column are set below
    out[:3, 3] = -(out[:3, :3] @ T_a_b[:3, 3])
    out[3] = _LAST_ROW
    return out
