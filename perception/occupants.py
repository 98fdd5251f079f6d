"""What is already on a found bollard: other ships' rope eyes around the post and the lines leading away.

Run after the bollard is found (:meth:`perception.pipeline.BollardPerception.detect`), on the thin returns
the detector left out of its search (``Detection.thin_lidar``), in the registered bollard's frame as the
CAD model fits it (``Detection.T_lidar_model``; ``bollard``: +y up along its axis, origin on the base's
bottom face, so a point's ``y`` is its height above the quay [m]):

1. **Rope returns**: the thin foreground returns (:mod:`perception.thin`: returns with the beams going past
   them on both sides, in long grid-connected parts) within ``neighbourhood_radius_m`` of the axis, at least
   ``min_height_m`` above the quay, not on the bollard model's surface (``model_distance_m``) nor over its head.
2. **Lines**: RANSAC of straight lines through the rope returns beyond ``eye_reach_m`` of the axis
   (two-point samples, ``max_line_width_m``); a line needs ``min_line_points`` inliers spread over
   ``min_line_length_m``, and its horizontal track must pass within ``max_line_miss_m`` of the axis (it
   leads away from the bollard); its direction is its principal axis pointing away from the bollard, its
   rise the angle above the bollard's horizontal plane. Up to two lines are taken.
3. **Eye**: among the rope returns left, the band about one plane (RANSAC over tilts up to
   ``max_eye_tilt_deg``, band ``eye_band_m``) whose returns run round the axis the longest unbroken arc of
   the 16 sectors about it (a sector counts with ``min_sector_points`` returns); an eye if that arc is
   at least ``min_eye_sectors`` of the circle: the eye *surrounds the post* (what the head hides of it
   aside), where a rope leading past the bollard, or clutter beside it, lies on one side or in scattered
   spots. Its lowest and highest point [m] above the quay (its plane at its returns) and its tilt (the plane's angle from the bollard's horizontal [deg]).
4. **A round loop** (:func:`find_loop`): the circle near at least ``min_loop_points`` returns whose returns
   cover at least ``min_eye_sectors`` of the sectors about *its own centre* (an eye pulled against the
   post has its centre off the axis, and the head hides its bite). When both tests find an eye, the one
   that runs round the larger share of its sectors is taken (:func:`_most_seen`).

When the bollard is detected again after rope was found (:class:`perception.pipeline.BollardPerception`),
the returns under the head and along each found eye's loop (:func:`occupant_space`) are left out, and
what the earlier detection found is kept if the last one does not find it again (:func:`find_occupants`).

Everything is vectorised numpy on a few hundred returns; the random steps (the lines' and the eye plane's
RANSAC) are drawn from ``bollard.seed``. ``Occupants.occupied`` is true when an eye or a line is found.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from perception import rigid
from perception._kernels import (
    PointGrid,
    line_fit,
    longest_runs,
    loop_circles,
    loop_sector_counts,
    plane_sector_counts,
    scatter_eigen,
    sector_medians,
    smooth_run,
)
from perception.config import PerceptionConfig
from perception.model import BollardModel
from perception.quantiles import mean_rows
from perception.seeded import generator
from perception.types import Detection, EyeSeen, LineSeen, Occupants

N_SECTORS = 16  # sectors about the bollard's axis for the eye's "surrounds the post" test
_LINE_HYPOTHESES = 200  # RANSAC samples per line
_PLANE_HYPOTHESES = 200  # RANSAC samples of the eye's plane
_LOOP_HYPOTHESES = 400  # RANSAC samples of a round loop (:func:`find_loop`)
_EYE_FINALISTS = 5  # the best planes whose arcs are checked for continuity in radius
_LINE_ATTEMPTS = 4  # RANSAC rounds for lines (a rejected one is taken out and another sought)
_MAX_LINES = 2
_MIN_RISE_DEG = -10.0  # a mooring line lies on the quay or rises towards a ship [deg]
_SURFACE_SPACING_M = 0.004  # sampling of the bollard model's surface for the distance test [m]
_SAMPLING_SEED = 0  # the model's surface sampling (fixed: not the detection's seed)


class OccupantModel:
    """The bollard model's surface sampled and binned (built once per model), for "is this return the
    bollard's" [m]."""

    def __init__(self, model: BollardModel) -> None:
        self.model = model
        self._grids: dict[float, PointGrid] = {}

    def near_surface(self, p_b: np.ndarray, distance_m: float) -> np.ndarray:
        """(N,) whether each point ``p_b`` [m] (bollard frame) lies closer than ``distance_m`` to the model's
        surface (sampled every 4 mm). The sampled surface is binned on first use: a found bollard's
        occupants need it, the one-shot set-up does not."""
        if distance_m not in self._grids:
            points, _ = self.model.sample(_SURFACE_SPACING_M, np.random.default_rng(_SAMPLING_SEED))
            self._grids[distance_m] = PointGrid(points, max(distance_m, _SURFACE_SPACING_M))
        return self._grids[distance_m].any_within(p_b, distance_m)


