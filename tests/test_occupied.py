"""The occupied bollard: another ship's eye already on it.

Rope eyes and lines are put into the bundled real scans along their beams (``perception.implant``) about
the bollard as 3DFM registers it in the free scan; the detector must still find the bollard where it is,
say it is occupied and where the eye's top is, and must not call the free scans occupied. The command
lines refuse bad rope settings (exit 2); the plan's JSON carries ``bollard.occupied`` and
``bollard.occupants``; the preview draws them.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from configkit import ConfigError
from mooring.plan import main as plan_main
from mooring.preview import PreviewScene, build_scene, paths
from mooring.scene import main as scene_main
from perception import implant, rope
from perception.config import OccupantConfig, PerceptionConfig
from perception.implant import main as implant_main
from perception.io import read_pcd
from perception.pipeline import BollardPerception
from perception.scan import Scan
from tests.test_preview_fixtures import recording_visualizer

REPO = Path(__file__).resolve().parents[1]
CALIBRATION = REPO / "data" / "templates" / "calibration_99.npz"
SCANS = ("point_cloud_0", "point_cloud_54", "point_cloud_99")  # tilted 36 deg, level, the calibration view
METHODS = ("mfcm", "3dfm")


@pytest.fixture(scope="module")
def bp() -> BollardPerception:
    return BollardPerception.from_config(PerceptionConfig(), calibration=CALIBRATION)


@pytest.fixture(scope="module")
def free(bp: BollardPerception) -> dict[str, tuple[Scan, np.ndarray]]:
    """Each scan and its bollard's pose ``T_lidar_bollard`` (3DFM, seed 0)."""
    out = {}
    for name in SCANS:
        scan = read_pcd(REPO / "data" / "scans" / f"{name}.pcd")
        det = bp.detect(scan, "3dfm")
        assert det.found and det.T_lidar_template is not None, det.reason
        out[name] = (scan, det.T_lidar_template)
    return out


def _neck_eye(bp: BollardPerception, tube_m: float = 0.024, azimuth_deg: float = 30.0) -> rope.RopeEye:
    """An eye pulled up against the neck: its tube's top 1 cm under the head's underside."""
    top = bp.model.head_underside_m - 0.01
    return rope.RopeEye(height_m=top - 0.5 * tube_m, tube_diameter_m=tube_m, azimuth_deg=azimuth_deg, tilt_deg=3.0)


def _occupied(scan: Scan, T: np.ndarray, eye: rope.RopeEye, line: rope.RopeLine | None, bp) -> Scan:
    return implant.implant(scan, implant.rope_meshes(eye, line, bp.model, T), np.random.default_rng(5))


def test_the_eye_goes_round_the_post_touching_it(bp) -> None:
    eye = _neck_eye(bp)
    c = rope.eye_centreline(eye, bp.model)
    r = np.hypot(c[:, 0], c[:, 2])
    assert r.min() == pytest.approx(
        rope.surface_radius_m(bp.model, eye.height_m, -rope.direction(30.0)) + 0.012, abs=2e-3
    )
    az = np.degrees(np.arctan2(c[:, 2], c[:, 0]))
    assert np.ptp(az) > 300  # it encircles the axis
    truth = rope.eye_truth(eye, rope.RopeLine(rise_deg=25.0), bp.model)
    assert truth.high_m > truth.low_m and truth.line_rise_deg == 25.0


def test_an_eye_taut_against_the_neck_no_longer_hides_the_bollard(bp, free) -> None:
    """Before: 'returns ... around the head where a bollard leaves free space' (refused), or 3DFM pulled
    2-3 cm by the rope in the head's candidate. Now found where it is and occupied in every view; the eye
    itself is seen in most (the head hides the part under it, the field of view cuts the rest), its top
    near the truth where seen (the 3 cm target is measured over seeds and scans by perception.occupied)."""
    seen, errors = 0, []
    for name, (scan, T) in free.items():
        eye = _neck_eye(bp)
        truth = rope.eye_truth(eye, rope.RopeLine(rise_deg=25.0), bp.model)
        scene = _occupied(scan, T, eye, rope.RopeLine(rise_deg=25.0), bp)
        for method in METHODS:
            ref = bp.detect(scan, method)
            det = bp.detect(scene, method)
            assert det.found, f"{name} {method}: {det.reason}"
            assert np.linalg.norm(det.p_lidar - ref.p_lidar) < 0.02, name
            assert det.occupied is True, f"{name} {method}"
            if det.occupants.eyes:
                seen += 1
                errors.append(abs(det.occupants.highest_eye_m - truth.high_m))
    assert seen >= 4, f"the eye seen in {seen} of 6 views"
    assert max(errors) < 0.05, errors  # the 3 cm target: measured by perception.occupied (docs/occupied.md)


def test_an_eye_at_the_foot_with_a_slack_line_is_seen(bp, free) -> None:
    """Resting on the base plate, raised over the quay beyond it: occupied in most views (the rate over
    every scan and seed is perception.occupied's), a seen line slack and along the eye's azimuth."""
    plate = rope.plate_top_m(bp.model)
    occupied = 0
    for name, (scan, T) in free.items():
        eye = rope.RopeEye(height_m=plate + 0.016, tube_diameter_m=0.032, azimuth_deg=120.0)
        scene = _occupied(scan, T, eye, rope.RopeLine(rise_deg=0.0), bp)
        det = bp.detect(scene, "3dfm")
        assert det.found, f"{name}: {det.reason}"
        occupied += bool(det.occupied)
        for line in det.occupants.lines:  # a slack line lies flat, leading away along the eye's azimuth
            assert abs(line.rise_deg) < 8.0
            assert line.direction_b @ rope.direction(120.0) > 0.9
    assert occupied >= 2, f"occupied in {occupied} of 3 views"


