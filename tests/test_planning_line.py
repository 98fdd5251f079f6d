"""Straight Cartesian lines: IK at every sample, sequential vs batch-refined, and the path timing."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

import robots
from planning.config import load_config
from planning.errors import LineTrackingFailed
from planning.line import plan_line
from planning.line_ik import hermite
from robots.robot import Robot


@pytest.fixture(scope="module")
def robot() -> Robot:
    return robots.load("abb_irb4600")


def start_pose(robot: Robot) -> pin.SE3:
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, robot.q_observe)
    return data.oMf[robot.model.getFrameId(robot.tcp_frame)].copy()


def test_hermite_reproduces_a_cubic_exactly() -> None:
    s_knots = np.array([0.0, 0.3, 0.5, 1.0])
    cubic = lambda s: 2 * s**3 - s**2 + 0.5 * s - 1  # noqa: E731
    slope = lambda s: 6 * s**2 - 2 * s + 0.5  # noqa: E731
    s = np.linspace(0.0, 1.0, 101)
    out = hermite(s, s_knots, cubic(s_knots)[:, None], slope(s_knots)[:, None])
    np.testing.assert_allclose(out[:, 0], cubic(s), atol=1e-12)


@pytest.mark.parametrize("stride", [1, 8])
def test_the_tcp_follows_the_line_with_fixed_orientation_at_every_sample(robot: Robot, stride: int) -> None:
    config = load_config()
    line_cfg = replace(config.line, ik_stride=stride)
    T0 = start_pose(robot)
    p_to = T0.translation + np.array([0.05, -0.03, -0.35])
    line = plan_line("descend", robot, robot.q_observe, T0, p_to, line_cfg, config.dt_s)
    data, fid = robot.model.createData(), robot.model.getFrameId(robot.tcp_frame)
    d = (p_to - T0.translation) / np.linalg.norm(p_to - T0.translation)
    s = line.path.pos[:, 0]
    for k, qk in enumerate(line.q):
        pin.framesForwardKinematics(robot.model, data, qk)
        T = data.oMf[fid]
        np.testing.assert_allclose(T.translation, T0.translation + s[k] * d, atol=1e-8)
        np.testing.assert_allclose(T.rotation, T0.rotation, atol=1e-8)
    assert s[0] == 0.0 and s[-1] == pytest.approx(np.linalg.norm(p_to - T0.translation))
    assert np.all(np.diff(s) >= 0.0)


def test_batch_refinement_lands_on_the_sequential_solution(robot: Robot) -> None:
    config = load_config()
    T0 = start_pose(robot)
    p_to = T0.translation + np.array([0.0, 0.0, -0.4])
    seq = plan_line("l", robot, robot.q_observe, T0, p_to, replace(config.line, ik_stride=1), config.dt_s)
    bat = plan_line("l", robot, robot.q_observe, T0, p_to, replace(config.line, ik_stride=8), config.dt_s)
    np.testing.assert_allclose(bat.q, seq.q, atol=1e-8)
    np.testing.assert_allclose(bat.qd, seq.qd, atol=1e-6)


def test_path_limits_hold_on_the_path_parameter(robot: Robot) -> None:
    config = load_config()
    T0 = start_pose(robot)
    p_to = T0.translation - np.array([0.0, 0.0, 0.3])
    line = plan_line("l", robot, robot.q_observe, T0, p_to, config.line, config.dt_s)
    s, dt = line.path.pos[:, 0], config.dt_s
    held = np.concatenate([np.zeros(3), s, np.full(3, s[-1])])
    for order, limit in ((1, config.line.v_mps), (2, config.line.a_mps2), (3, config.line.j_mps3)):
        assert np.abs(np.diff(held, n=order) / dt**order).max() <= limit * (1 + 1e-6)


def test_a_line_out_of_reach_fails_naming_the_path_position(robot: Robot) -> None:
    config = load_config()
    T0 = start_pose(robot)
    with pytest.raises(LineTrackingFailed) as info:
        p_far = T0.translation + np.array([3.0, 0.0, 0.0])
        plan_line("descend", robot, robot.q_observe, T0, p_far, config.line, config.dt_s)
    assert info.value.phase == "descend" and 0.0 < info.value.s_m < 3.0