def rope_returns(
    thin_lidar: np.ndarray, T_bollard_lidar: np.ndarray, om: OccupantModel, config: PerceptionConfig
) -> np.ndarray:
    """(N, 3) the frame's rope returns in the bollard frame [m] (step 1 of the module), from the thin
    returns ``thin_lidar`` (N, 3) [m] the detector left out (``Detection.thin_lidar``)."""
    occ = config.occupants
    p_b = np.asarray(thin_lidar, np.float64) @ T_bollard_lidar[:3, :3].T + T_bollard_lidar[:3, 3]
    r = np.hypot(p_b[:, 0], p_b[:, 2])
    near = (r <= occ.neighbourhood_radius_m) & (p_b[:, 1] <= om.model.height_m + occ.neighbourhood_radius_m)
    # Rope lies on or above the quay, and not over the head's top (where nothing may be, and where the real
    # head departs from the CAD by a few cm at its silhouette).
    m = om.model
    over_head = (r <= m.head_radius_m + occ.model_distance_m) & (p_b[:, 1] >= m.head_underside_m - occ.model_distance_m)
    # Nor beside the head above its underside: an eye held under the head cannot be there (a tube's width
    # from its side), the real head's silhouette can (on scan 25 such returns tilted an eye's plane by 7 deg
    # and read its top 4-6 cm high).
    beside = r <= m.head_radius_m + occ.max_tube_diameter_m + occ.model_distance_m
    over_head |= beside & (p_b[:, 1] >= m.head_underside_m + occ.model_distance_m)
    p_b = p_b[near & ~over_head & (p_b[:, 1] >= occ.min_height_m)]
    if len(p_b) == 0:
        return p_b
    return p_b[~om.near_surface(p_b, occ.model_distance_m)]


def principal_axis(d: np.ndarray) -> np.ndarray:
    """The unit direction [m/m] along which the centred points ``d`` (n, 3) [m] spread the most (their
    first right singular vector, its sign either way: every use here is sign-free or orients it)."""
    return scatter_eigen(d)[1][:, 2]


def _fit_line(p: np.ndarray, width_m: float, rng: np.random.Generator) -> np.ndarray | None:
    """Inlier mask of the best straight line through ``p`` (n, 3) [m] (RANSAC, then the inliers' principal
    axis), or None with fewer than two points."""
    n = len(p)
    if n < 2:
        return None
    ij = rng.integers(0, n, size=(_LINE_HYPOTHESES, 2))
    ij = ij[ij[:, 0] != ij[:, 1]]
    if len(ij) == 0:
        return None
    return line_fit(p, ij[:, 0], ij[:, 1], width_m)  # compiled: the hypotheses' counts, the best refitted


