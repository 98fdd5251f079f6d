"""Checks of every commanded sample, online: joint limits, the eye's clearance around the head, collisions.

The static plan checks a whole sampled trajectory after the fact (``planning.verify``); the loop has one
new sample per 4 ms cycle and checks it before it is sent, with the same limits and the same collision
scene (``planning.collision.build_scene``: the arm's links, the bollard cylinder and the quay box), but
with the obstacles where the tracker predicts them in the moving base frame.

Every sample must also leave the arm able to stop: ``check_stop`` bounds how far the brake from it
(``Brake``: Ruckig's braking profile, as a stop commands it) and the obstacles meanwhile
(``ObstacleDrift``) can close each pair's gap, with the same motion bound (pairs short of slack are
followed along the brake's samples); a sample whose brake could not keep a pair outside its padding is
refused.

Collisions use planning's motion bound incrementally: each checked pair keeps a slack (its last measured
distance minus its padding) that every cycle uses up by the pair's bound on how far the arm can have
moved it (``scene.motion_coeff @ |dq|``) plus how far its obstacle moved; only pairs whose slack is gone
are measured again with coal.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from mooring.cell.errors import StopReserveExceeded
from planning.collision import CollisionScene
from planning.differences import UNITS
from planning.errors import CollisionDetected, InsufficientMargin, LimitViolation
from robots.robot import Robot

_CONVEX = frozenset({"Box", "Cylinder", "Capsule", "Sphere", "Cone", "Ellipsoid", "Convex", "ConvexBase"})


def _is_convex(geometry: object) -> bool:
    """Whether a coal shape is convex (the separating plane of its closest points then bounds it)."""
    return type(geometry).__name__ in _CONVEX


@dataclass(frozen=True)
class ObstacleMotion:
    """How far any point of an obstacle moves when its pose changes: ``extent_m`` bounds the distance
    of its points from its origin [m]."""

    geometry_id: int
    extent_m: float


@dataclass(frozen=True)
class ObstacleDrift:
    """Where the obstacles (the bollard, the quay with it) go at m times of a brake: ``shift_m`` (m, 3)
    [m] their predicted translation from now, ``margin_m`` (m,) [m] what that prediction may miss in any
    direction (the head's jerk bound, the axis' tilt at the obstacle's extent), and ``bound_m`` (m,) [m]
    how far they can have gone at all, whatever the prediction (the sea's speed bound)."""

    shift_m: np.ndarray
    margin_m: np.ndarray
    bound_m: np.ndarray

    @staticmethod
    def standing(m: int) -> ObstacleDrift:
        """Obstacles that stay where they are (before a track: the nominal cell)."""
        return ObstacleDrift(np.zeros((m, 3)), np.zeros(m), np.zeros(m))

    def towards(self, normal: np.ndarray | None) -> np.ndarray:
        """(m,) [m]: how far the obstacles can have come towards a link: the prediction along ``normal``
        (unit, from the link to the obstacle: a shift against it closes the gap; None: in any direction)
        plus its margin, or the speed bound if that is less."""
        if normal is None:
            along = np.linalg.norm(self.shift_m, axis=1)
        else:
            along = np.maximum(-(self.shift_m @ normal), 0.0)
        return np.minimum(along + self.margin_m, self.bound_m)


@dataclass(frozen=True)
class Brake:
    """The brake a stop from a candidate sample would command: ``reach_rad`` (nq,) [rad] a bound on how far
    each joint goes from the candidate during it, ``drift_m`` [m] a bound on how far the obstacles go
    meanwhile in any direction, and ``samples()`` its commanded samples (n, nq) [rad] (row 0: the
    candidate) with the obstacles' drift at their times (made only when the bounds do not suffice)."""

    reach_rad: np.ndarray
    drift_m: float
    samples: Callable[[], tuple[np.ndarray, ObstacleDrift]]


class CollisionMonitor:
    """Incremental collision checking of one sample per call against moving obstacles."""

    def __init__(self, scene: CollisionScene, extents_m: dict[str, float]) -> None:
        self.scene = scene
        self.model = scene.robot.model
        self.data = self.model.createData()
        self.geometry_data = scene.geometry_model.createData()
        objects = scene.geometry_model.geometryObjects
        ids = {o.name: i for i, o in enumerate(objects)}
        self.obstacles = {name: ObstacleMotion(ids[name], extents_m[name]) for name in scene.obstacle_names}
        self.pair_obstacle = [other if other in scene.obstacle_names else None for _, other in scene.pair_names]
        self.obstacle_pairs = np.array([i for i, o in enumerate(self.pair_obstacle) if o is not None], dtype=int)
        convex = tuple(_is_convex(o.geometry) for o in objects)
        first_second = [(cp.first, cp.second) for cp in scene.geometry_model.collisionPairs]
        self.pair_convex = [convex[i] and convex[k] for i, k in first_second]
        self.slack = np.full(len(scene.pair_names), -1.0)  # measure every pair at the first sample
        self.last_q: np.ndarray | None = None
        self.min_distance_m = np.inf
        self.n_queries = 0

    def _move_obstacles(self, poses: dict[str, pin.SE3]) -> dict[str, float]:
        moved = {}
        for name, pose in poses.items():
            ob = self.obstacles[name]
            obj = self.scene.geometry_model.geometryObjects[ob.geometry_id]
            old = obj.placement
            # (math.sqrt of the dot product: np.linalg.norm's own arithmetic for a vector, without its checks)
            turn = pin.log3(old.rotation.T @ pose.rotation)
            step = pose.translation - old.translation
            moved[name] = math.sqrt(step.dot(step)) + math.sqrt(turn.dot(turn)) * ob.extent_m
            obj.placement = pose
        return moved

    def check(self, q: np.ndarray, obstacle_poses: dict[str, pin.SE3], t_s: float) -> float:
        """Raise ``CollisionDetected`` if sample ``q`` [rad] brings a pair inside its padding; returns the
        smallest distance measured this call [m] (inf when no pair needed measuring)."""
        moved = self._move_obstacles(obstacle_poses)
        if self.last_q is not None:
            use = self.scene.motion_coeff @ np.abs(q - self.last_q)
            use += np.array([moved.get(o, 0.0) if o else 0.0 for o in self.pair_obstacle])
            self.slack -= use
        self.last_q = np.array(q, dtype=float)
        due = np.flatnonzero(self.slack <= 0.0)
        if not due.size:
            return float("inf")
        pin.updateGeometryPlacements(self.model, self.data, self.scene.geometry_model, self.geometry_data, q)
        smallest = float("inf")
        for p in due:
            d = float(pin.computeDistance(self.scene.geometry_model, self.geometry_data, int(p)).min_distance)
            self.n_queries += 1
            smallest = min(smallest, d)
            padding = float(self.scene.padding_m[p])
            if d < padding:
                link, other = self.scene.pair_names[p]
                raise CollisionDetected(link, other, t_s, d, padding)
            self.slack[p] = d - padding
        self.min_distance_m = min(self.min_distance_m, smallest)
        return smallest

    def check_stop(self, brake: Brake, t_s: float) -> None:
        """After ``check(q, ...)`` passed for a candidate ``q``: raise ``StopReserveExceeded`` unless every
        sample of the brake from it keeps every pair outside its padding, the obstacles drifting.

        First the whole brake at once, by the motion bound on the pairs' slack (no query: most cycles end
        here). A pair short of it is followed along the brake's samples: measured at one, the motion
        bound clears the samples after it that it can, and the next measurement is at the first it
        cannot; a sample inside the padding refuses the candidate. There the obstacle's drift counts only
        as far as it goes towards the link (along the measured separation of two convex shapes, else in
        any direction). The pairs with the bollard and the quay only, what moves on its own: the arm's
        own pairs are checked on every commanded sample, as in the static plan (following them along
        every brake costs the mesh arms several ms a cycle)."""
        obstacle_pairs = self.obstacle_pairs
        need = self.scene.motion_coeff[obstacle_pairs] @ brake.reach_rad + brake.drift_m
        short = obstacle_pairs[self.slack[obstacle_pairs] < need]
        if not short.size:
            return
        q, drift = brake.samples()
        for p in short:
            self._follow(int(p), q, drift, t_s)

    def _follow(self, pair: int, q: np.ndarray, drift: ObstacleDrift, t_s: float) -> None:
        """One pair along the brake's samples ``q`` (n, nq) [rad] (see ``check_stop``)."""
        coeff, padding = self.scene.motion_coeff[pair], float(self.scene.padding_m[pair])
        k, n = 0, len(q)
        while k < n:
            pin.updateGeometryPlacements(self.model, self.data, self.scene.geometry_model, self.geometry_data, q[k])
            result = pin.computeDistance(self.scene.geometry_model, self.geometry_data, pair)
            d = float(result.min_distance)
            self.n_queries += 1
            if k == 0:
                self.slack[pair] = d - padding
            normal = np.asarray(result.normal) if self.pair_convex[pair] and d > 0.0 else None
            closing = np.abs(q[k:] - q[k]) @ coeff + drift.towards(normal)[k:]  # at each later sample [m]
            if closing[0] > d - padding:
                link, other = self.scene.pair_names[pair]
                raise StopReserveExceeded(link, other, t_s, d - padding, float(closing[0]))
            over = closing > d - padding
            k += int(np.argmax(over)) if over.any() else n - k


class LimitMonitor:
    """Position limits of each sample and finite-difference velocity, acceleration and jerk over the last
    four samples, as ``planning.verify.check_limits`` does for a whole trajectory (same ``rtol``)."""

    def __init__(self, robot: Robot, dt_s: float, rtol: float, q0: np.ndarray) -> None:
        self.robot = robot
        self.dt = dt_s
        self.rtol = rtol
        self.history = [np.array(q0, float)] * 4  # at rest before the first sample
        self.names = robot.joint_names
        lim = robot.limits
        self.bounds = (lim.v_max, lim.a_max, lim.j_max)
        self.q_tol = rtol * (lim.q_max - lim.q_min)  # the positions' tolerance [rad], made once

    def check(self, q: np.ndarray, t_s: float) -> None:
        """Raise ``LimitViolation`` (joint, quantity, time, value, limit) if sample ``q`` breaks a limit
        as the next sample after the accepted ones (``accept`` it once it is the one commanded: a sample
        refused by another check must not become the history its replacement is differenced against)."""
        lim, names, q_tol = self.robot.limits, self.names, self.q_tol
        for excess, bound in (
            (lim.q_min - q - q_tol, lim.q_min),
            (q - lim.q_max - q_tol, lim.q_max),
        ):
            if (excess > 0.0).any():
                j = int(excess.argmax())
                raise LimitViolation(names[j], "position", t_s, float(q[j]), float(bound[j]), UNITS["position"])
        q3, q2, q1, q0 = self.history[-3], self.history[-2], self.history[-1], q
        dt = self.dt
        derivatives = {
            "velocity": (q0 - q1) / dt,
            "acceleration": (q0 - 2 * q1 + q2) / dt**2,
            "jerk": (q0 - 3 * q1 + 3 * q2 - q3) / dt**3,
        }
        for (quantity, value), limit in zip(derivatives.items(), self.bounds):
            ratio = np.abs(value) / limit
            j = int(ratio.argmax())
            if ratio[j] > 1.0 + self.rtol:
                raise LimitViolation(names[j], quantity, t_s, float(value[j]), float(limit[j]), UNITS[quantity])

    def accept(self, q: np.ndarray) -> None:
        """``q`` [rad] is the sample commanded: the next ``check`` differences against it."""
        self.history = [*self.history[-3:], np.array(q, float)]


def eye_clearance_m(
    p_eye: np.ndarray, p_top: np.ndarray, up: np.ndarray, eye_radius_m: float, head_radius_m: float
) -> tuple[float, float]:
    """(height of the eye centre above the head top along the axis [m], clearance between the eye's rim
    and the head: eye radius - head radius - the eye centre's distance from the axis [m])."""
    rel = np.asarray(p_eye, float) - np.asarray(p_top, float)
    h = float(rel @ up)
    offset = float(np.linalg.norm(rel - h * up))
    return h, eye_radius_m - head_radius_m - offset


def check_clearance(h_m: float, clearance_m: float, required_m: float, head_depth_m: float, t_s: float) -> None:
    """``InsufficientMargin`` if the eye is level with the head (from its top down to its underside) and
    its clearance is below ``required_m`` [m] (k * the predicted 1-sigma)."""
    if -head_depth_m <= h_m <= 0.0 and clearance_m < required_m:
        raise InsufficientMargin(clearance_m, required_m, where=f"eye clearance around the head at t = {t_s:.3f} s:")
