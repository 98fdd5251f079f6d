"""``mooring.cell --source CAPTURE.pcap --meta META.json``: the real sensor's sweeps in the loop, on the
sensor's own clock (mapped into the loop's by the online offset), each logged with its frame id, first and
last column time stamps and valid columns; an incomplete sweep logged and never used; no bollard: exit 3."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mooring.cell.__main__ import main

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "data" / "ouster"
CAP128, META128 = DATA / "OS-1-128_v2.3.0_1024x10_lb_n3.pcap", DATA / "OS-1-128_v2.3.0_1024x10.json"


def _without_one_lidar_packet(src: Path, dst: Path, k: int) -> Path:
    raw = src.read_bytes()
    out, off, n = [raw[:24]], 24, 0
    while off < len(raw):
        incl = struct.unpack("<I", raw[off + 8 : off + 12])[0]
        rec = raw[off : off + 16 + incl]
        off += 16 + incl
        if struct.unpack("!H", rec[16 + 36 : 16 + 38])[0] == 7502:
            n += 1
            if n == k:
                continue
        out.append(rec)
    dst.write_bytes(b"".join(out))
    return dst


def test_a_capture_runs_in_the_loop_with_the_sensors_clock(tmp_path: Path) -> None:
    out = tmp_path / "log.json"
    assert main(["--source", str(CAP128), "--meta", str(META128), "--method", "3dfm", "--json", str(out)]) == 3
    frames = json.loads(out.read_text())["frames"]
    assert [f["sensor_frame_id"] for f in frames] == [1795, 1796, 1797]
    assert all(f["complete"] and f["valid_columns"] == 1024 and not f["found"] for f in frames)
    for f, g in zip(frames, frames[1:]):  # sweeps 99.9 ms apart on the sensor's clock and on the loop's
        assert g["sensor_t_first_ns"] - f["sensor_t_first_ns"] == pytest.approx(1e8, rel=1e-3)
        assert g["t_start_s"] - f["t_start_s"] == pytest.approx(0.1, rel=1e-3)
    assert frames[0]["t_start_s"] == 0.0
    assert all(0.0 <= f["clock_spread_ns"] < 5e6 for f in frames)  # the recording host's delays: < 5 ms
    assert len({f["clock_offset_ns"] for f in frames}) >= 1


def test_an_incomplete_sweep_is_logged_and_never_used(tmp_path: Path) -> None:
    cap = _without_one_lidar_packet(CAP128, tmp_path / "cut.pcap", 64 + 30)
    out = tmp_path / "log.json"
    assert main(["--source", str(cap), "--meta", str(META128), "--method", "3dfm", "--json", str(out)]) == 3
    frames = json.loads(out.read_text())["frames"]
    assert [f["complete"] for f in frames] == [True, False, True]
    assert frames[1]["valid_columns"] == 1024 - 16
    assert frames[1]["reason"].startswith("incomplete frame, not used: 16 of its columns never came")


@pytest.mark.parametrize(
    "argv, match",
    [
        (["--source", str(CAP128)], "give its metadata with --meta"),
        (["--source", str(CAP128), "--meta", str(DATA / "OS-1-64_sensor_config_reduced.json")], "8448-byte"),
        (["--source", str(CAP128), "--meta", str(META128), "--egm", "6510"], "not supported yet"),
    ],
)
def test_bad_sensor_input_is_refused(argv: list[str], match: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert match in err and err.count("\n") == 1 and "Traceback" not in err


def _replayer(port: int) -> subprocess.Popen[bytes]:
    argv = [sys.executable, "-m", "perception.ouster.replay", str(CAP128), "--meta", str(META128), "--port", str(port)]
    return subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def test_a_live_sensor_replayed_over_loopback_is_the_captures(tmp_path: Path) -> None:
    """The capture replayed at its pace from another process to 127.0.0.1: the loop gets its three sweeps,
    complete, with the file's frame ids and first/last column time stamps (whole sweeps: --full-frame)."""
    started: list[subprocess.Popen[bytes]] = []
    out = tmp_path / "log.json"
    argv = ["--source", "udp://127.0.0.1:0", "--meta", str(META128), "--method", "3dfm", "--full-frame",
            "--sensor-timeout", "8", "--json", str(out)]  # fmt: skip
    try:
        code = main(argv, on_sensor_listening=lambda address: started.append(_replayer(address[1])))
    finally:
        for p in started:
            p.communicate(timeout=30)
    assert started and started[0].returncode == 0
    assert code == 3, json.loads(out.read_text())["reason"]  # no bollard in the capture
    frames = json.loads(out.read_text())["frames"]
    expected = [
        (1795, 991587364520, 991687215910),
        (1796, 991687315250, 991787226800),
        (1797, 991787323080, 991887302080),
    ]
    got = [(f["sensor_frame_id"], f["sensor_t_first_ns"], f["sensor_t_last_ns"]) for f in frames]
    assert got == expected
    assert [(f["complete"], f["valid_columns"]) for f in frames] == [(True, 1024)] * 3
    assert [f["clock_spread_ns"] < 50e6 for f in frames] == [True] * 3, [f["clock_spread_ns"] for f in frames]