def find_lines(p_b: np.ndarray, config: PerceptionConfig) -> tuple[list[LineSeen], np.ndarray]:
    """The lines among rope returns ``p_b`` (bollard frame [m]) and the mask of the returns left over."""
    occ = config.occupants
    rng: np.random.Generator | None = None  # made at the first fit (most free bollards have too few returns)
    left = np.ones(len(p_b), bool)  # not on an accepted line
    searched = np.ones(len(p_b), bool)  # not on a line tried
    lines: list[LineSeen] = []
    r = np.hypot(p_b[:, 0], p_b[:, 2])
    outer = r >= occ.eye_reach_m  # a line is sought where it leads away, beyond most of an eye
    for _ in range(_LINE_ATTEMPTS):
        if len(lines) == _MAX_LINES:
            break
        idx = np.flatnonzero(searched & outer)
        if len(idx) < occ.min_line_points:  # its inliers are among these: too few for a line, whatever is drawn
            break
        rng = generator(config.bollard.seed) if rng is None else rng
        inl = _fit_line(p_b[idx], occ.max_line_width_m, rng)
        if inl is None or inl.sum() < occ.min_line_points:
            break
        # the line's inliers among all the returns (near the bollard too)
        c0 = mean_rows(p_b[idx[inl]])
        u0 = principal_axis(p_b[idx[inl]] - c0)
        rel = p_b - c0
        on = left & (np.linalg.norm(rel - np.outer(rel @ u0, u0), axis=1) <= occ.max_line_width_m)
        q = p_b[on]
        c = mean_rows(q)
        axis = principal_axis(q - c)
        s = (q - c) @ axis
        if float(np.ptp(s)) < occ.min_line_length_m:
            break
        # A line leads away from the bollard: orient it from its end nearer the axis to the farther one.
        ends = c + np.outer([s.min(), s.max()], axis)
        if np.hypot(ends[0, 0], ends[0, 2]) > np.hypot(ends[1, 0], ends[1, 2]):
            axis, ends = -axis, ends[::-1]
        horizontal = float(np.hypot(axis[0], axis[2]))
        rise_deg = float(np.degrees(np.arctan2(axis[1], horizontal)))
        if horizontal < 0.2 or rise_deg < _MIN_RISE_DEG:  # nearly vertical, or falling away: not a mooring line
            break
        # A mooring line leads away from the bollard: its horizontal track passes near the axis (it pulls the
        # eye towards it); a straight run of clutter beside the bollard need not.
        h = np.array([axis[0], 0.0, axis[2]]) / horizontal
        c_h = np.array([c[0], 0.0, c[2]])
        miss_m = float(np.linalg.norm(c_h - (c_h @ h) * h))
        searched &= ~on
        if miss_m > occ.max_line_miss_m:
            continue
        lines.append(LineSeen(p_from_b=ends[0], p_to_b=ends[1], direction_b=axis, rise_deg=rise_deg, n_points=len(q)))
        left &= ~on
    return lines, left


def find_eye(p_b: np.ndarray, config: PerceptionConfig) -> EyeSeen | None:
    """An eye among rope returns ``p_b`` (bollard frame [m]): the returns on one (tilted) plane band
    (RANSAC, ``eye_band_m``) if they surround the post (``min_eye_sectors``), else None."""
    occ = config.occupants
    if len(p_b) < occ.min_eye_points:
        return None
    sectors = _sectors(p_b)
    if arc_bound(sectors, occ.min_sector_points) / N_SECTORS < occ.min_eye_sectors:
        return None  # no plane's band can run round enough sectors: the search's answer, without it
    return _eye_search(p_b, sectors, config)


def arc_bound(sectors: np.ndarray, min_sector_points: int) -> int:
    """The longest arc (sectors, as :func:`longest_arc`) that the returns of ``sectors`` (their sector
    about the axis) could run round on any plane: the arc of the sectors that hold ``min_sector_points``
    of them all. A band about a plane holds a subset of each sector's returns, and a subset's arc, in
    sectors or unbroken in radius (:func:`smooth_arc`), is never longer: :func:`find_eye` skips its plane
    search (about half of its time on a free bollard, whose clutter lies on one side) when even this arc
    is too short."""
    total = np.bincount(sectors, minlength=N_SECTORS)
    return int(longest_arc((total >= min_sector_points)[None, :])[0])


