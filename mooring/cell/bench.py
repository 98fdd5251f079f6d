"""Per-cycle timing of the loop: prediction + IK + Ruckig + checks, on the 4 ms path.

    python -m mooring.cell.bench --seeds 2
    python -m mooring.cell.bench --live --seeds 2 --sea-states calm moderate
    python -m mooring.cell.bench --live --seeds 2 --worker thread   # as before: perception on a thread
    python -m mooring.cell.bench --wake-delay

``--live``: the whole cell (simulated lidar, perception in its worker process or, with ``--worker
thread``, on a worker thread, tracker, motion) stepped by
the loopback controller simulator over EGM (``controller.sim`` in its own process, as a
controller is), and prints the answer time per cycle (the EgmRobot's receipt to the EgmSensor's send, the
loop's step included), the step alone, the controller's period, the late and lost cycles and the frames'
latency (last column used -> first setpoint reflecting it) on the loop's clock. Each attempt runs in
real time. ``--wake-delay``: how late a thread wakes from a 2 ms sleep while another thread runs the
simulated lidar's ray cast or the detection (the interpreter's lock, what the live cycle waits for), and
while the worker process runs both, frame after frame (as live).

Runs whole placements per sea state and seed with the real tracker fed by noisy 10 Hz measurements of
the true (simulated) bollard, without perception (its cost is per frame, not per cycle:
``python -m perception.bench``), with the arm following through the site's lag model, the loop reading
that lag online and, for the first ``BLIND_S`` seconds, nothing seen so that the search's looks run; it
prints the median, p99 and max of each stage and of the cycle [ms] (targets: cycle median <= 1 ms,
p99 <= 4 ms). Wall clock on this machine, shared by others; "cpu" is the cycle's own processor time
(``time.thread_time``), what the wall clock would be without the other jobs' preemptions.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from typing import Any, Literal

import numpy as np

import robots
from mooring.cell.config import SEA_STATES, LoopConfig, TrackerConfig, sea_state
from mooring.cell.motion import OnlinePlacement
from mooring.cell.sea import resolve_sea_state
from mooring.cell.ship import Ship
from mooring.cell.tracker import BollardTracker, Measurement
from mooring.cell.vessel import VesselConfig
from planning.config import load_config
from planning.task import nominal_bollard
from robots.cell import load_cell
from robots.following import ArmFollower, FollowingConfig, LagReader

LiveWorker = Literal["process", "thread"]
BLIND_S = 2.0  # the offline bench's bollard is not seen for this long: the search runs first [s]


def run(
    sea: str, seed: int, sigma_m: float = 0.006, blind_s: float = BLIND_S
) -> tuple[dict[str, list[float]], str | None]:
    """One whole placement's cycles in ``sea`` for ``seed``, timed per stage [s]: the arm follows the
    commanded samples with the site's lag model (``[controller.following]``, :class:`ArmFollower`), the
    loop reads that lag online (:class:`LagReader`, timed as the stage "lag") and predicts through it,
    and the bollard is not seen for the first ``blind_s`` [s], so that the search's looks run (out to the
    sea's horizontal bounds, as the simulator's attempts); then noisy 10 Hz measurements of the truth."""
    from mooring.cell.attempts import motion_for, search_radius_m, tracker_for
    from mooring.cell.run import LAG_EVERY, LAG_MAX_S, LAG_WINDOW_S

    robot = robots.load("abb_irb4600")
    cell = load_cell()
    planning = load_config()
    sea_motion = resolve_sea_state(sea, VesselConfig())
    loop = LoopConfig(search_radius_m=search_radius_m(sea_motion, cell.p_base_head_top))
    ship = Ship(motion_for(sea_motion, seed))
    rng = np.random.default_rng(seed)
    tracker = BollardTracker(tracker_for(TrackerConfig(), sea_motion))
    op = OnlinePlacement(robot, cell, nominal_bollard(cell), planning, loop, robot.q_observe)
    arm = ArmFollower(FollowingConfig(), loop.dt_s, robot.q_observe)
    lag = LagReader(loop.dt_s, LAG_EVERY, LAG_WINDOW_S, LAG_MAX_S)
    stages: dict[str, list[float]] = {k: [] for k in ("predict", "ik", "ruckig", "checks", "lag", "cycle", "cpu")}
    next_frame = blind_s
    while op.phase != "done" and op.t_s < 40.0:
        if op.t_s >= next_frame + loop.perception_latency_s:
            p, up = ship.bollard_in_base(np.array([next_frame]), cell.p_base_head_top, np.array([0.0, 0.0, 1.0]))
            tracker.update(Measurement(next_frame, p[0] + rng.normal(0.0, sigma_m, 3), up[0], sigma_m))
            next_frame += 1.0 / loop.frame_rate_hz
        c0, t0 = time.perf_counter(), time.thread_time()
        pred = tracker.predict(op.t_s + loop.dt_s + lag.lag_s) if tracker.initialized else None
        c1 = time.perf_counter()
        sample = op.step(pred)
        c2 = time.perf_counter()
        lag.add(sample.t_s, sample.q, arm.step(sample.q))
        c3, t3 = time.perf_counter(), time.thread_time()
        stages["predict"].append(c1 - c0)
        for k in ("ik", "ruckig", "checks"):
            stages[k].append(op.stage_s[k])
        stages["lag"].append(c3 - c2)
        stages["cycle"].append(c3 - c0)
        stages["cpu"].append(t3 - t0)  # the cycle's own processor time: the wall clock less preemption
    looks = sum(e.startswith("look:") for _, e in op.result.events)
    return stages, f"{op.result.outcome} after {looks} looks"


def live_run(sea: str, seed: int, worker: LiveWorker = "process", nice: int | None = None) -> dict[str, object]:
    """One live attempt against the simulator in a subprocess; its timings and outcome."""
    import subprocess
    import sys

    from mooring.cell import live
    from mooring.cell.attempts import motion_for, sim_world, start_pose, tracker_for
    from mooring.pipeline import MooringPipeline

    app = MooringPipeline.from_config(None)
    site = app.config.cell
    sea_motion = resolve_sea_state(sea, site.vessel)
    world = sim_world(app, motion_for(sea_motion, seed), site.loop, seed)
    q0 = start_pose(app, sea_motion)
    cfg = app.config.controller.with_endpoint("127.0.0.1:0")
    start = "deg:" + ",".join(f"{v:.12f}" for v in np.degrees(q0))
    procs: list[subprocess.Popen[bytes]] = []

    def start_controller(address: tuple[str, int]) -> None:
        cmd = [
            sys.executable,
            "-m",
            "controller.sim",
            "--sensor",
            f"{address[0]}:{address[1]}",
            "--start",
            start,
        ]
        procs.append(subprocess.Popen(cmd, stdout=subprocess.DEVNULL))

    try:
        nice_ = live.WORKER_NICE if nice is None else nice
        tracker = tracker_for(site.tracker, sea_motion)
        run = live.live_sim_attempt(app, world, site.loop, tracker, "3dfm", q0, cfg, start_controller, worker, nice_)
    finally:
        for proc in procs:
            proc.wait(timeout=60)
    rep, res = run.report, run.result
    return {
        "answer": rep.answer_s,
        "step": [1e-3 * c for c in res.cycle_ms],
        "period": rep.period_s,
        "latency": [f.latency_s for f in res.frames if f.latency_s is not None],
        "detect": [1e-3 * f.detect_ms for f in res.frames if np.isfinite(f.detect_ms)],
        "cycles": rep.cycles,
        "late": rep.late_cycles,
        "lost": rep.lost_cycles,
        "skipped": sum(bool(f.reason and f.reason.startswith("not processed")) for f in res.frames),
        "frames": len(res.frames),
        "outcome": f"{sea}/{seed}: {res.outcome.outcome}"
        + ("" if rep.ok else f" (link: {rep.fault})")
        + (f" ({res.outcome.reason})" if rep.ok and res.outcome.outcome != "placed" else ""),
    }


def live_main(seeds: int, sea_states: list[str], worker: LiveWorker = "process", nice: int | None = None) -> int:
    import os

    load0 = ", ".join(f"{v:.1f}" for v in os.getloadavg())
    total: dict[str, list[float]] = {}
    counts = {"cycles": 0, "late": 0, "lost": 0, "skipped": 0, "frames": 0}
    outcomes = []
    for sea in sea_states:
        for seed in range(seeds):
            r = live_run(sea, seed, worker, nice)
            outcomes.append(str(r["outcome"]))
            for k in ("answer", "step", "period", "latency", "detect"):
                total.setdefault(k, []).extend(r[k])  # type: ignore[arg-type]
            for k in counts:
                counts[k] += int(r[k])  # type: ignore[call-overload]
    load = ", ".join(f"{v:.1f}" for v in os.getloadavg())
    print(f"machine  {os.cpu_count()} cores, load average {load0} before, {load} after (1, 5, 15 min)")
    from mooring.cell.live import WORKER_NICE

    niceness = f" at niceness {WORKER_NICE if nice is None else nice}" if worker == "process" else ""
    print(f"worker   perception on a {worker}{niceness}")
    print(f"live     {counts['cycles']} answered cycles ({', '.join(outcomes)})")
    cyc = max(counts["cycles"], 1)
    print(
        f"cycles   late {counts['late']} ({100 * counts['late'] / cyc:.2f} %), lost {counts['lost']}; frames "
        f"{counts['frames']}, {counts['skipped']} not processed (perception busy)"
    )
    print(f"{'[ms]':30s} {'median':>8s} {'p99':>8s} {'max':>8s}")
    names = {
        "answer": "answer (EgmRobot -> EgmSensor)",
        "step": "loop step alone",
        "period": "controller period (rx)",
        "detect": f"detection ({worker})",
        "latency": "latency last column -> setpoint",
    }
    for k, name in names.items():
        a = 1e3 * np.array(total.get(k, [np.nan]))
        print(f"{name:30s} {np.median(a):8.3f} {np.percentile(a, 99):8.3f} {a.max():8.3f}")
    return 0


def wake_delay_ms(work: Callable[[], object] | None, n: int = 300, sleep_s: float = 0.002) -> np.ndarray:
    """How late [ms] this thread wakes from ``sleep_s`` sleeps while another thread runs ``work`` in a loop
    (None: nothing): the wait for the interpreter's lock a live cycle sees beside the perception worker."""
    import threading

    stop = threading.Event()

    def loop() -> None:
        while work is not None and not stop.is_set():
            work()

    thread = threading.Thread(target=loop)
    thread.start()
    late = []
    try:
        for _ in range(n):
            t0 = time.perf_counter()
            time.sleep(sleep_s)
            late.append(time.perf_counter() - t0 - sleep_s)
    finally:
        stop.set()
        thread.join()
    return 1e3 * np.array(late)


