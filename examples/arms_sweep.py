"""Every arm on simulated scans of its own cell: how often it plans, and how far the bollard found is off.

    .venv/bin/python examples/arms_sweep.py [--seeds 5] [--robots ur5 ur10 panda abb_irb4600]

Per arm: the bollard at its cell's nominal place and moved by 5 cm two ways, turned 0-80 degrees, each
scanned with ``--seeds`` noise seeds from the arm's observation pose (``mooring.scene``'s simulation), then
perceived and planned by ``MooringPipeline`` as ``mooring.plan --robot`` does. Prints the plans made, the
head-top centroid's error in the base frame (median / max, [mm]) and the plan durations [s].
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from mooring.pipeline import MooringPipeline  # noqa: E402
from mooring.scene import simulate_cell_scan  # noqa: E402
from perception.model import load_bollard_model  # noqa: E402

OFFSETS_XY_M = ((0.0, 0.0), (0.05, -0.03), (-0.03, 0.04))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--robots", nargs="+", default=["ur5", "ur10", "panda", "abb_irb4600"])
    args = ap.parse_args()
    print(f"{'robot':12s} {'cell':8s} {'plans':>7s} {'error median/max [mm]':>22s} {'duration min-max [s]':>21s}")
    for name in args.robots:
        pipeline = MooringPipeline.from_config(robot=name)
        robot, cell = pipeline.robot, pipeline.cell
        model = load_bollard_model(pipeline.config.perception.bollard)
        errors, durations, refusals = [], [], []
        for k, offset in enumerate(OFFSETS_XY_M):
            for seed in range(args.seeds):
                yaw = np.radians(20.0 * ((seed + k) % 5))
                sim = simulate_cell_scan(robot, cell, model, robot.q_observe, offset, yaw, seed=seed)
                result = pipeline.run(sim.scan, sim.q)
                if result.target is not None:
                    errors.append(1e3 * float(np.linalg.norm(result.target.p_base - sim.p_base_top_centroid)))
                if result.plan is not None:
                    durations.append(result.plan.trajectory.duration_s)
                else:
                    refusals.append(str(result.plan_error or result.detection.reason))
        n = len(OFFSETS_XY_M) * args.seeds
        err = f"{np.median(errors):.1f} / {np.max(errors):.1f}" if errors else "-"
        dur = f"{min(durations):.2f}-{max(durations):.2f}" if durations else "-"
        print(f"{name:12s} {cell.name:8s} {len(durations):3d}/{n:<3d} {err:>22s} {dur:>21s}")
        for reason in sorted(set(refusals)):
            print(f"    refused: {reason}")


if __name__ == "__main__":
    main()
