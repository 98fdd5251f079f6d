"""Load the arm, put the lidar where the observation pose puts it, and solve IK back.

Run from the repository root:  .venv/bin/python examples/fk_ik.py [robot]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import robots  # noqa: E402
from robots.ik import solve_ik  # noqa: E402
from robots.kinematics import T_base_lidar, fk  # noqa: E402


def main(name: str = "abb_irb4600") -> None:
    robot = robots.load(name)
    np.set_printoptions(precision=4, suppress=True)
    print(f"{robot.name}: joints {robot.joint_names}")
    print(f"q_observe [deg] = {np.degrees(robot.q_observe)}")
    T = T_base_lidar(robot, robot.q_observe)
    print(f"T_base_lidar at q_observe:\n{T}")
    print(f"lidar -y in the base frame (should look down): {-T[:3, 1]}")

    # IK back, starting from the arm's zero configuration clamped into its limits.
    q_start = np.clip(np.zeros(robot.nq), robot.limits.q_min, robot.limits.q_max)
    result = solve_ik(robot, T, robot.lidar_frame, q_start)
    print(f"IK from zero: q [deg] = {np.degrees(result.q)} (seed {result.seed_index}, {result.iterations} it)")
    error = np.linalg.norm(fk(robot, result.q, robot.lidar_frame)[:3, 3] - T[:3, 3])
    print(f"position error {error:.2e} m; distance to q_observe {np.linalg.norm(result.q - robot.q_observe):.3f} rad")


if __name__ == "__main__":
    main(*sys.argv[1:])
