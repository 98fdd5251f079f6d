"""The live sensor's latency: a real capture with the cell's bollard implanted, replayed over 127.0.0.1.

    python -m mooring.cell.sensor_bench [--capture C.pcap --meta M.json] [--repeats 20] [--method 3dfm]
        [--seed 0] [--keep IMPLANTED.pcap] [--worker process|thread] [--min-window-deg DEG] [--rt-priority N]
        [--egm] [--cpu-latency-us US]

1. The capture's complete frames (default: the bundled OS-1-128's three) get the cell's quay and bollard
   implanted where the arm's lidar sees them from the observation pose, ray-cast along the sensor's own beams
   (``perception.implant`` with the metadata's beam directions, 12 mm range noise), and are re-encoded into
   the packets (the SDK's ``PacketFormat.set_field``); the frames repeat ``--repeats`` times with their
   frame ids and column time stamps moved on, written as a capture (the SDK's ``pcap.record``).
2. Perception is built and warmed up on simulated frames of the sensor (:mod:`mooring.cell.warmup`: the
   first frame's costs, numba's compilation among them, paid before the sensor is listened to); then
   ``perception.ouster.replay`` sends the capture from another process, at its recorded pace, to the
   cell's ``udp://127.0.0.1`` listener; the loop runs live (:func:`mooring.cell.ouster.run_sensor_loop`:
   window mode, the receiver in its own process, perception in a worker process, ``--worker thread`` on a
   thread, no ray cast, the real latency: ``perception_latency_s`` = 0; the window aimed at the tracked
   head, ``--min-window-deg`` its floor: 45, the site's ``window_half_deg``, keeps it fixed;
   ``--rt-priority N``: the loop's, the receiver's, the worker's and the replay's processes at SCHED_FIFO
   priority N, as a deployed cell's real-time processes would run, ahead of the machine's other jobs, which
   the kernel still leaves 5 % of each core).
3. Prints the frames (found, fused, accepted, not processed, detected ahead by the worker), the outcome
   and when it came against the stream's end, and over the frames fused: the latency from the kernel's
   arrival of the packet holding the window's last column to the first setpoint reflecting it [ms]
   (median, p99, max; the loop's own lateness against the wall clock added), the detection time, where that time went
   (:data:`mooring.cell.run.STAGES`, median and p99, on the host's monotonic clock), the accepted
   measurements' median head top against the implanted one and their largest deviation, the window's
   width, the clock offset's spread, and the loop's cycles late. Targets: <= 20 ms median, <= 40 ms p99.

``--cpu-latency-us US``: the kernel's PM QoS CPU latency request held at ``US`` while the stream runs
(:mod:`mooring.cell.idle`; 0: the idle CPUs poll instead of halting, so the loop's cycle does not start on
caches the host has had meanwhile).

``--egm``: the loop is stepped by a controller instead of its own 4 ms clock: ``python -m controller.sim``
in its own process (the loopback ABB controller, the arm following the setpoints) answers over EGM on
127.0.0.1 (:func:`mooring.cell.live.live_sensor_attempt`, as ``mooring.cell --source udp://... --egm``);
the replay starts once the controller is on its way, and the loop's clock is the controller's from its first
cycle. The latency is then from the arrival to the first EGM setpoint reflecting the sweep **sent** in the
answer to a controller cycle, on the host's clock (the sum of the stages: the answer goes out as the setpoint
is computed; the setpoints' time stamps are on the controller's clock, printed against when they were
sent); sweeps that came before the controller's first cycle are counted apart (they waited for the link,
not for the cell); a failed link exits 5.

The replayed frames were implanted from the start pose and do not follow the arm, so the loop is told so
(``frames_at_start``): it maps them into the base frame through the start pose, where the bollard was
implanted, and the bollard stands still in the base frame while the arm approaches and descends (were
they mapped through the moving arm's joints, the recorded bollard would move with the arm, its
measurements be refused by the tracker's gate and the attempt abort). At ``--repeats 10`` the stream
lasts 3 s, less than a placement (its release ends about 3.3 s in): an abort after the stream ended is
the silent sensor's, not perception's; the default 20 repeats (6 s) hold a whole placement.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from contextlib import ExitStack
from pathlib import Path

import numpy as np

from configkit.resources import resolve

CAPTURE = "data/ouster/OS-1-128_v2.3.0_1024x10_lb_n3.pcap"
META = "data/ouster/OS-1-128_v2.3.0_1024x10.json"


def implanted_capture(
    app: object, capture: str, meta_path: str, q: np.ndarray, out: Path, repeats: int, seed: int
) -> int:
    """Write the implanted, repeated capture to ``out`` (see the module doc); returns its lidar packets."""
    from ouster.sdk import core, pcap

    from mooring.pipeline import MooringPipeline
    from perception.implant import TriMesh, implant, sensor_beam_directions
    from perception.ouster.frames import FrameAssembler, ScanTables, destagger_gather, lidar_scan
    from perception.ouster.meta import load_meta
    from perception.ouster.sources import capture_packets
    from perception.sim import T_world_bollard_upright, bollard_mesh, box
    from robots.kinematics import T_base_lidar

    assert isinstance(app, MooringPipeline)
    meta = load_meta(meta_path)
    pf = core.PacketFormat(meta.info)
    T_lidar_base = np.linalg.inv(T_base_lidar(app.robot, q))
    quay = app.cell.quay
    meshes_base = [
        box(quay.T_base_quay[:3, 3], quay.size_m, quay.T_base_quay[:3, :3], name="quay"),
        bollard_mesh(app.perception.model, T_world_bollard_upright(app.cell.p_base_bollard)),
    ]
    R, t = T_lidar_base[:3, :3], T_lidar_base[:3, 3]
    meshes = [TriMesh(m.vertices @ R.T + t, m.faces, m.name) for m in meshes_base]
    directions = sensor_beam_directions(meta_path, staggered=False)
    tables, gather = ScanTables.of(meta, "lidar"), destagger_gather(meta)
    rng = np.random.default_rng(seed)
    # the complete frames' packets, and their implanted range images (staggered, as the packets carry them)
    asm = FrameAssembler(meta, capture)
    by_frame: dict[int, list[tuple[bytes, int]]] = {}
    ranges: dict[int, np.ndarray] = {}
    for p in capture_packets(capture, meta):
        fid = int(pf.frame_id(np.frombuffer(p.payload, np.uint8)))
        by_frame.setdefault(fid, []).append((p.payload, p.host_ns))
        for frame in asm.add(p.payload, p.host_ns, p.where):
            if frame.complete:
                scan = implant(lidar_scan(frame, meta, tables), meshes, rng, 0.012, directions)
                raw = np.zeros(meta.beams * meta.columns, np.uint32)
                raw[gather] = scan.points["range"]
                ranges[frame.frame_id] = raw.reshape(meta.beams, meta.columns)
    fids = [f for f in by_frame if f in ranges]
    if not fids:
        raise ValueError(f"{capture} holds no complete frame to implant into")
    firsts = [by_frame[f][0][1] for f in fids]
    period_ns = int(np.median(np.diff(firsts))) if len(fids) > 1 else int(1e9 / meta.frame_rate_hz)
    cycle_ns = period_ns * len(fids)
    stamp = core.ColHeader.TIMESTAMP
    packets = []
    for rep in range(repeats):
        for k, fid in enumerate(fids):
            for payload, host_ns in by_frame[fid]:
                pkt = core.LidarPacket(pf)
                pkt.buf[:] = np.frombuffer(payload, np.uint8)
                cols = np.asarray(pf.packet_header(core.ColHeader.MEASUREMENT_ID, pkt.buf), np.int64)
                ts = np.asarray(pf.packet_header(stamp, pkt.buf), np.int64) + rep * cycle_ns
                pf.set_field(pkt, "RANGE", np.ascontiguousarray(ranges[fid][:, cols]))
                pf.set_frame_id(pkt, (fids[0] + rep * len(fids) + k) % (pf.max_frame_id + 1))
                for i in range(cols.size):
                    pf.set_col_timestamp(pkt, i, int(ts[i]))
                pkt.host_timestamp = host_ns + rep * cycle_ns
                packets.append(pkt)
    pcap.record(packets, str(out), lidar_port=int(meta.info.config.udp_port_lidar or 7502))
    return len(packets)


def main(argv: Sequence[str] | None = None) -> int:
    from mooring.cell.attempts import start_pose
    from mooring.cell.config import replace
    from mooring.cell.idle import MAX_LATENCY_US, cpu_latency_bound
    from mooring.cell.live import live_sensor_attempt
    from mooring.cell.ouster import live_ouster_source, run_sensor_loop
    from mooring.cell.run import STAGES
    from mooring.cell.sensor_worker import SweepRecipe, sensor_perception
    from mooring.pipeline import MooringPipeline
    from perception.host import cpu_times, describe_since

    ap = argparse.ArgumentParser(prog="python -m mooring.cell.sensor_bench", description=__doc__.split("\n\n")[0])
    ap.add_argument("--capture", default=CAPTURE)
    ap.add_argument("--meta", default=META)
    ap.add_argument("--repeats", type=int, default=20, help="times the capture's frames are replayed")
    ap.add_argument("--method", default="3dfm", choices=("3dfm", "mfcm"))
    ap.add_argument("--seed", type=int, default=0, help="the implant's range noise")
    ap.add_argument("--keep", type=Path, help="also keep the implanted capture here")
    ap.add_argument("--worker", choices=("process", "thread"), default="process", help="where perception runs")
    ap.add_argument(
        "--min-window-deg",
        type=float,
        help="the aimed window's floor [deg] (the site's window_min_half_deg; its window_half_deg: a fixed window)",
    )
    ap.add_argument(
        "--rt-priority",
        type=int,
        default=0,
        help="run the loop's, the receiver's, the worker's and the replay's processes at this SCHED_FIFO "
        "priority (1-99; 0: the default scheduling), as a deployed cell's would run",
    )
    ap.add_argument(
        "--cpu-latency-us",
        type=int,
        help="hold the kernel's PM QoS CPU latency request at this bound [us] while the stream runs "
        "(/dev/cpu_dma_latency, root; 0: idle CPUs poll instead of halting; default: none)",
    )
    ap.add_argument(
        "--egm",
        action="store_true",
        help="the loop stepped by python -m controller.sim over EGM on 127.0.0.1 (default: its own 4 ms clock, a dry run)",
    )
    args = ap.parse_args(argv)
    if not 0 <= args.rt_priority <= 99:
        print(f"error: --rt-priority {args.rt_priority} must be within 0-99", file=sys.stderr)
        return 2
    if args.cpu_latency_us is not None and not 0 <= args.cpu_latency_us <= MAX_LATENCY_US:
        print(f"error: --cpu-latency-us {args.cpu_latency_us} must be within 0-{MAX_LATENCY_US}", file=sys.stderr)
        return 2
    capture, meta = str(resolve(args.capture)), str(resolve(args.meta))
    app = MooringPipeline.from_config()
    q_start = start_pose(app, None)
    site = app.config.cell
    loop = replace(site.loop, perception_latency_s=0.0)
    if args.min_window_deg is not None:
        loop = replace(loop, window_min_half_deg=args.min_window_deg)
    egm = app.config.controller.with_endpoint("127.0.0.1:0") if args.egm else None
    if egm is not None and abs(egm.cycle_s - loop.dt_s) > 1e-9:
        print(f"error: --egm needs controller.cycle_s ({egm.cycle_s:g} s) equal to cell.loop.dt_s ({loop.dt_s:g} s)",
              file=sys.stderr)  # fmt: skip
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        implanted = args.keep or Path(tmp) / "implanted.pcap"
        n = implanted_capture(app, capture, meta, q_start, implanted, args.repeats, args.seed)
        print(f"implanted capture: {n} lidar packets, {args.repeats} x the frames of {Path(capture).name}")
        started: list[subprocess.Popen[bytes]] = []

        sensor: list[tuple[str, int]] = []

        def start(*cmd: str) -> None:
            started.append(subprocess.Popen([sys.executable, "-m", *cmd], stdout=subprocess.DEVNULL,
                                            stderr=subprocess.PIPE))  # fmt: skip

        def replay(address: tuple[str, int]) -> None:
            start("perception.ouster.replay", str(implanted), "--meta", meta, "--port", str(address[1]))

        def listening(address: tuple[str, int]) -> None:  # the sensor's socket: replayed to at once, or
            sensor.append(address)  # with --egm once the controller is on its way
            if egm is None:
                replay(address)

        def controller(address: tuple[str, int]) -> None:  # the EGM sensor's socket is bound
            at = "deg:" + ",".join(f"{v:.12f}" for v in np.degrees(q_start))
            start("controller.sim", "--sensor", f"{address[0]}:{address[1]}", "--start", at, "--max-s", "60")
            if sensor:  # (none: the receiver did not start; the loop aborts on the sensor's failure)
                replay(sensor[0])

        source = live_ouster_source("udp://127.0.0.1:0", meta, loop, 8.0, listening)
        recipe = SweepRecipe(None, None, None, args.method, meta, tuple(map(float, q_start)))
        perception = sensor_perception(args.worker, app, recipe, loop)
        if args.rt_priority:  # after the warm-up: the stream's processes only (the receiver, the replay inherit it)
            worker = getattr(perception, "proc", None)
            try:
                for pid in (0, *(() if worker is None else (worker.pid,))):
                    os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(args.rt_priority))
            except (OSError, AttributeError) as exc:
                perception.close()
                print(f"error: --rt-priority {args.rt_priority} cannot be set here ({exc})", file=sys.stderr)
                return 2
            print(f"scheduling: the cell's processes at SCHED_FIFO priority {args.rt_priority}")
        if perception.warm_up is not None:
            print(f"warm-up: perception warmed up before the sensor is listened to: {perception.warm_up.describe()}")
        report = None
        qos = ExitStack()  # the idle CPUs' latency request, held until the stream's processes are stopped
        try:
            qos.enter_context(cpu_latency_bound(args.cpu_latency_us))
        except (OSError, ValueError) as exc:
            perception.close()
            print(f"error: --cpu-latency-us {args.cpu_latency_us} cannot be held here ({exc})", file=sys.stderr)
            return 2
        if args.cpu_latency_us is not None:
            print(f"idle: the CPUs' PM QoS latency request held at {args.cpu_latency_us} us")
        host_start = cpu_times()  # the host's accounting over the stream (its processes, the replay)
        try:
            if egm is None:
                run = run_sensor_loop(
                    app, source, loop, site.tracker, args.method, q_start, perception=perception, frames_at_start=True
                )
                result, late = run.result, np.asarray(run.late_ms)
            else:
                live, _ = live_sensor_attempt(
                    app, source, loop, site.tracker, args.method, q_start, egm, perception, controller, True
                )
                result, report, late = live.result, live.report, np.zeros(0)
        finally:
            qos.close()
            for p in started:
                p.kill()
                p.wait()
            host = describe_since(host_start)
    frames = result.frames
    meta_rate_hz, meta_columns = source.rate_hz, source.meta.columns
    dt = loop.dt_s
    lat, det_ms, det_cpu, stamp_ahead = [], [], [], []
    early = 0  # --egm: sweeps in before the controller's first cycle (they waited for the link)
    for f in frames:
        if f.latency_s is None or f.t_last_column_s is None:
            continue
        if egm is not None:  # on the host's clock: arrival -> the answer carrying the setpoint sent
            if f.t_last_column_s < 0.0 or f.stages_ms is None:
                early += f.t_last_column_s < 0.0
                continue
            sent = sum(f.stages_ms.values())
            lat.append(sent)
            stamp_ahead.append(1e3 * f.latency_s - sent)  # its time stamp, on the controller's clock
        else:  # to the setpoint's time stamp, the loop's lateness against the wall clock added
            i = int(round((f.t_last_column_s + f.latency_s) / dt)) - 1  # the step that made that setpoint
            lag = float(late[i]) * 1e-3 if 0 <= i < late.size else 0.0
            lat.append(1e3 * (f.latency_s + lag))
        det_ms.append(f.detect_ms)
        det_cpu.append(f.detect_cpu_ms if f.detect_cpu_ms is not None else float("nan"))
    found = sum(f.found for f in frames)
    accepted = sum(bool(f.accepted) for f in frames)
    dropped = sum(bool(f.reason and f.reason.startswith("not processed")) for f in frames)
    ahead = sum(bool(f.detected_ahead) for f in frames)
    spread = [f.clock_spread_ns for f in frames if f.clock_spread_ns is not None]
    widths = [f.window_columns for f in frames if f.window_columns]
    outcome = result.outcome
    ended = [t for t, e in outcome.events if e.startswith("abort")]
    t_stream = max((f.t_start_s for f in frames), default=0.0) + 1.0 / meta_rate_hz
    when = ""
    if ended:
        when = f" at t = {ended[0]:.2f} s, {'after' if ended[0] > t_stream else 'before'} the stream ended"
    print(
        f"frames {len(frames)}, bollard found in {found}, fused {len(lat)}, accepted {accepted}, "
        f"not processed {dropped} (perception busy), detected ahead of the loop's job {ahead}; "
        f"outcome {outcome.outcome or 'aborted'}"
        + (f" ({outcome.reason}){when}" if outcome.reason else "")
        + f"; the replayed stream lasted {t_stream:.2f} s"
    )
    if report is not None:
        answer = report.to_json()["answer_ms"]
        print(
            f"egm {'OK' if report.ok else 'FAILED'}{'' if report.ok else f' ({report.reason})'}: {report.cycles} "
            f"cycles answered, {report.lost_cycles} lost, {report.late_cycles} late, answer (receive -> send) "
            f"median {answer['p50'] or float('nan'):.3f} ms, p99 {answer['p99'] or float('nan'):.3f} ms; "
            f"{early} sweeps in before the controller's first cycle, not counted"
            + (f"; the setpoints' time stamps (the controller's clock) minus when they were sent: median "
               f"{np.median(stamp_ahead):.1f} ms" if stamp_ahead else "")
        )  # fmt: skip
    if lat:
        a = np.asarray(lat)
        print(
            f"latency arrival of the window's last packet -> first {'setpoint' if egm is None else 'EGM setpoint sent'} [ms]: "
            f"median {np.median(a):.1f}, "
            f"p99 {np.percentile(a, 99):.1f}, max {a.max():.1f} (targets <= 20 / <= 40); "
            f"detection median {np.median(det_ms):.1f} ms (its CPU time {np.nanmedian(det_cpu):.1f} ms)"
        )
    stages = [
        f.stages_ms
        for f in frames
        if f.stages_ms is not None and f.latency_s is not None and (egm is None or (f.t_last_column_s or 0.0) >= 0.0)
    ]
    if stages:
        parts = []
        for name in STAGES:
            v = np.asarray([st[name] for st in stages])
            parts.append(f"{name} {np.median(v):.1f} ({np.percentile(v, 99):.1f})")
        total = np.asarray([sum(st.values()) for st in stages])
        print(
            f"stages [ms], median (p99) over {len(stages)} frames: "
            + ", ".join(parts)
            + f"; arrival -> setpoint computed {np.median(total):.1f} ({np.percentile(total, 99):.1f}) on the wall clock"
            + (", then sent in that cycle's answer" if egm is not None else "")
        )
    tops = np.asarray([f.p_top_base for f in frames if f.accepted and f.p_top_base is not None])
    if tops.size:
        med = np.median(tops, axis=0)
        dev = 1e3 * np.linalg.norm(tops - med, axis=1)
        release = outcome.release_index
        print(
            f"measured head top (base frame), median of the accepted frames [m]: ({med[0]:.4f}, {med[1]:.4f}, "
            f"{med[2]:.4f}), {1e3 * np.linalg.norm(med - app.cell.p_base_head_top):.1f} mm from the implanted one; "
            f"largest deviation from the median {dev.max():.1f} mm"
            + ("" if release is None else f"; eye let go at t = {release * dt:.3f} s")
        )
    if widths:
        w = np.asarray(widths)
        print(
            f"window perception was given [columns of {meta_columns}]: median {np.median(w):.0f}, "
            f"min {w.min()}, max {w.max()}"
        )
    if spread:
        print(f"clock offset spread (median arrival delay above the smallest) median {np.median(spread) / 1e3:.0f} us")
    if late.size:
        print(
            f"loop lateness against the wall clock [ms]: median {np.median(late):.2f}, p99 {np.percentile(late, 99):.2f};"
            f" {int((late > 4.0).sum())} of {late.size} cycles more than one cycle late"
        )
    if host is not None:
        print(host)
    return 5 if report is not None and not report.ok else 0  # a failed link is the link's failure


if __name__ == "__main__":
    sys.exit(main())