def _eye_search(p_b: np.ndarray, sectors: np.ndarray, config: PerceptionConfig) -> EyeSeen | None:
    """:func:`find_eye`'s plane search over the rope returns ``p_b`` [m] (their ``sectors`` about the axis;
    at least ``min_eye_points`` of them, as :func:`find_eye` checks)."""
    occ = config.occupants
    n, offsets = _eye_planes(p_b, config)
    half_band = 0.5 * occ.eye_band_m
    counts = plane_sector_counts(n, offsets, p_b, sectors, half_band, N_SECTORS)  # compiled: (H, sectors)
    arc = longest_arc(counts >= occ.min_sector_points)
    score = arc * 100_000 + counts.sum(axis=1)  # the longest arc first, then the returns
    # The best few again, their arcs also unbroken in radius: a loop's distance from the axis changes
    # smoothly from sector to sector, scattered clutter's does not.
    radius = np.hypot(p_b[:, 0], p_b[:, 2])
    best, best_arc, best_keep = -1, 0, np.zeros(len(p_b), bool)
    for h in np.argsort(score)[::-1][:_EYE_FINALISTS]:
        inl_h = np.abs(p_b @ n[h] - offsets[h]) <= half_band
        keep_h = inl_h & (counts[h] >= occ.min_sector_points)[sectors]  # not stray returns in the band
        arc_h, held = smooth_arc_sectors(sectors[keep_h], radius[keep_h], occ.max_sector_jump_m)
        if arc_h > best_arc:
            # only the arc's returns: a patch of clutter in a sector apart from it (6 returns near the quay
            # on scan 99) tilted the eye's plane by 14 deg and read its top 3.3 cm high
            best, best_arc, best_keep = int(h), arc_h, keep_h & held[sectors]
    if best < 0:
        return None
    share = best_arc / N_SECTORS
    keep = best_keep
    if share < occ.min_eye_sectors or keep.sum() < occ.min_eye_points:
        return None
    # Returns far out of their sector's radius (the start of a line leaving the eye, a stray return in the
    # band) are not the loop's: they tilted its plane up along the line and read its top 4-10 cm high.
    keep &= _near_sector_radius(sectors, radius, keep, occ.max_sector_jump_m)
    return measure_eye(p_b[keep], share, config)


def find_loop(p_b: np.ndarray, config: PerceptionConfig, post_radius_m: float) -> EyeSeen | None:
    """An eye among rope returns ``p_b`` (bollard frame [m]) as a round loop: among the circles through
    three returns (RANSAC; the circle's plane tilted at most ``max_eye_tilt_deg``) with at least
    ``min_loop_points`` returns within half of ``eye_band_m`` of them, the one whose returns fall in the
    most of the 16 sectors about *its own centre* (a sector counts with ``min_sector_points``); an eye
    if they cover at least ``min_eye_sectors`` of them, in one arc or more (the post hides the bite and
    the line's junction breaks the far point: what is left may be the loop's two sides). The circle must
    hold the post: its radius more than ``post_radius_m`` [m] and at most ``neighbourhood_radius_m``, the
    axis inside it.

    The sectors about the bollard's axis (:func:`find_eye`) judge a loop whose centre is off the axis (its
    bite pulled against the post) by where it passes the post: a 16 mm eye resting on the base plate,
    0.2 m in radius, its centre 0.1 m off the axis, was found in 36-40 % of ``perception.occupied``'s runs
    (the head hides its bite). About its own centre its seen returns cover 6-13 sectors in every one of
    the 22 scan files (the 32 mm eye's, 9-13). Beside the free scans' bollards (22 files x 5 seeds x both
    methods) no circle near 40 returns covers more than 3."""
    occ = config.occupants
    n = len(p_b)
    if n < max(3, occ.min_eye_points, occ.min_loop_points):
        return None
    rng = generator(config.bollard.seed)
    tri = rng.integers(0, n, size=(_LOOP_HYPOTHESES, 3))
    # each triple's circle (its centre, radius, plane and in-plane axes), those that may hold the post kept
    centre, radius, normal, u, v = loop_circles(
        p_b, tri, np.cos(np.radians(occ.max_eye_tilt_deg)), post_radius_m, occ.neighbourhood_radius_m
    )  # compiled
    if len(radius) == 0:
        return None
    half_band = 0.5 * occ.eye_band_m
    counts = loop_sector_counts(p_b, centre, radius, normal, u, v, half_band, N_SECTORS)  # compiled: (H, sectors)
    covered = (counts >= occ.min_sector_points).sum(axis=1)
    n_inl = counts.sum(axis=1)
    # among the circles near enough returns, the most sectors first, then the returns
    score = np.where(n_inl >= max(occ.min_loop_points, occ.min_eye_points), covered * 100_000 + n_inl, -1)
    best = int(np.argmax(score))
    share = float(covered[best]) / N_SECTORS
    if score[best] < 0 or share < occ.min_eye_sectors:
        return None
    rel = p_b - centre[best]
    h = rel @ normal[best]
    ring = np.linalg.norm(rel - np.outer(h, normal[best]), axis=1)
    return measure_eye(p_b[np.hypot(ring - radius[best], h) <= half_band], share, config)


