"""Arms for the mooring stack: ``load(name)`` gives a ``Robot`` (models, frames, limits, q_observe).

Each arm is a folder ``robots/<name>/`` holding a ``config.toml`` (and, for arms not in
example-robot-data, the URDF). Nothing downstream depends on which arm it is.
"""

from __future__ import annotations

from pathlib import Path

from robots.config import load_arm_config
from robots.errors import UnknownRobot
from robots.loader import build_robot
from robots.robot import JointLimits, Reach, Robot

ROBOTS_DIR = Path(__file__).resolve().parent

__all__ = ["JointLimits", "Reach", "Robot", "known_robots", "load"]


def known_robots() -> tuple[str, ...]:
    """Names of the arms with a ``robots/<name>/config.toml``, sorted."""
    return tuple(sorted(p.parent.name for p in ROBOTS_DIR.glob("*/config.toml")))


def load(name: str = "abb_irb4600", config: Path | None = None) -> Robot:
    """Load arm ``name`` with its own ``robots/<name>/config.toml``, or with the configuration file
    ``config`` (same format: e.g. another lidar mount; a local URDF is looked up in ``robots/<name>/`` if
    that exists, else beside ``config``). ``UnknownRobot`` lists the known names."""
    folder = ROBOTS_DIR / name
    if config is None:
        if name not in known_robots():
            raise UnknownRobot(name, known_robots())
        config = folder / "config.toml"
    config = Path(config)
    arm = load_arm_config(config, name, folder if folder.is_dir() else config.parent)
    return build_robot(arm)
