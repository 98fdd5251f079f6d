"""Collision checks of a sampled joint path against the cell's obstacles and the arm itself.

Distances come from coal through Pinocchio's ``GeometryModel``: the robot's collision geometries plus
obstacle ``GeometryObject``s on the universe joint. Pairs of geometries on the same or adjacent joints are
not checked (they touch by construction), nor pairs of fixed geometries.

Every sample is covered, but distances are only computed where needed (conservative advancement): a point
of a geometry moves at most ``sum_j c_j |dq_j|`` between two samples, where ``c_j`` bounds its distance
from revolute joint j's axis (link offsets along the chain plus the geometry's bounding sphere, a
configuration-independent bound). Joints that are common ancestors of both geometries of a pair move them
rigidly together and do not count. After measuring distance d at sample k, the samples whose accumulated
motion bound stays below d - padding cannot be closer than the padding and are skipped.
"""

from __future__ import annotations

from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from planning.errors import CollisionDetected
from robots.robot import Robot

_UNBOUNDED = 1e9  # motion coefficient of joints we cannot bound (checked at every sample instead)
_UNIVERSE = 0


@dataclass(frozen=True)
class Obstacle:
    """A fixed obstacle: a coal shape at ``T_base_obstacle`` (its centre and axes in the base frame)."""

    name: str
    shape: coal.CollisionGeometry
    T_base_obstacle: pin.SE3


@dataclass(frozen=True)
class CollisionScene:
    """The robot's geometries plus obstacles, the checked pairs and their motion-bound coefficients.

    ``motion_coeff`` (n_pairs, nq) [m/rad]: the pair's distance changes by at most ``motion_coeff @ |dq|``.
    ``padding_m`` (n_pairs,) [m]: the smallest distance allowed for each pair.
    """

    robot: Robot
    geometry_model: pin.GeometryModel
    pair_names: tuple[tuple[str, str], ...]
    motion_coeff: np.ndarray
    padding_m: np.ndarray
    obstacle_names: frozenset[str]


@dataclass(frozen=True)
class CollisionSummary:
    """Result of a clean check: the smallest distances measured (to obstacles, between links) and where,
    and the work it took."""

    min_distance_m: float  # arm to obstacles, smallest measured [m]
    closest_pair: tuple[str, str]
    t_s: float
    min_self_distance_m: float  # between non-adjacent links, smallest measured [m]
    closest_self_pair: tuple[str, str]
    min_distance_bound_m: float  # guaranteed lower bound of the arm-obstacle distance at every sample [m]
    n_samples: int
    n_distance_queries: int  # pair distances actually computed (vs n_samples * n_pairs)
    n_pairs: int


def _chain(model: pin.Model, joint: int) -> list[int]:
    """Joint ids from ``joint`` up to (not including) the universe."""
    chain = []
    while joint != _UNIVERSE:
        chain.append(joint)
        joint = int(model.parents[joint])
    return chain


def _geometry_coeff(model: pin.Model, obj: pin.GeometryObject) -> np.ndarray:
    """(nq,) [m/rad]: how fast any point of ``obj`` can move per unit motion of each joint."""
    coeff = np.zeros(model.nq)
    shape = obj.geometry
    shape.computeLocalAABB()
    reach = float(np.linalg.norm(obj.placement.act(np.asarray(shape.aabb_center)))) + float(shape.aabb_radius)
    for joint in _chain(model, int(obj.parentJoint)):  # from the geometry's joint towards the base
        kind = model.joints[joint].shortname()
        idx = model.joints[joint].idx_q
        if kind.startswith("JointModelR") and model.joints[joint].nq == 1:
            coeff[idx] = reach
        elif kind.startswith("JointModelP") and model.joints[joint].nq == 1:
            coeff[idx] = 1.0
        else:
            coeff[idx : idx + model.joints[joint].nq] = _UNBOUNDED
        reach += float(np.linalg.norm(model.jointPlacements[joint].translation))
    return coeff


def _adjacent(model: pin.Model, a: int, b: int) -> bool:
    return a == b or int(model.parents[a]) == b or int(model.parents[b]) == a


