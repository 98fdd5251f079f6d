"""Where a bollard may be: standing upright on the quay, clear of the quay's edge and of the robot's base.

A detection that puts the bollard elsewhere (in the water, on the deck, inside the robot) is refused before
any motion is planned towards it.
"""

from __future__ import annotations

import numpy as np

from planning.config import PlanningConfig
from planning.errors import BollardInKeepOut
from planning.task import PlacementTask
from robots.cell import Cell

_Z = np.array([0.0, 0.0, 1.0])


def _xyz(p: np.ndarray) -> tuple[float, float, float]:
    return (float(p[0]), float(p[1]), float(p[2]))


def check_bollard_region(task: PlacementTask, cell: Cell, config: PlanningConfig) -> np.ndarray:
    """The bollard's foot point (3,) [m] in the base frame; ``BollardInKeepOut`` naming the region if the
    bollard is tilted, off the quay (or closer to its edge than the head's radius), not at the quay's
    height, or within ``min_base_distance_m`` of the robot's base axis."""
    keep = config.keepout
    top = task.p_base_top
    tilt = float(np.arccos(np.clip(task.up_base @ _Z, -1.0, 1.0)))
    if tilt > keep.max_axis_tilt_rad:
        raise BollardInKeepOut(
            "upright region",
            _xyz(top),
            f"its axis is {tilt:.3f} rad from vertical, more than {keep.max_axis_tilt_rad:.3f} rad",
        )
    foot = top - task.bollard.height_m * task.up_base
    dz = float(foot[2] - cell.quay.top_z_m)
    if abs(dz) > keep.quay_height_tolerance_m:
        raise BollardInKeepOut(
            "quay top",
            _xyz(top),
            f"its foot is {dz:+.3f} m from the quay top at z = {cell.quay.top_z_m:.3f} m "
            f"(tolerance {keep.quay_height_tolerance_m:.3f} m)",
        )
    quay = cell.quay
    rel = foot[:2] - np.asarray(quay.edge_point_xy_m, dtype=float)
    inland = float(rel @ quay.inland)
    along = float(rel @ quay.edge_direction)
    r = task.bollard.head_radius_m
    if not (r <= inland <= quay.depth_m - r and abs(along) <= 0.5 * quay.length_m - r):
        raise BollardInKeepOut(
            "quay footprint",
            _xyz(top),
            f"its foot is {inland:.3f} m inland and {along:+.3f} m along the edge, but the head "
            f"(radius {r:.3f} m) must fit within {quay.depth_m:.3f} m x {quay.length_m:.3f} m of quay",
        )
    base_distance = float(np.linalg.norm(top[:2]))
    if base_distance < keep.min_base_distance_m:
        raise BollardInKeepOut(
            "robot base keep-out",
            _xyz(top),
            f"its axis is {base_distance:.3f} m from the base axis, closer than {keep.min_base_distance_m:.3f} m",
        )
    return foot
