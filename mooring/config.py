"""The site configuration: one TOML file, one typed section per stage, read once by one strict loader.

``config/mooring.toml`` (the default, bundled) or ``--config FILE`` holds the sections

    [app]          which arm, which cell, which detector, which template           (:class:`AppConfig`)
    [perception]   the per-frame detector and the bollard model (scale, mesh)      (perception.config)
    [ik]           inverse kinematics                                              (robots' IkConfig)
    [planning]     the rope placement                                              (planning.config)
    [preview]      the Meshcat preview                                             (mooring.preview.config)
    [controller]   the ABB controller link: EGM streaming, RAPID export            (controller.config)
    [cell]         the closed loop on a moving ship: [cell.loop], [cell.tracker]   (mooring.cell.config)

Each stage is handed its own section only. Defaults live in the sections' dataclasses (one place); the
file says what the site sets. The project's one loader (:mod:`configkit`) refuses unknown keys, wrong
types and out-of-range values with a :class:`configkit.ConfigError` naming the file, the dotted key and
the value; :func:`dump_config` writes the effective configuration back as TOML.

A new stage's section is one field of :class:`SiteConfig`: a frozen dataclass (``configkit.Checked``,
fields declared with ``configkit.setting(default, ge=..., le=...)``) added as
``controller: ControllerConfig = field(default_factory=ControllerConfig)``; the loader, the refusals
and ``--dump-config`` need nothing else.

Relative paths resolve against the project root (the checkout, or the installed package's bundled
``config/`` and ``data/``): see :mod:`configkit.resources`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import configkit
from configkit import Checked, ConfigError, setting
from configkit.resources import default_site_config, resolve
from controller.config import ControllerConfig
from mooring.cell.config import CellConfig
from mooring.preview.config import PreviewConfig
from perception.config import PerceptionConfig
from planning.config import PlanningConfig
from robots import known_robots
from robots.cell import known_cells
from robots.ik import IkConfig

ConfigFileError = ConfigError  # the name this module used before the one loader; the same class


@dataclass(frozen=True)
class AppConfig(Checked):
    """What the application runs: which arm in which cell, the default detector and MFCM's template."""

    robot: str = setting("abb_irb4600", min_length=1)  # an arm of robots/ (robots.known_robots())
    robot_config: str | None = setting(None, path="file")  # another config.toml for that arm (another mount)
    cell: str = setting("default", min_length=1)  # a cell of robots/cells/ (robots.cell.known_cells())
    method: Literal["mfcm", "3dfm"] = "3dfm"  # the default detector ("mfcm" needs calibration_template)
    # MFCM's template (.npz, made by python -m perception.calibrate from the site's calibration scan)
    calibration_template: str | None = setting(None, path="file")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.robot_config is None and self.robot not in known_robots():
            raise ConfigError("robot", self.robot, "must be one of " + ", ".join(repr(r) for r in known_robots()))
        if self.method == "mfcm" and self.calibration_template is None:
            raise ConfigError("method", self.method, "needs app.calibration_template (MFCM's template from the site)")
        if self.cell not in known_cells():
            raise ConfigError("cell", self.cell, "must be one of " + ", ".join(repr(c) for c in known_cells()))

    def path(self, value: str) -> Path:
        """A configured path, resolved (absolute, or against the project root)."""
        return resolve(value)


@dataclass(frozen=True)
class SiteConfig(Checked):
    """The whole site configuration, one section per stage (see the module's docstring)."""

    app: AppConfig = field(default_factory=AppConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    ik: IkConfig = field(default_factory=IkConfig)
    planning: PlanningConfig = field(default_factory=PlanningConfig)
    preview: PreviewConfig = field(default_factory=PreviewConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    cell: CellConfig = field(default_factory=CellConfig)
    source: str = field(default="<defaults>", init=False, compare=False)  # the file it was read from


MooringConfig = SiteConfig  # the application's earlier name for it


def load_config(path: str | Path | None = None) -> SiteConfig:
    """The site configuration from the TOML file ``path`` (the bundled ``config/mooring.toml`` when None).

    Raises :class:`configkit.ConfigError` (file, dotted key, value, what is allowed) for anything the
    file should not say: no configuration that loads can make a stage run with a bad value.
    """
    path = Path(path) if path is not None else default_site_config()
    config = configkit.from_mapping(SiteConfig, configkit.read_toml(path), str(path))
    object.__setattr__(config, "source", str(path))  # frozen; not a key of the file
    return config


def dump_config(config: SiteConfig) -> str:
    """The effective configuration as TOML (every key of every section), loading back to equal values."""
    header = f"# The effective site configuration (from {config.source}), as python -m mooring.plan --dump-config prints it.\n"
    return header + configkit.dump(config)
