"""The main job from Python: ``MooringPipeline`` on one scan, the same result as ``python -m mooring.plan``.

    .venv/bin/python examples/api_plan.py [SCAN.pcd] [--robot NAME]

Reads the scan, takes its joint angles from the ``joints.csv`` beside it (keyed by robot) or the arm's
observation pose, runs perception, kinematics and planning, and prints the bollard in both frames and the
plan's outcome; ``python -m mooring.plan SCAN.pcd`` prints the same numbers.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from mooring.joints_csv import read_joints_csv  # noqa: E402
from mooring.pipeline import MooringPipeline  # noqa: E402
from perception.io import read_pcd  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scan", type=Path, nargs="?", default=REPO / "data" / "scans" / "point_cloud_54.pcd")
    ap.add_argument("--robot", help="another arm than the site's (robots/<name>)")
    args = ap.parse_args()

    pipeline = MooringPipeline.from_config(robot=args.robot)  # config/mooring.toml; the arm with its own cell
    robot = pipeline.robot
    joints = args.scan.parent / "joints.csv"
    q = read_joints_csv(joints, args.scan, robot.name, robot.nq) if joints.exists() else robot.q_observe
    result = pipeline.run(read_pcd(args.scan), q)

    if not result.detection.found:
        print(f"no bollard: {result.detection.reason}")
        return 3
    print(f"p_lidar = {result.detection.p_lidar.round(3)} m, p_base = {result.target.p_base.round(3)} m")
    if result.plan is None:
        print(f"no plan: {result.plan_error}")
        return 4
    trajectory = result.plan.trajectory
    print(
        f"plan OK: {trajectory.duration_s:.2f} s, {len(trajectory.t)} samples of {robot.nq} joints {robot.joint_names}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