def measure_eye(q: np.ndarray, share: float, config: PerceptionConfig) -> EyeSeen:
    """An eye's plane, tilt and heights from its returns ``q`` (n >= 3, bollard frame [m]); ``share`` the
    share of the 16 sectors its returns run round (about the axis, or the loop's own centre for
    :func:`find_loop`). The plane is fitted on the returns of the
    plane (tilted at most ``max_eye_tilt_deg``) that the most of them lie within a quarter of
    ``eye_band_m`` of, those within half of it kept (:func:`_on_one_plane`)."""
    on = _on_one_plane(q, config)
    if on.sum() >= 3:
        q = q[on]
    c = mean_rows(q)
    normal = np.linalg.svd(q - c, full_matrices=False)[2][2]
    normal = normal if normal[1] >= 0.0 else -normal
    tilt_deg = float(np.degrees(np.arccos(min(1.0, float(normal[1])))))
    # Heights on the fitted plane (through the rope's seen top surface): the single highest return would
    # overshoot by 2-3 sigma of range noise. (With the returns' spread added they read 1.4 cm high, median
    # over perception.occupied's 22 scans x 5 seeds.)
    along = (q - c) @ normal
    on_plane = q - np.outer(along, normal)
    spread = float(np.percentile(np.abs(along), 75.0))
    return EyeSeen(
        low_m=float(on_plane[:, 1].min()),
        high_m=float(on_plane[:, 1].max()),
        tilt_deg=tilt_deg,
        sector_share=share,
        n_points=len(q),
        points_b=q,
        normal_b=normal,
        centroid_b=c,
        spread_m=spread,
    )


def _eye_planes(p: np.ndarray, config: PerceptionConfig) -> tuple[np.ndarray, np.ndarray]:
    """The eye-plane hypotheses among returns ``p`` (n, 3) [m]: ``(normals (H, 3), offsets (H,))`` of the
    planes through ``_PLANE_HYPOTHESES`` random triples (drawn from ``bollard.seed``) tilted at most
    ``max_eye_tilt_deg``, then the horizontal plane through each return's height (an untilted eye, always
    a hypothesis)."""
    rng = generator(config.bollard.seed)
    tri = p[rng.integers(0, len(p), size=(_PLANE_HYPOTHESES, 3))]
    n = _cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-9
    n, p0 = n[ok] / norm[ok, None], tri[ok, 0]
    flat = np.abs(n[:, 1]) >= np.cos(np.radians(config.occupants.max_eye_tilt_deg))
    n = np.vstack([n[flat], np.tile([0.0, 1.0, 0.0], (len(p), 1))])
    p0 = np.vstack([p0[flat], p])
    return n, np.einsum("hk,hk->h", n, p0)


