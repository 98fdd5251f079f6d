"""The cell's fixed obstacles as coal shapes: the bollard (a cylinder enclosing its head, down to the quay),
the quay (a box) and the rope lines leading away from the bollard (capsules)."""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin

from planning.collision import Obstacle
from planning.config import OccupantsConfig
from planning.task import PlacementTask
from robots.cell import Cell


def _frame_with_z(z: np.ndarray) -> np.ndarray:
    """A rotation (3, 3) whose third column is the unit vector ``z``."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def bollard_obstacle(task: PlacementTask) -> Obstacle:
    """A cylinder of the head's radius along the bollard's axis, from the quay up to the head top."""
    b = task.bollard
    centre = task.p_base_top - 0.5 * b.height_m * task.up_base
    return Obstacle("bollard", coal.Cylinder(b.head_radius_m, b.height_m), pin.SE3(_frame_with_z(task.up_base), centre))


def quay_obstacle(cell: Cell) -> Obstacle:
    """The quay box of the cell."""
    T = cell.quay.T_base_quay
    return Obstacle("quay", coal.Box(*(float(s) for s in cell.quay.size_m)), pin.SE3(T[:3, :3], T[:3, 3]))


def line_obstacles(task: PlacementTask, config: OccupantsConfig) -> list[Obstacle]:
    """The lines leading away from the bollard (``task.occupants``) as capsules of ``line_radius_m`` [m]
    about their seen axes, each extended ``line_extension_m`` [m] beyond its far end (towards the ship)."""
    out = []
    for k, line in enumerate(task.occupants.lines):
        a, b = np.asarray(line.p_base_from, float), np.asarray(line.p_base_to, float)
        length = float(np.linalg.norm(b - a))
        if length < 1e-6:
            continue
        u = (b - a) / length
        b = b + config.line_extension_m * u
        length += config.line_extension_m
        T = pin.SE3(_frame_with_z(u), 0.5 * (a + b))
        out.append(Obstacle(f"rope line {k + 1}", coal.Capsule(config.line_radius_m, length), T))
    return out


def cell_obstacles(task: PlacementTask, cell: Cell, config: OccupantsConfig | None = None) -> list[Obstacle]:
    """Every fixed obstacle of a placement: the bollard, the quay and the lines leading away from it."""
    lines = line_obstacles(task, config or OccupantsConfig())
    return [bollard_obstacle(task), quay_obstacle(cell), *lines]
