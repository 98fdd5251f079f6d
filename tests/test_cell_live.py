"""``python -m mooring.cell --egm``: the closed loop stepped by the controller's cycles, live.

The loopback controller simulator (``python -m controller.sim``) runs as a separate process, as a
controller is; the cell binds port 0 on 127.0.0.1 and starts it once bound. Each run takes the attempt's
real time (about 6 s). Asserted: behaviour (outcomes, exit codes, the streamed samples, the latency of a
slow perception on the loop's clock, no cycle left unanswered for long), never wall-clock speed.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import robots
from mooring.cell.__main__ import main
from mooring.cell.attempts import start_pose
from mooring.cell.config import sea_state
from mooring.config import default_site_config
from mooring.pipeline import MooringPipeline
from tests.test_cell_cli import N_FRAMES, _write_pcd_recording, rest_scans

pytestmark = pytest.mark.realtime  # judged on the wall clock: make test runs these alone, after the rest

# 400 ms, as the streamer's own tests ride through with: the simulator and the cell share this loaded 2-core
# machine, and a scheduler stall of 100 ms (the site's default) is not what these tests are about
COMM_TIMEOUT_CYCLES = 100


def live_main(
    tmp_path: Path, argv: list[str], start_rad: np.ndarray, faults: tuple[str, ...] = ()
) -> tuple[int, dict, dict]:
    """``main(argv + --json + --egm 127.0.0.1:0)`` against the simulator started at ``start_rad`` with its
    ``faults``; returns the exit code, the cell's log and the simulator's record (received setpoints, feedback)."""
    start = "deg:" + ",".join(f"{v:.12f}" for v in np.degrees(start_rad))
    record, log_path = tmp_path / "sim.json", tmp_path / "cell.json"
    procs: list[subprocess.Popen[Any]] = []

    def start_controller(address: tuple[str, int]) -> None:
        args = ["--sensor", f"{address[0]}:{address[1]}", "--start", start, "--record", str(record), "--max-s", "60"]
        args += [a for f in faults for a in ("--fault", f)]
        procs.append(subprocess.Popen([sys.executable, "-m", "controller.sim", *args]))

    site = tmp_path / "site.toml"
    site.write_text(
        default_site_config().read_text() + f"\n[controller]\ncomm_timeout_cycles = {COMM_TIMEOUT_CYCLES}\n"
    )
    argv = [*argv, "--config", str(site), "--json", str(log_path), "--egm", "127.0.0.1:0"]
    try:
        code = main(argv, on_egm_bound=start_controller)
    finally:
        for p in procs:
            p.wait(timeout=60)
    return code, json.loads(log_path.read_text()), json.loads(record.read_text())


def live_run(tmp_path: Path, sea: str, seed: int, faults: tuple[str, ...] = ()) -> tuple[int, dict, dict]:
    """The simulated cell on ``sea``/``seed``, live against the simulator (see :func:`live_main`)."""
    app = MooringPipeline.from_config(None)
    argv = ["--source", "sim", "--sea-state", sea, "--seed", str(seed), "--method", "3dfm"]
    return live_main(tmp_path, argv, start_pose(app, sea_state(sea)), faults)


def received_deg(record: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The setpoints the simulator received [deg], their speed references [deg/s], its cycle at each."""
    rx = record["received"]
    return np.array([r[2] for r in rx]), np.array([r[3] for r in rx]), np.array([r[0] for r in rx])


