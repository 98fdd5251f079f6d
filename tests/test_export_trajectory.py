"""The trajectory as others read it (``mooring.export``): JSON samples with qd/qdd and a phase timeline, a CSV
with units and a phase column, a trajectory_msgs/JointTrajectory document; all the same samples."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from mooring.export import csv_header, dumps_rows, duration_msg, joint_trajectory, phase_timeline
from mooring.plan import main
from planning.types import Trajectory

REPO = Path(__file__).resolve().parents[1]
PHASES = ["approach", "descend", "release", "retreat"]


@pytest.fixture(scope="module")
def outputs(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path, dict]:
    out = tmp_path_factory.mktemp("export")
    scan = REPO / "data" / "scans" / "point_cloud_54.pcd"
    args = [
        "--json-samples",
        "full",
        "--json",
        str(out / "plan.json"),
        "--csv",
        str(out / "traj.csv"),
        "--joint-trajectory",
        str(out / "jt.json"),
    ]
    assert main([str(scan), *args, "-q"]) == 0
    return json.loads((out / "plan.json").read_text()), out / "traj.csv", json.loads((out / "jt.json").read_text())


def test_json_has_qd_qdd_that_are_the_derivatives_of_q(outputs: tuple[dict, Path, dict]) -> None:
    plan = outputs[0]["plan"]
    q, qd, qdd = (np.array(plan[k]) for k in ("q", "qd", "qdd"))
    assert q.shape == qd.shape == qdd.shape == (len(plan["t"]), len(plan["joint_names"]))
    dt = plan["dt_s"]
    # central differences of q and qd agree with qd and qdd to O(dt^2 * jerk) (jerk <= 40 rad/s^3)
    np.testing.assert_allclose((q[2:] - q[:-2]) / (2 * dt), qd[1:-1], atol=40 * dt**2)
    np.testing.assert_allclose((qd[2:] - qd[:-2]) / (2 * dt), qdd[1:-1], atol=40 * dt)
    assert np.abs(qd).max() > 0.1 and np.abs(qdd).max() > 0.1  # the arm moves


def test_json_phase_timeline_covers_every_sample_in_order(outputs: tuple[dict, Path, dict]) -> None:
    plan = outputs[0]["plan"]
    timeline, t = plan["phase_timeline"], plan["t"]
    assert [p["name"] for p in timeline] == PHASES
    assert timeline[0]["start"] == 0 and timeline[-1]["stop"] == len(t)
    for before, after in zip(timeline, timeline[1:]):
        assert before["stop"] == after["start"]
    for p in timeline:
        assert p["t_start_s"] == t[p["start"]] and p["t_end_s"] == t[p["stop"] - 1]
        assert plan["phases"][p["name"]] == [p["start"], p["stop"]]  # the contract's index ranges stay


def test_csv_has_units_and_a_phase_column(outputs: tuple[dict, Path, dict]) -> None:
    doc, path, _ = outputs
    plan = doc["plan"]
    with path.open() as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], rows[1:]
    assert header == csv_header(plan["joint_names"])
    assert header[:3] == ["t_s", "phase", "q_joint_1_rad"] and header[-1] == "qdd_joint_6_rad_per_s2"
    assert len(body) == len(plan["t"])
    phases = [r[1] for r in body]
    for p in plan["phase_timeline"]:
        assert set(phases[p["start"] : p["stop"]]) == {p["name"]}
    values = np.array([[float(v) for v in r[2:]] for r in body])
    n = len(plan["joint_names"])
    np.testing.assert_allclose(values[:, :n], plan["q"], atol=1e-8)
    np.testing.assert_allclose(values[:, n : 2 * n], plan["qd"], atol=1e-8)
    np.testing.assert_allclose([float(r[0]) for r in body], plan["t"], atol=1e-9)


def test_joint_trajectory_document_has_the_ros_message_shape(outputs: tuple[dict, Path, dict]) -> None:
    doc, _, jt = outputs
    plan = doc["plan"]
    assert set(jt) == {"header", "joint_names", "points"}
    assert jt["joint_names"] == plan["joint_names"]
    assert len(jt["points"]) == len(plan["t"])
    for k in (0, 1, len(plan["t"]) // 2, len(plan["t"]) - 1):
        point = jt["points"][k]
        assert set(point) == {"positions", "velocities", "accelerations", "effort", "time_from_start"}
        stamp = point["time_from_start"]
        assert isinstance(stamp["sec"], int) and 0 <= stamp["nanosec"] < 1_000_000_000
        assert stamp["sec"] + 1e-9 * stamp["nanosec"] == pytest.approx(plan["t"][k], abs=1e-9)
        assert point["positions"] == plan["q"][k] and point["velocities"] == plan["qd"][k]
        assert point["accelerations"] == plan["qdd"][k]


def test_the_default_json_keeps_every_position_and_leaves_the_derivatives_to_full(
    outputs: tuple[dict, Path, dict], tmp_path: Path
) -> None:
    """By default the plan's JSON holds every sample's time and positions, ``qd``/``qdd`` null, at about a
    third of the full document's size; the values are the full document's."""
    scan = REPO / "data" / "scans" / "point_cloud_54.pcd"
    assert main([str(scan), "--json", str(tmp_path / "plan.json"), "-q"]) == 0
    slim, full = json.loads((tmp_path / "plan.json").read_text()), outputs[0]
    assert slim["plan"]["samples"] == "q" and full["plan"]["samples"] == "full"
    assert slim["plan"]["qd"] is None and slim["plan"]["qdd"] is None
    for key in ("t", "q", "phases", "phase_timeline", "dt_s", "duration_s", "joint_names"):
        assert slim["plan"][key] == full["plan"][key]
    assert slim["bollard"] == full["bollard"]
    assert (tmp_path / "plan.json").stat().st_size < 0.5 * len(json.dumps(full, indent=1))


def test_rows_on_one_line_are_the_same_json() -> None:
    doc = {"a": [1.5, -2.0, 3], "b": {"q": [[0.1, 0.2], [0.3, 0.4]], "s": "x", "n": None, "e": []}, "f": [True, 1]}
    text = dumps_rows(doc)
    assert json.loads(text) == doc
    assert '"q": [\n   [0.1,0.2],\n   [0.3,0.4]\n  ]' in text


def test_duration_carries_and_refuses() -> None:
    assert duration_msg(1.9999999999) == {"sec": 2, "nanosec": 0}
    assert duration_msg(5.16) == {"sec": 5, "nanosec": 160_000_000}
    for bad in (-0.004, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="time_from_start"):
            duration_msg(bad)


def test_converters_on_a_small_trajectory() -> None:
    t = np.arange(5) * 0.5
    q = np.column_stack([t, -t])
    traj = Trajectory(t, q, np.ones_like(q), np.zeros_like(q), 0.5, ("a", "b"), {"move": (0, 3), "hold": (3, 5)})
    assert [p["name"] for p in phase_timeline(traj)] == ["move", "hold"]
    assert phase_timeline(traj)[1]["t_start_s"] == 1.5
    msg = joint_trajectory(traj, frame_id="base_link")
    assert msg["header"]["frame_id"] == "base_link"
    assert [p["time_from_start"] for p in msg["points"]][-1] == {"sec": 2, "nanosec": 0}
    assert msg["points"][2]["positions"] == [1.0, -1.0]


def test_python_api_gives_the_clis_result(outputs: tuple[dict, Path, dict]) -> None:
    """The README's API example: the same bollard and the same samples as the CLI's JSON."""
    from mooring.joints_csv import read_joints_csv
    from mooring.pipeline import MooringPipeline
    from perception.io import read_pcd

    scan = REPO / "data" / "scans" / "point_cloud_54.pcd"
    pipeline = MooringPipeline.from_config()
    robot = pipeline.robot
    q = read_joints_csv(scan.parent / "joints.csv", scan, robot.name, robot.nq)
    result = pipeline.run(read_pcd(scan), q)
    doc = outputs[0]
    np.testing.assert_allclose(result.target.p_base, doc["bollard"]["p_base"], atol=1e-12)
    np.testing.assert_allclose(result.plan.trajectory.q, doc["plan"]["q"], atol=1e-9)
    assert result.plan.trajectory.duration_s == doc["plan"]["duration_s"]