def _on_one_plane(q: np.ndarray, config: PerceptionConfig) -> np.ndarray:
    """(n,) bool: the returns ``q`` [m] within half of ``eye_band_m`` of the plane (RANSAC over the planes
    through three of them and the horizontal ones through each, tilted at most ``max_eye_tilt_deg``) that
    the most lie within a quarter of it of.

    An eye's arc may take in a patch of clutter in a sector next to it (scan 99 ``neck-40``: 6 returns
    near the quay, 12 cm under the eye): the least-squares plane through all of them tilted 14 deg and
    read the eye's top 3.3 cm high (1.9 cm on this plane). Where the seen arc is short the plane can turn
    about its chord and a tilted plane holds as many (scans 25 and 37, MFCM: docs/occupied.md)."""
    occ = config.occupants
    n, offsets = _eye_planes(q, config)
    near = plane_sector_counts(n, offsets, q, np.zeros(len(q), np.int64), 0.25 * occ.eye_band_m, 1)[:, 0]  # compiled
    best = int(np.argmax(near))
    return np.abs(q @ n[best] - offsets[best]) <= 0.5 * occ.eye_band_m


def longest_arc(covered: np.ndarray) -> np.ndarray:
    """(H,) the longest circular run of True in each row of ``covered`` (H, N_SECTORS), in sectors; a single
    empty sector between two covered ones is bridged (where a line leaves the eye, the two merge into a
    structure too wide to be thin)."""
    return longest_runs(covered)  # compiled


def smooth_arc(sectors: np.ndarray, radius_m: np.ndarray, max_jump_m: float) -> int:
    """The longest circular run of covered sectors (as :func:`longest_arc`, one empty sector bridged) whose
    median distance from the axis [m] changes by at most ``max_jump_m`` per sector step from one covered sector
    to the next (twice that across a bridged empty one: the loop's radius changes over both steps)."""
    return smooth_arc_sectors(sectors, radius_m, max_jump_m)[0]


def smooth_arc_sectors(sectors: np.ndarray, radius_m: np.ndarray, max_jump_m: float) -> tuple[int, np.ndarray]:
    """:func:`smooth_arc`, and which of the ``N_SECTORS`` sectors that longest run holds (bool)."""
    return smooth_run(sector_medians(sectors, radius_m, N_SECTORS), max_jump_m)  # compiled


def _near_sector_radius(sectors: np.ndarray, radius_m: np.ndarray, keep: np.ndarray, max_jump_m: float) -> np.ndarray:
    """(N,) bool: the returns within ``max_jump_m`` [m] of the median distance from the axis of the ``keep``
    returns of their sector (a sector without any is not judged)."""
    ref = sector_medians(sectors[keep], radius_m[keep], N_SECTORS)[sectors]
    return ~(np.abs(radius_m - ref) > max_jump_m)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of (N, 3) arrays (or one of them a 3-vector), by components: ``np.cross``
    costs about 100 us a call in its generality, several times the arithmetic on a few hundred rows."""
    x = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    y = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    z = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    out = np.empty(np.shape(x) + (3,))
    out[..., 0], out[..., 1], out[..., 2] = x, y, z
    return out


def _sectors(p_b: np.ndarray) -> np.ndarray:
    """The sector (0..N_SECTORS-1) about the bollard's axis of each point (bollard frame)."""
    az = np.arctan2(p_b[:, 2], p_b[:, 0])
    return np.floor((az + np.pi) / (2.0 * np.pi) * N_SECTORS).astype(np.int64) % N_SECTORS


