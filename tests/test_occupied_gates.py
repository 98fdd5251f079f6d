"""The occupied bollard's harder views: the cases where an eye made the detector lose the bollard or
read the eye's top high, on the bundled real scans (the evaluation's own scenes,
``perception.occupied``), and the pieces that fixed them.

- ``perception.thin.rope_masks``: a rope slanting across the grid (a staircase: each ring's run ends
  where the next ring's begins one pixel aside) and a rope cut by the field of view's edge are
  rope-like for the free-space gate, the strict thin set is unchanged;
- ``perception.occupants.eye_space``: where an eye lies under the head, never the head or the model;
- the pipeline detects again without that space when rope is found (a 40 mm eye tilted 3DFM's pose);
- the eye's returns far out of their sector's radius (a line's start) do not tilt its plane;
- occupants are measured in the CAD-refined pose (``Detection.T_lidar_model``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from perception import detect, occupied, rope
from perception.config import PerceptionConfig
from perception.io import read_pcd
from perception.occupants import N_SECTORS, _near_sector_radius, eye_space
from perception.pipeline import BollardPerception
from perception.scan import Scan
from perception.thin import rope_masks

REPO = Path(__file__).resolve().parents[1]
CALIBRATION = REPO / "data" / "templates" / "calibration_99.npz"
METHODS = ("mfcm", "3dfm")


@pytest.fixture(scope="module")
def bp() -> BollardPerception:
    return BollardPerception.from_config(PerceptionConfig(), calibration=CALIBRATION)


def _scene(bp: BollardPerception, name: str, index: int, kind: str) -> tuple[Scan, Scan, rope.EyeTruth]:
    """``perception.occupied``'s scene ``kind`` of the bundled scan ``name`` with its eye azimuth of the
    ``index``-th scan (37 deg x index): the free scan, the scene and the eye's truth."""
    scan = read_pcd(REPO / "data" / "scans" / f"{name}.pcd")
    ref = bp.detect(scan, "3dfm")
    assert ref.found and ref.T_lidar_template is not None
    k = next(s for s in occupied.scene_kinds(bp.model, 37.0 * index) if s.name == kind)
    assert k.eye is not None
    return scan, occupied.make_scene(scan, k, bp.model, ref.T_lidar_template), rope.eye_truth(k.eye, k.line, bp.model)


def _masks(bp: BollardPerception, scan: Scan) -> tuple[detect.Roi, np.ndarray, np.ndarray, np.ndarray]:
    config = bp.config
    roi = detect.denoise(detect.region_of_interest(scan, config), config)
    spacing = detect.beam_spacing(roi)
    return (roi, *rope_masks(scan, roi, spacing.ring_rad, spacing.column_rad, config))


def test_rope_like_is_a_superset_of_thin_and_the_gate_set_of_rope_like(bp) -> None:
    scan, scene, _ = _scene(bp, "point_cloud_0", 7, "neck-24")
    for s in (scan, scene):
        _, thin, rope_like, gate_free = _masks(bp, s)
        assert not (thin & ~rope_like).any() and not (rope_like & ~gate_free).any()
    _, thin, rope_like, gate_free = _masks(bp, scene)
    assert rope_like.sum() > thin.sum()  # the staircase's run ends


def test_the_field_of_view_edge_only_frees_the_gate(bp) -> None:
    """Rope-like returns at the edge rings are for the gate only: clutter there passes the open test too."""
    scan, _, _ = _scene(bp, "point_cloud_0", 7, "neck-24")
    roi, _, rope_like, gate_free = _masks(bp, scan)
    extra = gate_free & ~rope_like
    if extra.any():
        k_ring = 10  # far more than the thin test's reach in rings at these ranges
        assert ((roi.rows[extra] < k_ring) | (roi.rows[extra] >= scan.height - k_ring)).all()


