"""The application's configuration: which arm, which cell, which templates, and each stage's settings.

One TOML file (``config/mooring.toml`` by default) with tables ``[app]`` and ``[perception]`` (see
:mod:`perception.config`); planning's overrides live in their own file (``app.planning_config``, same
format as ``planning/default.toml``). Defaults live in the stages'
own dataclasses; this file only says what differs at a site. Relative paths resolve against the repo.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from perception.config import REPO_ROOT, PerceptionConfig
from planning.config import PlanningConfig
from planning.config import load_config as load_planning_config

DEFAULT_CONFIG = REPO_ROOT / "config" / "mooring.toml"


class ConfigFileError(ValueError):
    """The application's configuration file is missing or malformed (names the file and the key)."""


@dataclass(frozen=True)
class AppConfig:
    robot: str = "abb_irb4600"  # an arm of robots/ (robots.known_robots())
    robot_config: str | None = None  # another config.toml for that arm (a different lidar mount)
    cell: str = "default"  # a cell of robots/cells/
    method: str = "mfcm"  # default perception method: "mfcm" or "3dfm"
    calibration_template: str = "data/templates/calibration_99.npz"  # MFCM's template (from perception.calibrate)
    planning_config: str | None = None  # a planning TOML laid over planning/default.toml

    def path(self, value: str) -> Path:
        p = Path(value)
        return p if p.is_absolute() else REPO_ROOT / p


@dataclass(frozen=True)
class MooringConfig:
    app: AppConfig = field(default_factory=AppConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    planning: PlanningConfig = field(default_factory=load_planning_config)
    source: str = "<defaults>"


def load_config(path: str | Path | None = None) -> MooringConfig:
    """Read the application's TOML (``config/mooring.toml`` when ``path`` is None)."""
    path = Path(path) if path is not None else DEFAULT_CONFIG
    try:
        with path.open("rb") as fh:
            data: dict[str, Any] = tomllib.load(fh)
    except FileNotFoundError as exc:
        raise ConfigFileError(f"configuration file {path} does not exist") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigFileError(f"configuration file {path} is not valid TOML: {exc}") from exc
    unknown = set(data) - {"app", "perception"}
    if unknown:
        raise ConfigFileError(f"configuration file {path} has unknown tables {sorted(unknown)}")
    app_table = data.get("app", {})
    known = {f.name for f in dataclasses.fields(AppConfig)}
    if set(app_table) - known:
        raise ConfigFileError(f"configuration file {path} [app] has unknown keys {sorted(set(app_table) - known)}")
    try:
        perception = PerceptionConfig.from_dict(data.get("perception", {}))
        app = AppConfig(**app_table)
        planning = load_planning_config(app.path(app.planning_config) if app.planning_config else None)
    except ValueError as exc:
        raise ConfigFileError(f"configuration file {path}: {exc}") from exc
    return MooringConfig(app=app, perception=perception, planning=planning, source=str(path))
