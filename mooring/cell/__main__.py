"""``python -m mooring.cell``: the mooring cell's closed loop, on the simulator or on recorded frames.

    python -m mooring.cell --source sim --sea-state moderate --seed 3 --json out/cell.json
    python -m mooring.cell --source sim --motion motion.csv
    python -m mooring.cell --source 'recording/*.pcd'         # with recording/frames.csv
    python -m mooring.cell --source run.mcap                  # a ROS 2 bag (.mcap or a .db3 folder)
    python -m mooring.cell --source capture.pcap --meta sensor.json   # an Ouster capture (the real sensor)
    python -m mooring.cell --source udp://192.168.1.10:7502 --meta sensor.json   # a live Ouster sensor
    python -m mooring.cell --source sim --egm 127.0.0.1:6510  # the loop stepped by the controller, live
    python -m mooring.cell --source sim --html out/cell.html  # the run animated (--preview: live, loopback)

Exit codes: 0 placed, 2 bad input, 3 no bollard seen, 4 aborted, 5 the controller link failed (reason on stderr).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from clikit.exits import ExitCode
from clikit.outputs import Outputs
from mooring.cell.config import replace, sea_state
from mooring.cell.errors import CellError
from mooring.cell.sea import resolve_sea_state
from mooring.preview.errors import PreviewError
from robots.errors import RobotError


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m mooring.cell", description=__doc__.split("\n")[0])
    p.add_argument(
        "--source",
        default="sim",
        help="'sim', a folder or glob of PCD files, a ROS 2 bag, or an Ouster capture (.pcap)",
    )
    p.add_argument("--meta", help="the Ouster sensor's metadata (JSON), with a .pcap or udp://HOST:PORT source")
    p.add_argument(
        "--worker",
        choices=("process", "thread"),
        default="process",
        help="udp:// source: perception in a worker process (default) or on a worker thread",
    )
    p.add_argument(
        "--sensor-timeout", type=float, default=1.0, help="udp:// source: seconds of silence before the abort (exit 5)"
    )
    p.add_argument(
        "--sea-state",
        default="moderate",
        help="calm | moderate | rough, or hs:HS[,TP] (JONSWAP of significant height HS [m], peak period TP [s], "
        "through the site's [cell.vessel]) (simulator)",
    )
    p.add_argument("--motion", help="a ship-motion CSV instead of a sea state (simulator)")
    p.add_argument("--seed", type=int, default=0, help="random phases of the sea, sensor noise (simulator)")
    p.add_argument("--method", default=None, help="mfcm | 3dfm (default: the configuration's)")
    p.add_argument("--config", default=None, help="site configuration (default config/mooring.toml)")
    p.add_argument("--robot", default=None, help="the arm (robots/<name>; default the site's), as for mooring.plan")
    p.add_argument("--cell", default=None, help="the cell (robots/cells/<name>; default the arm's own)")
    p.add_argument("--json", dest="json_out", help="write the log here")
    p.add_argument("--egm", help="[HOST:]PORT: stream the setpoints over EGM (controller; default: a dry run)")
    p.add_argument("--full-frame", action="store_true", help="wait for whole sweeps instead of the azimuth window")
    p.add_argument("--frame-rate", type=float, default=None, help="lidar sweeps per second (default: [cell.loop])")
    p.add_argument("--preview", action="store_true", help="serve the run's animation on 127.0.0.1 until Ctrl-C")
    p.add_argument("--html", help="write the run's animation as one self-contained page")
    return p


class _Refusal(Exception):
    pass


def main(
    argv: list[str] | None = None,
    *,
    on_egm_bound: Callable[[tuple[str, int]], None] | None = None,
    on_sensor_listening: Callable[[tuple[str, int]], None] | None = None,
) -> int:
    """The command; ``on_egm_bound`` gets the EGM sensor's bound (host, port) with ``--egm`` (port 0 picks a
    free one: a caller starting the controller needs to know it); ``on_sensor_listening`` the bound address
    of a ``udp://`` lidar source once it listens (a caller starting a replay needs to know when)."""
    args = _parser().parse_args(argv)
    try:
        # the pages are checked (and their temporary files opened) before the run
        from mooring.cell.view import output_path

        requested = {"--json": output_path("--json", args.json_out), "--html": output_path("--html", args.html)}
        inputs = tuple(Path(p) for p in (args.config, args.motion) if p)
        with Outputs(requested, inputs) as outputs:
            return _run(args, outputs, on_egm_bound, on_sensor_listening)
    except PreviewError as exc:
        from mooring.cell.view import preview_failure

        print(f"error: {exc}", file=sys.stderr)
        return preview_failure(exc)
    except _Refusal as exc:
        print(f"error: {exc}", file=sys.stderr)
        return int(ExitCode.BAD_INPUT)
    except _LinkUnavailable as exc:
        print(f"error: the controller link failed: {exc}", file=sys.stderr)
        return int(ExitCode.LINK_FAILED)
    except (CellError, RobotError, ValueError, OSError) as exc:  # RobotError: --robot/--cell not loadable
        print(f"error: {exc}", file=sys.stderr)
        return int(ExitCode.BAD_INPUT)


