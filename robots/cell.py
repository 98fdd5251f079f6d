"""The work cell: the deck the robot stands on, the quay, the bollard's nominal place, the observation.

All positions are in the robot's base frame (z up) [m]. The numbers live in ``robots/cells/<name>.toml``
(``default`` is the documented cell); this module only gives them types and derived geometry.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from configkit import Checked, ConfigError, setting
from robots.errors import RobotConfigError
from robots.ik import solve_ik
from robots.robot import Robot
from robots.toml_io import load

CELLS_DIR = Path(__file__).resolve().parent / "cells"


@dataclass(frozen=True)
class Deck(Checked):
    """The vessel's deck under the robot: its top surface height ``top_z_m`` [m]."""

    top_z_m: float = setting(ge=-100.0, le=100.0, unit="m")


@dataclass(frozen=True)
class Quay(Checked):
    """The quay as a box: top at ``top_z_m`` [m]; towards the vessel an edge line through
    ``edge_point_xy_m`` [m] along ``edge_direction_xy``; ``depth_m`` inland, ``length_m`` along the edge,
    ``thickness_m`` below the top [m]."""

    top_z_m: float = setting(ge=-100.0, le=100.0, unit="m")
    edge_point_xy_m: tuple[float, ...] = setting(length=2, ge=-100.0, le=100.0, unit="m")
    edge_direction_xy: tuple[float, ...] = setting(length=2, ge=-1e3, le=1e3)
    depth_m: float = setting(gt=0.0, le=1000.0, unit="m")
    length_m: float = setting(gt=0.0, le=1000.0, unit="m")
    thickness_m: float = setting(gt=0.0, le=100.0, unit="m")

    def __post_init__(self) -> None:
        super().__post_init__()
        if not float(np.linalg.norm(self.edge_direction_xy)) > 1e-9:
            raise ConfigError("edge_direction_xy", self.edge_direction_xy, "must be a non-zero vector")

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
class Bollard(Checked):
    """The bollard's nominal place: ``base_xy_m`` [m] on the quay top; its head top ``height_m`` [m] above
    the quay; the head's footprint ``head_size_m`` [m]. The bollard's scale and shape are the perception
    model's (``[perception.bollard]``, measured on the scaled CAD); a test holds these nominal sizes to it."""

    base_xy_m: tuple[float, ...] = setting(length=2, ge=-100.0, le=100.0, unit="m")
    height_m: float = setting(gt=0.0, le=10.0, unit="m")
    head_size_m: tuple[float, ...] = setting(length=2, gt=0.0, le=10.0, unit="m")


@dataclass(frozen=True)
class Observe(Checked):
    """The observation: the lidar ``height_m`` [m] above the head top, its +z turned ``lidar_yaw_rad``
    [rad] about the vertical from the direction pointing from the bollard to the base."""

    height_m: float = setting(gt=0.0, le=20.0, unit="m")
    lidar_yaw_rad: float = setting(ge=-7.0, le=7.0, unit="rad")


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


@dataclass(frozen=True)
class CellFile(Checked):
    """The tables of one ``robots/cells/<name>.toml``, as the loader reads them (all required)."""

    deck: Deck = setting()
    quay: Quay = setting()
    bollard: Bollard = setting()
    observe: Observe = setting()


def load_cell(name: str = "default", path: Path | None = None) -> Cell:
    """Cell ``name`` from ``robots/cells/<name>.toml`` (or from the file ``path``), read by the project's
    one loader and checked for the bollard standing on the quay."""
    if path is None:
        known = known_cells()
        if name not in known:
            raise RobotConfigError(CELLS_DIR, "", f"has no cell {name!r}; the known cells are {', '.join(known)}")
        path = CELLS_DIR / f"{name}.toml"
    path = Path(path)
    data = load(CellFile, path)
    if not data.quay.contains_xy(np.array(data.bollard.base_xy_m)):
        raise RobotConfigError(path, "bollard.base_xy_m", "must lie on the quay's top surface", data.bollard.base_xy_m)
    return Cell(name=path.stem, deck=data.deck, quay=data.quay, bollard=data.bollard, observe=data.observe)


def known_cells() -> tuple[str, ...]:
    """The names of the bundled cells (``robots/cells/*.toml``)."""
    return tuple(sorted(p.stem for p in CELLS_DIR.glob("*.toml")))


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