def build_scene(
    robot: Robot, obstacles: list[Obstacle], obstacle_padding_m: float, self_padding_m: float
) -> CollisionScene:
    """Robot geometries plus ``obstacles``; pairs: every moving geometry with every obstacle (kept
    ``obstacle_padding_m`` apart), and every two geometries on non-adjacent joints, at least one moving
    (kept ``self_padding_m`` apart) [m], except the link pairs the robot's configuration disables."""
    model = robot.model
    geometry_model = robot.collision_model.clone()
    robot_ids = list(range(geometry_model.ngeoms))
    obstacle_ids = [
        geometry_model.addGeometryObject(pin.GeometryObject(o.name, _UNIVERSE, _UNIVERSE, o.T_base_obstacle, o.shape))
        for o in obstacles
    ]
    objects = geometry_model.geometryObjects
    joint_of = [int(o.parentJoint) for o in objects]
    coeff = [_geometry_coeff(model, o) for o in objects]
    pairs: list[tuple[int, int]] = []
    for i in robot_ids:
        if joint_of[i] == _UNIVERSE:
            continue
        pairs.extend((i, k) for k in obstacle_ids)
    n_obstacle_pairs = len(pairs)
    link_of = [model.frames[int(o.parentFrame)].name for o in objects]
    disabled = {frozenset(p) for p in robot.disabled_collision_pairs}
    for n, i in enumerate(robot_ids):
        for k in robot_ids[n + 1 :]:
            if joint_of[i] == _UNIVERSE and joint_of[k] == _UNIVERSE:
                continue
            if frozenset((link_of[i], link_of[k])) in disabled:
                continue
            if not _adjacent(model, joint_of[i], joint_of[k]):
                pairs.append((i, k))
    geometry_model.removeAllCollisionPairs()
    for i, k in pairs:
        geometry_model.addCollisionPair(pin.CollisionPair(i, k))
    # Joints moving both geometries of a pair (common ancestors) do not change their distance.
    moves = np.zeros((len(objects), model.nq), dtype=bool)
    for g, joint in enumerate(joint_of):
        for j in _chain(model, joint):
            moves[g, model.joints[j].idx_q : model.joints[j].idx_q + model.joints[j].nq] = True
    first, second = np.array(pairs, dtype=int).reshape(-1, 2).T
    C = np.array(coeff).reshape(len(objects), model.nq)
    rows = (C[first] + C[second]) * ~(moves[first] & moves[second])
    return CollisionScene(
        robot=robot,
        geometry_model=geometry_model,
        pair_names=tuple((objects[i].name, objects[k].name) for i, k in pairs),
        motion_coeff=rows,
        obstacle_names=frozenset(o.name for o in obstacles),
        padding_m=np.where(np.arange(len(pairs)) < n_obstacle_pairs, obstacle_padding_m, self_padding_m),
    )


def check_path(scene: CollisionScene, q: np.ndarray, dt_s: float) -> CollisionSummary:
    """Every sample of ``q`` (n, nq) [rad] keeps every pair at least its ``scene.padding_m`` apart.

    Raises ``CollisionDetected`` (the geometry, the obstacle or other link, the time, the distance) at
    the first sample found closer. ``dt_s`` only serves to report times.
    """
    model = scene.robot.model
    data = model.createData()
    geometry_data = scene.geometry_model.createData()
    n, n_pairs = len(q), len(scene.pair_names)
    steps = np.abs(np.diff(q, axis=0))
    bound = np.vstack([np.zeros((1, n_pairs)), np.cumsum(steps @ scene.motion_coeff.T, axis=0)])
    next_due = np.zeros(n_pairs, dtype=int)
    is_obstacle_pair = np.array([other in scene.obstacle_names for _, other in scene.pair_names], dtype=bool)
    best: dict[bool, tuple[float, int, int]] = {True: (np.inf, -1, 0), False: (np.inf, -1, 0)}  # distance, pair, sample
    lower = {True: np.inf, False: np.inf}
    queries = 0
    while n_pairs:
        k = int(next_due.min())
        if k >= n:
            break
        pin.updateGeometryPlacements(model, data, scene.geometry_model, geometry_data, q[k])
        for p in np.flatnonzero(next_due == k):
            distance = float(pin.computeDistance(scene.geometry_model, geometry_data, int(p)).min_distance)
            queries += 1
            kind = bool(is_obstacle_pair[p])
            if distance < best[kind][0]:
                best[kind] = (distance, int(p), k)
            padding = float(scene.padding_m[p])
            if distance < padding:
                link, other = scene.pair_names[p]
                raise CollisionDetected(link, other, k * dt_s, distance, padding)
            budget = bound[k, p] + (distance - padding)
            next_due[p] = max(k + 1, int(np.searchsorted(bound[:, p], budget, side="right")))
            skipped_bound = distance - (bound[min(next_due[p], n) - 1, p] - bound[k, p])
            lower[kind] = min(lower[kind], skipped_bound)
    distance, p_closest, k_closest = best[True]
    self_distance, p_self, _ = best[False]
    return CollisionSummary(
        min_distance_m=distance,
        closest_pair=scene.pair_names[p_closest] if p_closest >= 0 else ("", ""),
        t_s=k_closest * dt_s,
        min_self_distance_m=self_distance,
        closest_self_pair=scene.pair_names[p_self] if p_self >= 0 else ("", ""),
        min_distance_bound_m=float(lower[True]),
        n_samples=n,
        n_distance_queries=queries,
        n_pairs=n_pairs,
    )
