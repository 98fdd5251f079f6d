"""Write data/scans/joints.csv: the arm's joint angles for each bundled scan, so the CLI can map it.

The dataset records no joint angles. What it does give is each scan's pose relative to the calibration
scan 99 (``scan_to_calibration.csv``, from registering the static room). Taking scan 99 as the arm's
documented observation pose ``q_observe`` in the default cell, scan i was taken with the lidar at

    T_base_lidar_i = T_base_lidar(q_observe) @ T_99_i

and IK for the lidar frame gives its joint angles: of the solutions found from the observation pose and
from its flipped wrist (J4 + pi, -J5, J6 + pi), the nearest one in which the arm is clear of itself and
of the cell is kept. For scans 0-54 the room had changed, so their
registration (and so these joints) is only good to a few centimetres (data/README.md).

    python scripts/scan_joints.py
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

import robots
from planning.collision import build_scene, check_path
from planning.config import load_config
from planning.errors import CollisionDetected
from robots.errors import IkError
from robots.ik import solve_ik
from robots.kinematics import T_base_lidar

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    robot = robots.load("abb_irb4600")
    config = load_config()
    T_base_lidar99 = T_base_lidar(robot, robot.q_observe)
    quay_only = build_scene(robot, [], config.collision_padding_m, config.self_collision_padding_m)
    flipped = robot.q_observe + np.array([0.0, 0.0, 0.0, np.pi, 0.0, np.pi])
    flipped[4] = -robot.q_observe[4]
    poses = {}
    with (ROOT / "data" / "scan_to_calibration.csv").open() as fh:
        for row in csv.DictReader(fh):
            poses[int(row["scene"])] = np.array([float(row[f"T{i}{j}"]) for i in range(4) for j in range(4)]).reshape(
                4, 4
            )
    out = ROOT / "data" / "scans" / "joints.csv"
    rows = []
    for pcd in sorted((ROOT / "data" / "scans").glob("point_cloud_*.pcd"), key=lambda p: int(p.stem.split("_")[-1])):
        sid = int(pcd.stem.split("_")[-1])
        T_99_i = poses[sid].copy()
        u, _, vt = np.linalg.svd(T_99_i[:3, :3])  # the CSV's 6 decimals leave it not quite a rotation
        T_99_i[:3, :3] = u @ vt
        T_target = T_base_lidar99 @ T_99_i
        q = None
        for seed in (robot.q_observe, flipped):
            try:
                cand = solve_ik(robot, T_target, robot.lidar_frame, seed).q
                check_path(quay_only, cand[None, :], config.dt_s)
            except (IkError, CollisionDetected) as exc:
                print(f"  {pcd.name}: seed {np.round(seed, 2).tolist()} rejected: {exc}")
                continue
            q = cand
            break
        if q is None:
            raise SystemExit(f"no collision-free joint angles for {pcd.name}")
        rows.append([pcd.name] + [f"{v:.9f}" for v in q])
        print(pcd.name, np.round(q, 4).tolist())
    with out.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["scene"] + [f"q{i + 1}" for i in range(robot.nq)])
        w.writerows(rows)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
