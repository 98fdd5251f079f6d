"""Timings of FK, Jacobian and IK (prints numbers; nothing is asserted).

    .venv/bin/python -m robots.bench [robot] [--n N]

IK cold: a random reachable pose of the TCP from a random ``q_near``. IK warm: the planner's case, a
straight TCP line sampled every 4 ms at 0.25 m/s (1 mm apart), each solve started from the previous
solution, with one reused ``IkSolver``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import robots
from robots.ik import IkSolver
from robots.kinematics import Kinematics


def _median_us(times: list[float]) -> float:
    return float(np.median(times) * 1e6)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="FK / Jacobian / IK timings")
    parser.add_argument("robot", nargs="?", default="abb_irb4600")
    parser.add_argument("--n", type=int, default=200, help="samples per measurement")
    parser.add_argument("--step-m", type=float, default=0.001, help="warm-start line step [m]")
    args = parser.parse_args(argv)
    robot = robots.load(args.robot)
    kin = Kinematics(robot)
    rng = np.random.default_rng(0)
    qs = rng.uniform(robot.limits.q_min, robot.limits.q_max, size=(args.n, robot.nq))

    fk_t, jac_t = [], []
    for q in qs:
        t0 = time.perf_counter()
        kin.fk(q, robot.tcp_frame)
        t1 = time.perf_counter()
        kin.jacobian(q, robot.tcp_frame)
        fk_t.append(t1 - t0)
        jac_t.append(time.perf_counter() - t1)

    solver = IkSolver(robot, robot.tcp_frame)
    cold_t, cold_it = [], []
    for q in qs[: max(args.n // 4, 1)]:
        T = kin.fk(q, robot.tcp_frame)
        q_near = rng.uniform(robot.limits.q_min, robot.limits.q_max)
        t0 = time.perf_counter()
        try:
            cold_it.append(solver.solve(T, q_near).iterations)
        except Exception:  # noqa: BLE001 - a random pose may be singular; timing counts it anyway
            pass
        cold_t.append(time.perf_counter() - t0)

    T_line = kin.fk(robot.q_observe, robot.tcp_frame)
    q = robot.q_observe.copy()
    warm_t, warm_it = [], []
    for k in range(args.n):
        T = T_line.copy()
        T[2, 3] -= args.step_m * (k + 1)  # descend straight down
        t0 = time.perf_counter()
        result = solver.solve(T, q)
        warm_t.append(time.perf_counter() - t0)
        warm_it.append(result.iterations)
        q = result.q

    print(f"{robot.name} ({robot.nq} joints), median of {args.n} samples")
    print(f"  fk                  {_median_us(fk_t):8.1f} us")
    print(f"  jacobian            {_median_us(jac_t):8.1f} us")
    print(f"  ik cold (random)    {_median_us(cold_t) / 1e3:8.2f} ms   max {max(cold_t) * 1e3:.1f} ms")
    print(f"  ik warm (1 mm line) {_median_us(warm_t):8.1f} us   {np.mean(warm_it):.1f} iterations on average")


if __name__ == "__main__":
    main()
