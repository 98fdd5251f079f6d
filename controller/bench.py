"""Cycle timing of the EGM link on this machine: ``python -m controller.bench [--seconds 5]``.

Streams a smooth synthetic plan (all six joints, within the IRB 4600's limits) to the loopback simulator
running as a separate process, as a controller is, and prints p50/p99/max of the cycle period (the
sensor's receive interval and the simulator's send interval), the round trip (the simulator's send to the
sensor's answer), the late and lost cycle rates, and the streamed setpoints' deviation from the plan.
Nothing is asserted: this is a measurement; the tests judge rates.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from controller.config import ControllerConfig
from controller.setpoints import Setpoints
from controller.streamer import EgmStreamer
from controller.supervision import stats_ms

START_DEG = np.array([0.0, -12.7, 27.6, 0.0, 75.1, 90.0])  # the observation pose of robots/abb_irb4600


def synthetic_plan(duration_s: float, dt_s: float = 0.004) -> Setpoints:
    """Rest to rest through a smooth excursion (minimum-jerk blend of a sine sweep) [deg, deg/s]."""
    t = np.arange(0.0, duration_s + 1e-9, dt_s)
    s = t / duration_s
    amplitude = np.array([25.0, 15.0, -15.0, 40.0, -25.0, 60.0])
    shape = np.sin(np.pi * s) ** 2  # 0 -> 1 -> 0, zero slope at both ends
    dshape = 2 * np.pi / duration_s * np.sin(np.pi * s) * np.cos(np.pi * s)
    q = START_DEG + shape[:, None] * amplitude
    qd = dshape[:, None] * amplitude
    return Setpoints(q_deg=q, qd_deg_s=qd, dt_s=dt_s)


def _fmt(name: str, st: dict) -> str:
    if st["p50"] is None:
        return f"{name:<28} (none)"
    return f"{name:<28} p50 {st['p50']:7.3f}   p99 {st['p99']:7.3f}   max {st['max']:7.3f} ms"


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m controller.bench", description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="plan duration [s] (default 5, like a mooring plan)")
    args = ap.parse_args(argv)
    if not 0.1 <= args.seconds <= 600:
        print("error: --seconds must lie in [0.1, 600]", file=sys.stderr)
        return 2
    plan = synthetic_plan(args.seconds)
    cfg = ControllerConfig(port=0, first_message_timeout_s=20.0)
    with tempfile.TemporaryDirectory() as tmp, EgmStreamer(plan, cfg) as streamer:
        host, port = streamer.address
        record = Path(tmp) / "sim.json"
        start = "deg:" + ",".join(f"{v:.6f}" for v in plan.q_deg[0])
        sim = subprocess.Popen(
            [sys.executable, "-m", "controller.sim", "--sensor", f"{host}:{port}", "--start", start,
             "--record", str(record)],
            stdout=subprocess.DEVNULL,
        )  # fmt: skip
        try:
            report = streamer.run()
        finally:
            sim.wait(timeout=30)
        doc = json.loads(record.read_text())
    received = np.array([r[2] for r in doc["received"]])
    n = min(len(received), len(plan))
    deviation = float(np.abs(received[:n] - plan.q_deg[:n]).max()) if n else float("nan")
    load = ", ".join(f"{v:.1f}" for v in os.getloadavg())
    print(f"machine  {os.cpu_count()} cores, load average {load} (1, 5, 15 min)")
    print(f"plan     {len(plan)} setpoints ({args.seconds:g} s at 4 ms); stream {'OK' if report.ok else report.reason}")
    print(_fmt("cycle period (sensor rx)", stats_ms(report.period_s)))
    print(_fmt("cycle period (sim tx)", doc["period_ms"]))
    print(_fmt("round trip (sim tx -> rx)", doc["rtt_ms"]))
    print(_fmt("sensor answer (rx -> tx)", stats_ms(report.answer_s)))
    cycles = max(report.cycles, 1)
    print(
        f"cycles   {report.cycles} answered; late {report.late_cycles} ({100 * report.late_cycles / cycles:.2f} %), "
        f"lost {report.lost_cycles} ({100 * report.lost_cycles / cycles:.2f} %); periods over 8 ms "
        f"{100 * float(np.mean(np.asarray(report.period_s) > 0.008)):.2f} %"
    )
    print(f"setpoints streamed vs plan: max |difference| {deviation:.2e} deg over {n} samples")
    return 0 if report.ok else 5


if __name__ == "__main__":
    sys.exit(main())