def _run(
    args: argparse.Namespace,
    outputs: Outputs,
    on_egm_bound: Callable[[tuple[str, int]], None] | None = None,
    on_sensor_listening: Callable[[tuple[str, int]], None] | None = None,
) -> int:
    from mooring.cell.attempts import judge_loop, loop_attempt, motion_for, sim_world, start_pose, tracker_for
    from mooring.cell.log import run_log, write_log
    from mooring.cell.ship import TabulatedMotion
    from mooring.config import ConfigFileError
    from mooring.pipeline import MooringPipeline

    if not args.sea_state.lower().startswith("hs:"):
        sea_state(args.sea_state)  # a bad name: refused before the site is loaded
    try:
        app = MooringPipeline.from_config(args.config, robot=args.robot, cell=args.cell)
        egm_cfg = app.config.controller.with_endpoint(args.egm) if args.egm else None
    except ConfigFileError as exc:
        raise _Refusal(str(exc)) from None
    sea = resolve_sea_state(args.sea_state, app.config.cell.vessel)
    site = app.config.cell  # the site file's [cell.loop] and [cell.tracker]
    rate = args.frame_rate if args.frame_rate is not None else site.loop.frame_rate_hz
    loop = replace(site.loop, frame_rate_hz=rate, window_processing=site.loop.window_processing and not args.full_frame)
    tracker = site.tracker
    method = args.method or app.config.app.method
    if method not in ("mfcm", "3dfm"):
        raise _Refusal(f"--method {method!r} is not mfcm or 3dfm.")
    if egm_cfg is not None:
        if abs(egm_cfg.cycle_s - loop.dt_s) > 1e-9:
            raise _Refusal(
                f"--egm needs controller.cycle_s ({egm_cfg.cycle_s:g} s) equal to cell.loop.dt_s ({loop.dt_s:g} s)."
            )
    live: Any = None  # with --egm: the LiveRun (the loop stepped by the controller's cycles)
    failure: Exception | None = None  # a live sensor's end (silent past --sensor-timeout, or refused packets)
    if args.source == "sim":
        motion = TabulatedMotion.from_csv(args.motion) if args.motion else motion_for(sea, args.seed)
        sim_config = None
        if args.meta is not None:  # simulate that sensor: its beams, size and stagger
            from perception.errors import PerceptionError
            from perception.sim import SimConfig

            if egm_cfg is not None:
                raise _Refusal("--egm with a simulated sensor of --meta is not supported yet.")
            try:
                sim_config = SimConfig.from_metadata(args.meta, frame_rate_hz=loop.frame_rate_hz)
            except (PerceptionError, ValueError) as exc:
                raise _Refusal(str(exc).rstrip(".") + ".") from None
        world = sim_world(app, motion, loop, args.seed, sim_config)
        q_start = start_pose(app, None if args.motion else sea)
        tracker = tracker_for(tracker, None if args.motion else sea)
        if egm_cfg is not None:
            from mooring.cell.live import live_sim_attempt

            bound = _egm_bound(on_egm_bound, egm_cfg.first_message_timeout_s, q_start)
            live = _link(lambda: live_sim_attempt(app, world, loop, tracker, method, q_start, egm_cfg, bound), egm_cfg)
            result = live.result
        else:
            result = loop_attempt(app, world, loop, tracker, method, None, q_start, None if args.motion else sea)
        truth = world.truth
    elif args.source.startswith("udp://"):
        from mooring.cell.ouster import live_ouster_source, run_sensor_loop

        if args.meta is None:
            raise _Refusal(f"--source {args.source} is a live Ouster sensor: give its metadata with --meta META.json.")
        live_loop = replace(loop, perception_latency_s=0.0)  # the real latency, not a modelled one

        def listening(address: tuple[str, int]) -> None:
            print(f"sensor   listening on udp://{address[0]}:{address[1]}", flush=True)
            if on_sensor_listening is not None:
                on_sensor_listening(address)

        sensor_live = live_ouster_source(args.source, args.meta, live_loop, args.sensor_timeout, listening)
        q_start = start_pose(app, None)
        from mooring.cell.sensor_worker import SweepRecipe, sensor_perception

        recipe = SweepRecipe(args.config, args.robot, args.cell, method, args.meta, tuple(map(float, q_start)))
        perception = sensor_perception(args.worker, app, recipe, live_loop)
        if perception.warm_up is not None:
            print(f"warm-up  perception warmed up before the sensor is listened to: {perception.warm_up.describe()}")
        if egm_cfg is not None:  # the loop stepped by the controller's cycles
            from mooring.cell.live import live_sensor_attempt

            bound = _egm_bound(on_egm_bound, egm_cfg.first_message_timeout_s, q_start)
            live, failure = _link(
                lambda: live_sensor_attempt(
                    app, sensor_live, live_loop, tracker, method, q_start, egm_cfg, perception, bound
                ),
                egm_cfg,
            )
            result = live.result
        else:
            run = run_sensor_loop(app, sensor_live, live_loop, tracker, method, q_start, perception=perception)
            result, failure = run.result, run.failure
        truth = None
    elif args.source.endswith(".pcap") or args.meta is not None:
        from mooring.cell.ouster import ouster_source
        from mooring.cell.run import run_loop

        if args.meta is None:
            raise _Refusal(f"--source {args.source} is an Ouster capture: give its metadata with --meta META.json.")
        if egm_cfg is not None:
            raise _Refusal("--egm with an Ouster source is not supported yet: run it as a dry run.")
        sensor = ouster_source(args.source, args.meta, loop)
        q_start = start_pose(app, None)
        result = run_loop(app, sensor, loop, tracker, method, q_start, None, recorded_joints=False)
        truth = None
    else:
        from mooring.cell.run import run_loop
        from mooring.cell.sources import open_source

        source, q_start = open_source(args.source, app.robot, loop)
        if egm_cfg is not None:
            from mooring.cell.live import live_attempt

            bound = _egm_bound(on_egm_bound, egm_cfg.first_message_timeout_s, q_start)
            live = _link(
                lambda: live_attempt(app, source, loop, tracker, method, q_start, egm_cfg, True, bound), egm_cfg
            )
            result = live.result
        else:
            result = run_loop(app, source, loop, tracker, method, q_start, None, recorded_joints=True)
        truth = None
    log = run_log(app, result, truth)
    if args.json_out:
        write_log(args.json_out, log)
    found = sum(f.found for f in result.frames)
    skipped = sum(bool(f.reason and f.reason.startswith("not processed")) for f in result.frames)
    lat = [f.latency_s for f in result.frames if f.latency_s is not None]
    age = [f.age_s for f in result.frames if f.age_s is not None]
    cyc = np.array(result.cycle_ms)
    print(f"outcome  {log['outcome']}" + (f": {log['reason']}" if log["reason"] else ""))
    ri = log["release_index"]
    release = "never" if ri is None else f"t = {log['t'][ri]:.3f} s (sample {ri})"
    print(f"release  {release}")
    print(
        f"frames   {len(result.frames)}, bollard found in {found}"
        + (f", {skipped} not processed (perception busy)" if skipped else "")
        + f"; latency last column -> setpoint median "
        f"{1e3 * np.median(lat) if lat else float('nan'):.1f} ms ({'window' if loop.window_processing else 'full sweep'}), "
        f"age of the bollard's columns then {1e3 * np.median(age) if age else float('nan'):.1f} ms"
    )
    if len(cyc):  # none when the controller never came (--egm)
        print(f"cycle    median {np.median(cyc):.3f} ms, p99 {np.percentile(cyc, 99):.3f} ms over {len(cyc)} cycles")
    if truth is not None:
        j = judge_loop(app, result)
        miss = "n/a" if j.miss_m is None else f"{1e3 * j.miss_m:.1f} mm"
        rms = "n/a" if j.tracking_rms_m is None else f"{1e3 * j.tracking_rms_m:.1f} mm"
        print(
            f"truth    eye-to-axis miss at release {miss}; contact while held: {'YES' if j.contact else 'no'}; "
            f"smallest clearance level with the head {1e3 * j.min_clearance_m:.1f} mm; "
            f"eye off the moving axis over the descent {rms} RMS (where the arm was)"
        )
    if result.lag_s:
        print(f"arm      lag read online {1e3 * result.lag_s[-1][1]:.1f} ms (commanded -> where the arm was)")
    if args.preview or args.html:
        from mooring.cell.view import show
        from perception.evaluation.jsonable import jsonable

        show(jsonable(log), app, outputs.get("--html"), live=args.preview)  # the log as --json writes it
    if live is not None:
        print(_egm_line(live.report))
        if not live.report.ok:
            print(f"error: the controller link failed: {live.report.reason}", file=sys.stderr)
            return int(ExitCode.LINK_FAILED)
    if failure is not None:
        from perception.ouster import SensorSilent

        print(f"mooring.cell: the sensor link failed: {failure}", file=sys.stderr)
        return int(ExitCode.LINK_FAILED if isinstance(failure, SensorSilent) else ExitCode.BAD_INPUT)
    if log["outcome"] == "placed":
        return int(ExitCode.OK)
    if found == 0:
        return int(ExitCode.NOT_FOUND)
    print(f"error: aborted: {log['reason']}", file=sys.stderr)
    return int(ExitCode.NO_PLAN)