@pytest.mark.parametrize("sea", ["calm", "moderate"])
def test_the_live_cell_places_and_streams_exactly_the_logged_samples(
    tmp_path: Path, sea: str, capsys: pytest.CaptureFixture[str]
) -> None:
    code, log, record = live_run(tmp_path, sea, 0)
    printed = capsys.readouterr().out
    assert code == 0, printed
    assert log["outcome"] == "placed" and log["reason"] is None and 0 < log["release_index"] < len(log["q"])
    assert "contact while held: no" in printed and "egm      OK" in printed and "(live)" in printed
    q_log = np.degrees(np.array(log["q"]))
    q_rx, v_rx, _ = received_deg(record)
    n = len(q_log)
    assert len(q_rx) > n  # every logged sample was streamed, then the last one held until the arm settled
    assert np.abs(q_rx[:n] - q_log).max() < 1e-9  # the controller got the log's samples, in order, once each
    assert np.abs(q_rx[n:] - q_log[-1]).max() == 0 and np.abs(v_rx[n:]).max() == 0
    assert np.abs(np.array(record["feedback_deg"][-1]) - q_log[-1]).max() <= 0.1  # the arm ended there
    found = [f for f in log["frames"] if f["found"]]
    assert len(found) > 0.9 * len(log["frames"])
    assert all(f["latency_s"] >= 0.015 for f in found if f["latency_s"] is not None)  # never before available


@pytest.mark.parametrize(
    "faults, words",
    [
        (("silence_at=400", "silence_ms=800"), "fell silent for more than 400 ms"),
        (("stall_at=150",), "from the commanded path"),
    ],
    ids=["controller-silent", "arm-stalled"],
)
def test_a_link_failure_mid_attempt_aborts_it_with_exit_5(
    tmp_path: Path, faults: tuple[str, ...], words: str, capsys: pytest.CaptureFixture[str]
) -> None:
    code, log, record = live_run(tmp_path, "calm", 0, faults)
    out, err = capsys.readouterr()
    assert code == 5, out
    assert "the controller link failed" in err and words in err and "Traceback" not in err
    assert log["outcome"] == "aborted" and "the controller link failed" in log["reason"] and words in log["reason"]
    assert "egm      FAILED" in out and "outcome  aborted" in out
    q_log = np.degrees(np.array(log["q"]))
    q_rx, v_rx, _ = received_deg(record)
    assert 100 < len(q_log) < 1000  # stopped mid-attempt (a whole calm attempt is ~1500 samples)
    # the loop stopped commanding: the controller got the logged samples and then one hold of the last
    assert len(q_rx) == len(q_log) + 1
    assert np.abs(q_rx[:-1] - q_log).max() < 1e-9
    assert np.abs(q_rx[-1] - q_log[-1]).max() == 0 and np.abs(v_rx[-1]).max() == 0


SLOW_S = 0.05  # the perception's extra time per frame [s] (12.5 cycles; the detection itself: 5-30 ms)


def test_a_slow_perception_delays_the_measurements_not_the_cycles(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Each frame's processing made ``SLOW_S`` longer (the worker process's ``delay_s``): it runs in the
    worker, so the controller's cycles go on (answered throughout, the link never times out) and the
    frames' latency on the loop's clock grows by it (an inline perception would stall the cycles and leave
    the latency as modelled). With ~150 ms of latency the loop's own gates decide: placed, or aborted by
    them, never in contact."""
    import dataclasses

    from mooring.cell.worker import ProcessPerception, WorkerRecipe

    original = ProcessPerception.__init__

    def slow(self: ProcessPerception, recipe: WorkerRecipe, *args: Any, **kwargs: Any) -> None:
        original(self, dataclasses.replace(recipe, delay_s=SLOW_S), *args, **kwargs)

    monkeypatch.setattr(ProcessPerception, "__init__", slow)
    code, log, record = live_run(tmp_path, "calm", 0)
    printed = capsys.readouterr().out
    assert code in (0, 4) and "egm      OK" in printed and "contact while held: no" in printed, printed
    assert log["outcome"] == "placed" or "controller link" not in log["reason"]
    q_rx, _, rx_cycle = received_deg(record)
    n_frames = len(log["frames"])
    assert len(q_rx) > len(log["q"]) and np.abs(q_rx[: len(log["q"])] - np.degrees(log["q"])).max() < 1e-9
    gaps = np.diff(rx_cycle[: len(log["q"])])
    # a frame processed inline would leave >= 12 cycles unanswered once per frame; on the worker, rarely
    assert int(np.sum(gaps >= 12)) < 0.2 * n_frames
    latency = [f["latency_s"] for f in log["frames"] if f["latency_s"] is not None]
    assert len(latency) > 0.4 * n_frames
    assert min(latency) >= 0.6 * SLOW_S + 0.015  # on the loop's clock: the sleep plus the modelled transport
    # slower than the frames: the newest frame is processed, the ones it overtook are logged as skipped
    skipped = [f for f in log["frames"] if not f["found"]]
    assert all(f["reason"].startswith("not processed: perception was still busy") for f in skipped)
    assert [f["t_start_s"] for f in log["frames"]] == sorted(f["t_start_s"] for f in log["frames"])


def test_a_recording_runs_live_and_its_own_abort_is_exit_4_not_a_link_failure(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Recorded frames (their own joints) stepped by the controller: four frames, then blind: the loop
    aborts by itself (exit 4, its reason), the link stays OK, and the controller got the logged samples."""
    robot = robots.load("abb_irb4600")
    folder = tmp_path / "rec"
    _write_pcd_recording(folder, rest_scans(), robot.q_observe)
    code, log, record = live_main(tmp_path, ["--source", str(folder), "--method", "3dfm"], robot.q_observe)
    out, err = capsys.readouterr()
    assert code == 4 and "egm      OK" in out, out
    assert log["outcome"] == "aborted" and "no accepted measurement" in log["reason"] and "link" not in log["reason"]
    assert [f["found"] for f in log["frames"]] == [True] * N_FRAMES
    q_rx, _, _ = received_deg(record)
    assert np.abs(q_rx[: len(log["q"])] - np.degrees(log["q"])).max() < 1e-9


