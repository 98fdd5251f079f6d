"""Planning configuration: typed dataclasses holding planning's defaults and their allowed ranges.

The defaults live here only (the ``[planning]`` section of a site file overrides any subset). Values are
checked by the project's one loader (:mod:`configkit`): unknown keys, wrong types, non-finite numbers
and out-of-range values are refused with :class:`configkit.ConfigError` naming the file, the key and the
value. Work-setting values (the controller period, iteration counts) are capped so that no
configuration makes a plan take minutes or fill the memory with samples.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from configkit import Checked, ConfigError, from_mapping, load, setting

__all__ = [
    "ChecksConfig",
    "ConfigError",
    "KeepOutConfig",
    "LineConfig",
    "OccupantsConfig",
    "PlanningConfig",
    "load_config",
]


@dataclass(frozen=True)
class LineConfig(Checked):
    """Straight Cartesian moves (descent and straight retreat): path limits, line tolerance and the
    warm-started IK along the line."""

    v_mps: float = setting(0.25, ge=0.01, le=10.0, unit="m/s")  # path speed limit
    a_mps2: float = setting(1.0, ge=0.01, le=100.0, unit="m/s^2")  # path acceleration limit
    j_mps3: float = setting(5.0, ge=0.01, le=10_000.0, unit="m/s^3")  # path jerk limit
    max_deviation_m: float = setting(0.002, gt=0.0, le=0.05, unit="m")  # largest TCP distance from the line
    # Newton residual per sample (pose error norm [m] + [rad]); jerk checks amplify it by 8/dt^3 (0.13 rad/s^3)
    ik_tolerance: float = setting(1e-9, gt=0.0, le=1e-3)
    ik_max_iterations: int = setting(10, ge=1, le=100)  # Newton iterations per sample before giving up
    # sequential warm-started IK every ik_stride samples, batch-refined in between (1 = all sequential)
    ik_stride: int = setting(8, ge=1, le=64)
    max_slowdowns: int = setting(5, ge=0, le=20)  # how often the path limits may be scaled down for the joints
    slowdown_margin: float = setting(1.01, ge=1.0, le=2.0)  # extra factor on the computed time stretch


@dataclass(frozen=True)
class ChecksConfig(Checked):
    """Verification of a sampled trajectory."""

    limit_rtol: float = setting(1e-6, ge=0.0, le=1e-2)  # relative slack on joint limits (float rounding only)


@dataclass(frozen=True)
class KeepOutConfig(Checked):
    """Where a bollard may stand, beyond the cell's quay footprint."""

    min_base_distance_m: float = setting(0.8, ge=0.0, le=10.0, unit="m")  # bollard axis from the base's z axis
    quay_height_tolerance_m: float = setting(0.10, ge=0.0, le=1.0, unit="m")  # |foot height - quay top| allowed
    max_axis_tilt_rad: float = setting(0.26, ge=0.0, le=1.5707963267948966, unit="rad")  # axis from the base's +z


@dataclass(frozen=True)
class OccupantsConfig(Checked):
    """Planning around rope already on the bollard (perception's ``bollard.occupants``)."""

    eye_clearance_m: float = setting(
        0.025, ge=0.0, le=1.0, unit="m"
    )  # the release is never lower than the highest existing eye's top plus this [m] (the sampled path is
    #   verified against collision_padding_m above that top: a smaller value is refused there)
    min_head_engagement_m: float = setting(
        0.01, ge=0.0, le=1.0, unit="m"
    )  # ... and at least this below the head's top (the eye around the head, to fall onto the other eye),
    #   or the placement is refused [m]
    line_radius_m: float = setting(
        0.02, gt=0.0, le=0.5, unit="m"
    )  # a line leading away is an obstacle of this radius about its seen axis [m] (the thickest rope's)
    line_extension_m: float = setting(
        0.5, ge=0.0, le=20.0, unit="m"
    )  # ... extended this far beyond its farthest seen return, towards the ship [m]
    approach_yaws_deg: tuple[float, ...] = setting(
        (0.0, 90.0, -90.0, 180.0), ge=-180.0, le=180.0, min_length=1, unit="deg"
    )  # approach sides tried in turn (the eye's yaw about the bollard's axis) when a line is in the way


@dataclass(frozen=True)
class PlanningConfig(Checked):
    """Everything the placement planner needs besides the task, the robot, the cell and the bollard's
    geometry (which comes from the scaled bollard model, :mod:`perception.model`)."""

    dt_s: float = setting(0.004, ge=0.001, le=0.1, unit="s")  # controller period (EGM runs at 250 Hz)
    eye_diameter_m: float = setting(0.62, gt=0.0, le=5.0, unit="m")  # rope eye's inner diameter
    clearance_m: float = setting(0.10, ge=0.0, le=2.0, unit="m")  # eye centre above the head top before the descent
    release_depth_m: float = setting(0.05, ge=0.0, le=2.0, unit="m")  # eye below the head's underside at release
    retreat_height_m: float = setting(0.15, ge=0.0, le=2.0, unit="m")  # eye above the head top after the retreat
    release_dwell_s: float = setting(0.3, ge=0.0, le=10.0, unit="s")  # standstill while the gripper lets go
    sigma_factor: float = setting(3.0, ge=0.0, le=10.0)  # k: the eye margin must exceed k x perception's 1-sigma
    collision_padding_m: float = setting(0.02, ge=0.0, le=1.0, unit="m")  # least distance arm-obstacle
    self_collision_padding_m: float = setting(0.005, ge=0.0, le=1.0, unit="m")  # least distance between links
    synchronization: Literal["phase", "time"] = "phase"  # joint moves: straight in joint space, or time-synced
    line: LineConfig = field(default_factory=LineConfig)
    checks: ChecksConfig = field(default_factory=ChecksConfig)
    keepout: KeepOutConfig = field(default_factory=KeepOutConfig)
    occupants: OccupantsConfig = field(default_factory=OccupantsConfig)

    @property
    def eye_radius_m(self) -> float:
        """Inner radius of the rope's eye [m]."""
        return 0.5 * self.eye_diameter_m

    @staticmethod
    def from_dict(data: dict[str, Any], source: str = "", prefix: str = "planning") -> PlanningConfig:
        """Build from the ``[planning]`` section's table; refuses bad keys and values with ``ConfigError``."""
        return from_mapping(PlanningConfig, data, source, prefix)


def load_config(path: Path | str | None = None, table: str | None = None) -> PlanningConfig:
    """The defaults, or planning's settings from the TOML file at ``path``: its top level, or its table
    ``table`` (``"planning"`` in a site file)."""
    if path is None:
        return PlanningConfig()
    return load(PlanningConfig, path, table)
