"""Per-arm configuration (``robots/<name>/config.toml``): model source, mounted frames, limits, reach.

The numbers that differ between set-ups (where the lidar sits, where the rope's eye is held, how fast the
joints may move) live in the TOML file, never in code: a user with another mount edits numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from configkit import Checked, ConfigError, setting
from robots.toml_io import load

SOURCES = ("local", "example-robot-data")  # where a URDF may come from (ModelSource.source)


@dataclass(frozen=True)
class ModelSource(Checked):
    """Where the URDF comes from.

    ``source`` is ``"local"`` (``urdf`` relative to the config's folder) or ``"example-robot-data"``
    (``urdf`` relative to that installed package's ``robots/`` folder). ``lock_joints`` are joints frozen at
    ``lock_q`` [rad or m] (e.g. a gripper's fingers) so the model holds the arm's joints only.
    """

    urdf: str = setting(min_length=1)
    source: Literal["local", "example-robot-data"] = "local"
    tool_frame: str = setting("tool0", min_length=1)
    lock_joints: tuple[str, ...] = ()
    lock_q: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        super().__post_init__()
        if len(self.lock_q) not in (0, len(self.lock_joints)):
            raise ConfigError("lock_q", self.lock_q, "must be empty or give one value per entry of lock_joints")


@dataclass(frozen=True)
class FrameMount(Checked):
    """A frame fixed to ``parent``: offset ``xyz_m`` [m] and orientation ``rpy_rad`` [rad] in ``parent``."""

    frame: str = setting(min_length=1)
    xyz_m: tuple[float, ...] = setting(length=3, ge=-10.0, le=10.0, unit="m")
    rpy_rad: tuple[float, ...] = setting(length=3, ge=-7.0, le=7.0, unit="rad")
    parent: str = setting("tool0", min_length=1)


@dataclass(frozen=True, kw_only=True)
class LidarMount(FrameMount):
    """``[mount.lidar]``: the lidar's frame plus its body, a cylinder about the lidar's z axis centred on
    the frame, ``body_radius_m`` [m] across half and ``body_length_m`` [m] tall (collision and preview)."""

    body_radius_m: float = setting(gt=0.0, le=0.5, unit="m")
    body_length_m: float = setting(gt=0.0, le=0.5, unit="m")


@dataclass(frozen=True, kw_only=True)
class GripperMount(FrameMount):
    """``[gripper]``: the rope TCP frame plus the gripper's body, a box of ``bar_size_m`` [m] (x, y, z in
    ``parent``) from ``parent``'s origin out along its +z, ending short of the rope's eye (the TCP)."""

    bar_size_m: tuple[float, ...] = setting(length=3, gt=0.0, le=2.0, unit="m")

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.bar_size_m[2] < self.xyz_m[2]:
            raise ConfigError(
                "bar_size_m", self.bar_size_m, f"the bar must end short of the rope's eye at z = {self.xyz_m[2]:g} m"
            )


@dataclass(frozen=True)
class LimitsConfig(Checked):
    """Per-joint limits in joint order: ``v_max`` [rad/s], ``a_max`` [rad/s^2], ``j_max`` [rad/s^3].

    ``q_min``/``q_max`` [rad] are optional: absent means the URDF's. All may only be stricter than the
    URDF's (checked by the loader).
    """

    v_max: tuple[float, ...] = setting(ge=0.05, le=100.0, min_length=1, unit="rad/s")
    a_max: tuple[float, ...] = setting(ge=0.05, le=1000.0, min_length=1, unit="rad/s^2")
    j_max: tuple[float, ...] = setting(ge=0.5, le=100_000.0, min_length=1, unit="rad/s^3")
    q_min: tuple[float, ...] | None = setting(None, ge=-100.0, le=100.0)
    q_max: tuple[float, ...] | None = setting(None, ge=-100.0, le=100.0)


@dataclass(frozen=True)
class ReachConfig(Checked):
    """The quick reachability bound used by IK before iterating.

    ``wrist_frame`` is a frame at the wrist centre, fixed with respect to the tool frames (its position
    follows from a tool target alone). The wrist centre can never be farther than ``radius_m`` [m] from
    the point ``center_xyz_m`` [m] (base frame). ``radius_m`` absent: the loader computes a conservative
    bound (sum of the link offsets from joint 1 to the wrist), with ``center_xyz_m`` absent meaning joint
    1's origin.
    """

    wrist_frame: str = setting(min_length=1)
    center_xyz_m: tuple[float, ...] | None = setting(None, length=3, ge=-10.0, le=10.0, unit="m")
    radius_m: float | None = setting(None, gt=0.0, le=20.0, unit="m")


@dataclass(frozen=True)
class ArmConfig:
    """Everything in one ``config.toml`` read from ``path``; a local URDF is looked up in ``folder``."""

    name: str
    path: Path
    folder: Path
    model: ModelSource
    lidar: LidarMount
    tcp: GripperMount
    limits: LimitsConfig
    reach: ReachConfig
    q_observe: tuple[float, ...]
    observe_cell: str
    disabled_collision_pairs: tuple[tuple[str, str], ...] = ()  # link pairs never checked (SRDF-style)


@dataclass(frozen=True)
class MountTables(Checked):
    """``[mount.*]``: frames mounted on the arm (the lidar)."""

    lidar: LidarMount = setting()


@dataclass(frozen=True)
class ObserveTable(Checked):
    """``[observe]``: the observation pose ``q`` [rad] and the cell it was computed for."""

    q: tuple[float, ...] = setting(ge=-100.0, le=100.0, min_length=1, unit="rad")
    cell: str = setting("default", min_length=1)


@dataclass(frozen=True)
class CollisionTable(Checked):
    """``[collision]``: link pairs never checked for self-collision (SRDF-style)."""

    disabled_pairs: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True)
class ArmFile(Checked):
    """The tables of one ``config.toml``, as the loader reads them."""

    model: ModelSource = setting()
    mount: MountTables = setting()
    gripper: GripperMount = setting()
    limits: LimitsConfig = setting()
    reach: ReachConfig = setting()
    observe: ObserveTable = setting()
    collision: CollisionTable = field(default_factory=CollisionTable)


def load_arm_config(path: Path, name: str | None = None, folder: Path | None = None) -> ArmConfig:
    """Read and check one arm configuration file (tables ``model``, ``mount.lidar``, ``gripper``,
    ``limits``, ``reach``, ``observe``, optionally ``collision``) with the project's one loader;
    ``name`` and ``folder`` default to the file's folder."""
    path = Path(path)
    arm = load(ArmFile, path)
    return ArmConfig(
        name=name or path.parent.name,
        path=path,
        folder=folder or path.parent,
        model=arm.model,
        lidar=arm.mount.lidar,
        tcp=arm.gripper,
        limits=arm.limits,
        reach=arm.reach,
        q_observe=arm.observe.q,
        observe_cell=arm.observe.cell,
        disabled_collision_pairs=arm.collision.disabled_pairs,
    )
