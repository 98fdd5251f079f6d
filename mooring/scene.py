"""``python -m mooring.scene --robot NAME [--cell NAME] [--joints ...] --out DIR``: a scan to try an arm on.

Simulates the Ouster OS-1-64 scan (``perception.sim``) that the arm's lidar would take at joint angles
``q`` in its cell: the quay box and the bollard (the scaled CAD) at the cell's nominal place, optionally
moved by ``--offset`` and turned by ``--yaw``. Writes

    DIR/point_cloud_0.pcd   the scan in the bundled scans' layout (64 x 1024, column-major, staggered,
                            fields x y z intensity t reflectivity ring noise range; binary_compressed)
    DIR/joints.csv          robot, scene, q1..qN: the joint angles of the scan [rad]
    DIR/truth.json          what was simulated: robot, cell, q, T_base_lidar, the bollard's pose and its
                            head-top centroid in the base and lidar frames [m]

so that ``python -m mooring.plan DIR/point_cloud_0.pcd --robot NAME`` plans it. The deck and the arm
itself are not in the simulated world. Exit 0 when written, 2 on invalid input (one sentence on stderr).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from clikit.exits import ExitCode
from clikit.outputs import check_folder
from mooring.joints_csv import JOINTS_FILE, write_joints_csv
from perception.model import BollardModel
from perception.rope import RopeEye, RopeLine
from perception.scan import Scan
from perception.sim import SimConfig, SimScene, T_world_bollard_upright, bollard_mesh, box, rope_meshes, simulate
from robots.cell import Cell
from robots.kinematics import T_base_lidar
from robots.robot import Robot

SCAN_FILE = "point_cloud_0.pcd"
TRUTH_FILE = "truth.json"


class SceneInputError(ValueError):
    """A command-line value of ``mooring.scene`` is invalid (names the option)."""


@dataclass(frozen=True)
class SimulatedScene:
    """A simulated scan with its truth. Frames: ``base`` (the arm's, z up), ``lidar`` (the scan's)."""

    scan: Scan
    q: np.ndarray  # (nq,) joint angles of the scan [rad]
    T_base_lidar: np.ndarray  # (4, 4) the lidar's pose at q [m]
    T_base_bollard: np.ndarray  # (4, 4) the bollard frame (perception.model's, +y up) in the base frame [m]
    p_base_top_centroid: np.ndarray  # (3,) the CAD head top's centroid, base frame [m]

    @property
    def p_lidar_top_centroid(self) -> np.ndarray:
        """(3,) the head top's centroid in the scan's frame [m] (what the detector reports)."""
        T = np.linalg.inv(self.T_base_lidar)
        return T[:3, :3] @ self.p_base_top_centroid + T[:3, 3]


def simulate_cell_scan(
    robot: Robot,
    cell: Cell,
    model: BollardModel,
    q: np.ndarray,
    offset_xy_m: tuple[float, float] = (0.0, 0.0),
    yaw_rad: float = 0.0,
    sim: SimConfig | None = None,
    seed: int = 0,
    ropes: Sequence[tuple[RopeEye, RopeLine | None]] = (),
) -> SimulatedScene:
    """The scan ``robot``'s lidar takes at ``q`` [rad] of the bollard ``model`` standing on ``cell``'s quay,
    ``offset_xy_m`` [m] from the cell's nominal place and turned ``yaw_rad`` [rad] about the vertical,
    with ``ropes`` (eyes and their lines, :mod:`perception.rope`) already on it."""
    quay = cell.quay
    quay_box = box(quay.T_base_quay[:3, 3], quay.size_m, quay.T_base_quay[:3, :3], name="quay")
    p_base_foot = cell.p_base_bollard + np.array([offset_xy_m[0], offset_xy_m[1], 0.0])
    T_base_bollard = T_world_bollard_upright(p_base_foot, yaw_rad)
    T = T_base_lidar(robot, q)
    rope_meshes_base = [m for eye, line in ropes for m in rope_meshes(eye, line, model, T_base_bollard)]
    world = SimScene((quay_box, bollard_mesh(model, T_base_bollard), *rope_meshes_base))
    scan = simulate(world, T, sim or SimConfig(), np.random.default_rng(seed), source=SCAN_FILE)
    p_top = T_base_bollard[:3, :3] @ model.top_centroid + T_base_bollard[:3, 3]
    return SimulatedScene(scan=scan, q=np.asarray(q, float), T_base_lidar=T, T_base_bollard=T_base_bollard,
                          p_base_top_centroid=p_top)  # fmt: skip


def truth_json(
    scene: SimulatedScene,
    robot: Robot,
    cell: Cell,
    seed: int,
    sigma_m: float,
    occupants: list[dict] | None = None,
) -> dict:
    """The truth file's content (plain JSON types)."""
    return {
        "occupants": occupants or [],
        "robot": robot.name,
        "cell": cell.name,
        "joint_names": list(robot.joint_names),
        "q": [float(v) for v in scene.q],
        "T_base_lidar": np.round(scene.T_base_lidar, 12).tolist(),
        "T_base_bollard": np.round(scene.T_base_bollard, 12).tolist(),
        "p_base_top_centroid": [float(v) for v in scene.p_base_top_centroid],
        "p_lidar_top_centroid": [float(v) for v in scene.p_lidar_top_centroid],
        "seed": seed,
        "range_sigma_m": sigma_m,
    }


