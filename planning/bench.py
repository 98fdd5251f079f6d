"""Benchmark of the planning step: ``python -m planning.bench [-n N] [--tcp-z-m Z]``.

Plans a placement at the default cell's nominal bollard and at a few targets around it, N times each,
from the robot's observation pose, and prints the median and spread (10th-90th percentile) of each stage
(waypoint IK, trajectory generation incl. line IK, checks, total) in milliseconds. It also times a
brute-force collision check (every pair at every sample) of the same trajectory, to show what the
conservative-advancement pruning saves.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

import numpy as np
import pinocchio as pin

import robots
from planning.collision import build_scene
from planning.config import load_config
from planning.obstacles import cell_obstacles
from planning.planner import plan_placement
from planning.task import nominal_bollard, nominal_task
from robots.cell import load_cell
from robots.config import load_arm_config
from robots.loader import build_robot
from robots.robot import Robot

BENCH_SIGMA_M = 0.01  # perception's 1-sigma used for the benchmark tasks [m]
BENCH_OFFSETS_M = ((0.0, 0.0), (0.10, 0.0), (-0.10, 0.0), (0.0, 0.10), (0.0, -0.10))  # around the nominal bollard
STAGES = ("ik", "trajectory", "checks", "total")


def load_robot(name: str, tcp_z_m: float | None = None) -> Robot:
    """Arm ``name`` from its own config, with the rope TCP moved to ``tcp_z_m`` [m] along its parent
    frame's z if given (a rope gripper holding the eye further below the gripper bar)."""
    if tcp_z_m is None:
        return robots.load(name)
    arm = load_arm_config(robots.ROBOTS_DIR / name / "config.toml", name=name)
    x, y, _ = arm.tcp.xyz_m
    return build_robot(replace(arm, tcp=replace(arm.tcp, xyz_m=(x, y, float(tcp_z_m)))))


def brute_force_distance_ms(robot: Robot, q: np.ndarray, scene_pairs_model: pin.GeometryModel) -> float:
    """Time [ms] to compute every pair's distance at every sample of ``q``."""
    data = robot.model.createData()
    geometry_data = scene_pairs_model.createData()
    t0 = time.perf_counter()
    for qk in q:
        pin.computeDistances(robot.model, data, scene_pairs_model, geometry_data, qk)
    return (time.perf_counter() - t0) * 1e3


def main(argv: list[str] | None = None) -> None:
    """Plan N times per target and print per-stage timings."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-n", type=int, default=20, help="plans per target")
    parser.add_argument("--robot", default="abb_irb4600")
    parser.add_argument(
        "--tcp-z-m", type=float, default=-1.0, help="rope TCP along tool z [m]; negative: the arm's own"
    )
    args = parser.parse_args(argv)
    tcp_z = None if args.tcp_z_m < 0 else args.tcp_z_m
    robot = load_robot(args.robot, tcp_z)
    cell = load_cell()
    config = load_config()
    print(
        f"robot {robot.name}, rope TCP {'as configured' if tcp_z is None else f'at {tcp_z:.3f} m along tool z'}; "
        f"cell {cell.name}; load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores"
    )
    timings: dict[str, list[float]] = {stage: [] for stage in STAGES}
    n = max(1, args.n)
    bollard = nominal_bollard(cell)  # measured once on the scaled CAD model
    for dx, dy in BENCH_OFFSETS_M:
        task = nominal_task(cell, BENCH_SIGMA_M, np.array([dx, dy, 0.0]), bollard)
        plans = [plan_placement(task, robot, robot.q_observe, cell, config) for _ in range(n)]
        for plan in plans:
            for stage in STAGES:
                timings[stage].append(getattr(plan.report.timing_ms, stage))
        r = plan.report
        print(
            f"target {task.p_base_top.round(3).tolist()}: duration {r.total_duration_s:.3f} s "
            f"(Ruckig minima {r.ruckig_min_duration_sum_s:.3f} s + dwell {r.dwell_s:.3f} s), "
            f"{len(plan.trajectory.t)} samples, line deviation "
            f"{max(r.max_line_deviation_m.values()) * 1e3:.2e} mm, min distance "
            f"{r.min_collision_distance_m * 1e3:.1f} mm, {r.collision_distance_queries} distance queries"
        )
    print(f"{'stage':<11}{'median ms':>10}{'p10':>8}{'p90':>8}   ({len(timings['total'])} plans)")
    for stage in STAGES:
        values = np.array(timings[stage])
        p10, p50, p90 = np.percentile(values, [10, 50, 90])
        print(f"{stage:<11}{p50:>10.2f}{p10:>8.2f}{p90:>8.2f}")
    scene = build_scene(robot, cell_obstacles(task, cell), config.collision_padding_m, config.self_collision_padding_m)
    q = plan.trajectory.q
    brute = brute_force_distance_ms(robot, q, scene.geometry_model)
    print(
        f"brute-force distances of the last trajectory: {len(q)} samples x {len(scene.pair_names)} pairs = "
        f"{len(q) * len(scene.pair_names)} queries in {brute:.1f} ms (pruned: "
        f"{plan.report.collision_distance_queries} queries)"
    )


if __name__ == "__main__":
    main()
