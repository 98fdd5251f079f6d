"""The placement task (where the bollard is, how big) and the Cartesian poses that lay the eye over it.

Frames: everything is in the robot's base frame. The TCP is the centre of the rope's eye; the eye lies in
the TCP's x-y plane, so "eye plane perpendicular to the bollard axis" means TCP z along -up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from planning.config import PlanningConfig
from planning.errors import InsufficientMargin, OccupiedBollard
from robots.cell import Cell

_DEGENERATE = 1e-9  # below this a direction has no usable horizontal part


@dataclass(frozen=True)
class BollardGeometry:
    """The bollard's size.

    ``head_radius_m``: horizontal radius enclosing the head [m]; ``head_depth_m``: from the head top down
    to the head's underside, which the rope must get below [m]; ``height_m``: head top above the quay [m].
    """

    head_radius_m: float
    head_depth_m: float
    height_m: float


@dataclass(frozen=True)
class RopeLineObstacle:
    """A line leading away from the bollard, base frame [m]: its seen axis from ``p_base_from`` (near
    the bollard) to ``p_base_to``; ``rise_rad`` above the horizontal."""

    p_base_from: np.ndarray
    p_base_to: np.ndarray
    rise_rad: float = 0.0


@dataclass(frozen=True)
class TaskOccupants:
    """Rope already on the bollard: ``eye_top_m`` the highest existing eye's top above the bollard's foot,
    along its axis [m] (None without an eye); ``lines`` leading away."""

    eye_top_m: float | None = None
    lines: tuple[RopeLineObstacle, ...] = ()


@dataclass(frozen=True)
class PlacementTask:
    """Lay the eye over one bollard.

    ``p_base_top``: (3,) top-surface centroid in the base frame [m]; ``up_base``: (3,) the bollard's axis
    (normalised on construction); ``sigma_m``: perception's 1-sigma position uncertainty [m].
    """

    p_base_top: np.ndarray
    up_base: np.ndarray
    bollard: BollardGeometry
    sigma_m: float
    occupants: TaskOccupants = TaskOccupants()

    def __post_init__(self) -> None:
        p = np.asarray(self.p_base_top, dtype=float).reshape(3)
        up = np.asarray(self.up_base, dtype=float).reshape(3)
        norm = float(np.linalg.norm(up))
        if not np.isfinite(norm) or norm < _DEGENERATE:
            raise ValueError(f"bollard axis up_base {up.tolist()} has no direction.")
        object.__setattr__(self, "p_base_top", p)
        object.__setattr__(self, "up_base", up / norm)


def task_from_detection(
    p_lidar: np.ndarray, normal_lidar: np.ndarray, sigma_m: float, T_base_lidar: np.ndarray, bollard: BollardGeometry
) -> PlacementTask:
    """The task for a detection in the lidar frame (``perception.types.Detection``'s ``p_lidar`` [m],
    ``normal_lidar`` and ``sigma_m`` [m]), with ``T_base_lidar`` (4x4) the lidar's pose when it scanned."""
    R, t = np.asarray(T_base_lidar)[:3, :3], np.asarray(T_base_lidar)[:3, 3]
    return PlacementTask(
        p_base_top=R @ np.asarray(p_lidar, dtype=float) + t,
        up_base=R @ np.asarray(normal_lidar, dtype=float),
        bollard=bollard,
        sigma_m=float(sigma_m),
    )


@dataclass(frozen=True)
class PlacementPoses:
    """TCP targets in the base frame: above the head, at release depth, and at the top of the retreat."""

    T_base_above: pin.SE3
    T_base_release: pin.SE3
    T_base_retreat: pin.SE3
    eye_margin_m: float  # eye radius - head radius [m]
    required_margin_m: float  # k * sigma + padding [m]


def eye_margin(task: PlacementTask, config: PlanningConfig) -> tuple[float, float]:
    """(margin, required) [m]: raises ``InsufficientMargin`` with both if the eye is too small."""
    margin = config.eye_radius_m - task.bollard.head_radius_m
    required = config.sigma_factor * task.sigma_m + config.collision_padding_m
    if margin < required:
        raise InsufficientMargin(margin, required, where=f"eye radius {config.eye_radius_m:.3f} m vs head")
    return margin, required


def occupant_top_m(task: PlacementTask, config: PlanningConfig) -> float | None:
    """The highest rope [m] above the bollard's foot (along its axis) where the new eye comes down: the
    highest existing eye's top, and every line leading away (its seen axis plus ``line_radius_m``) where it
    passes within the eye's radius plus the padding and the line's radius of the axis. None without rope."""
    occ = task.occupants
    tops = [] if occ.eye_top_m is None else [occ.eye_top_m]
    up = task.up_base
    foot = task.p_base_top - task.bollard.height_m * up
    reach = config.eye_radius_m + config.collision_padding_m + config.occupants.line_radius_m
    for line in occ.lines:
        a, b = np.asarray(line.p_base_from, float), np.asarray(line.p_base_to, float)
        s = np.linspace(0.0, 1.0, max(2, int(np.ceil(np.linalg.norm(b - a) / 0.01)) + 1))[:, None]
        p = a + s * (b - a) - foot
        height = p @ up
        radial = np.linalg.norm(p - np.outer(height, up), axis=1)
        inside = radial <= reach
        if inside.any():
            tops.append(float(height[inside].max()) + config.occupants.line_radius_m)
    return max(tops) if tops else None