def test_the_thin_test_on_the_columns_it_reads_is_the_whole_crops(bp) -> None:
    """The thin test reads the crop's columns within its reach of the ROI's returns only (the crop is cut
    for the ROI before the denoise, often twice as wide): its three sets are those of the whole crop."""
    from perception import thin
    from perception._kernels import row_norms
    from perception.quantiles import median

    config, occ = bp.config, bp.config.occupants
    scan, scene, _ = _scene(bp, "point_cloud_0", 7, "neck-24")
    narrower = []
    for s in (scan, scene, read_pcd(REPO / "data" / "scans" / "point_cloud_65.pcd")):  # 65: the crop's edges
        roi, *got = _masks(bp, s)
        spacing = detect.beam_spacing(roi)
        rng = thin.crop_ranges(s, roi, config.sensor.pixel_shift)  # every column of the crop
        r_pts = row_norms(roi.points)
        rng[roi.rows, roi.cols] = r_pts
        reach_m, r_med = occ.thin_width_factor * occ.max_tube_diameter_m, median(r_pts)
        k_ring = max(1, int(np.ceil(reach_m / (r_med * spacing.ring_rad))))
        k_col = max(1, int(np.ceil(reach_m / (r_med * spacing.column_rad))))
        tests = thin._thin_returns(
            rng, roi.rows, roi.cols, k_ring, k_col, occ.thin_step_m, 0.7 * occ.thin_step_m, 2, 2, 1
        )
        long = thin._long_parts_each(
            tests, roi.rows, roi.cols, *roi.shape, roi.points, occ.min_thin_points, occ.min_thin_extent_m
        )
        whole = (long[:, 0], long[:, 0] | long[:, 1], long[:, 0] | long[:, 1] | long[:, 2])
        narrower.append(np.ptp(roi.cols) + 2 * k_col < roi.shape[1] - 1)  # fewer columns read than the crop has
        assert got[2].sum() > got[0].sum() > 20
        for g, w in zip(got, whole):
            np.testing.assert_array_equal(g, w)
    assert narrower == [True, True, False]


@pytest.mark.parametrize("method", METHODS)
def test_a_slanted_eye_on_the_neck_in_the_36_deg_view_no_longer_hides_the_bollard(bp, method) -> None:
    """Scan 0 (tilted 36 deg), the eye towards 259 deg: before, 29-39 of its returns in the free ring
    around the head refused the bollard in 9 of 10 runs (the staircase's run ends were not thin)."""
    scan, scene, truth = _scene(bp, "point_cloud_0", 7, "neck-24")
    free = bp.detect(scan, method)
    det = bp.detect(scene, method)
    assert det.found, det.reason
    assert np.linalg.norm(det.p_lidar - free.p_lidar) < 0.02
    assert det.occupied is True
    assert det.occupants.eyes and abs(det.occupants.highest_eye_m - truth.high_m) < 0.03


def test_eye_space_is_under_the_head_off_the_model(bp) -> None:
    m, om, config = bp.model, bp.occupant_model, bp.config
    mask = eye_space(np.eye(4), om, config)
    surface, _ = m.sample(0.01, np.random.default_rng(0))
    r = np.hypot(surface[:, 0], surface[:, 2])
    neck = surface[(surface[:, 1] > 0.08) & (surface[:, 1] < m.head_underside_m - 0.02) & (r > 0.03)]
    out = neck * np.array([1.0, 0.0, 1.0]) / np.hypot(neck[:, 0], neck[:, 2])[:, None]  # away from the axis
    off = neck + 0.06 * out
    groove = off[~om.near_surface(off, 2 * config.occupants.model_distance_m)]  # clear of the model: where rope lies
    assert len(groove) > 20
    assert mask(groove).all()  # rope in the groove under the head: left out
    assert not mask(neck).any()  # the post's own surface: kept
    head = surface[surface[:, 1] > m.head_underside_m + 0.01]
    assert not mask(head).any()  # the head: kept
    beside = np.array([[m.head_radius_m + 0.05, m.height_m - 0.01, 0.0], [0.25, 0.01, 0.0], [0.0, 0.1, 0.6]])
    assert not mask(beside).any()  # the free ring beside the head, the quay, beyond eye_reach_m
    # in the lidar frame of a posed bollard, the same
    T_lidar_bollard = np.eye(4)
    T_lidar_bollard[:3, 3] = [0.1, -1.2, 0.3]
    assert eye_space(T_lidar_bollard, om, config)(groove + T_lidar_bollard[:3, 3]).all()


def test_a_40mm_eye_no_longer_tilts_the_registration(bp) -> None:
    """Scan 65, a 40 mm eye on the neck: one detection (3DFM) is pulled by the rope's returns under
    the head that are not thin; detected again without them it is within a few mm of the free scan's."""
    scan, scene, truth = _scene(bp, "point_cloud_65", 4, "neck-40")
    free = bp.detect(scan, "3dfm")
    once = detect.detect(scene, bp.cad, bp.config, "3dfm")
    det = bp.detect(scene, "3dfm")
    assert once.found and det.found
    e_once = float(np.linalg.norm(once.p_lidar - free.p_lidar))
    e_det = float(np.linalg.norm(det.p_lidar - free.p_lidar))
    assert "again" in det.timing_ms and e_det < 0.006 and e_det < e_once, (e_once, e_det)
    assert det.occupants.eyes and abs(det.occupants.highest_eye_m - truth.high_m) < 0.03