def test_free_bundled_scans_are_not_occupied(bp) -> None:
    for path in sorted((REPO / "data" / "scans").glob("point_cloud_*.pcd")):
        scan = read_pcd(path)
        for method in METHODS:
            det = bp.detect(scan, method)
            assert det.found and det.occupied is False, f"{path.name} {method}: {det.occupants}"


def test_a_look_alike_is_still_refused_and_nothing_is_occupied(bp, free) -> None:
    scan, T = free["point_cloud_54"]
    cut, _ = implant.remove_cylinder(scan, T[:3, 3], T[:3, 1], 0.35)
    ball = implant.implant(cut, [implant.ball(T[:3, 3], T[:3, 1], 0.24)], np.random.default_rng(1))
    for s in (cut, ball):
        for method in METHODS:
            det = bp.detect(s, method)
            assert not det.found and det.reason and det.occupied is None


def test_occupant_settings_are_validated() -> None:
    with pytest.raises(ConfigError, match="sensor's resolution"):
        OccupantConfig(min_tube_diameter_m=0.005)
    with pytest.raises(ConfigError, match="max_tube_diameter_m"):
        OccupantConfig(min_tube_diameter_m=0.03, max_tube_diameter_m=0.02)
    with pytest.raises(ConfigError):
        PerceptionConfig.from_dict({"occupants": {"min_tube_diameter_m": -0.01}})
    with pytest.raises(ConfigError):
        rope.RopeEye(tube_diameter_m=-0.02)


def _err_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ")
    return err[0]


@pytest.mark.parametrize(
    ("spec", "words"),
    [
        ("tube=0.004", "resolution"),
        ("tube=-0.02", "tube_diameter_m"),
        ("inner=0", "inner_diameter_m"),
        ("foo=1", "foo"),
    ],
)
def test_implant_refuses_bad_rope_settings(tmp_path, capsys, spec: str, words: str) -> None:
    scan = REPO / "data" / "scans" / "point_cloud_54.pcd"
    out = tmp_path / "o.pcd"
    assert implant_main([str(scan), "--eye", spec, "--out", str(out)]) == 2
    assert words in _err_line(capsys) and not out.exists()


def test_scene_refuses_a_tube_below_the_resolution(tmp_path, capsys) -> None:
    assert scene_main(["--robot", "ur10", "--eye", "tube=0.003", "--out", str(tmp_path / "s")]) == 2
    assert "resolution" in _err_line(capsys)


def test_plan_reports_occupants_in_json_and_refuses_a_negative_clearance(tmp_path, capsys) -> None:
    scan = REPO / "data" / "scans" / "point_cloud_54.pcd"
    occupied = tmp_path / "occupied_54.pcd"
    eye = "height=0.15,tube=0.024,azimuth=30,tilt=3"
    assert implant_main([str(scan), "--eye", eye, "--line", "rise=25", "--out", str(occupied)]) == 0
    truth = json.loads(occupied.with_suffix(".json").read_text())
    assert truth["occupants"][0]["high_m"] > 0.15
    joints = next(
        line for line in (REPO / "data/scans/joints.csv").read_text().splitlines() if "point_cloud_54" in line
    )
    q = joints.split(",", 2)[2]
    code = plan_main([str(occupied), "--joints", q, "--json", str(tmp_path / "o.json"), "-q"])
    doc = json.loads((tmp_path / "o.json").read_text())
    b = doc["bollard"]
    assert b["found"] is True and b["occupied"] is True and b["occupants"]["eyes"]
    e = b["occupants"]["eyes"][0]
    assert abs(e["high_m"] - truth["occupants"][0]["high_m"]) < 0.05 and e["low_m"] < e["high_m"]
    assert code == 0 and doc["plan"]["ok"] is True
    free_doc = tmp_path / "free.json"
    assert plan_main([str(scan), "--joints", q, "--json", str(free_doc), "-q"]) == 0
    fb = json.loads(free_doc.read_text())["bollard"]
    assert fb["occupied"] is False and fb["occupants"] == {"eyes": [], "lines": []}
    capsys.readouterr()
    site = (REPO / "config" / "mooring.toml").read_text().replace("eye_clearance_m = 0.025", "eye_clearance_m = -0.1")
    (tmp_path / "bad.toml").write_text(site)
    assert plan_main([str(scan), "--config", str(tmp_path / "bad.toml")]) == 2
    assert "eye_clearance_m" in _err_line(capsys)


def test_preview_draws_the_occupants(bp, free) -> None:
    scan, T = free["point_cloud_54"]
    scene = _occupied(scan, T, _neck_eye(bp), rope.RopeLine(rise_deg=25.0), bp)
    det = bp.detect(scene, "3dfm")
    assert det.occupied
    vis, rec = recording_visualizer()
    summary = build_scene(vis, PreviewScene(scan=scene, detection=det))
    drawn = [n for n in summary.nodes if n.startswith(paths.OCCUPANTS)]
    assert len(drawn) == len(det.occupants.eyes) + len(det.occupants.lines) and drawn
    cloud = rec.last("set_object", f"/meshcat/{paths.OCCUPANTS}/eye_0")["object"]
    pos = np.frombuffer(cloud["geometries"][0]["data"]["attributes"]["position"]["array"].data, np.float32)
    shown = pos.reshape(-1, 3)
    T_l_b = det.occupants.T_lidar_bollard
    expect = det.occupants.eyes[0].points_b @ T_l_b[:3, :3].T + T_l_b[:3, 3]
    np.testing.assert_allclose(shown, expect, atol=1e-5)