def write_scene(
    out: Path,
    scene: SimulatedScene,
    robot: Robot,
    cell: Cell,
    seed: int,
    sigma_m: float,
    occupants: list[dict] | None = None,
) -> Path:
    """Write the scan, ``joints.csv`` and ``truth.json`` into ``out``; returns the scan's path."""
    from perception.io import write_pcd

    out.mkdir(parents=True, exist_ok=True)
    path = write_pcd(out / SCAN_FILE, scene.scan)
    write_joints_csv(out / JOINTS_FILE, robot.name, [(SCAN_FILE, scene.q)])
    doc = truth_json(scene, robot, cell, seed, sigma_m, occupants)
    (out / TRUTH_FILE).write_text(json.dumps(doc, indent=1))
    return path


def _pair(text: str, option: str) -> tuple[float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise SceneInputError(f"{option} must be two comma-separated numbers, not {text!r}") from None
    if len(values) != 2 or not np.isfinite(values).all():
        raise SceneInputError(f"{option} must be two finite comma-separated numbers, not {text!r}")
    return values[0], values[1]


def _ropes(eyes: list[str], lines: list[str]) -> list[tuple[RopeEye, RopeLine | None]]:
    """``--eye`` / ``--line`` specs as (eye, line) pairs; ``ValueError`` naming a bad one."""
    from perception.rope import eye_from_spec, line_from_spec

    if len(lines) > len(eyes):
        raise SceneInputError(f"{len(lines)} --line for {len(eyes)} --eye: one line per eye at most")
    out: list[tuple[RopeEye, RopeLine | None]] = []
    for k, text in enumerate(eyes):
        line_text = lines[k] if k < len(lines) else "none"
        out.append((eye_from_spec(text), None if line_text.strip() == "none" else line_from_spec(line_text)))
    return out


def _truth(eye: RopeEye, line: RopeLine | None, model: BollardModel) -> dict:
    """An implanted eye's truth for ``truth.json`` (heights above the quay [m], tilt [deg])."""
    from perception.rope import eye_truth

    t = eye_truth(eye, line, model)
    return {
        "eye": dataclasses.asdict(eye),
        "line": None if line is None else dataclasses.asdict(line),
        "low_m": t.low_m,
        "high_m": t.high_m,
        "tilt_deg": t.tilt_deg,
    }


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m mooring.scene",
        description=__doc__.split("\n\n")[0].split(": ", 1)[1],
        epilog="then: python -m mooring.plan DIR/point_cloud_0.pcd --robot NAME. Exit codes: 0 written, 2 invalid input",
    )
    ap.add_argument("--robot", required=True, help="an arm of robots/ (abb_irb4600, panda, ur10, ur5)")
    ap.add_argument("--cell", help="a cell of robots/cells/ (default: the arm's own, [observe] cell)")
    ap.add_argument(
        "--joints",
        help="the joint angles of the scan: --joints=q1,...,qN [rad] or --joints=deg:a1,... (write '=' when the first "
        "angle is negative); default: the arm's observation pose",
    )
    ap.add_argument("--offset", default="0,0", help="the bollard's offset from the cell's nominal place 'dx,dy' [m]")
    ap.add_argument("--yaw", type=float, default=0.0, help="the bollard's yaw about the vertical [deg]")
    ap.add_argument("--noise", type=float, default=SimConfig().range_sigma_m, help="range noise, 1 sigma [m]")
    ap.add_argument("--seed", type=int, default=0, help="noise seed")
    ap.add_argument(
        "--eye",
        action="append",
        default=[],
        help="another ship's eye already on the bollard: height=H,inner=D,tube=T,azimuth=A,tilt=B (m, deg; "
        "perception.rope); repeat for more",
    )
    ap.add_argument(
        "--line", action="append", default=[], help="the line of the eye in the same position: rise=R,length=L"
    )
    ap.add_argument(
        "--config", type=Path, help="site configuration for the bollard model (default config/mooring.toml)"
    )
    ap.add_argument("--out", type=Path, required=True, help="folder to write the scan, joints.csv and truth.json")
    return ap


