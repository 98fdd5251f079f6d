"""plan_placement at the default cell's nominal bollard, checked independently, and its refusals."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest
from ruckig import InputParameter, Ruckig, Synchronization
from ruckig import Trajectory as RuckigTrajectory

from planning.bench import load_robot
from planning.collision import build_scene
from planning.config import PlanningConfig, load_config
from planning.errors import (
    BollardInKeepOut,
    CollisionDetected,
    InsufficientMargin,
    LimitViolation,
    StartOutOfLimits,
)
from planning.obstacles import cell_obstacles
from planning.planner import plan_placement
from planning.task import PlacementTask, nominal_task
from planning.types import Plan
from robots.cell import Cell, load_cell
from robots.errors import TargetOutOfReach
from robots.robot import Robot

SIGMA_M = 0.01
# The arm as configured (the rope TCP 0.65 m along tool z, 0.27 m past the gripper's 0.38 m bar).
TCP_Z_M = None


@pytest.fixture(scope="module")
def robot() -> Robot:
    return load_robot("abb_irb4600", TCP_Z_M)


@pytest.fixture(scope="module")
def cell() -> Cell:
    return load_cell()


@pytest.fixture(scope="module")
def config() -> PlanningConfig:
    return load_config()


@pytest.fixture(scope="module")
def task(cell: Cell) -> PlacementTask:
    return nominal_task(cell, SIGMA_M)


@pytest.fixture(scope="module")
def plan(task: PlacementTask, robot: Robot, cell: Cell, config: PlanningConfig) -> Plan:
    return plan_placement(task, robot, robot.q_observe, cell, config)


def tcp_poses(robot: Robot, q: np.ndarray) -> list[pin.SE3]:
    data, fid = robot.model.createData(), robot.model.getFrameId(robot.tcp_frame)
    out = []
    for qk in q:
        pin.framesForwardKinematics(robot.model, data, qk)
        out.append(data.oMf[fid].copy())
    return out


def test_nominal_plan_is_ok_and_starts_and_ends_at_rest(plan: Plan, robot: Robot, config: PlanningConfig) -> None:
    traj = plan.trajectory
    assert traj.dt_s == config.dt_s
    np.testing.assert_allclose(np.diff(traj.t), config.dt_s, atol=1e-12)
    np.testing.assert_allclose(traj.q[0], robot.q_observe, atol=1e-12)
    np.testing.assert_allclose(traj.q[-1], robot.q_observe, atol=1e-9)
    np.testing.assert_allclose(traj.qd[[0, -1]], 0.0, atol=1e-9)
    assert traj.joint_names == robot.joint_names
    starts = [traj.phases[p][0] for p in ("approach", "descend", "release", "retreat")]
    assert starts == sorted(starts) and traj.phases["retreat"][1] == len(traj.t)


def test_finite_differences_stay_within_every_joint_limit(plan: Plan, robot: Robot) -> None:
    q, dt, lim = plan.trajectory.q, plan.trajectory.dt_s, robot.limits
    assert np.all(q >= lim.q_min) and np.all(q <= lim.q_max)
    held = np.concatenate([np.repeat(q[:1], 3, 0), q, np.repeat(q[-1:], 3, 0)])
    for order, limit in ((1, lim.v_max), (2, lim.a_max), (3, lim.j_max)):
        d = np.diff(held, n=order, axis=0) / dt**order
        worst = float((np.abs(d) / limit).max())
        assert worst <= 1.0 + 1e-6, f"derivative {order} uses {worst:.4f} of its limit"


def test_velocities_and_accelerations_in_the_trajectory_match_its_positions(plan: Plan) -> None:
    traj = plan.trajectory
    dt = traj.dt_s
    central = (traj.q[2:] - traj.q[:-2]) / (2 * dt)
    np.testing.assert_allclose(traj.qd[1:-1], central, atol=2e-3)
    second = (traj.q[2:] - 2 * traj.q[1:-1] + traj.q[:-2]) / dt**2
    np.testing.assert_allclose(traj.qdd[1:-1], second, atol=0.05)


def test_descent_is_straight_down_the_axis_with_the_eye_level(
    plan: Plan, robot: Robot, task: PlacementTask, config: PlanningConfig
) -> None:
    start, stop = plan.trajectory.phases["descend"]
    poses = tcp_poses(robot, plan.trajectory.q[start - 1 : stop])
    p = np.array([T.translation for T in poses])
    top, up = task.p_base_top, task.up_base
    above = top + config.clearance_m * up
    bottom = top - (task.bollard.head_depth_m + config.release_depth_m) * up
    np.testing.assert_allclose(p[0], above, atol=1e-6)
    np.testing.assert_allclose(p[-1], bottom, atol=1e-6)
    rel = p - above
    off_axis = np.linalg.norm(rel - np.outer(rel @ up, up), axis=1)
    assert off_axis.max() <= 0.002
    assert np.all(np.diff(rel @ up) <= 1e-9)  # only ever going down
    for T in poses:
        np.testing.assert_allclose(T.rotation[:, 2], -up, atol=1e-6)  # eye plane perpendicular to the axis
    assert plan.report.min_eye_clearance_m >= config.sigma_factor * task.sigma_m


def test_retreat_rises_straight_up_before_the_joint_move(
    plan: Plan, robot: Robot, task: PlacementTask, config: PlanningConfig
) -> None:
    start, _ = plan.trajectory.phases["retreat"]
    q = plan.trajectory.q[start - 1 :]
    p = np.array([T.translation for T in tcp_poses(robot, q)])
    height = (p - task.p_base_top) @ task.up_base
    top_k = int(np.argmax(height >= config.retreat_height_m - 1e-6))
    rel = p[: top_k + 1] - task.p_base_top
    off_axis = np.linalg.norm(rel - np.outer(rel @ task.up_base, task.up_base), axis=1)
    assert off_axis.max() <= 0.002
    assert np.all(np.diff(height[: top_k + 1]) >= -1e-9)


def test_no_pair_comes_closer_than_its_padding_at_any_sample(
    plan: Plan, robot: Robot, task: PlacementTask, cell: Cell, config: PlanningConfig
) -> None:
    pads = (config.collision_padding_m, config.self_collision_padding_m)
    scene = build_scene(robot, cell_obstacles(task, cell), *pads)
    data, gdata = robot.model.createData(), scene.geometry_model.createData()
    worst = np.inf
    for qk in plan.trajectory.q[::2]:
        pin.computeDistances(robot.model, data, scene.geometry_model, gdata, qk)
        d = np.array([r.min_distance for r in gdata.distanceResults])
        worst = min(worst, float((d - scene.padding_m).min()))
    assert worst >= 0.0
    assert plan.report.min_distance_lower_bound_m >= config.collision_padding_m


def ruckig_minimum(q0: np.ndarray, q1: np.ndarray, robot: Robot) -> float:
    inp = InputParameter(robot.nq)
    inp.current_position, inp.target_position = q0.tolist(), q1.tolist()
    inp.max_velocity = robot.limits.v_max.tolist()
    inp.max_acceleration = robot.limits.a_max.tolist()
    inp.max_jerk = robot.limits.j_max.tolist()
    inp.synchronization = Synchronization.Phase
    out = RuckigTrajectory(robot.nq)
    Ruckig(robot.nq).calculate(inp, out)
    return out.duration


def test_joint_moves_take_ruckigs_own_minimum_and_the_total_is_not_longer_than_needed(
    plan: Plan, robot: Robot, config: PlanningConfig
) -> None:
    traj, dt = plan.trajectory, config.dt_s
    a0, a1 = traj.phases["approach"]
    minimum = ruckig_minimum(traj.q[a0], traj.q[a1 - 1], robot)
    assert minimum - 1e-9 <= (a1 - 1 - a0) * dt <= minimum + dt
    segments = {s.name: s for s in plan.report.segments}
    assert segments["approach"].ruckig_min_duration_s == pytest.approx(minimum, abs=1e-9)
    r0 = len(traj.q) - 1 - round(segments["return"].duration_s / dt)
    assert segments["return"].ruckig_min_duration_s == pytest.approx(
        ruckig_minimum(traj.q[r0], traj.q[-1], robot), abs=1e-9
    )
    n_moves = len(segments) - 1  # all but the dwell
    excess = plan.report.total_duration_s - plan.report.ruckig_min_duration_sum_s - plan.report.dwell_s
    assert -1e-9 <= excess <= n_moves * dt
    assert plan.report.synchronization == ("phase",)


# The ``plan.report`` object of the JSON output contract (README), in order.
REPORT_KEYS = [
    "phase_durations_s",
    "segments",
    "line_time_stretch",
    "ruckig_min_duration_sum_s",
    "dwell_s",
    "total_duration_s",
    "synchronization",
    "max_line_deviation_m",
    "max_eye_tilt_rad",
    "min_collision_distance_m",
    "closest_pair",
    "min_distance_lower_bound_m",
    "min_self_distance_m",
    "closest_self_pair",
    "collision_distance_queries",
    "collision_pairs",
    "eye_margin_m",
    "required_margin_m",
    "min_eye_clearance_m",
    "limit_usage",
    "timing_ms",
]


def test_the_typed_report_as_dict_is_the_json_contract(plan: Plan) -> None:
    report = plan.report
    d = report.as_dict()
    assert list(d) == REPORT_KEYS
    assert json.loads(json.dumps(d, allow_nan=False)) == d  # plain JSON values, nothing lost
    assert [list(s) for s in d["segments"]] == [["name", "duration_s", "ruckig_min_duration_s", "synchronization"]] * 5
    assert [s["name"] for s in d["segments"]] == ["approach", "return", "descend", "lift", "release"]
    assert list(d["phase_durations_s"]) == ["approach", "descend", "release", "retreat"]
    assert list(d["limit_usage"]) == ["velocity", "acceleration", "jerk"]
    assert list(d["timing_ms"]) == ["ik", "trajectory", "checks", "total"]
    assert list(d["max_line_deviation_m"]) == list(d["line_time_stretch"]) == ["descend", "lift"]
    assert d["total_duration_s"] == plan.trajectory.duration_s
    assert d["closest_pair"] == list(report.closest_pair) and d["synchronization"] == ["phase"]
    assert d["timing_ms"]["total"] == report.timing_ms.total >= report.timing_ms.ik
    assert sum(d["phase_durations_s"].values()) == pytest.approx(report.total_duration_s, abs=1e-9)


def test_start_outside_the_limits_is_refused_naming_the_joint(task, robot, cell, config) -> None:
    q = robot.q_observe.copy()
    q[1] = robot.limits.q_max[1] + 0.01
    with pytest.raises(StartOutOfLimits) as info:
        plan_placement(task, robot, q, cell, config)
    assert info.value.joint == robot.joint_names[1]


def test_a_bollard_out_of_reach_is_refused(task, robot, cell, config) -> None:
    far = replace(task, p_base_top=task.p_base_top + np.array([1.5, 0.0, 0.0]))
    with pytest.raises(TargetOutOfReach):
        plan_placement(far, robot, robot.q_observe, cell, config)


@pytest.mark.parametrize(
    ("offset", "region"),
    [((-1.0, 0.0, 0.0), "quay footprint"), ((0.0, 0.0, 0.4), "quay top")],
)
def test_a_bollard_off_the_quay_is_refused(task, robot, cell, config, offset, region) -> None:
    moved = replace(task, p_base_top=task.p_base_top + np.array(offset))
    with pytest.raises(BollardInKeepOut) as info:
        plan_placement(moved, robot, robot.q_observe, cell, config)
    assert info.value.region == region


def test_a_leaning_bollard_is_refused(task, robot, cell, config) -> None:
    tilt = config.keepout.max_axis_tilt_rad + 0.05
    leaning = replace(task, up_base=np.array([np.sin(tilt), 0.0, np.cos(tilt)]))
    with pytest.raises(BollardInKeepOut) as info:
        plan_placement(leaning, robot, robot.q_observe, cell, config)
    assert info.value.region == "upright region"


def test_a_slightly_tilted_bollard_is_descended_along_its_own_axis(task, robot, cell, config) -> None:
    up = np.array([np.sin(0.1), 0.0, np.cos(0.1)])
    plan = plan_placement(replace(task, up_base=up), robot, robot.q_observe, cell, config)
    start, stop = plan.trajectory.phases["descend"]
    poses = tcp_poses(robot, plan.trajectory.q[start:stop])
    rel = np.array([T.translation for T in poses]) - task.p_base_top
    off_axis = np.linalg.norm(rel - np.outer(rel @ up, up), axis=1)
    assert off_axis.max() <= 0.002
    np.testing.assert_allclose([T.rotation[:, 2] for T in poses], np.tile(-up, (len(poses), 1)), atol=1e-6)


def test_a_bollard_inside_the_robot_base_keep_out_is_refused(task, robot, cell, config) -> None:
    keepout = replace(config.keepout, min_base_distance_m=float(np.linalg.norm(task.p_base_top[:2])) + 0.05)
    with pytest.raises(BollardInKeepOut) as info:
        plan_placement(task, robot, robot.q_observe, cell, replace(config, keepout=keepout))
    assert info.value.region == "robot base keep-out"


def test_an_eye_too_small_for_the_head_is_refused(task, robot, cell, config) -> None:
    small = replace(config, eye_diameter_m=2 * task.bollard.head_radius_m + 0.02)
    with pytest.raises(InsufficientMargin) as info:
        plan_placement(task, robot, robot.q_observe, cell, small)
    assert info.value.margin_m == pytest.approx(0.01)


def test_a_gripper_reaching_into_the_head_is_refused_as_a_collision(task, cell, config) -> None:
    short = load_robot("abb_irb4600", 0.40)  # the eye 2 cm past the gripper bar (0.38 m): the bar enters the head
    with pytest.raises(CollisionDetected) as info:
        plan_placement(task, short, short.q_observe, cell, config)
    assert (info.value.link, info.value.obstacle) == ("gripper_0", "bollard")


def test_too_fast_a_line_is_slowed_down_to_the_joint_limits_not_clipped(task, robot, cell, config) -> None:
    fast = replace(config, line=replace(config.line, v_mps=2.0, a_mps2=40.0, j_mps3=2000.0))
    plan = plan_placement(task, robot, robot.q_observe, cell, fast)
    assert plan.report.line_time_stretch["descend"] > 1.0
    with pytest.raises(LimitViolation) as info:
        plan_placement(task, robot, robot.q_observe, cell, replace(fast, line=replace(fast.line, max_slowdowns=0)))
    assert info.value.joint in robot.joint_names and abs(info.value.value) > info.value.limit
