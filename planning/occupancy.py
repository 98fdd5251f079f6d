"""The eye's path against rope already on the bollard, checked on the SAMPLED trajectory.

Independent of how the trajectory was made (as :mod:`planning.verify`): forward kinematics of every
sample gives the TCP (the eye's centre; the eye lies in the TCP's x-y plane); the eye is ``RING_POINTS``
points on its inner circle. At every sample each ring point must stay ``collision_padding_m`` clear of
every line leading away (a capsule of ``occupants.line_radius_m`` about its seen axis), and wherever the eye
surrounds the bollard's axis (its centre within the eye's radius of it) its lowest point must stay
``collision_padding_m`` above the highest existing eye's top.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planning.config import PlanningConfig
from planning.errors import OccupantTooClose
from planning.task import PlacementTask
from planning.types import Trajectory
from planning.verify import tcp_poses
from robots.robot import Robot

RING_POINTS = 24  # points on the eye's inner circle


@dataclass(frozen=True)
class OccupantClearance:
    """The smallest clearances measured [m] (inf when there is no such occupant)."""

    to_lines_m: float
    above_eye_m: float


def segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance [m] of points ``p`` (..., 3) from the segment ``a -> b`` (3,)."""
    d = b - a
    t = np.clip(((p - a) @ d) / max(float(d @ d), 1e-18), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * d), axis=-1)


def eye_ring(R: np.ndarray, p: np.ndarray, radius_m: float) -> np.ndarray:
    """(n, RING_POINTS, 3) the eye's inner circle [m] at TCP rotations ``R`` (n, 3, 3), positions ``p``."""
    a = np.linspace(0.0, 2.0 * np.pi, RING_POINTS, endpoint=False)
    local = radius_m * np.column_stack([np.cos(a), np.sin(a), np.zeros_like(a)])  # TCP frame
    return p[:, None, :] + np.einsum("nij,kj->nki", R, local)


def check_occupants(
    trajectory: Trajectory, robot: Robot, task: PlacementTask, config: PlanningConfig
) -> OccupantClearance:
    """Every sample's eye clear of the occupants by the padding; ``OccupantTooClose`` at the first that is not."""
    occ = task.occupants
    if occ.eye_top_m is None and not occ.lines:
        return OccupantClearance(np.inf, np.inf)
    R, p = tcp_poses(robot, trajectory.q)
    ring = eye_ring(R, p, config.eye_radius_m)
    pad, dt = config.collision_padding_m, trajectory.dt_s
    to_lines = np.inf
    for k, line in enumerate(occ.lines):
        a, b = np.asarray(line.p_base_from, float), np.asarray(line.p_base_to, float)
        u = (b - a) / max(float(np.linalg.norm(b - a)), 1e-12)
        b = b + config.occupants.line_extension_m * u
        d = segment_distance(ring, a, b).min(axis=1) - config.occupants.line_radius_m
        i = int(np.argmin(d))
        to_lines = min(to_lines, float(d[i]))
        if d[i] < pad:
            raise OccupantTooClose(f"rope line {k + 1}", i * dt, float(d[i]), pad)
    above = np.inf
    if occ.eye_top_m is not None:
        up = task.up_base
        foot = task.p_base_top - task.bollard.height_m * up
        rel = p - task.p_base_top
        offset = np.linalg.norm(rel - np.outer(rel @ up, up), axis=1)
        around = offset < config.eye_radius_m
        if around.any():
            low = ((ring - foot) @ up).min(axis=1) - occ.eye_top_m  # the eye's lowest point above the top
            low = np.where(around, low, np.inf)
            i = int(np.argmin(low))
            above = float(low[i])
            if above < pad:
                raise OccupantTooClose("the existing eye's top", i * dt, above, pad)
    return OccupantClearance(to_lines, above)
