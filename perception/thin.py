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
from perception._kernels import row_norms
from perception.config import PerceptionConfig
from perception.quantiles import median
from perception.scan import Scan, ring_shifts

if TYPE_CHECKING:
    from perception.detect import Roi

# (across ring step, across column step, along ring step, along column step): rings, columns, two diagonals
_DIRS = np.array([[1, 0, 0, 1], [0, 1, 1, 0], [1, 1, 1, -1], [1, -1, 1, 1]], np.int64)
_ALONG_STEPS = 2  # the rope goes on within this many pixels along it ...
_ALONG_SHARE = 0.7  # ... with a return within this share of the step of its range (3 sigma of two returns)
_MIN_BEHIND = 2  # farther returns needed on each side (one may be noise; at most 127: counted in bytes)
_SLANT = 1  # rope_like: the rope may go on this many pixels aside of the along direction (a slanted rope)


def crop_ranges(
    scan: Scan, roi: Roi, pixel_shift: tuple[int, ...], columns: tuple[int, int] | None = None
) -> np.ndarray:
    """The ranges [m] of every return of ``scan`` (not only the ROI's) on the ROI's crop of the destaggered
    image, ``roi.shape``, or on its ``columns`` ``(first, last)`` (crop columns, inclusive) only; -inf where
    there is none."""
    x, y, z = scan.flat_xyz32()
    shift = ring_shifts(pixel_shift, scan.height)
    first, last = (0, roi.shape[1] - 1) if columns is None else columns
    return _crop_ranges(
        x, y, z, scan.height, scan.width, scan.order == "column-major", shift, roi.col_start + first, last - first + 1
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
        cr = (col_start - shift[r]) % w  # then one column on per pixel, wrapping
        for c in range(span):
            if c > 0:
                cr = cr + 1 if cr < w - 1 else 0
            k = cr * h + r if column_major else r * w + cr
            xf, yf, zf = float(x[k]), float(y[k]), float(z[k])
            v = np.sqrt(xf * xf + yf * yf + zf * zf)
            out[r, c] = v if v > 0.0 else -np.inf
    return out


def thin_mask(scan: Scan, roi: Roi, ring_rad: float, column_rad: float, config: PerceptionConfig) -> np.ndarray:
    """(N,) bool: which of the ROI's returns are thin foreground returns, judged against every return of
    ``scan`` around them. ``ring_rad``, ``column_rad``: the beam spacing [rad] (0: unknown, nothing is thin)."""
    return rope_masks(scan, roi, ring_rad, column_rad, config)[0]


def rope_masks(
    scan: Scan, roi: Roi, ring_rad: float, column_rad: float, config: PerceptionConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(thin, rope_like, gate_free)``, (N,) bool each over the ROI's returns: :func:`thin_mask`'s returns;
    those with the rope's continuation also looked for one pixel aside (``_SLANT``) along the
    perpendicular; and those again with the field of view's upper and lower edge taken as open (a rope
    crossing it has no return beyond).

    A rope crossing the image at a shallow slant is a staircase on the grid: each ring holds a run of
    it, and the run's last return has its continuation on the next ring, one pixel aside, where the
    straight test does not look (at 36 deg tilted views whole stretches of an eye on the neck failed it and
    were counted in the free ring around the head). An eye's far side cut by the field of view's edge
    has no ring beyond it to show the background (a 40 mm eye on the neck, scan 50: 46 returns on the top
    four rings counted in that ring, the bollard refused). Each is a superset of the one before. The
    detector removes only ``thin`` from its search (what it registers on a free bollard is unchanged),
    gives the occupant step ``rope_like``, and does not count ``gate_free`` returns in the space a bollard
    leaves free (:func:`perception.detect._evaluate`): at the edge, clutter on the quay's level passes the
    open test too (two free scans' 30-40 thin returns became 300), so it only keeps rope from refusing a
    bollard, never makes an occupant."""
    points, rows, cols = roi.points, roi.rows, roi.cols
    n = len(points)
    if n == 0 or ring_rad <= 0.0 or column_rad <= 0.0:
        return np.zeros(n, bool), np.zeros(n, bool), np.zeros(n, bool)
    r_pts = row_norms(points)
    config_o = config.occupants
    reach_m = config_o.thin_width_factor * config_o.max_tube_diameter_m
    r_med = median(r_pts)
    k_ring = max(1, int(np.ceil(reach_m / (r_med * ring_rad))))
    k_col = max(1, int(np.ceil(reach_m / (r_med * column_rad))))
    # The test looks at most this many columns either side of a return: the crop's columns it reads, the
    # ROI's own and that far beyond (often half the crop, cut for the ROI before the denoise); every ring
    # (the field of view's edge is the first and the last)
    look = max(k_col, _ALONG_STEPS + _SLANT)
    first, last = max(int(cols.min()) - look, 0), min(int(cols.max()) + look, roi.shape[1] - 1)
    rng = crop_ranges(scan, roi, config.sensor.pixel_shift, (first, last))
    cols = cols - first
    rng = _put(rng, rows, cols, r_pts)  # the ROI's own ranges (float64, from its points)
    along_tol = _ALONG_SHARE * config_o.thin_step_m
    tests = _thin_returns(
        rng, rows, cols, k_ring, k_col, config_o.thin_step_m, along_tol, _MIN_BEHIND, _ALONG_STEPS, _SLANT
    )
    long = _long_parts_each(
        tests, rows, cols, roi.shape[0], last - first + 1, np.ascontiguousarray(points, np.float64),
        config_o.min_thin_points, config_o.min_thin_extent_m,
    )  # fmt: skip
    thin = long[:, 0]
    rope_like = thin | long[:, 1]
    gate_free = rope_like | long[:, 2]
    return thin, rope_like, gate_free


@kernel()
def _put(
    image: np.ndarray, rows: np.ndarray, cols: np.ndarray, values: np.ndarray
) -> np.ndarray:  # pragma: no cover - compiled
    """``image[rows[i], cols[i]] = values[i]`` for every ``i``, in order (numpy's fancy assignment); returns
    ``image`` (the array written: the ahead-of-time module's guard may hand the kernel a converted copy)."""
    for i in range(rows.shape[0]):
        image[rows[i], cols[i]] = values[i]
    return image


@kernel()
def _long_parts_each(
    tests: np.ndarray,
    rows: np.ndarray,
    cols: np.ndarray,
    h: int,
    w: int,
    points: np.ndarray,
    min_points: int,
    min_extent_m: float,
) -> np.ndarray:  # pragma: no cover - compiled
    """(N, K): each column of ``tests`` (N, K) kept where its grid-connected part is long (``min_points``
    returns over ``min_extent_m`` [m], the diagonal of their bounding box): a rope is long, a noisy return
    or the narrow tip of a head's silhouette is not. The returns are pixels ``rows``, ``cols`` of an
    ``h x w`` crop, at ``points`` [m]; parts are 8-connected on it."""
    n, n_tests = tests.shape
    out = np.zeros((n, n_tests), np.bool_)
    # Parts are found from each test's own returns (a flood over an image of their indices, cleared after
    # each test), not by labelling the whole crop: a test holds tens to hundreds of its thousands of pixels.
    # Each test's returns are listed first (two passes over all of them); the rest walks only the lists.
    count = np.zeros(n_tests, np.int64)
    for i in range(n):
        for t in range(n_tests):
            count[t] += tests[i, t]
    index = np.empty((n_tests, max(1, count.max())), np.int64)
    fill = np.zeros(n_tests, np.int64)
    for i in range(n):
        for t in range(n_tests):
            if tests[i, t]:
                index[t, fill[t]] = i
                fill[t] += 1
    at = np.full((h, w), -1, np.int32)  # 4 bytes a pixel: half the lines a cold call fetches
    longest = max(1, count.max())
    stack = np.empty(longest, np.int64)
    members = np.empty(longest, np.int64)
    seen = np.zeros(n, np.bool_)
    for t in range(n_tests):
        m_t = count[t]
        if t > 0 and m_t == count[t - 1]:  # the same returns as the test before (each implies the next): its parts
            same = True
            for u in range(m_t):
                if index[t, u] != index[t - 1, u]:
                    same = False
                    break
            if same:
                for u in range(m_t):
                    i = index[t, u]
                    out[i, t] = out[i, t - 1]
                continue
        for u in range(m_t):
            i = index[t, u]
            at[rows[i], cols[i]] = i
        for u0 in range(m_t):
            i0 = index[t, u0]
            if seen[i0]:
                continue
            seen[i0] = True
            stack[0] = i0
            top = 0
            m = 0
            while top >= 0:  # every return 8-connected to i0 through the test's returns
                i = stack[top]
                top -= 1
                members[m] = i
                m += 1
                r, c = rows[i], cols[i]
                for a in range(max(r - 1, 0), min(r + 2, h)):
                    for b in range(max(c - 1, 0), min(c + 2, w)):
                        q = at[a, b]
                        if q >= 0 and not seen[q]:
                            seen[q] = True
                            top += 1
                            stack[top] = q
            lo0 = lo1 = lo2 = np.inf
            hi0 = hi1 = hi2 = -np.inf
            for u in range(m):
                i = members[u]
                lo0, hi0 = min(lo0, points[i, 0]), max(hi0, points[i, 0])
                lo1, hi1 = min(lo1, points[i, 1]), max(hi1, points[i, 1])
                lo2, hi2 = min(lo2, points[i, 2]), max(hi2, points[i, 2])
            d0, d1, d2 = hi0 - lo0, hi1 - lo1, hi2 - lo2
            long = m >= min_points and np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) >= min_extent_m
            for u in range(m):
                out[members[u], t] = long
        for u in range(m_t):  # clear for the next test
            i = index[t, u]
            at[rows[i], cols[i]] = -1
            seen[i] = False
    return out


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
    slant: int,
) -> np.ndarray:  # pragma: no cover - compiled
    """(N, 3) the thin test of the module at each pixel ``(rows[i], cols[i])`` of the range image ``rng`` [m]
    (-inf: no return; outside the image: nothing), three ways: column 0 the strict test; column 1 with
    the structure's continuation also looked for up to ``slant`` pixels aside of the along direction;
    column 2 as column 1 with beyond the first and the last ring (the field of view's edge) counted as
    behind the return (the beams there saw nothing). Each column implies the next.

    The image is copied once into a flat one with a border of ``-inf`` as wide as the farthest look (no
    return there: what the test says of outside the image), so every look is a fixed offset from the
    pixel. The farther returns on each side of each direction are counted for the whole image at once,
    ring by ring (:func:`_behind_counts`, passes over contiguous runs that vectorise), and which directions
    have enough on both sides is one byte per pixel (:func:`_both_sides`); the continuation is then looked
    for only at the ROI's returns that have such a direction (about a quarter of them)."""
    h, w = rng.shape
    k_ring, k_col = int(k_ring), int(k_col)
    pad = max(k_ring, k_col, int(along_steps) + int(slant))
    wp = w + 2 * pad
    img = np.full((h + 2 * pad) * wp, -np.inf)
    for r in range(h):
        base = (r + pad) * wp + pad
        for c in range(w):
            img[base + c] = rng[r, c]
    n_along = along_steps * (2 * slant + 1)
    along = np.empty((4, n_along), np.int64)  # offsets of the continuation's looks, along + (minus: negated)
    straight = np.zeros((4, n_along), np.bool_)
    for d in range(4):
        dr, dc, er, ec = _DIRS[d, 0], _DIRS[d, 1], _DIRS[d, 2], _DIRS[d, 3]
        m = 0
        for j in range(1, along_steps + 1):
            for o in range(-slant, slant + 1):
                along[d, m] = (j * er + o * dr) * wp + (j * ec + o * dc)
                straight[d, m] = o == 0
                m += 1
    behind = _behind_counts(img, h, w, pad, k_ring, k_col, step_m, min_behind)
    both = _both_sides(behind, h, w, k_ring, k_col, min_behind)
    out = np.zeros((len(rows), 3), np.bool_)
    for i in range(len(rows)):
        r0, c0 = rows[i], cols[i]
        dirs = both[r0, c0]
        if dirs == 0:
            continue
        at = (r0 + pad) * wp + c0 + pad
        v = img[at]
        for d in range(4):
            if not (dirs >> d) & 1:
                continue
            across = behind[2 * d, r0, c0] >= min_behind and behind[2 * d + 1, r0, c0] >= min_behind
            on_plus = False
            on_minus = False
            on_plus_aside = False
            on_minus_aside = False
            for m in range(n_along):
                off = along[d, m]
                if abs(img[at + off] - v) <= along_tol_m:
                    on_plus_aside = True
                    on_plus = on_plus or straight[d, m]
                if abs(img[at - off] - v) <= along_tol_m:
                    on_minus_aside = True
                    on_minus = on_minus or straight[d, m]
            if across and on_plus and on_minus:
                out[i, 0] = True
            if on_plus_aside and on_minus_aside:
                out[i, 1] = out[i, 1] or across
                out[i, 2] = True
            if out[i, 0] and out[i, 1] and out[i, 2]:
                break
    return out


@kernel()
def _behind_counts(
    img: np.ndarray, h: int, w: int, pad: int, k_ring: int, k_col: int, step_m: float, min_behind: int
) -> np.ndarray:  # pragma: no cover - compiled
    """(8, h, w) int8: for every pixel of the bordered flat image ``img`` (``h x w`` inside a border of
    ``pad``), how many of the ``k`` pixels on each side of each direction (``2 d``: along ``_DIRS[d]``,
    ``2 d + 1``: against it) hold a return more than ``step_m`` farther than the pixel's, counted up to
    ``min_behind`` (all the test asks). Each look is a pass over a ring's run of pixels against the run
    ``j`` steps on: slices, so the compiler sees contiguous runs it may vectorise (an index computed from a
    signed offset keeps Python's negative-index wrap, and the loop scalar)."""
    wp = w + 2 * pad
    cap = np.int8(min(min_behind, 127))  # saturating at what the test asks: each count stays in a byte
    counts = np.zeros((8, h, w), np.int8)
    limit = np.empty(w)
    for d in range(4):
        dr, dc = _DIRS[d, 0], _DIRS[d, 1]
        k = _reach(dr, dc, k_ring, k_col)
        stride = dr * wp + dc
        for r in range(h):
            base = (r + pad) * wp + pad
            own = img[base : base + w]
            for c in range(w):
                limit[c] = own[c] + step_m
            ahead_count = counts[2 * d, r]
            back_count = counts[2 * d + 1, r]
            for j in range(1, k + 1):
                ahead = img[base + j * stride : base + j * stride + w]
                back = img[base - j * stride : base - j * stride + w]
                for c in range(w):
                    ahead_count[c] = min(ahead_count[c] + np.int8(ahead[c] > limit[c]), cap)
                    back_count[c] = min(back_count[c] + np.int8(back[c] > limit[c]), cap)
    return counts


@kernel()
def _both_sides(
    counts: np.ndarray, h: int, w: int, k_ring: int, k_col: int, min_behind: int
) -> np.ndarray:  # pragma: no cover - compiled
    """(h, w) uint8: bit ``d`` set where direction ``d`` has ``min_behind`` farther returns on both sides
    (:func:`_behind_counts`), the steps beyond the first or the last ring counted as such (open,
    :func:`_open_steps`: only within ``k`` rings of them)."""
    both = np.zeros((h, w), np.uint8)
    for d in range(4):
        dr, dc = _DIRS[d, 0], _DIRS[d, 1]
        k = _reach(dr, dc, k_ring, k_col)
        bit = np.uint8(1 << d)
        for r in range(h):
            ahead = counts[2 * d, r]
            back = counts[2 * d + 1, r]
            row = both[r]
            if dr == 0 or (r >= k and r <= h - 1 - k):  # no open step this far from the ring edges
                for c in range(w):
                    if ahead[c] >= min_behind and back[c] >= min_behind:
                        row[c] |= bit
            else:
                for c in range(w):
                    if (
                        ahead[c] + _open_steps(h, w, r, c, dr, dc, k) >= min_behind
                        and back[c] + _open_steps(h, w, r, c, -dr, -dc, k) >= min_behind
                    ):
                        row[c] |= bit
    return both


@kernel(inline="always")
def _reach(dr: int, dc: int, k_ring: int, k_col: int) -> int:  # pragma: no cover - compiled
    """How many pixels the test looks along the direction ``(dr, dc)``: ``k_ring`` across the rings,
    ``k_col`` across the columns, the fewer of the two along a diagonal."""
    return k_ring if dc == 0 else (k_col if dr == 0 else min(k_ring, k_col))


@kernel(inline="always")
def _open_steps(h: int, w: int, r0: int, c0: int, dr: int, dc: int, k: int) -> int:  # pragma: no cover - compiled
    """How many of the ``k`` steps from ``(r0, c0)`` along ``(dr, dc)`` lie beyond the first or the last ring
    (the field of view's edge: the beams there saw nothing, an open side) but inside the image's columns."""
    j_cols = k if dc == 0 else (min(k, w - 1 - c0) if dc > 0 else min(k, c0))  # steps inside the columns
    j_rings = k if dr == 0 else (min(k, h - 1 - r0) if dr > 0 else min(k, r0))  # ... and inside the rings
    return max(0, j_cols - j_rings)


def warm_up() -> None:
    """Load (or compile) this module's kernels with the per-frame path's types."""
    flat = np.zeros(4, np.float32)
    rng = _crop_ranges(flat, flat, flat, 2, 2, True, np.zeros(2, np.int64), 0, 2)
    rows = np.zeros(1, np.int64)
    _put(rng, rows, rows, np.ones(1))
    _thin_returns(rng, rows, rows, 1, 1, 0.05, 0.035, _MIN_BEHIND, _ALONG_STEPS, _SLANT)
    _long_parts_each(np.zeros((1, 3), np.bool_), rows, rows, 1, 1, np.zeros((1, 3)), 12, 0.1)
