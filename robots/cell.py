"""The work cell: the deck the robot stands on, the quay, the bollard's nominal place, the observation.

All positions are in the robot's base frame (z up) [m]. The numbers live in ``robots/cells/<name>.toml``
(``default`` is the documented cell); this module only gives them types and derived geometry.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planning.ik import solve_ik
from robots.errors import RobotConfigError
from robots.robot import Robot
from robots.toml_io import build, read_toml, table, vector

CELLS_DIR = Path(__file__).resolve().parent / "cells"


@dataclass(frozen=True)
class Deck:
    """The vessel's deck under the robot: its top surface height ``top_z_m`` [m]."""

    top_z_m: float


@dataclass(frozen=True)
class Quay:
    """The quay as a box: top at ``top_z_m`` [m]; towards the vessel an edge line through
    ``edge_point_xy_m`` [m] along ``edge_direction_xy``; ``depth_m`` inland, ``length_m`` along the edge,
    ``thickness_m`` below the top [m]."""

    top_z_m: float
    edge_point_xy_m: tuple[float, ...]
    edge_direction_xy: tuple[float, ...]
    depth_m: float
    length_m: float
    thickness_m: float

    @property
    def edge_direction(self) -> np.ndarray:
        """Unit vector (2,) along the edge line."""
        d = np.array(self.edge_direction_xy, dtype=float)
        return d / np.linalg.norm(d)

    @property
    def inland(self) -> np.ndarray:
        """Unit vector (2,) perpendicular to the edge, pointing away from the robot's base (onto the quay)."""
        d = self.edge_direction
        n = np.array([-d[1], d[0]])
        return n if float(n @ np.array(self.edge_point_xy_m)) >= 0.0 else -n

    @property
    def T_base_quay(self) -> np.ndarray:
        """4x4 pose of the quay box's centre: x inland, y along the edge, z up."""
        x, y = self.inland, self.edge_direction
        if x[0] * y[1] - x[1] * y[0] < 0.0:
            y = -y
        T = np.eye(4)
        T[:2, 0], T[:2, 1] = x, y
        centre_xy = np.array(self.edge_point_xy_m) + 0.5 * self.depth_m * self.inland
        T[:3, 3] = [centre_xy[0], centre_xy[1], self.top_z_m - 0.5 * self.thickness_m]
        return T

    @property
    def size_m(self) -> np.ndarray:
        """Box size (3,) [m] along the axes of ``T_base_quay``."""
        return np.array([self.depth_m, self.length_m, self.thickness_m])

    def contains_xy(self, p_xy: np.ndarray) -> bool:
        """Whether the point ``p_xy`` [m] lies on the quay's top surface footprint."""
        rel = np.asarray(p_xy, dtype=float) - np.array(self.edge_point_xy_m)
        along, inland = float(rel @ self.edge_direction), float(rel @ self.inland)
        return 0.0 <= inland <= self.depth_m and abs(along) <= 0.5 * self.length_m


@dataclass(frozen=True)
class Bollard:
    """The bollard's nominal place: ``base_xy_m`` [m] on the quay top; its head top ``height_m`` [m] above
    the quay; the head's footprint ``head_size_m`` [m]; ``cad_scale`` the replica's scale to its CAD model."""

    base_xy_m: tuple[float, ...]
    height_m: float
    head_size_m: tuple[float, ...]
    cad_scale: float


@dataclass(frozen=True)
class Observe:
    """The observation: the lidar ``height_m`` [m] above the head top, its +z turned ``lidar_yaw_rad``
    [rad] about the vertical from the direction pointing from the bollard to the base."""

    height_m: float
    lidar_yaw_rad: float


