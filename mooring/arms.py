"""One arm in one cell, as the application's commands choose them (``--robot NAME [--cell NAME]``).

Each arm brings its own defaults: its cell (``[observe] cell`` of ``robots/<arm>/config.toml``), its
observation pose for that cell, its reach, and its planning settings (``robots/<arm>/planning.toml``, laid
over ``planning/default.toml``: e.g. the base keep-out of a small arm). In another cell the observation pose
is solved by IK for that cell's observation (``robots.cell.observation_pose``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

import configkit
import robots
from planning.config import PlanningConfig
from planning.errors import PlanningError
from robots.cell import Cell, load_cell, observation_pose
from robots.errors import RobotError
from robots.robot import Robot

PLANNING_FILE = "planning.toml"


class NoObservationPose(ValueError):
    """The arm cannot take the cell's observation pose (out of reach, no IK solution within its limits)."""

    def __init__(self, robot: str, cell: str, cause: Exception) -> None:
        self.robot = robot
        self.cell = cell
        super().__init__(f"{robot} has no observation pose in cell {cell}: {str(cause).rstrip('.')}.")


def arm_planning_file(name: str) -> Path | None:
    """The arm's planning overrides ``robots/<name>/planning.toml`` if it has one."""
    path = robots.ROBOTS_DIR / name / PLANNING_FILE
    return path if path.is_file() else None


def _merged(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``over`` laid over it, table by table."""
    out = dict(base)
    for key, value in over.items():
        out[key] = _merged(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def arm_planning(name: str, site_file: str | Path | None) -> PlanningConfig | None:
    """The planning settings when arm ``name`` is in use: its ``robots/<name>/planning.toml`` with the site
    file's ``[planning]`` section laid over it (the site has the last word); None if the arm has no file of
    its own (then the site's section alone applies). ``configkit.ConfigError`` names a bad key or value."""
    path = arm_planning_file(name)
    if path is None:
        return None
    site: dict[str, Any] = {}
    if site_file is not None and Path(site_file).is_file():
        site = dict(configkit.read_toml(site_file).get("planning", {}))
    return PlanningConfig.from_dict(_merged(configkit.read_toml(path), site), str(path), "")


def load_arm(name: str, cell_name: str | None = None, config: Path | None = None) -> tuple[Robot, Cell]:
    """Arm ``name`` (optionally with another ``config.toml``) and its cell: ``cell_name``, or the cell its
    observation pose was computed for. In another cell, ``q_observe`` is re-solved for that cell's
    observation (starting from the stored pose); ``NoObservationPose`` if it cannot."""
    robot = robots.load(name, config)
    cell = load_cell(cell_name or robot.observe_cell)
    if cell.name != robot.observe_cell:
        try:
            q = observation_pose(robot, cell)
        except (PlanningError, RobotError) as exc:  # IK's refusals (planning.ik today, robots.ik later)
            raise NoObservationPose(robot.name, cell.name, exc) from exc
        robot = dataclasses.replace(robot, q_observe=np.asarray(q, dtype=float), observe_cell=cell.name)
    return robot, cell