def wake_delay_process_ms(perception: Any, jobs: list[Any], n: int = 300, sleep_s: float = 0.002) -> np.ndarray:
    """How late [ms] this thread wakes from ``sleep_s`` sleeps while the worker process runs ``jobs`` (ray
    cast and detection) one after another, handed over and collected between the sleeps as the live loop
    does."""
    late = []
    k = 0
    for _ in range(n):
        t0 = time.perf_counter()
        time.sleep(sleep_s)
        late.append(time.perf_counter() - t0 - sleep_s)
        perception.completed()
        if perception.in_flight == 0:
            perception.submit(jobs[k % len(jobs)])
            k += 1
    return 1e3 * np.array(late)


def wake_main() -> int:
    """The wake-up delay beside the simulated lidar's ray cast and beside the detection (calm, seed 0)."""
    from mooring.cell.attempts import motion_for, sim_world, start_pose
    from mooring.cell.frames import FrameJob, JointHistory, PlanKey
    from mooring.cell.measure import process_frame
    from mooring.cell.run import SimSource
    from mooring.cell.sensor import window_columns
    from mooring.cell.worker import ProcessPerception, SimRecipe, WorkerRecipe
    from mooring.pipeline import MooringPipeline

    app = MooringPipeline.from_config(None)
    loop = app.config.cell.loop
    world = sim_world(app, motion_for(sea_state("calm"), 0), loop, 0)
    q0 = start_pose(app, sea_state("calm"))
    cols = window_columns(-0.5 * np.pi, loop.window_half_deg, world.lidar.config)

    def still(t: np.ndarray) -> np.ndarray:
        return np.tile(q0, (len(np.atleast_1d(t)), 1))

    scan = world.lidar.frame(0.0, cols, still).scan
    depth = float(app.perception.config.roi.expected_depth_m)
    cases: dict[str, Callable[[], object] | None] = {
        "nothing": None,
        "ray cast (simulated lidar)": lambda: world.lidar.frame(0.0, cols, still),
        "detection (3dfm)": lambda: process_frame(app, scan, 0.0, still, "3dfm", depth),
    }
    print(
        f"wake-up delay [ms] of a 2 ms sleep, beside another thread running ... (switch interval {1e3 * sys.getswitchinterval():g} ms)"
    )
    for name, work in cases.items():
        a = wake_delay_ms(work)
        print(f"{name:28s} median {np.median(a):6.2f}  p99 {np.percentile(a, 99):6.2f}  max {a.max():6.2f}")
    n_frames = 40
    source = SimSource(world.lidar, loop, n_frames)
    hist = JointHistory(np.array([0.0]), q0[None, :])
    jobs = []
    for k in range(n_frames):
        key = PlanKey(k, None, loop.window_processing)
        planned = source.plan(*key)
        assert planned is not None
        jobs.append(FrameJob(planned, hist, planned.t_ready_s, app.cell.p_base_head_top, key))
    recipe = WorkerRecipe.of(app, "3dfm", loop, q0, SimRecipe(motion_for(sea_state("calm"), 0), 0, n_frames))
    with ProcessPerception(recipe) as worker:
        a = wake_delay_process_ms(worker, jobs)
    name = "both, in the worker process"
    print(f"{name:28s} median {np.median(a):6.2f}  p99 {np.percentile(a, 99):6.2f}  max {a.max():6.2f}")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m mooring.cell.bench", description=__doc__.split("\n")[0])
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--sea-states", nargs="+", default=list(SEA_STATES), help="calm | moderate | rough | hs:HS[,TP]")
    p.add_argument("--live", action="store_true", help="the live cell against the loopback controller simulator")
    p.add_argument("--wake-delay", action="store_true", help="a thread's wake-up delay beside perception's work")
    p.add_argument("--worker", choices=["process", "thread"], default="process", help="--live: where perception runs")
    p.add_argument("--worker-nice", type=int, default=None, help="--live: the process's niceness (default: live's)")
    args = p.parse_args(argv)
    if args.seeds < 1:
        p.error(f"--seeds must be at least 1, not {args.seeds}")
    for sea in args.sea_states:
        try:
            resolve_sea_state(sea, VesselConfig())  # a bad name or height: refused before anything runs
        except ValueError as exc:
            p.error(str(exc))
    if args.wake_delay:
        return wake_main()
    if args.live:
        return live_main(args.seeds, args.sea_states, args.worker, args.worker_nice)
    total: dict[str, list[float]] = {}
    outcomes = []
    for sea in args.sea_states:
        for seed in range(args.seeds):
            stages, outcome = run(sea, seed)
            outcomes.append(f"{sea}/{seed}: {outcome}")
            for k, v in stages.items():
                total.setdefault(k, []).extend(v)
    print(f"{len(total['cycle'])} cycles ({', '.join(outcomes)})")
    print(f"{'stage':8s} {'median':>8s} {'p99':>8s} {'max':>8s}  [ms]")
    for k, v in total.items():
        a = 1e3 * np.array(v)
        print(f"{k:8s} {np.median(a):8.3f} {np.percentile(a, 99):8.3f} {a.max():8.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
