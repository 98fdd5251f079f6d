"""Per-frame bollard detection: the paper's Algorithm 1 steps 5-12 (3DFM) and Algorithm 3 (MFCM).

One function of (scan, template, config). The steps, each a small function below:

1. ``region_of_interest``: drop returns above the lidar (+y) and keep those near the expected head top
   (the paper's "about 1.4 m below", here a configurable prior with a tolerance), on the organised grid.
2. ``denoise``: organised outlier removal (grid neighbours within reach).
3. ``support_planes``: RANSAC for the surface the bollard stands on (quay, table, a block on it), on a few
   thousand points, each plane refit on all the ROI's returns in its band, gated on an absolute count of
   returns on it; up to ``max_planes`` distinct planes,
   most supported first, tried in turn until one holds the bollard.
4. ``head_candidates``: points at the head's height band above that plane, split into grid-connected
   clusters.
5. ``register_recut``: point-to-plane ICP of each candidate onto the template from evenly spaced yaw
   starts about the support's normal (coarse, thinned template), every distinct result refined on the
   CAD head, the best re-cut from the whole search ball about its registered axis (``recut``) and
   registered again; MFCM's calibration surface refines last. The sources are strided, not random.
6. ``_evaluate``: the candidate is the bollard only if it fits the template's shape and size (inlier
   fraction, RMSE, how much of the top surface it covers, the CAD model's shape, the top's relief and rim,
   free space above and around the head); otherwise not found, with the reason.

The only random choices (RANSAC's samples) are drawn from ``bollard.seed``: one seed gives one answer, and
the answer does not depend on the seed (``perception.evaluate --seeds`` measures how little).
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import overload

import numpy as np

from perception import rigid
from perception._kernels import (
    any_within,
    band_labels,
    beam_medians,
    column_span,
    cylinder_mask,
    distinct_poses,
    free_space_counts,
    linked_component_sizes,
    neighbour_count,
    part_below_top,
    plane_hypotheses,
    plane_refit,
    ransac_plane_counts,
    roi_gather,
    roi_mask,
    scatter_eigen,
    select_pixels,
    strided_rows,
    view_counts,
    yaw_starts,
)
from perception.config import PerceptionConfig
from perception.icp import IcpResult, TemplateMatcher
from perception.quantiles import mean_rows, share
from perception.scan import Scan, ring_shifts
from perception.seeded import generator
from perception.thin import rope_masks
from perception.types import Detection, Template


@dataclass(frozen=True)
class Roi:
    """ROI points [m] (lidar frame) with their grid positions in the cropped image."""

    points: np.ndarray  # (N, 3)
    rows: np.ndarray  # (N,)
    cols: np.ndarray  # (N,) column index in the crop
    shape: tuple[int, int]  # crop shape (rings, columns)
    col_start: int = 0  # the crop's first column in the destaggered image

    def kept(self, keep: np.ndarray) -> Roi:
        """The ROI's returns where ``keep`` (N,) bool is set, on the same crop."""
        points, rows, cols = select_pixels(self.points, self.rows, self.cols, keep)
        return Roi(points, rows, cols, self.shape, self.col_start)


@dataclass(frozen=True)
class Plane:
    normal: np.ndarray  # unit, pointing towards the lidar side (up)
    offset: float  # plane: normal . p = offset
    inlier_fraction: float  # share of the ROI's points on the plane
    n_inliers: int = 0  # ROI points on the plane (estimated from the RANSAC sample when it is one)

    def height(self, p: np.ndarray) -> np.ndarray:
        return p @ self.normal - self.offset


class PreparedTemplate:
    """A template with its lookup tables and the numbers the per-frame path needs, built once.

    ``coarse_from``: take the coarse (yaw-search) stage from another template of the same bollard frame.
    MFCM does this with the CAD template: the complete CAD head settles the yaw robustly, and the
    calibration scan's surface, which only shows the head as seen from above, refines the pose.
    """

    def __init__(
        self,
        template: Template,
        voxel_m: float = 0.012,
        coarse_from: PreparedTemplate | None = None,
        rim_radius_fraction: float = 0.75,
    ) -> None:
        self.template = template
        self.matcher = TemplateMatcher(template.points, template.normals)
        # The CAD template judges every candidate's shape (see ``shape_check``), whatever refines its pose.
        self.reference: PreparedTemplate = coarse_from.reference if coarse_from is not None else self
        if coarse_from is not None:
            self.coarse: TemplateMatcher = coarse_from.coarse
        else:
            keep = _voxel_first(template.points, voxel_m)
            self.coarse = TemplateMatcher(template.points[keep], template.normals[keep], cell_m=2 * voxel_m / 3)
        top = template.points[template.top_mask]
        self.top_points = top
        self.top_centroid_points = top.mean(axis=0)  # c of Algorithm 1 step 3 (centroid of the top points)
        band = template.meta["head_band_m"]  # heights [m] above the support the template spans
        self.band_low, self.band_high = float(band[0]), float(band[1])
        # The re-cut keeps heights the template has points at (a calibration scan sees the head from above).
        self.recut_low = max(self.band_low, float(template.points[:, 1].min()))
        # The top's largest horizontal extent [m] (along its principal axes in the x-z plane).
        xz = top[:, [0, 2]] - top[:, [0, 2]].mean(0)
        self.top_extent_m = float(np.ptp(xz @ np.linalg.eigh(np.cov(xz.T))[1], axis=0).max())
        # The top's outer rim: its points in the outer part of its radius about the bollard's axis (y).
        r_top = np.linalg.norm(top[:, [0, 2]], axis=1)
        self.head_radius_m = float(template.meta["head_radius_m"])
        self.top_radius_m = float(r_top.max())
        self.rim_points = top[r_top >= rim_radius_fraction * self.top_radius_m]
        self.top_parts = top_parts(top)  # separate caps on the head top (a double bitt has two)
        self.view_index = _voxel_first(template.points, 0.01)  # one point per 1 cm voxel, for ``view_check``
        self._view_models: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def view_model(self, max_points: int) -> tuple[np.ndarray, np.ndarray]:
        """``(points, normals)`` [m] of at most ``max_points`` of the template, one per 1 cm voxel, evenly
        strided (the model :func:`view_check` predicts the view of), made once per size."""
        if max_points not in self._view_models:
            pick = _subsample(self.view_index, max_points)
            self._view_models[max_points] = (
                np.ascontiguousarray(self.template.points[pick], np.float64),
                np.ascontiguousarray(self.template.normals[pick], np.float64),
            )
        return self._view_models[max_points]


