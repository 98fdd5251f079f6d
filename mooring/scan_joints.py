"""``python -m mooring.scan_joints SCAN_DIR POSES.csv --robot NAME --out joints.csv``: joint angles per scan.

For scans whose joint angles were not recorded but whose poses relative to one reference scan are known
(``POSES.csv``: ``scene, T00..T33``, row-major, the 4x4 transform ``T_ref_i`` from scan i's frame to the
reference scan's frame [m], e.g. from registering the static room), taking the reference scan as seen from
the joint angles ``q_ref`` (default: the arm's observation pose in its cell), scan i was taken with the
lidar at

    T_base_lidar_i = T_base_lidar(q_ref) @ T_ref_i

and IK of the lidar frame gives its joint angles: of the solutions found from ``q_ref`` and (6 joints)
from its flipped wrist (J4 + pi, -J5, J6 + pi), the first in which the arm is clear of itself and of the
cell's quay is kept. Scans with no such solution are skipped and listed (on stderr), not fatal. The
output is a ``joints.csv`` keyed by robot (``robot, scene, q1..qN``, see ``mooring.joints_csv``).

Exit codes: 0 written (even with skipped scans), 2 invalid input, 4 no scan could be mapped.
"""

from __future__ import annotations

import argparse
import csv
import re
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from clikit.exits import ExitCode
from robots.robot import Robot

_TRAILING_INT = re.compile(r"(\d+)$")


class PosesFileError(ValueError):
    """The poses file cannot be read as ``scene, T00..T33`` rows (names the file and the row)."""


@dataclass(frozen=True)
class Skipped:
    """A scan without joint angles: ``scene`` (file name) and why."""

    scene: str
    reason: str


def read_poses(path: Path) -> dict[str, np.ndarray]:
    """``scene -> T_ref_i`` (4, 4) [m] from a CSV with columns ``scene, T00..T33``; each rotation is
    re-orthonormalised (files round to a few decimals)."""
    poses: dict[str, np.ndarray] = {}
    keys = [f"T{i}{j}" for i in range(4) for j in range(4)]
    with Path(path).open(newline="") as fh:
        reader = csv.DictReader(fh)
        missing = [k for k in ["scene", *keys] if k not in (reader.fieldnames or [])]
        if missing:
            raise PosesFileError(f"{path} lacks the columns {', '.join(missing)} (expected scene, T00..T33)")
        for n, row in enumerate(reader, start=2):
            try:
                T = np.array([float(row[k]) for k in keys]).reshape(4, 4)
            except (TypeError, ValueError):
                raise PosesFileError(f"{path} line {n}: T00..T33 must be numbers") from None
            if not np.isfinite(T).all() or not np.allclose(T[3], [0, 0, 0, 1]):
                raise PosesFileError(f"{path} line {n}: not a finite homogeneous transform")
            u, s, vt = np.linalg.svd(T[:3, :3])
            if np.linalg.det(u @ vt) < 0 or not np.allclose(s, 1.0, atol=1e-3):
                raise PosesFileError(f"{path} line {n}: the rotation part is not a rotation")
            T[:3, :3] = u @ vt
            poses[str(row["scene"]).strip()] = T
    return poses


def pose_of(poses: dict[str, np.ndarray], scan: Path) -> np.ndarray | None:
    """The row for ``scan``: keyed by its file name, its stem, or the number its stem ends with."""
    for key in (scan.name, scan.stem):
        if key in poses:
            return poses[key]
    m = _TRAILING_INT.search(scan.stem)
    return poses.get(str(int(m.group(1)))) if m else None


def scan_files(folder: Path) -> list[Path]:
    """The ``*.pcd`` files of ``folder``, ordered by the number their name ends with (then by name)."""

    def key(p: Path) -> tuple[int, str]:
        m = _TRAILING_INT.search(p.stem)
        return (int(m.group(1)) if m else -1, p.name)

    return sorted(folder.glob("*.pcd"), key=key)


def seeds(robot: Robot, q_ref: np.ndarray) -> list[np.ndarray]:
    """IK starts: ``q_ref`` and, for a 6-joint arm, its flipped wrist (J4 + pi, -J5, J6 + pi)."""
    out = [q_ref]
    if robot.nq == 6:
        flipped = q_ref + np.array([0.0, 0.0, 0.0, np.pi, 0.0, np.pi])
        flipped[4] = -q_ref[4]
        out.append(flipped)
    return out


