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

from perception._compile import kernel
from perception._kernels import label8
from perception.config import PerceptionConfig
from perception.scan import Scan

if TYPE_CHECKING:
    from perception.detect import Roi

# (across ring step, across column step, along ring step, along column step): rings, columns, two diagonals
_DIRS = np.array([[1, 0, 0, 1], [0, 1, 1, 0], [1, 1, 1, -1], [1, -1, 1, 1]], np.int64)
_ALONG_STEPS = 2  # the rope goes on within this many pixels along it ...
_ALONG_SHARE = 0.7  # ... with a return within this share of the step of its range (3 sigma of two returns)
_MIN_BEHIND = 2  # farther returns needed on each side (one may be noise)


def crop_ranges(scan: Scan, roi: Roi, pixel_shift: tuple[int, ...]) -> np.ndarray:
    """The ranges [m] of every return of ``scan`` (not only the ROI's) on the ROI's crop of the destaggered
    image, ``roi.shape``; -inf where there is none."""
    x, y, z = scan.flat_xyz32()
    shift = np.resize(np.asarray(pixel_shift, np.int64), scan.height)
    return _crop_ranges(
        x, y, z, scan.height, scan.width, scan.order == "column-major", shift, roi.col_start, roi.shape[1]
    )


@kernel()
def _crop_ranges(
    x: np.ndarray,
    y: np.ndarray,
    z: np.ndarray,
    h: int,
    w: int,
    column_major: bool,
    shift: np.ndarray,
    col_start: int,
    span: int,
) -> np.ndarray:  # pragma: no cover - compiled
    """:func:`crop_ranges` from the scan's flat float32 coordinate fields [m]: pixel ``[r, c]`` is raw
    ``[r, (col_start + c - shift[r]) % w]``."""
    out = np.empty((h, span))
    for r in range(h):
        for c in range(span):
            cr = (col_start + c - shift[r]) % w
            k = cr * h + r if column_major else r * w + cr
            xf, yf, zf = float(x[k]), float(y[k]), float(z[k])
            v = np.sqrt(xf * xf + yf * yf + zf * zf)
            out[r, c] = v if v > 0.0 else -np.inf
    return out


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
    along_tol = _ALONG_SHARE * config_o.thin_step_m
    is_thin = _thin_returns(rng, rows, cols, k_ring, k_col, config_o.thin_step_m, along_tol, _MIN_BEHIND, _ALONG_STEPS)
    thin = np.zeros(shape, bool)
    thin[rows[is_thin], cols[is_thin]] = True
    # A rope is long: keep grid-connected thin parts of some size (not a noisy return, nor the narrow tip
    # of a head's silhouette).
    labels, n_parts = label8(thin)
    if n_parts == 0:
        return np.zeros(n, bool)
    idx = np.flatnonzero(is_thin)
    lab = labels[rows[idx], cols[idx]]
    sizes, extent = _part_sizes(lab.astype(np.int64), np.ascontiguousarray(points[idx]), n_parts)
    keep = (sizes >= config_o.min_thin_points) & (extent >= config_o.min_thin_extent_m)
    keep[0] = False
    out = np.zeros(n, bool)
    out[idx] = keep[lab]
    return out


@kernel()
def _part_sizes(lab: np.ndarray, points: np.ndarray, n_parts: int) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
    """``(returns, extent [m])`` of each labelled part (index 0: none): how many of ``points`` [m] carry
    its label, and the diagonal of their axis-aligned bounding box."""
    sizes = np.zeros(n_parts + 1, np.int64)
    lo = np.full((n_parts + 1, 3), np.inf)
    hi = np.full((n_parts + 1, 3), -np.inf)
    for i in range(len(lab)):
        k = lab[i]
        sizes[k] += 1
        for a in range(3):
            lo[k, a] = min(lo[k, a], points[i, a])
            hi[k, a] = max(hi[k, a], points[i, a])
    extent = np.zeros(n_parts + 1)
    for k in range(n_parts + 1):
        if sizes[k] > 0:
            extent[k] = np.sqrt(((hi[k] - lo[k]) ** 2).sum())
        else:
            extent[k] = np.nan
    return sizes, extent


@kernel()
def _thin_returns(
    rng: np.ndarray,
    rows: np.ndarray,
    cols: np.ndarray,
    k_ring: int,
    k_col: int,
    step_m: float,
    along_tol_m: float,
    min_behind: int,
    along_steps: int,
) -> np.ndarray:  # pragma: no cover - compiled
    """(N,) the thin test of the module at each pixel ``(rows[i], cols[i])`` of the range image ``rng`` [m]
    (-inf: no return; outside the image: nothing)."""
    h, w = rng.shape
    out = np.zeros(len(rows), np.bool_)
    for i in range(len(rows)):
        r0, c0 = rows[i], cols[i]
        v = rng[r0, c0]
        limit = v + step_m
        for d in range(4):
            dr, dc, er, ec = _DIRS[d, 0], _DIRS[d, 1], _DIRS[d, 2], _DIRS[d, 3]
            k = k_ring if dc == 0 else (k_col if dr == 0 else min(k_ring, k_col))
            if not (
                _farther(rng, r0, c0, dr, dc, k, limit, min_behind)
                and _farther(rng, r0, c0, -dr, -dc, k, limit, min_behind)
            ):
                continue
            if _continues(rng, r0, c0, er, ec, along_steps, v, along_tol_m) and _continues(
                rng, r0, c0, -er, -ec, along_steps, v, along_tol_m
            ):
                out[i] = True
                break
    return out


@kernel(inline="always")
def _farther(
    rng: np.ndarray, r0: int, c0: int, dr: int, dc: int, k: int, limit: float, need: int
) -> bool:  # pragma: no cover - compiled
    """Whether at least ``need`` of the ``k`` pixels from ``(r0, c0)`` along ``(dr, dc)`` hold a return
    farther than ``limit`` [m] (stops as soon as it knows)."""
    h, w = rng.shape
    found = 0
    for j in range(1, k + 1):
        if found + (k - j + 1) < need:
            return False
        r, c = r0 + j * dr, c0 + j * dc
        if 0 <= r < h and 0 <= c < w and rng[r, c] > limit:
            found += 1
            if found >= need:
                return True
    return found >= need


@kernel(inline="always")
def _continues(
    rng: np.ndarray, r0: int, c0: int, er: int, ec: int, steps: int, v: float, tol_m: float
) -> bool:  # pragma: no cover - compiled
    """Whether one of the ``steps`` pixels from ``(r0, c0)`` along ``(er, ec)`` holds a return within
    ``tol_m`` [m] of range ``v``."""
    h, w = rng.shape
    for j in range(1, steps + 1):
        r, c = r0 + j * er, c0 + j * ec
        if 0 <= r < h and 0 <= c < w and abs(rng[r, c] - v) <= tol_m:
            return True
    return False


def warm_up() -> None:
    """Load (or compile) this module's kernels with the per-frame path's types."""
    flat = np.zeros(4, np.float32)
    rng = _crop_ranges(flat, flat, flat, 2, 2, True, np.zeros(2, np.int64), 0, 2)
    rows = np.zeros(1, np.int64)
    _thin_returns(rng, rows, rows, 1, 1, 0.05, 0.035, _MIN_BEHIND, _ALONG_STEPS)
    _part_sizes(rows, np.zeros((1, 3)), 1)
