"""How much of the dataset's viewing sphere the arm can take, in the default cell.

The dataset's lidar moves on a sphere of 1.15 m about the head top: 20 azimuths x tilts 36/27/18/9 deg
(and the level pose). For each tilted pose (the observation pose rotated about the vertical through the
head top), solve IK for the lidar frame from the observation pose and check the arm clear of itself and
the quay (planning's collision checker). Prints how many of the 80 are feasible and which are not.

    python scripts/viewing_sphere.py
"""

from __future__ import annotations

import numpy as np

import robots
from planning.collision import build_scene, check_path
from planning.config import load_config
from planning.errors import CollisionDetected
from robots.cell import load_cell, observation_pose
from robots.errors import IkError
from robots.ik import solve_ik
from robots.kinematics import T_base_lidar


def main() -> None:
    robot, cell, config = robots.load("abb_irb4600"), load_cell(), load_config()
    q_observe = observation_pose(robot, cell)
    T_observe = T_base_lidar(robot, q_observe)
    p_head = cell.p_base_head_top
    scene = build_scene(robot, [], config.collision_padding_m, config.self_collision_padding_m)
    infeasible = []
    poses = [(az, tilt) for az in range(0, 360, 18) for tilt in (36, 27, 18, 9)]
    for az_deg, tilt_deg in poses:
        az, tilt = np.radians(az_deg), np.radians(tilt_deg)
        Rz = np.array([[np.cos(az), -np.sin(az), 0.0], [np.sin(az), np.cos(az), 0.0], [0.0, 0.0, 1.0]])
        Rx = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(tilt), -np.sin(tilt)], [0.0, np.sin(tilt), np.cos(tilt)]])
        R = Rz @ Rx @ Rz.T  # tilt about a horizontal axis at azimuth az
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R @ T_observe[:3, :3], p_head + R @ (T_observe[:3, 3] - p_head)
        try:
            q = solve_ik(robot, T, robot.lidar_frame, q_observe).q
            check_path(scene, q[None, :], config.dt_s)
        except (IkError, CollisionDetected) as exc:
            infeasible.append((az_deg, tilt_deg, type(exc).__name__))
    print(f"{len(poses) - len(infeasible)} of {len(poses)} tilted poses of the viewing sphere are feasible")
    for az_deg, tilt_deg, why in infeasible:
        print(f"  azimuth {az_deg:3d} deg, tilt {tilt_deg} deg: {why}")


if __name__ == "__main__":
    main()