def derive_joints(
    robot: Robot, cell: object, scans: Sequence[Path], poses: dict[str, np.ndarray], q_ref: np.ndarray
) -> tuple[list[tuple[str, np.ndarray]], list[Skipped]]:
    """Joint angles [rad] for every scan of ``scans`` that has a pose and a collision-free IK solution;
    the others are returned as ``Skipped`` with the reason."""
    from planning.collision import build_scene, check_path
    from planning.config import load_config
    from planning.errors import PlanningError
    from planning.obstacles import quay_obstacle
    from robots.errors import RobotError
    from robots.ik import solve_ik
    from robots.kinematics import T_base_lidar

    config = load_config()
    scene = build_scene(robot, [quay_obstacle(cell)], config.collision_padding_m, config.self_collision_padding_m)  # type: ignore[arg-type]
    T_base_lidar_ref = T_base_lidar(robot, q_ref)
    rows: list[tuple[str, np.ndarray]] = []
    skipped: list[Skipped] = []
    for scan in scans:
        T_ref_i = pose_of(poses, scan)
        if T_ref_i is None:
            skipped.append(Skipped(scan.name, "no pose in the poses file"))
            continue
        T_target = T_base_lidar_ref @ T_ref_i
        reasons = []
        for seed in seeds(robot, q_ref):
            try:
                q = solve_ik(robot, T_target, robot.lidar_frame, seed).q
                check_path(scene, q[None, :], config.dt_s)
            except (PlanningError, RobotError) as exc:
                reasons.append(str(exc).rstrip("."))
                continue
            rows.append((scan.name, np.asarray(q, float)))
            break
        else:
            skipped.append(Skipped(scan.name, "; ".join(dict.fromkeys(reasons))))  # distinct reasons
    return rows, skipped


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m mooring.scan_joints",
        description="Write the joints file (robot, scene, q1..qN [rad]) of a folder of scans from their poses "
        "relative to a reference scan, by IK of the lidar frame; unreachable scans are skipped and listed.",
        epilog="exit codes: 0 written, 2 invalid input, 4 no scan could be mapped",
    )
    ap.add_argument("scans", type=Path, help="folder of scans (*.pcd)")
    ap.add_argument("poses", type=Path, help="CSV scene, T00..T33: each scan's pose in the reference scan's frame")
    ap.add_argument("--robot", required=True, help="the arm that took the scans (robots/<name>)")
    ap.add_argument("--cell", help="its cell (default: the arm's own); its quay is checked for collisions")
    ap.add_argument(
        "--reference-joints",
        help="joint angles of the reference scan 'q1,...,qN' [rad] or 'deg:...' (default: the observation pose)",
    )
    ap.add_argument("--out", type=Path, required=True, help="the joints file to write (e.g. SCANS/joints.csv)")
    return ap


def _fail(code: ExitCode, message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return int(code)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from mooring.arms import load_arm
    from mooring.joints_csv import parse_joint_text, write_joints_csv
    from planning.errors import PlanningError
    from robots.errors import RobotError

    if not args.scans.is_dir():
        return _fail(ExitCode.BAD_INPUT, f"the scan folder {args.scans} does not exist.")
    if not args.poses.is_file():
        return _fail(ExitCode.BAD_INPUT, f"the poses file {args.poses} does not exist.")
    try:
        robot, cell = load_arm(args.robot, args.cell)
        q_ref = robot.q_observe.copy()
        if args.reference_joints:
            q_ref = parse_joint_text(args.reference_joints, robot.nq, "--reference-joints")
        poses = read_poses(args.poses)
    except (ValueError, RobotError, PlanningError) as exc:
        return _fail(ExitCode.BAD_INPUT, str(exc).rstrip(".") + ".")
    scans = scan_files(args.scans)
    if not scans:
        return _fail(ExitCode.BAD_INPUT, f"the folder {args.scans} holds no *.pcd scans.")
    rows, skipped = derive_joints(robot, cell, scans, poses, q_ref)
    for name, q in rows:
        print(f"{name:24s} " + " ".join(f"{v:+.4f}" for v in q))
    for s in skipped:
        print(f"skipped  {s.scene}: {s.reason}", file=sys.stderr)
    if not rows:
        return _fail(
            ExitCode.NO_PLAN, f"none of the {len(scans)} scans could be mapped to joint angles of {robot.name}."
        )
    write_joints_csv(args.out, robot.name, rows)
    print(f"wrote {args.out}: {len(rows)} of {len(scans)} scans ({robot.name}), {len(skipped)} skipped")
    return int(ExitCode.OK)


if __name__ == "__main__":
    sys.exit(main())
