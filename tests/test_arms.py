"""Any arm end to end: ``mooring.scene`` simulates a scan from the arm's pose in its cell, ``mooring.plan
--robot`` plans it; the joints file is keyed by robot; ``mooring.scan_joints`` maps scans to joint angles."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import robots
from mooring import plan, scan_joints, scene
from mooring.joints_csv import JointsFileError, read_joints_csv, write_joints_csv
from perception.io import read_pcd

REPO = Path(__file__).resolve().parents[1]
ARMS = ("ur5", "ur10", "panda")
TOL_P_BASE_M = 0.015  # MFCM on simulated (CAD-shaped) scans: see tests/test_end_to_end.py


def urdf_limits(robot: robots.Robot) -> dict[str, tuple[float, float]]:
    """Position limits [rad] straight from the arm's URDF file, by joint name (not from the loader)."""
    model = pin.buildModelFromUrdf(str(robot.urdf_path))
    return {
        name: (float(model.lowerPositionLimit[model.joints[j].idx_q]), float(model.upperPositionLimit[model.joints[j].idx_q]))
        for j, name in enumerate(model.names)
        if j > 0
    }  # fmt: skip


@pytest.fixture(scope="module")
def scenes(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One simulated scene per arm, the bollard 5 cm off its nominal place and turned 20 degrees."""
    out = {}
    for name in ARMS:
        folder = tmp_path_factory.mktemp(name)
        assert scene.main(["--robot", name, "--out", str(folder), "--offset", "0.04,-0.03", "--yaw", "20"]) == 0
        out[name] = folder
    return out


@pytest.mark.parametrize("name", ARMS)
def test_scene_then_plan_makes_a_plan_inside_the_urdf_limits(
    name: str, scenes: dict[str, Path], tmp_path: Path
) -> None:
    folder = scenes[name]
    out = tmp_path / "plan.json"
    code = plan.main([str(folder / scene.SCAN_FILE), "--robot", name, "--json", str(out), "-q"])
    doc = json.loads(out.read_text())
    assert code == 0, doc["plan"]["reason"]
    robot = robots.load(name)
    truth = json.loads((folder / scene.TRUTH_FILE).read_text())
    assert doc["robot"] == name == truth["robot"]
    assert doc["plan"]["joint_names"] == list(robot.joint_names)
    q = np.array(doc["plan"]["q"])
    assert q.ndim == 2 and q.shape[1] == robot.nq and len(q) > 100
    limits = urdf_limits(robot)
    lo = np.array([limits[j][0] for j in robot.joint_names])
    hi = np.array([limits[j][1] for j in robot.joint_names])
    assert np.all(q >= lo) and np.all(q <= hi)
    np.testing.assert_allclose(doc["q_scan"], truth["q"], atol=1e-8)  # the scene's joints.csv row was used
    np.testing.assert_allclose(q[0], truth["q"], atol=1e-6)
    assert np.linalg.norm(np.array(doc["bollard"]["p_base"]) - truth["p_base_top_centroid"]) < TOL_P_BASE_M


def test_scene_has_the_bundled_scans_layout(scenes: dict[str, Path]) -> None:
    simulated = read_pcd(scenes["ur10"] / scene.SCAN_FILE)
    real = read_pcd(REPO / "data" / "scans" / "point_cloud_99.pcd")
    assert simulated.points.dtype == real.points.dtype
    assert (simulated.width, simulated.height, simulated.order) == (real.width, real.height, real.order)
    assert 5_000 < int(simulated.valid.sum()) < simulated.width * simulated.height
    with (scenes["ur10"] / "joints.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["robot"], r["scene"]) for r in rows] == [("ur10", scene.SCAN_FILE)]


def test_joints_of_another_arm_are_refused(scenes: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    code = plan.main([str(scenes["ur5"] / scene.SCAN_FILE), "--robot", "ur10", "-q"])
    err = capsys.readouterr().err
    assert code == 2
    assert "for ur5, not for ur10" in err and len(err.strip().splitlines()) == 1


def test_assumed_observation_pose_gives_one_notice(
    scenes: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    shutil.copy(scenes["ur5"] / scene.SCAN_FILE, tmp_path / "scan.pcd")  # no joints.csv beside it
    code = plan.main([str(tmp_path / "scan.pcd"), "--robot", "ur5", "-q"])
    notices = [line for line in capsys.readouterr().err.splitlines() if line.startswith("notice:")]
    assert code == 0
    assert len(notices) == 1 and "observation pose" in notices[0] and "ur5" in notices[0]


def test_joints_file_without_robot_column_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "joints.csv"
    path.write_text("scene,q1,q2,q3,q4,q5,q6\nscan.pcd,0,0,0,0,0,0\n")
    with pytest.raises(JointsFileError, match="no 'robot'"):
        read_joints_csv(path, Path("scan.pcd"), "ur10", 6)


def test_joints_file_round_trip_and_its_refusals(tmp_path: Path) -> None:
    path = write_joints_csv(tmp_path / "joints.csv", "panda", [("a.pcd", np.arange(7) * 0.1)])
    np.testing.assert_allclose(read_joints_csv(path, Path("a.pcd"), "panda", 7), np.arange(7) * 0.1)
    with pytest.raises(JointsFileError, match="more than the 6 joints"):
        read_joints_csv(path, Path("a.pcd"), "panda", 6)
    with pytest.raises(JointsFileError, match="no joint angles for b.pcd"):
        read_joints_csv(path, Path("b.pcd"), "panda", 7)


def test_unknown_robot_is_a_clean_refusal(capsys: pytest.CaptureFixture[str]) -> None:
    assert scene.main(["--robot", "kuka", "--out", "/nonexistent/never-written"]) == 2
    err = capsys.readouterr().err
    assert "unknown robot 'kuka'" in err and "Traceback" not in err


def test_scan_joints_reproduces_the_bundled_joints(tmp_path: Path) -> None:
    out = tmp_path / "joints.csv"
    args = [str(REPO / "data" / "scans"), str(REPO / "data" / "scan_to_calibration.csv"), "--out", str(out)]
    assert scan_joints.main([*args, "--robot", "abb_irb4600"]) == 0
    with out.open() as a, (REPO / "data" / "scans" / "joints.csv").open() as b:
        assert list(csv.DictReader(a)) == list(csv.DictReader(b))


def test_scan_joints_skips_and_lists_unreachable_scans(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The UR10 (1.3 m reach) cannot reach the ABB's tilted views of the dataset: those are listed, the
    others written."""
    out = tmp_path / "joints.csv"
    args = [str(REPO / "data" / "scans"), str(REPO / "data" / "scan_to_calibration.csv"), "--out", str(out)]
    assert scan_joints.main([*args, "--robot", "ur10"]) == 0
    skipped = [line for line in capsys.readouterr().err.splitlines() if line.startswith("skipped")]
    with out.open() as fh:
        written = [r["scene"] for r in csv.DictReader(fh)]
    assert skipped and written
    assert len(skipped) + len(written) == len(list((REPO / "data" / "scans").glob("*.pcd")))
    assert "point_cloud_99.pcd" in written  # the reference scan itself is the observation pose


def test_scan_joints_help_runs_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "joints.csv"
    args = [str(REPO / "data" / "scans"), str(REPO / "data" / "scan_to_calibration.csv"), "--out", str(out)]
    with pytest.raises(SystemExit) as exit_:
        scan_joints.main([*args, "--robot", "abb_irb4600", "--help"])
    assert exit_.value.code == 0 and "usage:" in capsys.readouterr().out
    assert not out.exists()


def test_another_cell_solves_the_observation_pose_there(tmp_path: Path) -> None:
    """The UR10 in the compact cell (not its own): its observation pose is solved by IK for that cell, and
    the scan taken there plans with --cell."""
    assert scene.main(["--robot", "ur10", "--cell", "compact", "--out", str(tmp_path)]) == 0
    truth = json.loads((tmp_path / scene.TRUTH_FILE).read_text())
    assert truth["cell"] == "compact"
    assert not np.allclose(truth["q"], robots.load("ur10").q_observe, atol=1e-3)
    code = plan.main([str(tmp_path / scene.SCAN_FILE), "--robot", "ur10", "--cell", "compact", "-q"])
    assert code == 0


def test_a_cell_out_of_the_arms_reach_is_a_clean_refusal(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert scene.main(["--robot", "ur5", "--cell", "ur10", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "ur5 has no observation pose in cell ur10" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()


def test_arm_planning_defaults_under_the_sites_planning_section(tmp_path: Path) -> None:
    from mooring.arms import arm_planning

    assert arm_planning("abb_irb4600", None) is None  # the ABB keeps the stage's own defaults
    assert arm_planning("ur10", None).keepout.min_base_distance_m == pytest.approx(0.45)
    site = tmp_path / "site.toml"
    site.write_text("[planning.keepout]\nmin_base_distance_m = 0.6\n[planning]\ndt_s = 0.008\n")
    planning = arm_planning("ur10", site)
    assert planning.keepout.min_base_distance_m == pytest.approx(0.6) and planning.dt_s == pytest.approx(0.008)


def test_scan_joints_recovers_known_joint_angles(tmp_path: Path) -> None:
    """Two simulated UR10 scans, the reference from its observation pose and one from known other joint
    angles: their relative pose alone gives those joint angles back (IK of the lidar frame)."""
    from robots.kinematics import T_base_lidar

    robot = robots.load("ur10")
    q_other = robot.q_observe + np.array([0.10, -0.05, 0.08, 0.12, -0.06, 0.20])
    scans = tmp_path / "scans"
    for name, q in (("point_cloud_0", robot.q_observe), ("point_cloud_1", q_other)):
        joints = "--joints=" + ",".join(map(str, q))  # "=": the first angle may start with a minus sign
        assert scene.main(["--robot", "ur10", joints, "--out", str(tmp_path / name)]) == 0
        scans.mkdir(exist_ok=True)
        shutil.copy(tmp_path / name / scene.SCAN_FILE, scans / f"{name}.pcd")
    T_ref = T_base_lidar(robot, robot.q_observe)
    rows = ["scene," + ",".join(f"T{i}{j}" for i in range(4) for j in range(4))]
    for sid, q in ((0, robot.q_observe), (1, q_other)):
        T = np.linalg.inv(T_ref) @ T_base_lidar(robot, q)
        rows.append(f"{sid}," + ",".join(f"{v:.12f}" for v in T.reshape(-1)))
    (tmp_path / "poses.csv").write_text("\n".join(rows) + "\n")
    out = tmp_path / "joints.csv"
    assert scan_joints.main([str(scans), str(tmp_path / "poses.csv"), "--robot", "ur10", "--out", str(out)]) == 0
    np.testing.assert_allclose(read_joints_csv(out, Path("point_cloud_1.pcd"), "ur10", 6), q_other, atol=1e-6)
    np.testing.assert_allclose(read_joints_csv(out, Path("point_cloud_0.pcd"), "ur10", 6), robot.q_observe, atol=1e-6)