class _LinkUnavailable(Exception):
    """The EGM sensor could not bind its address (exit 5)."""


def _egm_bound(
    on_bound: Callable[[tuple[str, int]], None] | None, wait_s: float, q_start_rad: np.ndarray
) -> Callable[[tuple[str, int]], None]:
    """Says where the sensor listens and where the arm must stand [deg], then calls ``on_bound``."""
    start = "deg:" + ",".join(f"{v:.6f}" for v in np.degrees(q_start_rad))

    def bound(address: tuple[str, int]) -> None:
        print(
            f"egm      listening on {address[0]}:{address[1]} for the controller (up to {wait_s:g} s); "
            f"the arm must stand at {start}",
            flush=True,
        )
        if on_bound is not None:
            on_bound(address)

    return bound


def _link(attempt: Callable[[], Any], cfg: Any) -> Any:
    """Run the live attempt; a failure to bind is the link's failure (exit 5), not bad input."""
    try:
        return attempt()
    except OSError as exc:
        raise _LinkUnavailable(f"cannot listen on {cfg.host}:{cfg.port}: {exc.strerror or exc}") from None


def _egm_line(rep: Any) -> str:
    """The stream's summary: cycles, samples (the live loop's length is not known up front), the answer
    time per cycle (receive -> answer, the loop's step included), lost/late cycles, the tracking."""
    answer = rep.to_json()["answer_ms"]
    timing = "" if answer["p50"] is None else f", answer median {answer['p50']:.3f} ms, p99 {answer['p99']:.3f} ms"
    total = "live" if rep.samples_total is None else str(rep.samples_total)
    return (
        f"egm      {'OK' if rep.ok else 'FAILED'}: {rep.cycles} cycles, {rep.samples_sent} samples ({total}), "
        f"{rep.lost_cycles} lost, {rep.late_cycles} late, tracking <= {rep.max_tracking_error_deg:.3f} deg{timing}"
    )


if __name__ == "__main__":
    raise SystemExit(main())