def test_no_controller_is_a_link_failure_exit_5_and_nothing_claims_success(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    site = tmp_path / "site.toml"
    site.write_text(default_site_config().read_text() + "\n[controller]\nfirst_message_timeout_s = 0.5\n")
    log_path = tmp_path / "cell.json"
    argv = ["--source", "sim", "--sea-state", "calm", "--config", str(site), "--json", str(log_path)]
    assert main([*argv, "--egm", "127.0.0.1:0"]) == 5
    out, err = capsys.readouterr()
    assert "no EgmRobot arrived" in err and err.count("\n") == 1 and "Traceback" not in err
    log = json.loads(log_path.read_text())
    assert log["outcome"] == "aborted" and "no EgmRobot arrived" in log["reason"] and log["release_index"] is None
    assert len(log["q"]) == 1 and "egm      FAILED: 0 cycles, 0 samples (live)" in out


KILL_AT_CALL = 400  # the loop's cycle (1.6 s on its clock: tracking, not yet placed) at which the worker is killed


def test_a_perception_worker_dying_live_aborts_the_attempt_cleanly_with_its_reason(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The perception process killed at the loop's 400th cycle: the loop aborts (exit 4, the reason names
    the worker's death), lifts and returns while the link stays OK, and the controller got every logged
    sample; nothing hangs and nothing claims placed."""
    import os
    import signal

    from mooring.cell.worker import ProcessPerception

    original = ProcessPerception.completed
    calls = [0]

    def completed(self: ProcessPerception) -> Any:
        calls[0] += 1
        if calls[0] == KILL_AT_CALL:
            os.kill(self.process.pid or 0, signal.SIGKILL)
        return original(self)

    monkeypatch.setattr(ProcessPerception, "completed", completed)
    code, log, record = live_run(tmp_path, "calm", 0)
    out, err = capsys.readouterr()
    assert code == 4 and "egm      OK" in out and "contact while held: no" in out, out
    assert log["outcome"] == "aborted" and log["release_index"] is None
    assert "the perception worker failed" in log["reason"] and "died (exit code -9)" in log["reason"]
    assert "the perception worker failed" in err and "Traceback" not in err
    q_rx, _, _ = received_deg(record)
    assert len(q_rx) > len(log["q"]) > KILL_AT_CALL
    assert np.abs(q_rx[: len(log["q"])] - np.degrees(log["q"])).max() < 1e-9
    assert np.abs(np.array(record["feedback_deg"][-1]) - np.degrees(log["q"][-1])).max() <= 0.1