def test_a_silent_sensor_aborts_with_exit_5(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["--source", "udp://127.0.0.1:0", "--meta", str(META128), "--sensor-timeout", "0.3"]
    assert main(argv) == 5
    err = capsys.readouterr().err
    assert "the sensor link failed: sensor udp://127.0.0.1:" in err and "sent no lidar packet for 0.3 s" in err
    assert err.count("\n") == 1


def test_the_benchs_implanted_capture_holds_the_cells_bollard(tmp_path: Path) -> None:
    """The bench's capture: the cell's bollard implanted into the real OS-1-128 frames along the sensor's
    beams and re-encoded into its packets; mooring.plan on it finds the bollard where the cell has it."""
    from mooring.cell.sensor_bench import implanted_capture
    from mooring.pipeline import MooringPipeline
    from mooring.plan import main as plan

    app = MooringPipeline.from_config()
    cap = tmp_path / "implanted.pcap"
    assert implanted_capture(app, str(CAP128), str(META128), app.robot.q_observe, cap, 2, 0) == 2 * 192
    out = tmp_path / "plan.json"
    assert plan([str(cap), "--meta", str(META128), "--frame", "4", "--method", "3dfm", "--json", str(out), "-q"]) == 0
    p_top = np.array(json.loads(out.read_text())["bollard"]["p_base"])
    assert np.linalg.norm(p_top - app.cell.p_base_head_top) < 0.05


def test_the_sweep_worker_process_perceives_as_inline(tmp_path: Path) -> None:
    """A live sweep sent to the worker process (``--worker process``) gives inline's measurement, bit for
    bit; an incomplete one is never sent and comes back unused."""
    import dataclasses
    import time

    from mooring.cell.config import LoopConfig
    from mooring.cell.frames import FrameJob, FrameWork, JointHistory
    from mooring.cell.ouster import ouster_source
    from mooring.cell.sensor_bench import implanted_capture
    from mooring.cell.sensor_worker import SweepProcessPerception, SweepRecipe
    from mooring.pipeline import MooringPipeline

    app = MooringPipeline.from_config()
    cap = tmp_path / "implanted.pcap"
    implanted_capture(app, str(CAP128), str(META128), app.robot.q_observe, cap, 1, 0)
    planned = ouster_source(str(cap), str(META128), LoopConfig()).plan(1, None, True)
    assert planned is not None and planned.note is not None
    q = app.robot.q_observe
    job = FrameJob(planned, JointHistory(np.array([0.0, 1.0]), np.vstack([q, q])), planned.t_ready_s,
                   app.cell.p_base_head_top)  # fmt: skip
    bad = dataclasses.replace(job, planned=dataclasses.replace(planned, note=dataclasses.replace(
        planned.note, complete=False, problem="16 of its columns never came")))  # fmt: skip
    inline = FrameWork(app, "3dfm")(job)
    worker = SweepProcessPerception(SweepRecipe(None, None, None, "3dfm"))
    done: list = []
    try:
        worker.submit(bad)
        worker.submit(job)  # the newest first: the incomplete one, already answered, is not dropped
        deadline = time.monotonic() + 120.0
        while len(done) < 2 and time.monotonic() < deadline:
            done += worker.completed()
            time.sleep(0.01)
    finally:
        worker.close()
    assert done[0].result.detection.reason == "incomplete frame, not used: 16 of its columns never came"
    m, m_inline = done[1].result.measurement, inline.result.measurement
    assert m is not None and m_inline is not None
    np.testing.assert_array_equal(m.p_top_base, m_inline.p_top_base)
    assert m.t_s == m_inline.t_s


def test_perception_is_warmed_up_before_the_sensor_is_listened_to(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The live loop's perception processes simulated frames of the sensor (found) before the listener
    binds: the warm-up line is out when the sensor is first listened to, and the log has its times."""
    started: list[subprocess.Popen[bytes]] = []
    out_at_listening: list[str] = []
    out = tmp_path / "log.json"

    def listening(address: tuple[str, int]) -> None:
        out_at_listening.append(capsys.readouterr().out)
        started.append(_replayer(address[1]))

    argv = ["--source", "udp://127.0.0.1:0", "--meta", str(META128), "--method", "3dfm", "--worker", "thread",
            "--sensor-timeout", "8", "--json", str(out)]  # fmt: skip
    try:
        code = main(argv, on_sensor_listening=listening)
    finally:
        for p in started:
            p.communicate(timeout=30)
    assert code == 3
    assert (
        out_at_listening
        and "perception warmed up before the sensor is listened to: 2 simulated frames" in (out_at_listening[0])
    )
    assert "(found 2 of 2)" in out_at_listening[0]
    log = json.loads(out.read_text())
    assert len(log["warm_up_ms"]) == 2 and all(ms > 0 for ms in log["warm_up_ms"])


def test_the_sweep_worker_process_warms_up_before_it_is_ready() -> None:
    from mooring.cell.sensor_worker import SweepProcessPerception, SweepRecipe
    from mooring.pipeline import MooringPipeline

    q = MooringPipeline.from_config().robot.q_observe
    worker = SweepProcessPerception(SweepRecipe(None, None, None, "3dfm", str(META128), tuple(map(float, q))))
    try:
        assert worker.warm_up is not None and worker.warm_up.found == (True, True)
    finally:
        worker.close()


def test_the_live_bench_finds_and_fuses_every_sweep_it_processes(capsys: pytest.CaptureFixture[str]) -> None:
    """The bench's replayed sweeps were implanted from the start pose and are mapped through it: the
    bollard stands still in the base frame while the arm moves, so every sweep perception processed has
    it found and accepted (none refused by the tracker's gate); the stages of the latency are printed."""
    import re

    from mooring.cell import sensor_bench
    from mooring.cell.run import STAGES

    assert sensor_bench.main(["--repeats", "3", "--worker", "thread"]) == 0
    out = capsys.readouterr().out
    m = re.search(r"frames (\d+), bollard found in (\d+), fused (\d+), accepted (\d+), not processed (\d+)", out)
    assert m is not None, out
    frames, found, fused, accepted, dropped = map(int, m.groups())
    assert frames == found + dropped and found == fused == accepted and found >= 3, out
    stages = re.search(r"stages \[ms\], median \(p99\) over (\d+) frames: (.*?); arrival", out)
    assert stages is not None, out
    names = re.findall(r"(\w+) (-?[\d.]+) \((-?[\d.]+)\)", stages.group(2))
    assert [n for n, _, _ in names] == list(STAGES) and all(float(m) >= 0.0 for _, m, _ in names), out
    # the first window is the fixed +-45 deg (256 of 1024 columns); once tracked it is aimed, narrower
    w = re.search(r"window perception was given \[columns of 1024\]: median (\d+), min (\d+), max (\d+)", out)
    assert w is not None and int(w.group(3)) == 256 and int(w.group(2)) < 256, out
    top = re.search(r"([\d.]+) mm from the implanted one", out)
    assert top is not None and float(top.group(1)) < 50.0, out
    if Path("/proc/stat").exists():  # the host's accounting over the stream, printed beside the figures
        host = r"host CPU time over the run: busy \d+ %, idle \d+ %, stolen by the hypervisor [\d.]+ %"
        assert re.search(host, out), out


def test_a_live_sensor_runs_with_the_controller_over_egm(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``--source udp://... --egm``: the replayed capture as the sensor and the loopback controller
    simulator as the arm, each its own process: the loop is stepped by the controller's cycles, the
    sensor's sweeps come in (logged with the file's frame ids), the link stays up, and with no bollard in
    the capture the attempt ends found false (exit 3)."""
    from configkit.resources import default_site_config
    from mooring.pipeline import MooringPipeline

    q = MooringPipeline.from_config().robot.q_observe
    start = "deg:" + ",".join(f"{v:.12f}" for v in np.degrees(q))
    procs: list[subprocess.Popen[bytes]] = []
    sensor: list[tuple[str, int]] = []

    def controller(address: tuple[str, int]) -> None:
        args = ["--sensor", f"{address[0]}:{address[1]}", "--start", start, "--max-s", "60"]
        procs.append(subprocess.Popen([sys.executable, "-m", "controller.sim", *args]))
        procs.append(_replayer(sensor[0][1]))  # the sensor once the controller is on its way

    site = tmp_path / "site.toml"
    site.write_text(default_site_config().read_text() + "\n[controller]\ncomm_timeout_cycles = 100\n")
    out = tmp_path / "log.json"
    argv = ["--source", "udp://127.0.0.1:0", "--meta", str(META128), "--method", "3dfm", "--sensor-timeout", "10",
            "--config", str(site), "--json", str(out), "--egm", "127.0.0.1:0"]  # fmt: skip
    try:
        code = main(argv, on_egm_bound=controller, on_sensor_listening=sensor.append)
    finally:
        for p in procs:
            p.wait(timeout=60)
    printed = capsys.readouterr().out
    log = json.loads(out.read_text())
    assert code == 3, (log["reason"], printed)
    assert "egm      OK" in printed, printed
    assert {f["sensor_frame_id"] for f in log["frames"]} <= {1795, 1796, 1797} and log["frames"]
    assert len(log["warm_up_ms"]) == 2


def test_detection_on_the_window_equals_detection_on_the_whole_sweep(tmp_path: Path) -> None:
    """Perception sees only the live window's points (the destaggered +-45 deg about the predicted
    bollard): on the bench's implanted frames it finds the same head top as on the whole sweep, exactly."""
    from mooring.cell.config import LoopConfig
    from mooring.cell.measure import perceive
    from mooring.cell.ouster import ouster_source, window_columns, window_of
    from mooring.cell.sensor_bench import implanted_capture
    from mooring.pipeline import MooringPipeline

    app = MooringPipeline.from_config()
    cap = tmp_path / "implanted.pcap"
    implanted_capture(app, str(CAP128), str(META128), app.robot.q_observe, cap, 1, 0)
    src = ouster_source(str(cap), str(META128), LoopConfig())
    cols = window_columns(src.meta, src.column_azimuth_rad, -0.5 * np.pi, LoopConfig().window_half_deg)
    assert 0 < cols.size < src.meta.columns // 3
    for sweep in src.sweeps:
        full = sweep.scan
        assert full is not None
        window = window_of(full, cols)
        assert (window.width, window.height) == (cols.size, full.height)
        a, b = perceive(app, full, "3dfm", 1.15, (0,)), perceive(app, window, "3dfm", 1.15, (0,))
        assert a.found and b.found and a.p_lidar is not None and b.p_lidar is not None
        np.testing.assert_array_equal(a.p_lidar, b.p_lidar)


def test_rebase_moves_the_sweeps_already_in_onto_the_new_clock() -> None:
    """``--egm``: the loop's clock starts at the controller's first cycle; the sweeps already in are put
    on it (their times shift by the move), later ones are timed from it."""
    from mooring.cell.config import LoopConfig
    from mooring.cell.ouster import ReadySweep, live_ouster_source

    source = live_ouster_source("udp://127.0.0.1:0", str(META128), LoopConfig(), 1.0)
    source.t0_ns = 5_000_000_000
    source.ready.append(ReadySweep(None, 0.10, 0.15, None))  # type: ignore[arg-type]
    source.rebase(5_250_000_000)  # 250 ms later
    (sweep,) = source.ready
    assert source.t0_ns == 5_250_000_000
    assert sweep.t_first_s == pytest.approx(-0.15) and sweep.t_ready_s == pytest.approx(-0.10)


def test_the_live_bench_detects_sweeps_ahead_of_the_loops_job(capsys: pytest.CaptureFixture[str]) -> None:
    """With the worker process, the receiver hands each complete window straight to the worker, which
    detects it before the loop's job comes: sweeps are detected ahead, and still every sweep processed is
    found and accepted, the head top where it was implanted."""
    import re

    from mooring.cell import sensor_bench

    assert sensor_bench.main(["--repeats", "3"]) == 0
    out = capsys.readouterr().out
    m = re.search(r"frames (\d+), bollard found in (\d+), fused (\d+), accepted (\d+), not processed (\d+) "
                  r"\(perception busy\), detected ahead of the loop's job (\d+)", out)  # fmt: skip
    assert m is not None, out
    frames, found, fused, accepted, dropped, ahead = map(int, m.groups())
    assert frames == found + dropped and found == fused == accepted and found >= 3, out
    assert ahead >= 1, out
    top = re.search(r"([\d.]+) mm from the implanted one", out)
    assert top is not None and float(top.group(1)) < 50.0, out


def test_a_detection_ahead_maps_through_the_jobs_own_joints() -> None:
    """A sweep detected ahead (the ROI from the loop's advice) and then given its job gives the job's own
    result: with the advice the job's, exactly the frame's result without it; with stale joints advised
    (the arm moved since), the same detection here, mapped through the job's joints, not the advised."""
    from mooring.cell.attempts import start_pose
    from mooring.cell.frames import FrameWork
    from mooring.cell.warmup import warm_up_job
    from mooring.pipeline import MooringPipeline

    app = MooringPipeline.from_config()
    q = start_pose(app, None)
    job = warm_up_job(app, str(META128), app.config.cell.loop, q)
    work = FrameWork(app, "3dfm")
    plain = work(job)
    frame = job.planned.make(job.q_at)
    q_job = frame.q_at(np.array([job.t_s]))[0]
    m0 = plain.result.measurement
    assert m0 is not None and plain.result.detection.p_lidar is not None
    detected = work.detect_ahead(frame.scan, frame.pixel_shift, q_job, job.p_roi_base)
    assert detected is not None
    done = work(job, detected)
    m = done.result.measurement
    assert done.result.detection is detected.detection and m is not None
    np.testing.assert_array_equal(detected.detection.p_lidar, plain.result.detection.p_lidar)
    np.testing.assert_array_equal(m.p_top_base, m0.p_top_base)
    assert m.t_s == m0.t_s
    stale = q_job + np.radians([0.0, 1.0, -1.0, 0.0, 1.0, 0.0])  # the ROI's depth from where the arm was
    detected = work.detect_ahead(frame.scan, frame.pixel_shift, stale, job.p_roi_base)
    assert detected is not None
    m = work(job, detected).result.measurement
    assert m is not None and np.linalg.norm(m.p_top_base - m0.p_top_base) < 1e-4  # the job's joints
    assert np.linalg.norm(app.to_base(detected.detection, stale).p_base_axis_top - m0.p_top_base) > 5e-3


def test_the_live_bench_runs_with_the_controller_over_egm(capsys: pytest.CaptureFixture[str]) -> None:
    """``--egm``: the loop stepped by ``python -m controller.sim`` in its own process, the replay started once
    the controller is on its way: the link stays up, every sweep processed is found and accepted, and the
    latency to the EGM setpoint sent is printed with its stages (on the host's clock, their sum)."""
    import re

    from mooring.cell import sensor_bench

    assert sensor_bench.main(["--repeats", "3", "--worker", "thread", "--egm"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"egm OK: \d+ cycles answered", out), out
    m = re.search(r"frames (\d+), bollard found in (\d+), fused (\d+), accepted (\d+), not processed (\d+)", out)
    assert m is not None, out
    frames, found, fused, accepted, dropped = map(int, m.groups())
    assert frames == found + dropped and found == fused == accepted and found >= 3, out
    sent = re.search(r"first EGM setpoint sent \[ms\]: median ([\d.]+)", out)
    total = re.search(r"arrival -> setpoint computed ([\d.]+) \(", out)
    assert sent is not None and total is not None and sent.group(1) == total.group(1), out


def test_the_live_benchs_priority_out_of_range_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    from mooring.cell import sensor_bench

    assert sensor_bench.main(["--rt-priority", "150"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --rt-priority 150 must be within 0-99") and err.count("\n") == 1
