"""Planning configuration: typed dataclasses whose values come from ``planning/default.toml``.

The defaults live in that TOML file only; :func:`load_config` reads it and overlays an optional user file
(any subset of the keys). Unknown keys and wrongly typed values are refused, naming the key.
"""

from __future__ import annotations

import dataclasses
import tomllib
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

DEFAULT_TOML = Path(__file__).with_name("default.toml")


class ConfigError(ValueError):
    """A configuration file has an unknown key or a value of the wrong type."""

    def __init__(self, key: str, detail: str) -> None:
        self.key = key
        self.detail = detail
        super().__init__(f"planning configuration key {key!r} {detail}.")


@dataclass(frozen=True)
class LineConfig:
    """Straight Cartesian moves: path limits, line tolerance and the warm-started IK along the line."""

    v_mps: float  # path speed limit [m/s]
    a_mps2: float  # path acceleration limit [m/s^2]
    j_mps3: float  # path jerk limit [m/s^3]
    max_deviation_m: float  # largest TCP distance from the line [m]
    ik_tolerance: float  # Newton residual per sample (norm of the pose error's log, [m] and [rad] mixed)
    ik_max_iterations: int
    ik_stride: int  # sequential warm-started IK every ik_stride samples, batch-refined in between
    max_slowdowns: int  # how often the path limits may be scaled down to meet the joint limits
    slowdown_margin: float  # extra factor (>= 1) on the computed time stretch


@dataclass(frozen=True)
class ChecksConfig:
    """Verification of a sampled trajectory."""

    limit_rtol: float  # relative slack on joint limits in finite-difference checks (rounding only)


@dataclass(frozen=True)
class KeepOutConfig:
    """Where a bollard may stand, beyond the cell's quay footprint."""

    min_base_distance_m: float  # horizontal distance of the bollard axis from the base's z axis [m]
    quay_height_tolerance_m: float  # |foot height - quay top| allowed [m]
    max_axis_tilt_rad: float  # largest angle of the bollard axis from the base's +z [rad]


@dataclass(frozen=True)
class BollardDefaults:
    """Bollard facts the cell does not carry."""

    head_depth_m: float  # head top to the head's underside [m]


@dataclass(frozen=True)
class PlanningConfig:
    """Everything the placement planner needs besides the task, the robot and the cell."""

    dt_s: float  # controller period [s]
    eye_diameter_m: float  # rope eye's inner diameter [m]
    clearance_m: float  # eye centre above the head top before the descent [m]
    release_depth_m: float  # eye below the head's underside at release [m]
    retreat_height_m: float  # eye above the head top after the straight retreat [m]
    release_dwell_s: float  # standstill at the bottom while the gripper lets go [s]
    sigma_factor: float  # k on perception's 1-sigma for the eye margin
    collision_padding_m: float  # minimum allowed distance arm-obstacle [m]
    self_collision_padding_m: float  # minimum allowed distance between non-adjacent links [m]
    synchronization: str  # "phase" or "time" for joint moves
    line: LineConfig
    checks: ChecksConfig
    keepout: KeepOutConfig
    bollard: BollardDefaults

    @property
    def eye_radius_m(self) -> float:
        """Inner radius of the rope's eye [m]."""
        return 0.5 * self.eye_diameter_m


def _merge(base: dict[str, Any], override: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``base`` with ``override`` laid over it, table by table; unknown keys raise ``ConfigError``."""
    merged = dict(base)
    for key, value in override.items():
        name = f"{prefix}{key}"
        if key not in base:
            raise ConfigError(name, "is not a known key")
        if isinstance(base[key], dict):
            if not isinstance(value, dict):
                raise ConfigError(name, "must be a table")
            merged[key] = _merge(base[key], value, prefix=f"{name}.")
        else:
            merged[key] = value
    return merged


def _build(cls: type, values: dict[str, Any], prefix: str = "") -> Any:
    """Instantiate dataclass ``cls`` from a (nested) dict, checking every field's type."""
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        name = f"{prefix}{f.name}"
        if f.name not in values:
            raise ConfigError(name, "is missing")
        value, hint = values[f.name], hints[f.name]
        if dataclasses.is_dataclass(hint):
            kwargs[f.name] = _build(hint, value, prefix=f"{name}.")
        elif hint is float and isinstance(value, (int, float)) and not isinstance(value, bool):
            kwargs[f.name] = float(value)
        elif isinstance(value, hint) and not (hint is int and isinstance(value, bool)):
            kwargs[f.name] = value
        else:
            raise ConfigError(name, f"must be of type {hint.__name__}, got {value!r}")
    return cls(**kwargs)


def load_config(path: Path | str | None = None) -> PlanningConfig:
    """The default configuration, overlaid with the TOML file at ``path`` if one is given."""
    with DEFAULT_TOML.open("rb") as fh:
        values = tomllib.load(fh)
    if path is not None:
        with Path(path).open("rb") as fh:
            values = _merge(values, tomllib.load(fh))
    config = _build(PlanningConfig, values)
    if config.synchronization not in ("phase", "time"):
        raise ConfigError("synchronization", f"must be 'phase' or 'time', got {config.synchronization!r}")
    return config
