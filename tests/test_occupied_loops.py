"""An eye as a loop: the circle through its returns, what it is used for, and the eye kept between detections.

- ``perception.occupants.eye_loop`` / ``occupant_space``: the loop fitted on the eye's returns is left out
  when the bollard is detected again (the rope pulled against the neck is not all thin, and the pose it
  pulled does not see it under the head);
- ``perception.occupants.find_loop``: an eye whose bite is pulled against the post runs round its own
  centre, not the bollard's axis (a 16 mm eye at the foot);
- ``find_occupants(previous=...)``: an eye found by an earlier detection of the scan is kept;
- ``measure_eye``: a patch of clutter beside the eye's arc does not tilt its plane;
- ``perception.occupied.summarise``: a missed eye is counted visible or not by its returns.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from perception import detect, occupied, rope
from perception.config import PerceptionConfig
from perception.io import read_pcd
from perception.occupants import (
    eye_loop,
    find_eye,
    find_lines,
    find_loop,
    find_occupants,
    measure_eye,
    occupant_space,
    rope_returns,
)
from perception.pipeline import BollardPerception
from perception.types import Occupants

REPO = Path(__file__).resolve().parents[1]
CALIBRATION = REPO / "data" / "templates" / "calibration_99.npz"


@pytest.fixture(scope="module")
def bp() -> BollardPerception:
    return BollardPerception.from_config(PerceptionConfig(), calibration=CALIBRATION)


def _arc(centre: np.ndarray, radius_m: float, a0_deg: float, a1_deg: float, n: int, height_m: float) -> np.ndarray:
    """``n`` points [m] (bollard frame) on a level circle about ``centre`` (x, z) from ``a0`` to ``a1``."""
    a = np.radians(np.linspace(a0_deg, a1_deg, n))
    return np.column_stack([centre[0] + radius_m * np.cos(a), np.full(n, height_m), centre[1] + radius_m * np.sin(a)])


def test_the_loop_through_an_eyes_arc_is_left_out_not_the_head(bp) -> None:
    config, om, m = bp.config, bp.occupant_model, bp.model
    assert om is not None
    centre = np.array([0.09, 0.0])  # the loop's centre 9 cm off the axis: its bite against the post
    seen = _arc(centre, 0.22, -60.0, 90.0, 60, 0.15)  # a third of the loop seen
    eye = measure_eye(seen, 0.4, config)
    loop = eye_loop(eye, config)
    assert loop is not None
    c, r = loop
    assert abs(r - 0.22) < 1e-6 and np.allclose(c[[0, 2]], centre, atol=1e-6)
    T = np.eye(4)
    T[:3, 3] = [0.2, -1.1, 0.4]  # the bollard posed in the lidar frame
    space = occupant_space(Occupants(occupied=True, eyes=(eye,), T_lidar_bollard=T), om, config)
    hidden = _arc(centre, 0.22 + 0.015, 150.0, 200.0, 10, 0.16)  # the unseen side, off the circle by 1.5 cm
    head_top = np.array([[0.0, m.height_m, 0.0], [0.1, m.height_m - 0.01, 0.05]])
    assert space(hidden + T[:3, 3]).all()
    assert not space(head_top + T[:3, 3]).any()
    # an arc that does not go round the axis is no loop to extrapolate
    aside = measure_eye(_arc(np.array([0.6, 0.0]), 0.2, -40.0, 40.0, 30, 0.15), 0.3, config)
    assert eye_loop(aside, config) is None


def test_a_patch_of_clutter_beside_the_arc_does_not_tilt_the_eye(bp) -> None:
    """Scans 25 and 99: 6-9 returns near the quay in a sector next to a neck eye's arc tilted its plane
    14-19 deg (its top read 3-4 cm high)."""
    config = bp.config
    eye = _arc(np.array([0.05, 0.0]), 0.22, -20.0, 100.0, 70, 0.17)
    clutter = _arc(np.array([0.05, 0.0]), 0.25, -75.0, -60.0, 9, 0.042)
    seen = measure_eye(np.vstack([eye, clutter]), 0.5, config)
    assert seen.tilt_deg < 1.0 and abs(seen.high_m - 0.17) < 0.005 and seen.n_points == 70


def test_a_16mm_eye_at_the_foot_is_found_round_its_own_centre(bp) -> None:
    """Bundled scan 35, ``perception.occupied``'s foot-16 scene: the eye's returns run round 4 sectors of
    the bollard's axis at most (the head hides its bite), too few for the axis test; round the loop's
    own centre they run round more than a third of it."""
    scan = read_pcd(REPO / "data" / "scans" / "point_cloud_35.pcd")
    ref = bp.detect(scan, "3dfm")
    kind = next(k for k in occupied.scene_kinds(bp.model, 37.0 * 2) if k.name == "foot-16")
    assert kind.eye is not None and ref.T_lidar_template is not None
    scene = occupied.make_scene(scan, kind, bp.model, ref.T_lidar_template)
    truth = rope.eye_truth(kind.eye, kind.line, bp.model)
    config, om = bp.config, bp.occupant_model
    assert om is not None
    for method in ("mfcm", "3dfm"):
        first = detect.detect(scene, bp.calibration if method == "mfcm" else bp.cad, config, method)
        assert first.T_lidar_model is not None
        p_b = rope_returns(first.thin_lidar, np.linalg.inv(first.T_lidar_model), om, config)
        _, left = find_lines(p_b, config)
        assert find_eye(p_b[left], config) is None  # the axis test alone misses it
        assert find_loop(p_b[left], config, bp.model.post_radius_m) is not None
        det = bp.detect(scene, method)
        assert det.found and det.occupied and det.occupants is not None
        assert abs(det.occupants.highest_eye_m - truth.high_m) < 0.03
    # the loop test on clutter: the free scan is not occupied
    for method in ("mfcm", "3dfm"):
        assert bp.detect(scan, method).occupied is False


def test_the_loop_test_refuses_a_short_or_sparse_arc(bp) -> None:
    config = bp.config
    post = bp.model.post_radius_m
    full = _arc(np.array([0.1, 0.0]), 0.22, -100.0, 100.0, 60, 0.06)  # 200 deg about its centre
    assert find_loop(full, config, post) is not None
    short = _arc(np.array([0.1, 0.0]), 0.22, -40.0, 40.0, 60, 0.06)  # 80 deg: less than min_eye_sectors
    assert find_loop(short, config, post) is None
    sparse = full[:: len(full) // 30][:30]  # 30 returns: fewer than min_loop_points
    assert find_loop(sparse, config, post) is None
    strict = dataclasses.replace(config, occupants=dataclasses.replace(config.occupants, min_loop_points=100))
    assert find_loop(full, strict, post) is None


def test_an_eye_found_before_is_kept_and_measured_in_the_final_pose(bp) -> None:
    """The again-detection's pose may turn the axis test at its margin: the eye stays, its heights in the
    final frame."""
    scan = read_pcd(REPO / "data" / "scans" / "point_cloud_54.pcd")
    det = detect.detect(scan, bp.cad, bp.config, "3dfm")
    assert det.found and det.T_lidar_model is not None and bp.occupant_model is not None
    T_final = det.T_lidar_model
    T_before = T_final.copy()
    T_before[:3, 3] -= 0.01 * T_final[:3, 1]  # the earlier frame 1 cm lower along the axis
    eye = measure_eye(_arc(np.array([0.08, 0.0]), 0.22, -90.0, 90.0, 60, 0.15), 0.5, bp.config)
    previous = Occupants(occupied=True, eyes=(eye,), T_lidar_bollard=T_before)
    kept = find_occupants(det, bp.occupant_model, bp.config, previous)
    assert kept.occupied and len(kept.eyes) == 1
    assert abs(kept.eyes[0].high_m - (eye.high_m - 0.01)) < 1e-6
    assert find_occupants(det, bp.occupant_model, bp.config).occupied is False  # nothing without it


def test_the_summary_counts_a_missed_eye_visible_or_not() -> None:
    def row(occupied_right: bool, returns: int) -> dict:
        return {"scan": "s", "scene": "foot-16", "method": "3dfm", "found": True, "expected_found": True,
                "expected_occupied": True, "occupied": occupied_right, "occupied_right": occupied_right,
                "eyes": int(occupied_right), "lines": 0, "eye_returns": returns}  # fmt: skip

    rows = [row(True, 150), row(False, 2), row(False, 0), row(False, 108)]
    s = occupied.summarise(rows, ["3dfm"], min_eye_returns=20)["3dfm"]
    assert s["occupied_right"] == 1 and s["missed_not_visible"] == 2 and s["missed_visible"] == 1
    p = s["scenes"]["foot-16"]
    assert p["missed_not_visible_returns"] == [0, 2] and p["missed_visible_returns"] == [108]
    assert "2 eye not visible, 1 visible" in occupied.report({"3dfm": s}, "cmd")


def test_visible_returns_counts_the_pixels_each_mesh_replaces(bp) -> None:
    """The evaluation's ``eye_returns``: the beams that hit a mesh first, nearer than their own return."""
    from perception import implant

    scan = read_pcd(REPO / "data" / "scans" / "point_cloud_54.pcd")
    ref = bp.detect(scan, "3dfm")
    assert ref.T_lidar_template is not None
    eye = rope.RopeEye(height_m=rope.plate_top_m(bp.model) + 0.008, tube_diameter_m=0.016, azimuth_deg=40.0)
    meshes = implant.rope_meshes(eye, rope.RopeLine(rise_deg=0.0), bp.model, ref.T_lidar_template)
    counts = implant.visible_returns(scan, meshes)
    edited = implant.implant(scan, meshes, np.random.default_rng(0), 0.0)
    changed = edited.valid & (~scan.valid | (np.abs(edited.xyz - scan.xyz).max(axis=-1) > 1e-6))
    assert len(counts) == 2 and counts[0] > 0 and int(counts.sum()) == int(changed.sum())
    assert implant.visible_returns(scan, []).shape == (0,)


