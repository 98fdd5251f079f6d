"""Thin foreground structures on the organised range image: rope (an eye around the post, a line leading
away) seen against what lies behind it.

A return is *thin* when, along one of the image's four directions (across the rings, across the columns,
the two diagonals), both sides within ``occupants.max_tube_diameter_m`` x ``thin_width_factor`` (in pixels at
the return's range and the scan's beam spacing) hold a return more than ``occupants.thin_step_m`` farther
than it (two of them, one may be noise): the beam went past it on either side; the structure goes on
along the perpendicular direction both ways (a return within 0.7 of that step of it one or two pixels away: the
rope continues, where the edge of a convex surface, left on both sides along its tangent, is not); and the
grid-connected
thin part it belongs to holds ``min_thin_points`` returns spread over ``min_thin_extent_m`` (a rope is long). A rope 16-40 mm thick is; a bollard's head (0.3 m and more
across), its post, a box's or a ball's edge is not (one side of an edge is the object itself). Empty pixels
(no return) say nothing: holes in a surface are common. The neighbours are every return of the scan,
not only the region of interest's (the ground behind a rope rising towards a ship lies beyond it).

The per-frame detector drops thin returns before it looks for the bollard (:func:`perception.detect.locate`):
a rope taut against the neck is then neither part of the head's candidate (where it pulled the
registration by 2-3 cm) nor a return in the free ring around the head (which refused the bollard).
The occupant detector (:mod:`perception.occupants`) reads them back.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy import ndimage

from perception.config import PerceptionConfig
from perception.scan import Scan

if TYPE_CHECKING:
    from perception.detect import Roi

_DIRECTIONS = (((1, 0), (0, 1)), ((0, 1), (1, 0)), ((1, 1), (1, -1)), ((1, -1), (1, 1)))  # (across, along) steps
_ALONG_STEPS = 2  # the rope goes on within this many pixels along it ...
_ALONG_SHARE = 0.7  # ... with a return within this share of the step of its range (3 sigma of two returns)
_MIN_BEHIND = 2  # farther returns needed on each side (one may be noise)


def crop_ranges(scan: Scan, roi: Roi, pixel_shift: tuple[int, ...]) -> np.ndarray:
    """The ranges [m] of every return of ``scan`` (not only the ROI's) on the ROI's crop of the destaggered
    image, ``roi.shape``; -inf where there is none."""
    h, w = scan.height, scan.width
    shift = np.resize(np.asarray(pixel_shift, np.int64), h)
    cols = (roi.col_start + np.arange(roi.shape[1])) % w
    raw_c = (cols[None, :] - shift[:, None]) % w
    r = np.arange(h)[:, None]
    k = raw_c * h + r if scan.order == "column-major" else r * w + raw_c
    x, y, z = (np.asarray(scan.points[c], np.float64)[k] for c in "xyz")
    rng = np.sqrt(x * x + y * y + z * z)
    return np.where(rng > 0.0, rng, -np.inf)


def thin_mask(scan: Scan, roi: Roi, ring_rad: float, column_rad: float, config: PerceptionConfig) -> np.ndarray:
    """(N,) bool: which of the ROI's returns are thin foreground returns, judged against every return of
    ``scan`` around them. ``ring_rad``, ``column_rad``: the beam spacing [rad] (0: unknown, nothing is thin)."""
    points, rows, cols, shape = roi.points, roi.rows, roi.cols, roi.shape
    n = len(points)
    if n == 0 or ring_rad <= 0.0 or column_rad <= 0.0:
        return np.zeros(n, bool)
    rng = crop_ranges(scan, roi, config.sensor.pixel_shift)
    r_pts = np.linalg.norm(points, axis=1)
    rng[rows, cols] = r_pts
    config_o = config.occupants
    reach_m = config_o.thin_width_factor * config_o.max_tube_diameter_m
    r_med = float(np.median(r_pts))
    k_ring = max(1, int(np.ceil(reach_m / (r_med * ring_rad))))
    k_col = max(1, int(np.ceil(reach_m / (r_med * column_rad))))
    h, w = shape
    pad = max(k_ring, k_col)
    padded = np.full((h + 2 * pad, w + 2 * pad), -np.inf)
    padded[pad : pad + h, pad : pad + w] = rng
    limit = rng + config_o.thin_step_m  # farther than this is "behind"
    thin = np.zeros(shape, bool)

    def shifted(a: int, b: int) -> np.ndarray:
        return padded[pad + a : pad + a + h, pad + b : pad + b + w]

    for (dr, dc), (er, ec) in _DIRECTIONS:
        steps = k_ring if dc == 0 else k_col if dr == 0 else min(k_ring, k_col)
        plus = np.zeros(shape, np.int32)
        minus = np.zeros(shape, np.int32)
        for j in range(1, steps + 1):
            plus += shifted(j * dr, j * dc) > limit
            minus += shifted(-j * dr, -j * dc) > limit
        # ... and the structure goes on across that direction, both ways (along the rope): the edge of a
        # convex surface (a head's rim) is left on both sides along its tangent too, but not along its normal.
        on_plus = np.zeros(shape, bool)
        on_minus = np.zeros(shape, bool)
        with np.errstate(invalid="ignore"):  # empty minus empty: not on it
            for j in range(1, _ALONG_STEPS + 1):
                on_plus |= np.abs(shifted(j * er, j * ec) - rng) <= _ALONG_SHARE * config_o.thin_step_m
                on_minus |= np.abs(shifted(-j * er, -j * ec) - rng) <= _ALONG_SHARE * config_o.thin_step_m
        thin |= (plus >= _MIN_BEHIND) & (minus >= _MIN_BEHIND) & on_plus & on_minus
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
    keep = (sizes >= config_o.min_thin_points) & (extent >= config_o.min_thin_extent_m)
    keep[0] = False
    return keep[lab]
