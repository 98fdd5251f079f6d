"""Thin foreground structures on the organised range image: rope (an eye around the post, a line leading
away) seen against what lies behind it.

A return is *thin* when, along one of the image's four directions (across the rings, across the columns,
the two diagonals), both sides within ``occupants.max_tube_diameter_m`` x ``thin_width_factor`` (in pixels at
the return's range and the scan's beam spacing) hold a return more than ``occupants.thin_step_m`` farther
than it (two of them, one may be noise): the beam went past it on either side; and the grid-connected
thin part it belongs to holds ``min_thin_points`` returns spread over ``min_thin_extent_m`` (a rope is long). A rope 16-40 mm thick is; a bollard's head (0.3 m and more
across), its post, a box's or a ball's edge is not (one side of an edge is the object itself). Empty pixels
(no return, outside the region of interest, denoised away) say nothing: holes in a surface are common.

The per-frame detector drops thin returns before it looks for the bollard (:func:`perception.detect.locate`):
a rope taut against the neck is then neither part of the head's candidate (where it pulled the
registration by 2-3 cm) nor a return in the free ring around the head (which refused the bollard).
The occupant detector (:mod:`perception.occupants`) reads them back.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from perception.config import OccupantConfig

_DIRECTIONS = ((1, 0), (0, 1), (1, 1), (1, -1))  # (ring step, column step)
_MIN_BEHIND = 2  # farther returns needed on each side (one may be noise)


def thin_mask(
    points: np.ndarray,
    rows: np.ndarray,
    cols: np.ndarray,
    shape: tuple[int, int],
    ring_rad: float,
    column_rad: float,
    config: OccupantConfig,
) -> np.ndarray:
    """(N,) bool: which of ``points`` [m] (lidar frame; at grid ``rows``, ``cols`` of an image of ``shape``)
    are thin foreground returns. ``ring_rad``, ``column_rad``: the beam spacing [rad] (0: unknown, nothing
    is thin)."""
    n = len(points)
    if n == 0 or ring_rad <= 0.0 or column_rad <= 0.0:
        return np.zeros(n, bool)
    rng = np.full(shape, -np.inf)  # empty: never farther
    r_pts = np.linalg.norm(points, axis=1)
    rng[rows, cols] = r_pts
    reach_m = config.thin_width_factor * config.max_tube_diameter_m
    r_med = float(np.median(r_pts))
    k_ring = max(1, int(np.ceil(reach_m / (r_med * ring_rad))))
    k_col = max(1, int(np.ceil(reach_m / (r_med * column_rad))))
    h, w = shape
    pad = max(k_ring, k_col)
    padded = np.full((h + 2 * pad, w + 2 * pad), -np.inf)
    padded[pad : pad + h, pad : pad + w] = rng
    limit = rng + config.thin_step_m  # farther than this is "behind"
    thin = np.zeros(shape, bool)
    for dr, dc in _DIRECTIONS:
        steps = k_ring if dc == 0 else k_col if dr == 0 else min(k_ring, k_col)
        plus = np.zeros(shape, np.int32)
        minus = np.zeros(shape, np.int32)
        for j in range(1, steps + 1):
            a, b = j * dr, j * dc
            plus += padded[pad + a : pad + a + h, pad + b : pad + b + w] > limit
            minus += padded[pad - a : pad - a + h, pad - b : pad - b + w] > limit
        thin |= (plus >= _MIN_BEHIND) & (minus >= _MIN_BEHIND)
    # A rope is long: keep grid-connected thin parts of some size (not a noisy return, nor the narrow tip
    # of a head's silhouette).
    labels, n_parts = ndimage.label(thin, structure=np.ones((3, 3), bool))
    if n_parts == 0:
        return np.zeros(n, bool)
    lab = labels[rows, cols]
    sizes = np.bincount(lab, minlength=n_parts + 1)
    lo = np.full((n_parts + 1, 3), np.inf)
    hi = np.full((n_parts + 1, 3), -np.inf)
    np.minimum.at(lo, lab, points)
    np.maximum.at(hi, lab, points)
    extent = np.linalg.norm(hi - lo, axis=1)
    keep = (sizes >= config.min_thin_points) & (extent >= config.min_thin_extent_m)
    keep[0] = False
    return keep[lab]
