"""The fixed cell as the viewer draws it: the quay as a box."""

from __future__ import annotations

import numpy as np

from robots.cell import Cell


def quay_box(cell: Cell) -> tuple[np.ndarray, np.ndarray]:
    """``T_base_quay`` (4, 4), the quay box centre's pose in the base frame, and its size (3,) [m]."""
    return np.asarray(cell.quay.T_base_quay, dtype=np.float64), np.asarray(cell.quay.size_m, dtype=np.float64)
