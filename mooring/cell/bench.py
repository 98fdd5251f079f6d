"""Per-cycle timing of the loop: prediction + IK + Ruckig + checks, on the 4 ms path.

    python -m mooring.cell.bench --seeds 2

Runs whole placements per sea state and seed with the real tracker fed by noisy 10 Hz measurements of
the true (simulated) bollard, without perception (its cost is per frame, not per cycle:
``python -m perception.bench``), and prints the median, p99 and max of each stage and of the cycle
[ms] (targets: cycle median <= 1 ms, p99 <= 4 ms). Wall clock on this machine, shared by others.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import robots
from mooring.cell.config import SEA_STATES, LoopConfig, TrackerConfig, sea_state
from mooring.cell.motion import OnlinePlacement
from mooring.cell.ship import Ship, WaveMotion
from mooring.cell.tracker import BollardTracker, Measurement
from planning.config import load_config
from planning.task import nominal_bollard
from robots.cell import load_cell


def run(sea: str, seed: int, sigma_m: float = 0.006) -> tuple[dict[str, list[float]], str | None]:
    robot = robots.load("abb_irb4600")
    cell = load_cell()
    planning = load_config()
    loop = LoopConfig()
    ship = Ship(WaveMotion.from_sea_state(sea_state(sea), seed))
    rng = np.random.default_rng(seed)
    tracker = BollardTracker(TrackerConfig())
    op = OnlinePlacement(robot, cell, nominal_bollard(cell), planning, loop, robot.q_observe)
    stages: dict[str, list[float]] = {"predict": [], "ik": [], "ruckig": [], "checks": [], "cycle": []}
    next_frame = 0.0
    while op.phase != "done" and op.t_s < 40.0:
        if op.t_s >= next_frame + loop.perception_latency_s:
            p, up = ship.bollard_in_base(np.array([next_frame]), cell.p_base_head_top, np.array([0.0, 0.0, 1.0]))
            tracker.update(Measurement(next_frame, p[0] + rng.normal(0.0, sigma_m, 3), up[0], sigma_m))
            next_frame += 1.0 / loop.frame_rate_hz
        c0 = time.perf_counter()
        pred = tracker.predict(op.t_s + loop.dt_s) if tracker.initialized else None
        c1 = time.perf_counter()
        op.step(pred)
        c2 = time.perf_counter()
        stages["predict"].append(c1 - c0)
        for k in ("ik", "ruckig", "checks"):
            stages[k].append(op.stage_s[k])
        stages["cycle"].append(c2 - c0)
    return stages, op.result.outcome


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m mooring.cell.bench", description=__doc__.split("\n")[0])
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--sea-states", nargs="+", default=list(SEA_STATES))
    args = p.parse_args(argv)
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