def eye_space(
    T_lidar_bollard: np.ndarray, om: OccupantModel, config: PerceptionConfig
) -> Callable[[np.ndarray], np.ndarray]:
    """Which returns (N, 3) [m] (lidar frame) lie where an eye lies on the bollard posed at
    ``T_lidar_bollard``: under the head (below its underside, at least ``min_height_m`` above the quay),
    within ``eye_reach_m`` of the axis and more than ``model_distance_m`` from the model's surface.

    The rope's returns there are often not thin (the post is just behind an eye pulled against the neck),
    and in the head's candidate they tilt the registration (3DFM, a 40 mm eye on the neck: 2.5 cm). When
    a first detection finds rope, :class:`perception.pipeline.BollardPerception` detects again without
    them (``perception.detect.locate``'s ``exclude``); the head itself is never left out."""
    T_bollard_lidar = rigid.inverse(T_lidar_bollard)
    occ, m = config.occupants, om.model

    def mask(points_lidar: np.ndarray) -> np.ndarray:
        p_b = np.asarray(points_lidar, np.float64) @ T_bollard_lidar[:3, :3].T + T_bollard_lidar[:3, 3]
        r = np.hypot(p_b[:, 0], p_b[:, 2])
        out = (p_b[:, 1] < m.head_underside_m) & (p_b[:, 1] >= occ.min_height_m) & (r <= occ.eye_reach_m)
        idx = np.flatnonzero(out)
        if len(idx):
            out[idx] = ~om.near_surface(p_b[idx], occ.model_distance_m)
        return out

    return mask


def eye_loop(eye: EyeSeen, config: PerceptionConfig) -> tuple[np.ndarray, float] | None:
    """The circle through an eye's returns in its plane (algebraic least squares, frame ``bollard``): its
    centre [m] and radius [m]; None when it does not surround the bollard's axis or is wider than
    ``neighbourhood_radius_m`` (too short or scattered an arc to extrapolate the loop from)."""
    q = eye.points_b - eye.centroid_b
    n = eye.normal_b
    u = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 0.0, 1.0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    x, y = q @ u, q @ v
    if len(x) < 3:
        return None
    a = np.column_stack([x, y, np.ones_like(x)])
    sol = np.linalg.lstsq(a, x**2 + y**2, rcond=None)[0]
    cx, cy = 0.5 * sol[0], 0.5 * sol[1]
    r2 = float(sol[2] + cx**2 + cy**2)
    if not r2 > 0.0:
        return None
    radius = float(np.sqrt(r2))
    centre = eye.centroid_b + cx * u + cy * v
    if radius > config.occupants.neighbourhood_radius_m or float(np.hypot(centre[0], centre[2])) >= radius:
        return None
    return centre, radius


def occupant_space(
    occupants: Occupants, om: OccupantModel, config: PerceptionConfig
) -> Callable[[np.ndarray], np.ndarray]:
    """Which returns (N, 3) [m] (lidar frame) to leave out when the bollard is detected again after rope
    was found on it: :func:`eye_space` about the found pose, and every return within ``loop_reach_m`` of a
    found eye's loop (:func:`eye_loop`, extrapolated round the post from the returns seen).

    The loop's rope pulled against the neck is not all thin (the head and post are just behind it) and
    where the first pose is pulled by it, :func:`eye_space` about that pose keeps the rope that pulls: on
    scan 45 (a 40 mm eye on the neck, 3DFM) the pose was 3.5 cm and 9 deg off, and 117 of the rope's 445
    returns were left in, in the head's lower rim as that pose saw it. The loop is fitted on the eye's
    thin returns, lidar-frame facts that the pose's error does not move: 437 of the 445 lie within 3 cm
    of it, 6 other returns do."""
    assert occupants.T_lidar_bollard is not None
    T_lidar_bollard = occupants.T_lidar_bollard
    T_bollard_lidar = rigid.inverse(T_lidar_bollard)
    under = eye_space(T_lidar_bollard, om, config)
    loops = [(loop[0], loop[1], e.normal_b) for e in occupants.eyes if (loop := eye_loop(e, config)) is not None]
    reach = config.occupants.loop_reach_m

    def mask(points_lidar: np.ndarray) -> np.ndarray:
        out = under(points_lidar)
        if not loops or reach <= 0.0:
            return out
        p_b = np.asarray(points_lidar, np.float64) @ T_bollard_lidar[:3, :3].T + T_bollard_lidar[:3, 3]
        for centre, radius, n in loops:
            q = p_b - centre
            h = q @ n
            ring = np.linalg.norm(q - np.outer(h, n), axis=1)
            out |= np.hypot(ring - radius, h) < reach
        return out

    return mask