def test_a_free_scan_is_detected_once(bp) -> None:
    scan = read_pcd(REPO / "data" / "scans" / "point_cloud_54.pcd")
    for method in METHODS:
        det = bp.detect(scan, method)
        assert det.found and det.occupied is False and "again" not in det.timing_ms
        once = detect.detect(scan, bp.calibration if method == "mfcm" else bp.cad, bp.config, method)
        np.testing.assert_array_equal(det.p_lidar, once.p_lidar)


def test_occupants_are_measured_in_the_cad_refined_pose(bp) -> None:
    """MFCM's pose comes from the calibration template (the head's top): its axis strays a few degrees on
    scan 0; the occupants' frame is the pose refined on the CAD model, nearer 3DFM's axis."""
    _, scene, _ = _scene(bp, "point_cloud_0", 7, "foot-32")
    d3 = bp.detect(scene, "3dfm")
    dm = bp.detect(scene, "mfcm")
    assert dm.found and dm.T_lidar_model is not None and dm.occupants is not None
    np.testing.assert_array_equal(dm.occupants.T_lidar_bollard, dm.T_lidar_model)

    def tilt(T: np.ndarray) -> float:
        return float(np.degrees(np.arccos(min(1.0, float(T[:3, 1] @ d3.T_lidar_model[:3, 1])))))

    assert tilt(dm.T_lidar_model) < tilt(dm.T_lidar_template)


def test_returns_far_out_of_their_sector_radius_are_not_the_eye() -> None:
    sectors = np.array([0, 0, 0, 0, 1, 1, 1])
    radius = np.array([0.30, 0.31, 0.29, 0.55, 0.30, 0.32, 0.31])  # the 4th: a line's start, 0.25 m out
    keep = np.ones(7, bool)
    assert _near_sector_radius(sectors, radius, keep, 0.12).tolist() == [True] * 3 + [False] + [True] * 3
    # a sector with none kept is not judged
    keep[4:] = False
    assert _near_sector_radius(sectors, radius, keep, 0.12)[4:].all()
    assert N_SECTORS == 16


def test_returns_beside_the_head_above_its_underside_are_not_rope(bp) -> None:
    """An eye held under the head cannot lie beside it above its underside (within a tube's width of its
    side); the real head's silhouette can (scan 25: such returns tilted an eye's plane by 7 deg)."""
    from perception.occupants import rope_returns

    m, config = bp.model, bp.config
    r = m.head_radius_m + 0.035  # clear of the model's surface everywhere by more than model_distance_m
    beside = np.array([[r, m.head_underside_m + 0.04, 0.0], [0.0, m.head_underside_m + 0.05, -r]])
    below = np.array([[r, m.head_underside_m - 0.03, 0.0], [0.0, m.head_underside_m - 0.03, -r]])
    far_out = np.array([[0.45, m.head_underside_m + 0.04, 0.0]])  # a tilted eye's far side: rope
    assert not bp.occupant_model.near_surface(np.vstack([beside, below]), config.occupants.model_distance_m).any()
    kept = rope_returns(np.vstack([beside, below, far_out]), np.eye(4), bp.occupant_model, config)
    np.testing.assert_array_equal(kept, np.vstack([below, far_out]))


def test_the_loop_radius_may_change_twice_as_much_across_a_bridged_sector() -> None:
    """Scan 80's 32 mm eye at the foot: 0.41 m from the axis, an empty sector, then 0.23 m; the limit is per
    sector step (0.12 m), so 0.24 m across the bridged one (it was refused at 0.12 m before)."""
    from perception.occupants import smooth_arc

    medians = [0.27, 0.36, 0.41, 0.41, None, 0.23, 0.14]
    sectors = np.array([k for k, m in enumerate(medians) if m is not None])
    radius = np.array([m for m in medians if m is not None])
    assert smooth_arc(sectors, radius, 0.12) == 7
    radius_far = radius.copy()
    radius_far[4] = 0.10  # 0.31 m across the bridged sector: not one loop
    assert smooth_arc(sectors, radius_far, 0.12) == 4
