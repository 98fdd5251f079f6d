"""Collision checking with conservative advancement, against brute-force distances at every sample."""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest

import robots
from planning.collision import Obstacle, build_scene, check_path
from planning.errors import CollisionDetected
from planning.obstacles import cell_obstacles
from planning.task import nominal_task
from robots.cell import load_cell
from robots.ik import solve_ik
from robots.kinematics import Kinematics
from robots.robot import Robot

DT = 0.004
PAD, SELF_PAD = 0.02, 0.005
GJK_TOL = 1e-5  # coal distance precision: single-pair and all-pair queries differ by ~1e-7 m


@pytest.fixture(scope="module")
def robot() -> Robot:
    return robots.load("abb_irb4600")


# A pose with the tool pointing down above x ~ 1.4 m (the observation pose of an earlier default cell): the
# paths below start from it, so they do not depend on where the current cell puts the observation pose.
Q_ABOVE_QUAY = np.array([-0.10674, 0.29209, -0.04832, 0.0, 1.32703, -0.10674])


def obstacles() -> list[Obstacle]:
    quay = Obstacle("quay", coal.Box(3.0, 8.0, 1.0), pin.SE3(np.eye(3), np.array([2.3, 0.0, -0.8])))
    post = Obstacle("post", coal.Cylinder(0.2, 0.25), pin.SE3(np.eye(3), np.array([1.4, 0.0, -0.175])))
    return [quay, post]


def brute_force(robot: Robot, scene, q: np.ndarray) -> np.ndarray:
    """Distances (n, n_pairs) [m] of every pair at every sample."""
    data, gdata = robot.model.createData(), scene.geometry_model.createData()
    out = np.empty((len(q), len(scene.pair_names)))
    for k, qk in enumerate(q):
        pin.computeDistances(robot.model, data, scene.geometry_model, gdata, qk)
        out[k] = [r.min_distance for r in gdata.distanceResults]
    return out


def test_pairs_skip_adjacent_and_fixed_geometry(robot: Robot) -> None:
    scene = build_scene(robot, obstacles(), PAD, SELF_PAD)
    pairs = {frozenset(p) for p in scene.pair_names}
    assert frozenset(("link_1_0", "link_2_0")) not in pairs  # adjacent joints
    assert frozenset(("link_5_0", "gripper_0")) not in pairs  # adjacent joints
    assert frozenset(("gripper_0", "lidar_0")) not in pairs  # same joint
    assert frozenset(("base_link_0", "quay")) not in pairs  # both fixed
    assert frozenset(("link_4_0", "gripper_0")) in pairs
    assert frozenset(("gripper_0", "post")) in pairs
    assert frozenset(("base_link_0", "link_3_0")) in pairs


def test_motion_bound_covers_the_real_change_of_distance(robot: Robot) -> None:
    scene = build_scene(robot, obstacles(), PAD, SELF_PAD)
    rng = np.random.default_rng(0)
    q_a = rng.uniform(robot.limits.q_min, robot.limits.q_max, (200, robot.nq)) * 0.5
    q_b = q_a + rng.normal(scale=0.05, size=q_a.shape)
    d_a, d_b = brute_force(robot, scene, q_a), brute_force(robot, scene, q_b)
    bound = np.abs(q_b - q_a) @ scene.motion_coeff.T
    free = (d_a > 0) & (d_b > 0)  # penetration depths are not distances
    assert np.all(np.abs(d_b - d_a)[free] <= bound[free] + GJK_TOL)


def path(q0: np.ndarray, q1: np.ndarray, n: int) -> np.ndarray:
    s = 0.5 - 0.5 * np.cos(np.linspace(0.0, np.pi, n))
    return q0 + s[:, None] * (q1 - q0)


def test_a_free_path_passes_with_few_queries_and_honest_distances(robot: Robot) -> None:
    scene = build_scene(robot, obstacles(), PAD, SELF_PAD)
    q = path(Q_ABOVE_QUAY, Q_ABOVE_QUAY + np.array([0.6, -0.2, 0.2, 1.0, -0.3, 2.0]), 400)
    d = brute_force(robot, scene, q)
    obstacle_pairs = np.array([other in ("quay", "post") for _, other in scene.pair_names])
    assert np.all(d[:, obstacle_pairs] >= PAD) and np.all(d[:, ~obstacle_pairs] >= SELF_PAD)
    summary = check_path(scene, q, DT)
    true_min = float(d[:, obstacle_pairs].min())
    assert summary.min_distance_bound_m - GJK_TOL <= true_min <= summary.min_distance_m + GJK_TOL
    assert summary.min_self_distance_m >= float(d[:, ~obstacle_pairs].min()) - GJK_TOL
    assert summary.n_distance_queries < 0.1 * d.size


def test_a_path_into_the_quay_is_refused_where_brute_force_agrees(robot: Robot) -> None:
    scene = build_scene(robot, obstacles(), PAD, SELF_PAD)
    q_down = Q_ABOVE_QUAY + np.array([0.0, 0.9, 0.5, 0.0, 0.0, 0.0])  # reach down into the quay
    q = path(Q_ABOVE_QUAY, q_down, 300)
    d = brute_force(robot, scene, q)
    with pytest.raises(CollisionDetected) as info:
        check_path(scene, q, DT)
    err = info.value
    pair = scene.pair_names.index((err.link, err.obstacle))
    k = int(round(err.t_s / DT))
    assert d[k, pair] == pytest.approx(err.distance_m, abs=GJK_TOL)
    assert err.distance_m < scene.padding_m[pair]
    # No earlier sample of any pair violates its padding by more than the first found one could have missed.
    first_violation = int(np.flatnonzero((d < scene.padding_m).any(axis=1))[0])
    assert k >= first_violation


def test_a_target_putting_the_gripper_bar_through_the_quay_is_refused_naming_the_bar() -> None:
    """UR10 (no gripper in its URDF): the rope TCP 0.30 m under the quay top, 0.3 m beside the bollard and
    0.1 m inside the quay edge, tool down, puts only the bar's end (0.27 m short of the eye) 0.03 m into
    the quay; every other pair keeps its padding, so the refusal can only come from the bar the loader
    adds from ``[gripper] bar_size_m``."""
    robot = robots.load("ur10")
    cell = load_cell(robot.observe_cell)
    scene = build_scene(robot, cell_obstacles(nominal_task(cell, 0.01), cell), PAD, SELF_PAD)
    kin = Kinematics(robot)
    T_base_tcp = kin.placement(robot.q_observe, robot.tcp_frame)
    p_base_target = cell.p_base_bollard + np.array([*(0.3 * cell.quay.edge_direction - 0.2 * cell.quay.inland), -0.3])
    assert cell.quay.contains_xy(p_base_target[:2] - 0.09 * cell.quay.inland)  # well inside the edge
    target = pin.SE3(T_base_tcp.rotation, p_base_target)
    q = solve_ik(robot, target, robot.tcp_frame, robot.q_observe).q
    assert kin.placement(q, robot.tcp_frame).isApprox(target, 1e-6)
    d = brute_force(robot, scene, q[None])[0]
    bar = scene.pair_names.index(("gripper_0", "quay"))
    assert d[bar] < 0.0
    others = [p for p, pair in enumerate(scene.pair_names) if "gripper_0" not in pair]
    assert np.all(d[others] > scene.padding_m[others])
    with pytest.raises(CollisionDetected) as info:
        check_path(scene, q[None], DT)
    assert (info.value.link, info.value.obstacle) == ("gripper_0", "quay")
    assert "gripper_0" in str(info.value)