def find_occupants(
    detection: Detection, om: OccupantModel, config: PerceptionConfig, previous: Occupants | None = None
) -> Occupants:
    """The eyes and lines on the found bollard of ``detection``, from its thin returns (see the module).

    ``previous``: what an earlier detection of the same scan found (:class:`perception.pipeline.
    BollardPerception` detects again when rope is found). An eye or line found there and not here is
    kept, measured again in this detection's frame (an eye: its returns' plane and heights; a line: its
    ends and direction): the rope is still there, and the arc test, at its margin, can turn on the pose
    (scan 45, a 40 mm eye on the neck: found about the pose its rope had pulled 3.5 cm off, its arc one
    sector short of the test about the pose without the rope's pull)."""
    if not detection.found or detection.T_lidar_template is None:
        return Occupants(occupied=False)
    T_lidar_bollard = detection.T_lidar_model if detection.T_lidar_model is not None else detection.T_lidar_template
    T_bollard_lidar = rigid.inverse(T_lidar_bollard)
    p_b = rope_returns(detection.thin_lidar, T_bollard_lidar, om, config)
    lines, left = find_lines(p_b, config)
    eye = _most_seen(find_eye(p_b[left], config), find_loop(p_b[left], config, om.model.post_radius_m))
    eyes: tuple[EyeSeen, ...] = () if eye is None else (eye,)
    found_lines = tuple(lines)
    if previous is not None and previous.T_lidar_bollard is not None:
        T_new_old = T_bollard_lidar @ previous.T_lidar_bollard  # the earlier bollard frame in this one
        if not eyes:
            eyes = tuple(measure_eye(_moved(e.points_b, T_new_old), e.sector_share, config) for e in previous.eyes)
        if not found_lines:
            found_lines = tuple(_moved_line(line, T_new_old) for line in previous.lines)
    return Occupants(occupied=bool(eyes or found_lines), eyes=eyes, lines=found_lines, T_lidar_bollard=T_lidar_bollard)


def _most_seen(*eyes: EyeSeen | None) -> EyeSeen | None:
    """Of the eyes the two tests found (either may be None), the one that runs round the larger share of
    its sectors, then the one with more returns: the same loop, the more of it measured.

    The axis test can hold an arc made long enough by clutter next to it (scan 25 ``neck-24``, MFCM: a
    5-sector arc and 9 returns near the quay one bridged sector away, its plane tilted 19 deg and its top
    4.0 cm high), where the round-loop test sees the loop round 13 of its sectors, its top 0.1 cm off."""
    seen = [e for e in eyes if e is not None]
    return max(seen, key=lambda e: (e.sector_share, e.n_points)) if seen else None


def _moved(p: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Points (n, 3) [m] under the rigid transform ``T`` (4x4)."""
    return np.asarray(p, np.float64) @ T[:3, :3].T + T[:3, 3]


def _moved_line(line: LineSeen, T: np.ndarray) -> LineSeen:
    """``line`` in another bollard frame (``T``: the old frame in the new one); its rise recomputed."""
    d = T[:3, :3] @ line.direction_b
    rise_deg = float(np.degrees(np.arctan2(d[1], float(np.hypot(d[0], d[2])))))
    ends = _moved(np.vstack([line.p_from_b, line.p_to_b]), T)
    return LineSeen(p_from_b=ends[0], p_to_b=ends[1], direction_b=d, rise_deg=rise_deg, n_points=line.n_points)