def release_depth_m(task: PlacementTask, config: PlanningConfig) -> float:
    """How far [m] below the head's highest point the eye is released: the head's depth plus
    ``release_depth_m``, but never lower than the highest rope where it comes down (:func:`occupant_top_m`:
    an existing eye's top, a line crossing its circle) plus ``occupants.eye_clearance_m``;
    ``OccupiedBollard`` if that leaves the eye less than ``occupants.min_head_engagement_m`` below the
    head's top (it would not go over the head)."""
    depth = task.bollard.head_depth_m + config.release_depth_m
    top = occupant_top_m(task, config)
    if top is None:
        return depth
    occ = config.occupants
    floor_depth = task.bollard.height_m - (top + occ.eye_clearance_m)  # below the head top [m]
    depth = min(depth, floor_depth)
    if depth < occ.min_head_engagement_m:
        raise OccupiedBollard(
            f"rope already on it reaches {top:.3f} m above the quay where the eye comes down, so the release "
            f"(at least {occ.eye_clearance_m:.3f} m above it) would be {depth:.3f} m below the head's top, "
            f"less than the {occ.min_head_engagement_m:.3f} m needed to go over the head"
        )
    return depth


def eye_rotation(up_base: np.ndarray, R_base_tcp_start: np.ndarray) -> np.ndarray:
    """TCP orientation with z = -up and the yaw about the axis closest to the start's orientation.

    With z fixed, trace(R_start^T R) is largest for x along the projection of x_s + y_s x z onto the plane
    perpendicular to z, which is the smallest rotation away from the start (no needless wrist spin).
    """
    z = -np.asarray(up_base, dtype=float)
    x_s, y_s = R_base_tcp_start[:, 0], R_base_tcp_start[:, 1]
    x = x_s + np.cross(y_s, z)
    x -= (x @ z) * z
    if np.linalg.norm(x) < _DEGENERATE:  # start z exactly along +up: every yaw is equally far
        x = x_s - (x_s @ z) * z
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def placement_poses(
    task: PlacementTask, R_base_tcp_start: np.ndarray, config: PlanningConfig, yaw_rad: float = 0.0
) -> PlacementPoses:
    """The three TCP poses of the placement (above, release, retreat top), after the eye-margin check;
    ``yaw_rad`` turns the eye about the bollard's axis from the start's nearest yaw (the approach side)."""
    margin, required = eye_margin(task, config)
    R = eye_rotation(task.up_base, R_base_tcp_start)
    if yaw_rad:
        c, s = np.cos(yaw_rad), np.sin(yaw_rad)
        R = R @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    up, top = task.up_base, task.p_base_top
    depth_m = release_depth_m(task, config)
    return PlacementPoses(
        T_base_above=pin.SE3(R, top + config.clearance_m * up),
        T_base_release=pin.SE3(R, top - depth_m * up),
        T_base_retreat=pin.SE3(R, top + config.retreat_height_m * up),
        eye_margin_m=margin,
        required_margin_m=required,
    )


def model_bollard() -> BollardGeometry:
    """The default bollard's geometry measured on its scaled CAD model (:mod:`perception.model`, the one
    place the bollard's scale and shape are defined): head radius, head depth, height [m]."""
    from perception.config import BollardConfig
    from perception.model import load_bollard_model

    model = load_bollard_model(BollardConfig())
    return BollardGeometry(head_radius_m=model.head_radius_m, head_depth_m=model.head_depth_m, height_m=model.height_m)


def nominal_bollard(cell: Cell, head_depth_m: float | None = None) -> BollardGeometry:
    """The cell's bollard: head radius = half the diagonal of its head footprint, its height; the head's
    depth ``head_depth_m`` [m], by default measured on the scaled CAD model (:func:`model_bollard`)."""
    half = 0.5 * np.asarray(cell.bollard.head_size_m, dtype=float)
    return BollardGeometry(
        head_radius_m=float(np.linalg.norm(half)),
        head_depth_m=model_bollard().head_depth_m if head_depth_m is None else head_depth_m,
        height_m=cell.bollard.height_m,
    )


def nominal_task(
    cell: Cell, sigma_m: float, offset_base_m: np.ndarray | None = None, bollard: BollardGeometry | None = None
) -> PlacementTask:
    """A task at the cell's nominal bollard (shifted by ``offset_base_m`` (3,) [m]), axis straight up;
    ``bollard`` defaults to :func:`nominal_bollard` (pass it when making many tasks: it loads the model)."""
    offset = np.zeros(3) if offset_base_m is None else np.asarray(offset_base_m, dtype=float)
    return PlacementTask(
        p_base_top=cell.p_base_head_top + offset,
        up_base=np.array([0.0, 0.0, 1.0]),
        bollard=nominal_bollard(cell) if bollard is None else bollard,
        sigma_m=sigma_m,
    )