def _fail(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return int(ExitCode.BAD_INPUT)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from mooring.arms import load_arm
    from mooring.config import ConfigFileError, load_config
    from mooring.joints_csv import parse_joint_text
    from perception.errors import PerceptionError
    from perception.model import load_bollard_model
    from perception.rope import check_resolution
    from perception.sim import resolution_m
    from planning.errors import PlanningError
    from robots.errors import RobotError

    try:
        offset = _pair(args.offset, "--offset")
        if not (np.isfinite(args.yaw) and np.isfinite(args.noise) and args.noise >= 0.0):
            raise SceneInputError("--yaw must be finite and --noise finite and not negative")
        robot, cell = load_arm(args.robot, args.cell)
        q = robot.q_observe.copy() if args.joints is None else parse_joint_text(args.joints, robot.nq, "--joints")
        outside = np.flatnonzero((q < robot.limits.q_min) | (q > robot.limits.q_max))
        if outside.size:
            j = int(outside[0])
            raise SceneInputError(f"--joints: joint {robot.joint_names[j]} = {q[j]:.4f} rad is outside its limits")
        site = load_config(args.config)
        check_folder("--out", Path(args.out))
        model = load_bollard_model(site.perception.bollard)  # the scaled CAD the detector also uses
        sim = SimConfig(range_sigma_m=float(args.noise))
        ropes = _ropes(args.eye, args.line)
        range_m = float(np.linalg.norm(T_base_lidar(robot, q)[:3, 3] - cell.p_base_head_top))
        for k, (eye, _) in enumerate(ropes):
            check_resolution(eye.tube_diameter_m, resolution_m(sim, range_m), f"--eye #{k + 1}")
        scene = simulate_cell_scan(robot, cell, model, q, offset, np.radians(args.yaw), sim, args.seed, ropes)
    except (SceneInputError, ValueError, ConfigFileError, RobotError, PlanningError, PerceptionError) as exc:
        return _fail(str(exc).rstrip(".") + ".")
    occupants = [_truth(eye, line, model) for eye, line in ropes]
    path = write_scene(args.out, scene, robot, cell, args.seed, float(args.noise), occupants)
    n_valid = int(scene.scan.valid.sum())
    print(f"scene    {path}  ({robot.name} in cell {cell.name}, {n_valid} returns)")
    p = scene.p_base_top_centroid
    print(f"bollard  head top centroid p_base = ({p[0]:+.3f}, {p[1]:+.3f}, {p[2]:+.3f}) m (truth in {TRUTH_FILE})")
    print(
        f"next     python -m mooring.plan {path} --robot {robot.name}" + (f" --cell {cell.name}" if args.cell else "")
    )
    return int(ExitCode.OK)


if __name__ == "__main__":
    sys.exit(main())
