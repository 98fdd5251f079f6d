"""The main job's contract: ``python -m mooring.plan SCENE.pcd`` (JSON output, CSV, exit codes, messages)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mooring.plan import main
from perception.io import read_pcd, write_pcd
from perception.scan import Scan

ROOT = Path(__file__).resolve().parents[1]
SCAN = ROOT / "data" / "scans" / "point_cloud_54.pcd"
CONFIG = ROOT / "config" / "mooring.toml"


def run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def planned(tmp_path_factory: pytest.TempPathFactory) -> tuple[int, dict, Path]:
    out = tmp_path_factory.mktemp("plan")
    code = main([str(SCAN), "--json", str(out / "out.json"), "--csv", str(out / "traj.csv"), "-q"])
    return code, json.loads((out / "out.json").read_text()), out


def test_plan_writes_the_output_contract(planned: tuple[int, dict, Path]) -> None:
    code, doc, _ = planned
    assert code == 0
    assert set(doc) >= {"scene", "method", "bollard", "plan", "timing_ms"}
    assert doc["method"] == "mfcm" and doc["scene"].endswith("point_cloud_54.pcd")
    b = doc["bollard"]
    assert b["found"] is True and b["reason"] is None
    assert len(b["p_lidar"]) == 3 and len(b["p_base"]) == 3
    assert isinstance(b["n_points"], int) and b["n_points"] > 0 and 0.0 < b["fitness"] <= 1.0
    # The head top is about 1.15 m below the lidar in this (level) scan.
    assert -1.25 < b["p_lidar"][1] < -1.05
    p = doc["plan"]
    assert p["ok"] is True and p["reason"] is None
    q, t = np.array(p["q"]), np.array(p["t"])
    assert q.shape == (len(t), len(p["joint_names"])) == (len(t), 6)
    assert np.allclose(np.diff(t), p["dt_s"]) and p["dt_s"] == pytest.approx(0.004)
    assert p["duration_s"] == pytest.approx(t[-1])
    assert set(doc["timing_ms"]) >= {"read", "perceive", "plan"}


def test_p_base_is_the_lidar_point_mapped_by_the_arm_kinematics(planned: tuple[int, dict, Path]) -> None:
    import robots
    from robots.kinematics import T_base_lidar

    _, doc, _ = planned
    robot = robots.load(doc["robot"])
    T = T_base_lidar(robot, np.array(doc["q_scan"]))
    expected = T[:3, :3] @ np.array(doc["bollard"]["p_lidar"]) + T[:3, 3]
    assert np.allclose(doc["bollard"]["p_base"], expected, atol=1e-9)


def test_csv_holds_the_sampled_trajectory(planned: tuple[int, dict, Path]) -> None:
    _, doc, out = planned
    table = np.genfromtxt(out / "traj.csv", delimiter=",", names=True)
    assert len(table) == len(doc["plan"]["t"])
    assert np.allclose(table["q_joint_1_rad"], np.array(doc["plan"]["q"])[:, 0], atol=1e-8)


def _write(path: Path, text: str | bytes) -> Path:
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    return path


@pytest.mark.parametrize(
    "name, content, words",
    [
        ("empty.pcd", b"", "empty"),
        ("passwd.pcd", "root:x:0:0:root:/root:/bin/bash\n", "not a PCD"),
        (
            "typo.pcd",
            "VERSION 0.7\nFEILDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1\nHEIGHT 1\n"
            "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 1\nDATA ascii\n1 2 3\n",
            "FEILDS",
        ),
        (
            "count.pcd",
            "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\n"
            "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA ascii\n1 2 3\n4 5 6\n",
            "POINTS",
        ),
        (
            "short.pcd",
            "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\n"
            "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA ascii\n1 2 3\n",
            "2",
        ),
        (
            "nan.pcd",
            "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\n"
            "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA ascii\n1 2 3\nnan 5 6\n",
            "NaN",
        ),
    ],
)
def test_bad_scans_exit_2_with_one_sentence(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str, content: str | bytes, words: str
) -> None:
    code, out, err = run(capsys, _write(tmp_path / name, content))
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and words.lower() in lines[0].lower()
    assert "Traceback" not in err


def test_truncated_binary_scan_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = SCAN.read_bytes()
    code, _, err = run(capsys, _write(tmp_path / "cut.pcd", data[: len(data) // 2]))
    assert code == 2 and "error:" in err


def test_missing_scan_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(capsys, "no/such/scan.pcd")
    assert code == 2 and "does not exist" in err


@pytest.mark.parametrize(
    "joints, words", [("1,2,3", "6"), ("0,0,0,0,0,x", "numbers"), ("0,0,0,0,9,0", "outside its limits")]
)
def test_bad_joints_exit_2(capsys: pytest.CaptureFixture[str], joints: str, words: str) -> None:
    code, _, err = run(capsys, SCAN, "--joints", joints)
    assert code == 2 and words in err


def _without_bollard(scan: Scan, p_lidar: np.ndarray, radius_m: float) -> Scan:
    pts = scan.points.copy()
    xyz = np.stack([pts["x"], pts["y"], pts["z"]], axis=1).astype(float)
    lateral = xyz - p_lidar
    lateral[:, 1] = 0.0  # distance from the head's vertical axis (lidar +y is about up in this scan)
    cut = (np.linalg.norm(lateral, axis=1) < radius_m) & (xyz[:, 1] > p_lidar[1] - 0.35)
    for f in ("x", "y", "z"):
        pts[f][cut] = 0.0
    return Scan(points=pts, width=scan.width, height=scan.height, order=scan.order, source="cut")


def test_scan_without_bollard_exits_3_with_reason(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], planned: tuple[int, dict, Path]
) -> None:
    _, doc, _ = planned
    cut = _without_bollard(read_pcd(SCAN), np.array(doc["bollard"]["p_lidar"]), 0.35)
    path = write_pcd(tmp_path / "no_bollard.pcd", cut)
    code, _, err = run(capsys, path, "--json", tmp_path / "o.json", "-q")
    assert code == 3 and "no bollard" in err
    res = json.loads((tmp_path / "o.json").read_text())
    assert res["bollard"]["found"] is False and res["bollard"]["reason"]
    assert res["bollard"]["p_lidar"] is None and res["plan"]["ok"] is False


def test_too_small_an_eye_exits_4(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = CONFIG.read_text().replace("eye_diameter_m = 0.62", "eye_diameter_m = 0.30", 1)
    config = _write(tmp_path / "mooring.toml", text)
    code, _, err = run(capsys, SCAN, "--config", config, "--json", tmp_path / "o.json", "-q")
    assert code == 4 and "margin" in err
    res = json.loads((tmp_path / "o.json").read_text())
    assert res["bollard"]["found"] is True and res["plan"]["ok"] is False
    assert res["plan"]["error"] == "InsufficientMargin" and res["plan"]["q"] == []


def test_bad_config_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = _write(tmp_path / "bad.toml", "[app]\nrobto = 'abb'\n")
    code, _, err = run(capsys, SCAN, "--config", config)
    assert code == 2 and "robto" in err


def test_entry_point_prints_positions_and_duration() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "mooring.plan", str(SCAN)], capture_output=True, text=True, cwd=ROOT, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    assert "p_lidar" in proc.stdout and "p_base" in proc.stdout and "plan     OK" in proc.stdout


def test_html_preview_is_one_self_contained_page(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, SCAN, "--html", tmp_path / "p.html")
    assert code == 0 and "preview  written to" in out
    page = (tmp_path / "p.html").read_text()
    assert "<html" in page.lower() and len(page) > 100_000  # the viewer's JavaScript is inlined
    assert 'src="http' not in page and "src='http" not in page  # nothing to fetch: it opens offline