@dataclass(frozen=True)
class Cell:
    """A mooring cell, read from ``robots/cells/<name>.toml``."""

    name: str
    deck: Deck
    quay: Quay
    bollard: Bollard
    observe: Observe

    @property
    def observe_height_m(self) -> float:
        """Lidar height above the bollard's nominal head top in the observation pose [m]."""
        return self.observe.height_m

    @property
    def p_base_bollard(self) -> np.ndarray:
        """The bollard's nominal base point (3,) on the quay top [m]."""
        x, y = self.bollard.base_xy_m
        return np.array([x, y, self.quay.top_z_m])

    @property
    def p_base_head_top(self) -> np.ndarray:
        """The bollard's nominal head top (3,) [m]."""
        return self.p_base_bollard + np.array([0.0, 0.0, self.bollard.height_m])

    @property
    def T_base_lidar_observe(self) -> np.ndarray:
        """The lidar's observation pose (4x4): ``observe_height_m`` above the head top, +y up (so -y looks
        straight down), +z horizontal, +x = y x z."""
        p_head = self.p_base_head_top
        to_base = -p_head[:2]
        heading = np.arctan2(to_base[1], to_base[0]) + self.observe.lidar_yaw_rad
        z_l = np.array([np.cos(heading), np.sin(heading), 0.0])
        y_l = np.array([0.0, 0.0, 1.0])
        T = np.eye(4)
        T[:3, 0], T[:3, 1], T[:3, 2] = np.cross(y_l, z_l), y_l, z_l
        T[:3, 3] = p_head + np.array([0.0, 0.0, self.observe.height_m])
        return T


def load_cell(name: str = "default", path: Path | None = None) -> Cell:
    """Cell ``name`` from ``robots/cells/<name>.toml`` (or from the file ``path``), checked for shape and
    for the bollard standing on the quay."""
    path = Path(path) if path is not None else CELLS_DIR / f"{name}.toml"
    data = read_toml(path)
    unknown = sorted(set(data) - {"deck", "quay", "bollard", "observe"})
    if unknown:
        raise RobotConfigError(path, "", f"unknown tables {unknown}")
    quay = build(Quay, table(data, "quay", path), path, "quay")
    vector(quay.edge_point_xy_m, 2, path, "quay.edge_point_xy_m")
    vector(quay.edge_direction_xy, 2, path, "quay.edge_direction_xy")
    bollard = build(Bollard, table(data, "bollard", path), path, "bollard")
    vector(bollard.base_xy_m, 2, path, "bollard.base_xy_m")
    vector(bollard.head_size_m, 2, path, "bollard.head_size_m")
    if min(quay.depth_m, quay.length_m, quay.thickness_m, bollard.height_m) <= 0.0:
        raise RobotConfigError(path, "quay", "extents and the bollard's height must be positive")
    if not np.linalg.norm(quay.edge_direction_xy) > 0.0:
        raise RobotConfigError(path, "quay.edge_direction_xy", "must be a non-zero vector")
    if not quay.contains_xy(np.array(bollard.base_xy_m)):
        raise RobotConfigError(path, "bollard.base_xy_m", f"{bollard.base_xy_m} is not on the quay")
    return Cell(
        name=path.stem,
        deck=build(Deck, table(data, "deck", path), path, "deck"),
        quay=quay,
        bollard=bollard,
        observe=build(Observe, table(data, "observe", path), path, "observe"),
    )


def observation_pose(robot: Robot, cell: Cell, q_near: np.ndarray | None = None) -> np.ndarray:
    """Joint angles [rad] putting ``robot``'s lidar at ``cell.T_base_lidar_observe`` (solved by IK from
    ``q_near``, default ``robot.q_observe``)."""
    q0 = robot.q_observe if q_near is None else q_near
    return solve_ik(robot, cell.T_base_lidar_observe, robot.lidar_frame, q0).q


def main(argv: list[str] | None = None) -> None:
    """Print the observation pose of an arm in a cell, to store as ``[observe] q`` in its config.toml."""
    import robots

    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("robot", nargs="?", default="abb_irb4600")
    parser.add_argument("cell", nargs="?", default="default")
    parser.add_argument("--seed", type=float, nargs="+", help="IK start [rad] (default: the stored q)")
    args = parser.parse_args(argv)
    robot = robots.load(args.robot)
    q = observation_pose(robot, load_cell(args.cell), None if args.seed is None else np.array(args.seed))
    print("q = [" + ", ".join(repr(float(v)) for v in q) + "]")


if __name__ == "__main__":
    main()