def test_of_two_eyes_the_one_seen_round_more_is_taken(bp) -> None:
    """Scan 25 ``neck-24`` (MFCM): the axis test's arc, 5 sectors made 8 by clutter near the quay, tilted
    its plane 19 deg; the round-loop test saw the loop round 13 of its sectors, its top 0.1 cm off."""
    from perception.occupants import _most_seen

    config = bp.config
    tilted = measure_eye(_arc(np.array([0.05, 0.0]), 0.22, -20.0, 100.0, 40, 0.17), 0.5, config)
    round_ = measure_eye(_arc(np.array([0.05, 0.0]), 0.22, -150.0, 150.0, 80, 0.17), 0.81, config)
    assert _most_seen(tilted, round_) is round_ and _most_seen(round_, tilted) is round_
    assert _most_seen(None, tilted) is tilted and _most_seen(None, None) is None


def test_a_line_needs_its_least_count_of_returns_leading_away() -> None:
    # a straight rope rising away from the bollard: found with min_line_points returns, not with one fewer
    config = PerceptionConfig()
    occ = config.occupants
    n = occ.min_line_points
    t = np.linspace(occ.eye_reach_m + 0.05, occ.eye_reach_m + 0.05 + max(0.6, 2 * occ.min_line_length_m), n)
    rope_b = np.column_stack([t, 0.1 + 0.3 * t, np.zeros(n)])  # along +x, rising ~17 deg
    lines, left = find_lines(rope_b, config)
    assert len(lines) == 1 and not left.any()
    lines, left = find_lines(rope_b[:-1], config)
    assert lines == [] and left.all()
