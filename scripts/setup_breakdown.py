"""Where the one-shot ``mooring.plan``'s set-up goes: each step's CPU and wall time, median over fresh runs.

    .venv/bin/python scripts/setup_breakdown.py [--runs 5]

Each run is a fresh interpreter that takes the set-up's steps one at a time, in the order ``mooring.plan``
meets them (the site configuration, the bollard model and templates from the artefact cache, the default
arm and cell): numba's import, the scipy.linalg import numba's BLAS check makes, numba's one-time typing
set-up (what loading the first compiled kernel triggers), the kernels from numba's cache, Pinocchio and
coal, the rest of the pipeline's modules, and the building steps. Then the interpreter's own exit, timed
from outside: ``sys.exit`` (what ``mooring.plan`` did) against ``os._exit`` (what it does now). Run
``make setup`` (or one plan) first, so the caches are warm. Times are this process's CPU [ms]
(``process_time``) and wall clock [ms]; on a shared machine the CPU figures are the steadier ones.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, os, sys, time
steps = []
def step(name, run):
    c, w = time.process_time(), time.perf_counter()
    run()
    steps.append((name, 1e3 * (time.process_time() - c), 1e3 * (time.perf_counter() - w)))
def imports():
    import numpy, mooring.plan  # noqa: F401  (what the CLI loads before its timers)
def numba_import():
    import numba  # noqa: F401
def blas():
    import scipy.linalg.cython_blas  # noqa: F401
def typing_setup():
    from numba.core.registry import cpu_target
    cpu_target.target_context.refresh()
def kernels():
    from perception._kernels import warm_up
    warm_up()
def pinocchio():
    import coal, pinocchio  # noqa: F401
def modules():
    import mooring.pipeline  # noqa: F401
state = {}
def config():
    from mooring.config import load_config
    state["config"] = load_config(None)
def perception():
    from perception.pipeline import BollardPerception
    app = state["config"].app
    template = app.path(app.calibration_template) if app.calibration_template else None
    BollardPerception.from_config(state["config"].perception, calibration=template)
def arm():
    from mooring.arms import arm_planning, load_arm
    app = state["config"].app
    load_arm(app.robot, app.cell, app.path(app.robot_config) if app.robot_config else None)
    arm_planning(app.robot, state["config"].source)
for name, run in [
    ("interpreter's numpy + the CLI's modules", imports),
    ("import numba", numba_import),
    ("scipy.linalg (numba's BLAS check)", blas),
    ("numba's typing set-up (first kernel)", typing_setup),
    ("the kernels from numba's cache", kernels),
    ("import pinocchio, coal", pinocchio),
    ("the pipeline's other modules", modules),
    ("site configuration", config),
    ("bollard model, templates (cache)", perception),
    ("arm, cell, planning settings", arm),
]:
    step(name, run)
print(json.dumps(steps), flush=True)
print(time.time(), flush=True)
if sys.argv[-1] == "_exit":
    os._exit(0)
sys.exit(0)
"""


def run_child(exit_mode: str) -> tuple[list[tuple[str, float, float]], float]:
    """One fresh interpreter: its steps ``(name, cpu_ms, wall_ms)`` and the time from its last step to
    the process's end [ms]."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, exit_mode], cwd=REPO, env=env, capture_output=True, text=True, check=False
    )
    end = time.time()
    if proc.returncode != 0:
        sys.exit(f"error: the measuring interpreter failed: {proc.stderr.strip()[-300:]}")
    lines = proc.stdout.strip().splitlines()
    return [tuple(s) for s in json.loads(lines[-2])], 1e3 * (end - float(lines[-1]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5, help="fresh interpreters of each exit kind")
    args = ap.parse_args()
    if args.runs < 1:
        print("error: --runs must be at least 1", file=sys.stderr)
        return 2
    runs: dict[str, list[tuple[list[tuple[str, float, float]], float]]] = {"sys.exit": [], "_exit": []}
    for _ in range(args.runs):
        for mode in runs:  # alternating, so a burst of other load falls on both
            runs[mode].append(run_child(mode))
    steps = [s for r in runs.values() for s, _ in r]
    print(f"{args.runs * 2} fresh interpreters; load {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    print(f"{'step':<42s} {'cpu [ms]':>9s} {'wall [ms]':>10s}")
    total_cpu = total_wall = 0.0
    for k, (name, _, _) in enumerate(steps[0]):
        cpu = statistics.median(s[k][1] for s in steps)
        wall = statistics.median(s[k][2] for s in steps)
        total_cpu += cpu
        total_wall += wall
        print(f"{name:<42s} {cpu:9.1f} {wall:10.1f}")
    print(f"{'sum of the medians':<42s} {total_cpu:9.1f} {total_wall:10.1f}")
    for mode, label in (("sys.exit", "exit by sys.exit (finalisation)"), ("_exit", "exit by os._exit")):
        print(f"{label:<42s} {'':>9s} {statistics.median(t for _, t in runs[mode]):10.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