def _voxel_first(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """Indices of one point per occupied voxel of size ``voxel_m`` [m]."""
    keys = np.floor(points / voxel_m).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return np.sort(first)


def destagger_index(height: int, width: int, pixel_shift: tuple[int, ...]) -> np.ndarray:
    """``(height, width)`` raw column index of each destaggered pixel: ``raw[r, (c - shift[r]) % width]``."""
    return (np.arange(width)[None, :] - ring_shifts(pixel_shift, height)[:, None]) % width


def region_of_interest(scan: Scan, config: PerceptionConfig) -> Roi:
    """Valid returns below the lidar (y < 0) near the expected head top, on the destaggered grid.

    The ROI is a ball of radius ``depth_tolerance_m + lateral_radius_m`` about the point
    ``expected_depth_m`` below the lidar; the grid is cropped to the shortest column span holding it.
    """
    roi_cfg = config.roi
    h = scan.height
    xyz32 = scan.flat_xyz32()
    column_major = scan.order == "column-major"
    p0 = np.array([0.0, -roi_cfg.expected_depth_m, 0.0])
    shift = ring_shifts(config.sensor.pixel_shift, h)
    mask_d = roi_mask(
        *xyz32,
        h,
        scan.width,
        column_major,
        shift,
        p0,
        roi_cfg.depth_tolerance_m + roi_cfg.lateral_radius_m,
        roi_cfg.min_range_m,
    )
    # The ROI may wrap around column 0: the shortest circular span holding all kept columns.
    start, span = column_span(mask_d)
    if span == 0:
        return Roi(np.zeros((0, 3)), np.zeros(0, int), np.zeros(0, int), (scan.height, 0))
    points, r, c = roi_gather(mask_d, *xyz32, column_major, shift, start, span)
    return Roi(points=points, rows=r, cols=c, shape=(h, span), col_start=start)


def denoise(roi: Roi, config: PerceptionConfig) -> Roi:
    """Keep points with at least ``min_neighbours`` of their 8 grid neighbours within reach [m]."""
    if len(roi.points) == 0:
        return roi
    count = neighbour_count(roi.points, roi.rows, roi.cols, roi.shape, config.denoise.neighbour_distance_m)
    keep = count >= config.denoise.min_neighbours
    return roi.kept(keep)


@dataclass(frozen=True)
class BeamSpacing:
    """Angles [rad] between neighbouring beams of the scan: between rings and between columns."""

    ring_rad: float
    column_rad: float

    def cell_half_diagonal_m(self, range_m: float) -> float:
        """Half the diagonal of the sampling cell at ``range_m`` [m] (facing the beam): every point of a
        surface there lies within this distance [m] of a return."""
        return 0.5 * range_m * float(np.hypot(self.ring_rad, self.column_rad))


def beam_spacing(roi: Roi, max_pairs: int = 500) -> BeamSpacing:
    """The scan's beam spacing measured on the ROI's grid: the median angle between the directions of
    returns in neighbouring rings (same column) and in neighbouring columns (same ring), over at most
    ``max_pairs`` evenly strided pairs each. 0 when the ROI has no such neighbours."""
    ring_chord, n_ring, column_chord, n_column = beam_medians(roi.points, roi.rows, roi.cols, roi.shape, max_pairs)

    def angle(chord: float, n_pairs: int) -> float:  # the median |u_p - u_q| of the pairs as an angle
        return float(2.0 * np.arcsin(min(1.0, 0.5 * chord))) if n_pairs else 0.0

    return BeamSpacing(angle(ring_chord, n_ring), angle(column_chord, n_column))


def without_thin(
    scan: Scan, roi: Roi, spacing: BeamSpacing, config: PerceptionConfig
) -> tuple[Roi, np.ndarray, np.ndarray]:
    """The ROI without its thin foreground returns (:func:`perception.thin.rope_masks`: rope on the bollard);
    the rope-like returns (N, 3) [m] (lidar frame: the thin ones and those only the slant-tolerant test
    finds) for the occupant step; and which of the returned ROI's returns the free-space gate does not
    count (rope-like, also at the field of view's edge: kept in the search)."""
    thin, rope_like, gate_free = rope_masks(scan, roi, spacing.ring_rad, spacing.column_rad, config)
    if not gate_free.any():
        return roi, np.zeros((0, 3)), np.zeros(len(roi.points), bool)
    keep = ~thin
    return (
        roi.kept(keep),
        roi.points[rope_like],
        gate_free[keep],
    )


def support_plane(points: np.ndarray, config: PerceptionConfig, rng: np.random.Generator) -> Plane | None:
    """RANSAC plane of the surface below the head, its normal within ``max_tilt_deg`` of the lidar's +y."""
    planes = support_planes(points, config, rng, 1)
    return planes[0] if planes else None


def support_planes(points: np.ndarray, config: PerceptionConfig, rng: np.random.Generator, k: int) -> list[Plane]:
    """Up to ``k`` distinct RANSAC planes, most supported first, each normal within ``max_tilt_deg`` of the
    lidar's +y: the best, then the best hypothesis off its inliers' band or tilted from it by more than
    ``distinct_deg``, and so on. Where clutter or a layered, uneven surface (a foam block on a table on a
    floor) makes the largest plane not the one the bollard stands on, a later one is.
    """
    return list(iter_support_planes(points, config, rng, k))


def iter_support_planes(
    points: np.ndarray, config: PerceptionConfig, rng: np.random.Generator, k: int
) -> Iterator[Plane]:
    """:func:`support_planes` one at a time: the hypotheses are drawn and counted at the first ``next``
    (all of ``rng``'s draws), each later plane refitted only when asked for (a bollard found on the first
    plane never pays for the others' refits)."""
    cfg = config.support
    if len(points) < 3:
        return
    # the sample: at most max_points of the returns (their indices; the counting kernel reads them there)
    pick = (
        np.arange(len(points))
        if len(points) <= cfg.max_points
        else rng.choice(len(points), cfg.max_points, replace=False)
    )
    tri = points[pick[rng.integers(0, len(pick), size=(cfg.ransac_iterations, 3))]]
    # each triple's unit normal towards +y (up, the lidar's side), those tilted too far left out
    n, p0, offsets = plane_hypotheses(tri, np.cos(np.radians(cfg.max_tilt_deg)))
    if len(n) == 0:
        return
    counts = ransac_plane_counts(points, pick, n, p0, cfg.ransac_threshold_m)
    alive = np.ones(len(n), bool)
    made = 0
    while made < k and alive.any():
        best = int(np.flatnonzero(alive)[np.argmax(counts[alive])])
        normal, c, count = _refit_plane(points, n[best], float(offsets[best]), cfg.ransac_threshold_m)
        made += 1
        yield Plane(normal=normal, offset=float(normal @ c), inlier_fraction=count / len(points), n_inliers=count)
        # Hypotheses of the same surface: nearly parallel and through this plane's band at its centroid.
        same = (n @ normal >= np.cos(np.radians(cfg.distinct_deg))) & (np.abs(offsets - n @ c) <= cfg.distinct_offset_m)
        alive &= ~same
        alive[best] = False


def _refit_plane(
    points: np.ndarray, normal: np.ndarray, offset: float, threshold_m: float, rounds: int = 4
) -> tuple[np.ndarray, np.ndarray, int]:
    """Least-squares refit of a RANSAC hypothesis on *all* ``points`` [m] within ``threshold_m`` of it,
    repeated until its inlier count stops changing (at most ``rounds`` times).

    Hypotheses drawn by different seeds that land on the same surface (within about 2 deg of it) converge
    to the same plane: the plane, and what is cut above it, no longer depends on which three points were
    drawn. Few rounds on purpose: on a layered, uneven surface more of them let the band creep from layer
    to layer (10 rounds doubled the seed spread on the 15 real scans: 4.3 / 3.7 mm against 2.9 / 1.9).
    Returns ``(normal, centroid, inlier count)``, the normal towards +y.
    """
    normal, c, n = plane_refit(
        np.ascontiguousarray(points, np.float64), np.asarray(normal, np.float64), offset, threshold_m, rounds
    )
    return normal, c, int(n)


def head_candidates(roi: Roi, plane: Plane, prepared: PreparedTemplate, config: PerceptionConfig) -> list[np.ndarray]:
    """Grid-connected clusters of points in the head's height band above the support, largest first."""
    tol = config.segment.height_tolerance_m
    h = plane.height(roi.points)
    index, part, sizes = band_labels(
        h, roi.rows, roi.cols, roi.shape, prepared.band_low - tol, prepared.band_high + tol
    )  # compiled: the band's returns, their 8-connected parts (scipy.ndimage.label's numbering) and sizes
    if len(index) == 0:
        return []
    order = np.argsort(sizes[1:])[::-1] + 1
    depth = prepared.band_high - prepared.band_low
    out = []
    for k in order:
        if sizes[k] < config.segment.min_points:
            break
        # Trim to the template's height span below the cluster's own top (its 95th percentile): the
        # support found by RANSAC may lie below what the bollard really stands on (a block, a raised kerb).
        kept = part_below_top(h, index, part, int(k), depth)
        if len(kept) >= config.segment.min_points:
            out.append(roi.points[kept])
    if prepared.reference.top_parts > 1:
        out = merged_candidates(out, plane, prepared.reference.head_radius_m, config) + out
    return out


def top_parts(top_points: np.ndarray, gap_m: float = 0.04, min_share: float = 0.05) -> int:
    """How many separate parts a template's head top has: connected components of its top points
    (linked within ``gap_m`` [m]) holding at least ``min_share`` of them. A tee, a kidney or the tb50 has
    one; a double bitt's two caps, 0.2 m apart, are two."""
    if len(top_points) < 2:
        return 1
    n = len(top_points)
    sizes = linked_component_sizes(top_points, gap_m)  # compiled: no scipy import on the one-shot path
    return max(1, int((sizes >= min_share * n).sum()))


def merged_candidates(
    clusters: list[np.ndarray], plane: Plane, head_radius_m: float, config: PerceptionConfig
) -> list[np.ndarray]:
    """For a head made of separate parts (a double bitt's caps): each cluster, largest first, joined by
    every other cluster whose union with it still fits the head's footprint (horizontal diameter, in the
    support plane, at most ``2 * head_radius_m`` plus ``segment.height_tolerance_m``). One candidate per
    distinct union of two or more clusters."""
    reach = 2.0 * head_radius_m + config.segment.height_tolerance_m
    n = plane.normal

    def flat(p: np.ndarray) -> np.ndarray:
        q = _subsample(p, 200)
        return q - np.outer(q @ n, n)

    flats = [flat(c) for c in clusters]
    out: list[np.ndarray] = []
    seen: set[tuple[int, ...]] = set()
    for i in range(len(clusters)):
        members = [i]
        for j in range(len(clusters)):
            if j == i:
                continue
            union = np.vstack([flats[k] for k in [*members, j]])
            if _diameter(union) <= reach:
                members.append(j)
        key = tuple(sorted(members))
        if len(members) > 1 and key not in seen:
            seen.add(key)
            out.append(np.vstack([clusters[k] for k in key]))
    return out


def _diameter(points: np.ndarray) -> float:
    """Largest distance between two of ``points`` [m]."""
    d = points[:, None, :] - points[None, :, :]
    return float(np.sqrt(np.einsum("ijk,ijk->ij", d, d).max()))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two 3-vectors (np.cross costs tens of microseconds in its generality)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def register(points: np.ndarray, plane: Plane, prepared: PreparedTemplate, config: PerceptionConfig) -> IcpResult:
    """Best ICP of candidate ``points`` (lidar frame) onto the template; ``T`` is ``T_bollard_lidar``.

    Coarse: a thinned template and source, from ``yaw_hypotheses`` yaws about the support's normal, the
    template's top centroid on the candidate's upper points. Fine: every distinct coarse result (the
    rounded-triangle head has basins 120 deg apart that the coarse stage scores almost alike) on the full
    template, the best of them then at the tighter correspondence distance. Deterministic: the sources are
    evenly strided subsets of the candidate, not random ones.
    """
    cfg = config.icp
    src = _subsample(points, cfg.max_source_points)
    src_coarse = _subsample(points, cfg.coarse_source_points)
    up = plane.normal
    top = points[plane.height(points) >= float(prepared.template.meta["top_plane_m"]) - 0.02]
    c_scan = mean_rows(top if len(top) >= 3 else points)
    ref_axis = _cross(up, np.array([0.0, 0.0, 1.0]))
    if np.linalg.norm(ref_axis) < 1e-6:
        ref_axis = _cross(up, np.array([1.0, 0.0, 0.0]))
    ref_axis /= np.linalg.norm(ref_axis)
    side = _cross(up, ref_axis)
    c_tpl = prepared.top_centroid_points  # the template's top centroid, made once
    starts_T = yaw_starts(up / np.linalg.norm(up), ref_axis, side, c_tpl, c_scan, cfg.yaw_hypotheses)
    coarse = prepared.coarse.align_many(
        src_coarse, starts_T, cfg.max_correspondence_m, cfg.coarse_iterations, cfg.convergence_m
    )
    # Refine every distinct coarse result (starts that converged apart) that scored within the margin.
    score = _fit_score(coarse.fitness, coarse.rmse_m)
    order = _best_first(score)
    close = order[score[order] >= score[order[0]] - cfg.refine_margin]
    starts = close[_distinct_poses(coarse.T[close])[: cfg.refine_hypotheses]]
    src_mid = _subsample(points, cfg.refine_source_points)
    shape = prepared.reference.matcher
    refined = shape.align_many(
        src_mid, coarse.T[starts], cfg.max_correspondence_m, cfg.refine_iterations, cfg.convergence_m
    )
    order = _best_first(_fit_score(refined.fitness, refined.rmse_m))
    if cfg.final_hypotheses == 0:  # the re-cut's registration is the fine stage
        return refined.result(int(order[0]))
    final = [
        shape.align(src, refined.T[k], cfg.fine_correspondence_m, cfg.fine_iterations, cfg.convergence_m)
        for k in order[_distinct_poses(refined.T[order])[: cfg.final_hypotheses]]
    ]
    return max(final, key=_score)


def _best_first(score: np.ndarray) -> np.ndarray:
    """Indices of ``score`` from the highest down, equal scores in their order (a stable sort)."""
    return np.argsort(-score, kind="stable")


def _distinct_poses(T: np.ndarray, move_m: float = 0.01, turn: float = 0.05) -> np.ndarray:
    """Indices of the poses ``T`` (K, 4, 4), best first, that differ from every earlier kept one (see
    :func:`_distinct`)."""
    if len(T) == 0:
        return np.zeros(0, np.int64)
    return distinct_poses(T, move_m, turn)


def _distinct(results: list[IcpResult], move_m: float = 0.01, turn: float = 0.05) -> list[int]:
    """Indices of the results (best first) whose poses differ from every earlier kept one: more than
    ``move_m`` [m] apart or a rotation entry more than ``turn`` (about 3 deg) apart (one ICP basin each)."""
    return _distinct_poses(np.array([r.T for r in results]), move_m, turn).tolist()


def recut(
    roi_points: np.ndarray, T_bollard_lidar: np.ndarray, prepared: PreparedTemplate, config: PerceptionConfig
) -> np.ndarray:
    """The candidate cut again once its pose is known: ROI points inside the head's cylinder about the
    registered axis (radius plus ``recut_margin_m``) and within the template's height band [m] (the heights
    the template has points at).

    A support plane tilted by clutter or uneven ground lets surface points join the first cut, or cuts
    off part of the head; the registered pose does neither.
    """
    tol = config.segment.height_tolerance_m
    radius = prepared.head_radius_m + config.icp.recut_margin_m
    return roi_points[cylinder_mask(roi_points, T_bollard_lidar, radius, prepared.recut_low, prepared.band_high + tol)]


def registered_support(T_bollard_lidar: np.ndarray) -> Plane:
    """The support a registered bollard stands on: the plane through its base (bollard-frame y = 0),
    normal to its registered axis, in the lidar frame."""
    T_l_b = rigid.inverse(T_bollard_lidar)
    normal = T_l_b[:3, 1].copy()
    return Plane(normal=normal, offset=float(normal @ T_l_b[:3, 3]), inlier_fraction=0.0)


def register_recut(
    points: np.ndarray, roi_points: np.ndarray, plane: Plane, prepared: PreparedTemplate, config: PerceptionConfig
) -> tuple[IcpResult, np.ndarray, np.ndarray]:
    """:func:`register`, then ``recut_rounds`` of re-cut (:func:`recut`) and re-registration from the pose;
    MFCM then refines on the calibration surface for ``calibration_iterations``.

    Returns the final fit, the points it was made on (the re-cut candidate) and the CAD template's
    registration ``T_bollard_lidar`` (4x4; the final fit's for 3DFM, the one before the refinement for MFCM).
    """
    cfg = config.icp
    shape = prepared.reference.matcher
    res = register(points, plane, prepared, config)
    for _ in range(cfg.recut_rounds):
        cut = recut(roi_points, res.T, prepared, config)
        if len(cut) < config.segment.min_points:
            break
        src = _subsample(cut, cfg.max_source_points)
        again = shape.align(src, res.T, cfg.fine_correspondence_m, cfg.fine_iterations, cfg.convergence_m)
        points, moved = cut, len(_distinct([again, res])) == 2
        res = again
        if not moved:
            break
    T_cad_lidar = res.T  # the CAD template's registration (T_bollard_lidar on the CAD)
    if prepared.reference is not prepared:  # MFCM: the calibration surface refines the CAD's pose
        src = _subsample(points, cfg.max_source_points)
        res = prepared.matcher.align(
            src, res.T, cfg.fine_correspondence_m, cfg.calibration_iterations, cfg.convergence_m
        )
    return res, points, T_cad_lidar


def _subsample(points: np.ndarray, n: int) -> np.ndarray:
    """At most ``n`` of ``points``, evenly strided through their (grid) order: deterministic."""
    if len(points) <= n:
        return points
    if n <= 1:
        return points[:n]
    if points.ndim == 2 and points.shape[1] == 3 and points.dtype == np.float64:
        return strided_rows(points, n)  # compiled: the picks and the gather in one pass
    # np.linspace(0, len - 1, n).astype(int64), by its own arithmetic (index times step, the end exact)
    # without its generality's overhead: the same indices.
    pick = (np.arange(n, dtype=np.float64) * ((len(points) - 1) / (n - 1))).astype(np.int64)
    pick[-1] = len(points) - 1
    return points[pick]


@overload
def _fit_score(fitness: float, rmse_m: float) -> float: ...
@overload
def _fit_score(fitness: np.ndarray, rmse_m: np.ndarray) -> np.ndarray: ...
def _fit_score(fitness: float | np.ndarray, rmse_m: float | np.ndarray) -> float | np.ndarray:
    """One number to rank fits: the inlier fraction, less 10 per metre of RMSE (1 % per mm); of one fit,
    or of a batch's (arrays)."""
    return fitness - 10.0 * rmse_m


def _score(res: IcpResult) -> float:
    return _fit_score(res.fitness, res.rmse_m)


Exclude = Callable[[np.ndarray], np.ndarray]  # (N, 3) lidar-frame returns [m] -> (N,) bool: leave out


def detect(
    scan: Scan,
    prepared: PreparedTemplate,
    config: PerceptionConfig,
    method: str = "3dfm",
    exclude: Exclude | None = None,
) -> Detection:
    """Find the bollard's head top in one organised scan; never a centroid on something else."""
    return locate(scan, prepared, config, method, exclude)[0]


def locate(
    scan: Scan,
    prepared: PreparedTemplate,
    config: PerceptionConfig,
    method: str = "3dfm",
    exclude: Exclude | None = None,
) -> tuple[Detection, np.ndarray]:
    """:func:`detect`, plus the matched head's inlier points (lidar frame [m]) for building templates.

    ``exclude``: returns to leave out of the search besides the thin ones (where the rope a first
    detection's occupant step found lies, :func:`perception.occupants.eye_space`)."""
    t0 = time.perf_counter()
    rng = generator(config.bollard.seed)
    roi = denoise(region_of_interest(scan, config), config)
    t1 = time.perf_counter()
    timing = {"preprocess": 1e3 * (t1 - t0)}
    none = np.zeros((0, 3))

    def fail(reason: str) -> tuple[Detection, np.ndarray]:
        timing["detect"] = 1e3 * (time.perf_counter() - t1)
        return Detection(found=False, method=method, reason=reason, timing_ms=timing), none

    if len(roi.points) < config.segment.min_points:
        return fail(
            f"only {len(roi.points)} returns lie near the expected head top "
            f"({config.roi.expected_depth_m:.2f} m below the lidar), too few to look for a bollard"
        )
    sup = config.support
    planes = (  # lazily: a later plane is refitted only if the bollard is not found on the ones before
        p
        for p in iter_support_planes(roi.points, config, rng, sup.max_planes)
        if p.n_inliers >= sup.min_inlier_points and p.inlier_fraction >= sup.min_inlier_fraction
    )
    first = next(planes, None)
    if first is None:
        return fail("no surface for a bollard to stand on was found below the lidar")
    spacing = beam_spacing(roi)
    roi, thin_lidar, gate_free = without_thin(scan, roi, spacing, config)  # rope on the bollard is not it
    roi_cut = roi  # the candidates are cut with the left-out returns in: leaving them out can split the head
    if exclude is not None:
        out = exclude(roi.points)
        keep, gate_free = ~out, gate_free[~out]
        roi = roi.kept(keep)
    best: tuple[Detection, np.ndarray] | None = None
    tried: list[np.ndarray] = []  # registered head-top points of the candidates tried (one per bollard pose)
    for plane in itertools.chain([first], planes):
        for pts in _without(head_candidates(roi_cut, plane, prepared, config), exclude, config)[
            : config.segment.max_candidates
        ]:
            res, pts, T_cad_lidar = register_recut(pts, roi.points, plane, prepared, config)
            if config.icp.reseat:  # again, about the support the registered bollard stands on
                res, pts, T_cad_lidar = register_recut(pts, roi.points, registered_support(res.T), prepared, config)
            T_lidar_bollard = rigid.inverse(res.T)
            p_top = T_lidar_bollard[:3, :3] @ prepared.template.centroid + T_lidar_bollard[:3, 3]
            if any(np.linalg.norm(p_top - q) < 0.01 for q in tried):
                continue  # the same candidate, reached from another plane
            tried.append(p_top)
            det, inliers = _evaluate(
                pts, roi.points, res, prepared, config, method, spacing, gate_free, T_cad_lidar=T_cad_lidar
            )
            if (
                best is None
                or (det.found and not best[0].found)
                or (det.found == best[0].found and _quality(det) > _quality(best[0]))
            ):
                best = (det, inliers)
            if det.found:
                break
        if best is not None and best[0].found:
            break
    if best is None:
        return fail("nothing stands at the bollard head's height above the supporting surface")
    timing["detect"] = 1e3 * (time.perf_counter() - t1)
    return dataclasses.replace(best[0], timing_ms=timing, thin_lidar=thin_lidar), best[1]


def _without(candidates: list[np.ndarray], exclude: Exclude | None, config: PerceptionConfig) -> list[np.ndarray]:
    """The candidates (lidar frame [m]) without the returns ``exclude`` leaves out, those still holding
    ``segment.min_points``, in their order. Cut first and left out after: a ring left out about a rope's
    loop across the head would otherwise split it in two, and its smaller part can register off the head."""
    if exclude is None:
        return candidates
    kept = (c[~exclude(c)] for c in candidates)
    return [c for c in kept if len(c) >= config.segment.min_points]


def _quality(det: Detection) -> float:
    return _fit_score(det.fitness, det.rmse_m)


def _free_space_violations(
    roi_points: np.ndarray,
    not_counted: np.ndarray,
    T_bollard_lidar: np.ndarray,
    prepared: PreparedTemplate,
    config: PerceptionConfig,
) -> tuple[int, int]:
    """Returns in the space a bollard leaves free: above its top, and in a ring around its head; of
    ``roi_points`` (lidar frame [m]) those not flagged ``not_counted``."""
    acc = config.accept
    meta = prepared.template.meta
    head_r = float(meta["head_radius_m"])
    return free_space_counts(
        roi_points,
        not_counted,
        T_bollard_lidar,
        (float(prepared.template.centroid[0]), float(prepared.template.centroid[2])),
        head_r,
        prepared.band_high + acc.clear_above_m,
        float(meta["head_underside_m"]),
        prepared.band_high,
        (head_r + acc.clear_ring_m[0], head_r + acc.clear_ring_m[1]),
    )


@dataclass(frozen=True)
class ShapeCheck:
    """How well a candidate matches the CAD model's shape (see :func:`shape_check`)."""

    fitness: float  # fraction of the candidate's points within the inlier distance of the model's surface
    relief: float  # RMS distance of its top points to their plane / their RMS residual to the model
    rim_coverage: float  # fraction of the model top's outer rim with a candidate top point nearby
    T_bollard_lidar: np.ndarray | None = None  # the pose refined on the CAD template


def shape_check(
    points: np.ndarray,
    T_bollard_lidar: np.ndarray,
    reference: PreparedTemplate,
    config: PerceptionConfig,
    rim_reach_m: float | None = None,
) -> ShapeCheck:
    """Is the candidate shaped like the bollard model? Judged against the CAD template.

    The pose is first refined on the CAD template (a few ICP steps: MFCM's pose comes from another
    template). ``fitness``: the fraction of the candidate's points within the inlier distance of the
    model's surface. ``relief``: the RMS distance of its top points to their best plane over their RMS
    residual to the model: about 1 or more when the model explains the top's shape (its dome, its
    flange) at least as well as a plane, well below 1 for a flat top where the model has relief (a box
    the head's size). A model with a flat top makes ``relief`` about 1 for any flat top: no harm done.
    ``rim_coverage``: the top's outline and size: the share of the model top's outer rim (beyond
    ``rim_radius_fraction`` of its radius) with a candidate point on the model's top within
    ``rim_reach_m`` (default ``coverage_radius_m``; :func:`rim_reach_m` grows it with the beam spacing at
    the candidate's range). A ball or a dome smaller than the head fits the middle of the top and the
    head's sides, but nothing of it lies on the rim.
    """
    acc, icp = config.accept, config.icp
    src = points[:: max(1, len(points) // icp.max_source_points)]
    T = reference.matcher.align(
        src, T_bollard_lidar, icp.fine_correspondence_m, icp.shape_iterations, icp.convergence_m
    ).T
    d, r, idx = reference.matcher.residuals(points, T, acc.inlier_distance_m)
    inl = np.isfinite(d)
    top = inl & reference.template.top_mask[idx]
    if top.sum() < 4:
        return ShapeCheck(share(inl), 0.0, 0.0, T)
    q = points[top]
    # the RMS distance to their best plane: the smallest singular value of the centred points
    plane_rms = float(np.sqrt(max(float(scatter_eigen(q - mean_rows(q))[0][0]), 0.0) / len(q)))
    model_rms = float(np.sqrt(mean_rows(r[top] ** 2)))
    q_b = q @ T[:3, :3].T + T[:3, 3]
    reach = acc.coverage_radius_m if rim_reach_m is None else rim_reach_m
    seen = any_within(reference.rim_points, q_b, reach)  # a rim point is seen with a top point nearer than reach
    return ShapeCheck(share(inl), plane_rms / max(model_rms, 1e-9), share(seen), T)


def _evaluate(
    points: np.ndarray,
    roi_points: np.ndarray,
    res: IcpResult,
    prepared: PreparedTemplate,
    config: PerceptionConfig,
    method: str,
    spacing: BeamSpacing | None = None,
    gate_free: np.ndarray | None = None,
    *,
    T_cad_lidar: np.ndarray,
) -> tuple[Detection, np.ndarray]:
    """Accept or refuse one registered candidate. ``gate_free`` (over ``roi_points``): the returns the
    free-space gate does not count (default none; :func:`locate` leaves out the rope-like ones).
    ``T_cad_lidar``: the candidate's registration on the CAD template, where the shape check starts
    (``res.T`` for 3DFM; MFCM's pose before the calibration surface refined it)."""
    acc = config.accept
    T_b_l = res.T
    T_l_b = rigid.inverse(T_b_l)
    p_b = points @ T_b_l[:3, :3].T + T_b_l[:3, 3]
    d, r, idx = prepared.matcher.residuals(points, T_b_l, acc.inlier_distance_m)
    inl = np.isfinite(d)
    fitness = share(inl)
    rmse = float(np.sqrt(mean_rows(r[inl] ** 2))) if inl.any() else float("inf")
    on_top = inl & prepared.template.top_mask[idx]
    # Coverage: fraction of the template's top points with a scan point nearby.
    if on_top.any():
        coverage = share(any_within(prepared.top_points, p_b[on_top], acc.coverage_radius_m))
    else:
        coverage = 0.0
    centroid_l = T_l_b[:3, :3] @ prepared.template.centroid + T_l_b[:3, 3]
    normal_l = T_l_b[:3, :3] @ prepared.template.normal
    top_pts_l = points[on_top]
    paper_err = (
        float(np.linalg.norm(prepared.top_centroid_points - mean_rows(p_b[on_top]))) if on_top.any() else float("nan")
    )
    n_top = int(on_top.sum())
    # 1-sigma of the reported point: the statistical spread of the fit and the registration's bias.
    sigma = float(np.hypot(rmse / np.sqrt(n_top), acc.systematic_sigma_m)) if n_top else float("nan")
    not_counted = np.zeros(len(roi_points), bool) if gate_free is None else gate_free
    n_above, n_ring = _free_space_violations(roi_points, not_counted, T_b_l, prepared, config)
    reach = rim_reach_m(centroid_l, normal_l, spacing, config)
    shape = shape_check(points, T_cad_lidar, prepared.reference, config, reach)
    T_shape = T_b_l if shape.T_bollard_lidar is None else shape.T_bollard_lidar
    view = view_check(roi_points, T_shape, prepared.reference, spacing, config)
    shape_fitness, relief = shape.fitness, shape.relief
    reasons = []
    if shape.rim_coverage < acc.min_rim_coverage:
        reasons.append(
            f"its top is smaller than the bollard's: {shape.rim_coverage:.0%} of the head top's rim is seen "
            f"(need {acc.min_rim_coverage:.0%})"
        )
    if view.see_through > acc.max_see_through:
        reasons.append(
            f"the scan sees past {view.see_through:.0%} of the bollard model's surface facing the lidar, "
            f"{view.n_expected} beams (allowed {acc.max_see_through:.0%}): the model is bigger than it, or shaped otherwise"
        )
    if shape_fitness < acc.min_shape_fitness:
        reasons.append(
            f"only {shape_fitness:.0%} of the candidate's points fit the bollard model's shape "
            f"(need {acc.min_shape_fitness:.0%})"
        )
    if relief < acc.min_relief_ratio:
        reasons.append(
            f"its top is flatter than the bollard's (a plane fits it {1 / max(relief, 1e-9):.2f}x "
            f"as well as the model; need at most {1 / acc.min_relief_ratio:.2f}x)"
        )
    if max(n_above, n_ring) > acc.max_clear_violations * len(points):
        reasons.append(f"{n_above} returns above and {n_ring} around the head where a bollard leaves free space")
    if fitness < acc.min_fitness:
        reasons.append(f"only {fitness:.0%} of the candidate's points fit the template (need {acc.min_fitness:.0%})")
    if rmse > acc.max_rmse_m:
        reasons.append(f"fit RMSE {1e3 * rmse:.1f} mm exceeds {1e3 * acc.max_rmse_m:.1f} mm")
    if coverage < acc.min_top_coverage:
        reasons.append(
            f"the candidate covers {coverage:.0%} of the head's top surface (need {acc.min_top_coverage:.0%})"
        )
    if n_top < acc.min_top_points:
        reasons.append(f"only {n_top} points on the head's top (need {acc.min_top_points})")
    found = not reasons
    det = Detection(
        found=found,
        method=method,
        reason=None if found else "no bollard: " + "; ".join(reasons),
        p_lidar=centroid_l,
        normal_lidar=normal_l,
        T_lidar_template=T_l_b,
        T_lidar_model=rigid.inverse(T_shape),
        points_lidar=top_pts_l,
        n_points=n_top,
        fitness=fitness,
        rmse_m=rmse,
        top_coverage=coverage,
        paper_error_m=paper_err,
        sigma_m=sigma,
    )
    return det, points[inl]


def rim_reach_m(
    p_lidar: np.ndarray, normal_lidar: np.ndarray, spacing: BeamSpacing | None, config: PerceptionConfig
) -> float:
    """How near [m] a return must be to a rim point for the rim gate to count it seen: the larger of
    ``accept.coverage_radius_m`` and the half-diagonal of the beams' sampling cell at the candidate's range
    (ring and column spacing x range), stretched by the top's incidence (1 / cos of the angle between the
    beam and the top's normal, at most 2x): farther away the beams sample the top more coarsely, and a
    fixed radius would call a rim unseen that the beams could not have hit closer."""
    base = config.accept.coverage_radius_m
    if spacing is None:
        return base
    range_m = float(np.linalg.norm(p_lidar))
    cos_inc = abs(float(normal_lidar @ p_lidar)) / max(range_m * float(np.linalg.norm(normal_lidar)), 1e-12)
    return max(base, spacing.cell_half_diagonal_m(range_m) / max(cos_inc, 0.5))


@dataclass(frozen=True)
class ViewCheck:
    """The model's surface that the view predicts visible, against the scan's beams (see :func:`view_check`)."""

    n_expected: int  # model points facing the lidar with a return along (about) their beam
    confirmed: float  # fraction of those whose beam's return lies on them
    see_through: float  # fraction whose beam's return lies beyond them: the scan sees past the model


def view_check(
    roi_points: np.ndarray,
    T_bollard_lidar: np.ndarray,
    reference: PreparedTemplate,
    spacing: BeamSpacing | None,
    config: PerceptionConfig,
    min_facing_cos: float = 0.3,
    max_model_points: int = 4000,
) -> ViewCheck:
    """Does the scan confirm the whole model surface the view predicts visible?

    Every CAD template point facing the lidar (its normal within acos(``min_facing_cos``) of the beam; one
    per 1 cm voxel, at most ``max_model_points``) is paired with the return whose beam is nearest its
    own direction, within half the sampling cell's diagonal (the beam spacing; 2 mrad if unknown). The
    return *confirms* the point when its range is within the allowance of the point's, is an *occluder* (not counted) when nearer, and shows the scan
    *sees past* the model when farther and below the model head's underside (the beam went through
    the head). The allowance is ``accept.inlier_distance_m`` (the range noise)
    plus how far the surface recedes over the angular offset (range x offset x tan(incidence)).
    A candidate smaller than the model, or shaped otherwise (a kidney's bean inside a tee's stadium),
    leaves the model's surface beyond its own outline seen past: beams hit the ground behind it.
    The real bollard leaves only the silhouette's half-cell band.
    """
    points_b, normals_b = reference.view_model(max_model_points)
    tol = (
        0.002
        if spacing is None or spacing.ring_rad <= 0.0
        else 0.5 * float(np.hypot(spacing.ring_rad, spacing.column_rad))
    )
    acc = config.accept
    underside_m = float(reference.template.meta["head_underside_m"]) - acc.inlier_distance_m
    counted, n_on, n_beyond = view_counts(
        points_b, normals_b, T_bollard_lidar, roi_points, tol, min_facing_cos, acc.inlier_distance_m, underside_m
    )
    if counted == 0:
        return ViewCheck(0, 0.0, 0.0)
    return ViewCheck(counted, n_on / counted, n_beyond / counted)
