"""``python -m mooring.plan SCENE --egm`` end to end against the simulator (two processes, as in the README),
and the CLI's refusals: a bad endpoint is exit 2, a failed link exit 5 with one sentence and the JSON's
``stream`` section."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from controller.config import ControllerConfig
from controller.sim import IRB4600_Q_MAX_DEG, IRB4600_Q_MIN_DEG
from mooring.plan import main

ROOT = Path(__file__).resolve().parents[1]
SCAN = ROOT / "data" / "scans" / "point_cloud_54.pcd"


def scan_joints_deg() -> list[float]:
    with (SCAN.parent / "joints.csv").open() as fh:
        row = next(r for r in csv.DictReader(fh) if r["scene"] in (SCAN.name, SCAN.stem))
    return [float(np.degrees(float(row[f"q{i}"]))) for i in range(1, 7)]


@pytest.mark.realtime  # 4 ms cycles between two processes, judged on the wall clock
def test_plan_streams_to_the_simulator_in_two_processes(tmp_path: Path) -> None:
    """The one full-length run (about 5 s of 4 ms cycles): the README's two terminals."""
    plan_cmd = [
        sys.executable,
        "-m",
        "mooring.plan",
        str(SCAN),
        "--egm",
        "127.0.0.1:0",
        "--json",
        str(tmp_path / "o.json"),
    ]
    plan = subprocess.Popen(plan_cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert plan.stdout is not None
    try:
        for line in plan.stdout:
            if line.startswith("egm      listening on"):
                port = int(line.split()[3].rsplit(":", 1)[1])
                break
        else:
            pytest.fail(f"mooring.plan never listened: {plan.stderr.read() if plan.stderr else ''}")
        start = "deg:" + ",".join(f"{v:.9f}" for v in scan_joints_deg())
        sim = subprocess.run(
            [sys.executable, "-m", "controller.sim", "--sensor", f"127.0.0.1:{port}", "--start", start,
             "--record", str(tmp_path / "sim.json")],
            cwd=ROOT, capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        out, err = plan.communicate(timeout=60)
    finally:
        plan.kill() if plan.poll() is None else None
    assert plan.returncode == 0, err
    assert sim.returncode == 0 and "setpoints received" in sim.stdout
    doc = json.loads((tmp_path / "o.json").read_text())
    stream = doc["stream"]
    assert stream["ok"] is True and stream["reason"] is None and stream["cycles"] >= len(doc["plan"]["t"])
    q_plan = np.degrees(np.array(doc["plan"]["q"]))
    rec = json.loads((tmp_path / "sim.json").read_text())
    q_sent = np.array([r[2] for r in rec["received"]])
    assert len(q_sent) == stream["cycles"]  # one setpoint per cycle
    assert np.abs(q_sent[: len(q_plan)] - q_plan).max() <= 0.05  # the plan within 0.05 deg, in order
    assert np.abs(q_sent[len(q_plan) :] - q_plan[-1]).max() <= 0.05  # then the held last point
    assert (q_sent >= IRB4600_Q_MIN_DEG).all() and (q_sent <= IRB4600_Q_MAX_DEG).all()
    assert np.abs(np.array(rec["feedback_deg"][-1]) - q_plan[-1]).max() <= ControllerConfig().converge_deg
    assert "egm      OK" in out and "plan     OK" in out


@pytest.mark.parametrize(
    "endpoint, words",
    [("0.0.0.0:6510", "every interface"), ("127.0.0.1:http", "integer port"), ("10.1.2.3:6510", "loopback")],
)
def test_a_bad_endpoint_exits_2_before_planning(endpoint: str, words: str, capsys: pytest.CaptureFixture[str]) -> None:
    code = main([str(SCAN), "--egm", endpoint])
    out, err = capsys.readouterr()
    assert code == 2 and words in err and err.count("\n") == 1 and out == ""


def site_config(tmp_path: Path, controller: str) -> Path:
    """The bundled site configuration with a ``[controller]`` section added."""
    path = tmp_path / "site.toml"
    path.write_text((ROOT / "config" / "mooring.toml").read_text() + "\n[controller]\n" + controller + "\n")
    return path


def test_no_controller_exits_5_with_the_stream_section(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = site_config(tmp_path, "first_message_timeout_s = 0.3")
    code = main([str(SCAN), "--config", str(config), "--egm", "127.0.0.1:0", "--json", str(tmp_path / "o.json"), "-q"])
    _, err = capsys.readouterr()
    assert code == 5 and err.startswith("error: the controller link failed: no EgmRobot") and err.count("\n") == 1
    stream = json.loads((tmp_path / "o.json").read_text())["stream"]
    assert stream["ok"] is False and stream["fault"] == "no_controller" and stream["cycles"] == 0
    assert json.loads((tmp_path / "o.json").read_text())["plan"]["ok"] is True


def test_a_listed_non_loopback_host_is_accepted_only_from_the_site_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """10.1.2.3 is refused by default (above); listed in [controller] allowed_hosts it passes the check and
    fails only at the bind (no such interface here): exit 5, the link could not be opened."""
    config = site_config(tmp_path, 'allowed_hosts = ["10.1.2.3"]\nfirst_message_timeout_s = 0.3')
    code = main([str(SCAN), "--config", str(config), "--egm", "10.1.2.3:0", "-q"])
    _, err = capsys.readouterr()
    assert code == 5 and "cannot listen on 10.1.2.3:0" in err


def test_egm_refuses_a_plan_period_other_than_the_controller_cycle(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    config = site_config(tmp_path, "cycle_s = 0.008")
    code = main([str(SCAN), "--config", str(config), "--egm", "127.0.0.1:0", "-q"])
    _, err = capsys.readouterr()
    assert code == 2 and "controller.cycle_s" in err and "planning.dt_s" in err and err.count("\n") == 1


def test_no_plan_means_no_module_and_no_stream(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from perception.io import read_pcd, write_pcd
    from tests.test_cli import _without_bollard

    cut = _without_bollard(read_pcd(SCAN), np.array([0.022, -1.164, 0.002]), 0.35)
    scene = write_pcd(tmp_path / "no_bollard.pcd", cut)
    args = [str(scene), "--rapid", str(tmp_path / "p.mod"), "--egm", "127.0.0.1:0", "--json", str(tmp_path / "o.json")]
    code = main(args)
    out, err = capsys.readouterr()
    assert code == 3 and "no bollard" in err and "egm" not in out and not (tmp_path / "p.mod").exists()
    stream = json.loads((tmp_path / "o.json").read_text())["stream"]
    assert stream["ok"] is False and stream["fault"] == "no_plan" and stream["cycles"] == 0
