"""Per-arm configuration (``robots/<name>/config.toml``): model source, mounted frames, limits, reach.

The numbers that differ between set-ups (where the lidar sits, where the rope's eye is held, how fast the
joints may move) live in the TOML file, never in code: a user with another mount edits numbers.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from robots.errors import RobotConfigError
from robots.toml_io import build, read_toml, table, vector

SOURCES = ("local", "example-robot-data")


@dataclass(frozen=True)
class ModelSource:
    """Where the URDF comes from.

    ``source`` is ``"local"`` (``urdf`` relative to the config's folder) or ``"example-robot-data"``
    (``urdf`` relative to that installed package's ``robots/`` folder). ``lock_joints`` are joints frozen at
    ``lock_q`` [rad or m] (e.g. a gripper's fingers) so the model holds the arm's joints only.
    """

    urdf: str
    source: str = "local"
    tool_frame: str = "tool0"
    lock_joints: tuple[str, ...] = ()
    lock_q: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise ValueError(f"source {self.source!r} is not one of {SOURCES}")
        if len(self.lock_q) not in (0, len(self.lock_joints)):
            raise ValueError("lock_q must be empty or give one value per entry of lock_joints")


@dataclass(frozen=True)
class FrameMount:
    """A frame fixed to ``parent``: offset ``xyz_m`` [m] and orientation ``rpy_rad`` [rad] in ``parent``."""

    frame: str
    xyz_m: tuple[float, ...]
    rpy_rad: tuple[float, ...]
    parent: str = "tool0"


@dataclass(frozen=True)
class LimitsConfig:
    """Per-joint limits in joint order: ``v_max`` [rad/s], ``a_max`` [rad/s^2], ``j_max`` [rad/s^3].

    ``q_min``/``q_max`` [rad] are optional: absent means the URDF's. All may only be stricter than the
    URDF's (checked by the loader).
    """

    v_max: tuple[float, ...]
    a_max: tuple[float, ...]
    j_max: tuple[float, ...]
    q_min: tuple[float, ...] | None = None
    q_max: tuple[float, ...] | None = None


@dataclass(frozen=True)
class ReachConfig:
    """The quick reachability bound used by IK before iterating.

    ``wrist_frame`` is a frame at the wrist centre, fixed with respect to the tool frames (its position
    follows from a tool target alone). The wrist centre can never be farther than ``radius_m`` [m] from
    the point ``center_xyz_m`` [m] (base frame). ``radius_m`` absent: the loader computes a conservative
    bound (sum of the link offsets from joint 1 to the wrist), with ``center_xyz_m`` absent meaning joint
    1's origin.
    """

    wrist_frame: str
    center_xyz_m: tuple[float, ...] | None = None
    radius_m: float | None = None


@dataclass(frozen=True)
class ArmConfig:
    """Everything in one ``config.toml`` read from ``path``; a local URDF is looked up in ``folder``."""

    name: str
    path: Path
    folder: Path
    model: ModelSource
    lidar: FrameMount
    tcp: FrameMount
    limits: LimitsConfig
    reach: ReachConfig
    q_observe: tuple[float, ...]
    observe_cell: str
    disabled_collision_pairs: tuple[tuple[str, str], ...] = ()  # link pairs never checked (SRDF-style)


def load_arm_config(path: Path, name: str | None = None, folder: Path | None = None) -> ArmConfig:
    """Read and check one arm configuration file (tables ``model``, ``mount.lidar``, ``gripper``,
    ``limits``, ``reach``, ``observe``); ``name`` and ``folder`` default to the file's folder."""
    path = Path(path)
    data = read_toml(path)
    known = {"model", "mount", "gripper", "limits", "reach", "observe", "collision"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise RobotConfigError(path, "", f"unknown tables {unknown}; expected {sorted(known)}")
    mount = table(data, "mount", path)
    observe = table(data, "observe", path)
    limits = build(LimitsConfig, table(data, "limits", path), path, "limits")
    lidar = build(FrameMount, table(mount, "lidar", path), path, "mount.lidar")
    tcp = build(FrameMount, table(data, "gripper", path), path, "gripper")
    for mounted, key in ((lidar, "mount.lidar"), (tcp, "gripper")):
        vector(mounted.xyz_m, 3, path, f"{key}.xyz_m")
        vector(mounted.rpy_rad, 3, path, f"{key}.rpy_rad")
    reach = build(ReachConfig, table(data, "reach", path), path, "reach")
    vector(reach.center_xyz_m, 3, path, "reach.center_xyz_m")
    unknown_observe = sorted(set(observe) - {"q", "cell"})
    if unknown_observe or "q" not in observe:
        raise RobotConfigError(path, "observe", 'must give q = [...] [rad] and optionally cell = "<name>"')
    q_observe = tuple(float(v) for v in observe["q"])
    collision = data.get("collision", {})
    if set(collision) - {"disabled_pairs"}:
        raise RobotConfigError(path, "collision", 'only disabled_pairs = [["link_a", "link_b"], ...] is known')
    pairs = collision.get("disabled_pairs", [])
    if not all(isinstance(p, list) and len(p) == 2 and all(isinstance(n, str) for n in p) for p in pairs):
        raise RobotConfigError(path, "collision.disabled_pairs", "must be a list of [link, link] name pairs")
    return ArmConfig(
        name=name or path.parent.name,
        path=path,
        folder=folder or path.parent,
        model=build(ModelSource, table(data, "model", path), path, "model"),
        lidar=lidar,
        tcp=tcp,
        limits=limits,
        reach=reach,
        q_observe=q_observe,
        observe_cell=str(observe.get("cell", "default")),
        disabled_collision_pairs=tuple((a, b) for a, b in pairs),
    )
