"""The verification helpers on hand-made inputs: batch FK, limit checks, line checks, piece assembly."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

import robots
from planning.assemble import Piece, assemble
from planning.config import load_config
from planning.errors import InsufficientMargin, LimitViolation, LineDeviation, PiecesDoNotJoin
from planning.task import BollardGeometry, PlacementTask
from planning.types import Trajectory
from planning.verify import LineSpec, axis_offset, check_limits, check_lines, line_deviation
from robots.robot import Robot

DT = 0.004


@pytest.fixture(scope="module")
def robot() -> Robot:
    return robots.load("abb_irb4600")


def trajectory(q: np.ndarray, robot: Robot) -> Trajectory:
    z = np.zeros_like(q)
    return Trajectory(np.arange(len(q)) * DT, q, z, z, DT, robot.joint_names)


def test_a_velocity_step_is_a_limit_violation_naming_joint_and_time(robot: Robot) -> None:
    q = np.tile(robot.q_observe, (100, 1))
    q[50:, 2] += 1.01 * robot.limits.v_max[2] * DT  # one step slightly faster than allowed
    with pytest.raises(LimitViolation) as info:
        check_limits(trajectory(q, robot), robot, 1e-6)
    err = info.value
    # The velocity step itself is within 1.01 x the limit, but its acceleration and jerk are huge: the
    # velocity check comes first and must catch it.
    assert (err.joint, err.quantity) == ("joint_3", "velocity")
    assert err.t_s == pytest.approx(49.5 * DT)
    assert err.value == pytest.approx(1.01 * robot.limits.v_max[2])


def test_a_position_beyond_the_limit_is_a_limit_violation(robot: Robot) -> None:
    q = np.tile(robot.q_observe, (10, 1))
    q[:, 4] = robot.limits.q_max[4] + 0.01
    with pytest.raises(LimitViolation) as info:
        check_limits(trajectory(q, robot), robot, 1e-6)
    assert (info.value.joint, info.value.quantity) == ("joint_5", "position")


def test_line_deviation_and_axis_offset_by_hand() -> None:
    p = np.array([[0.0, 0.003, 0.5], [0.004, 0.0, -0.2], [0.0, 0.0, 1.3]])
    dev = line_deviation(p, np.zeros(3), np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(dev, [0.003, np.hypot(0.004, 0.2), 0.3])
    np.testing.assert_allclose(axis_offset(p, np.zeros(3), np.array([0.0, 0.0, 1.0])), [0.003, 0.004, 0.0])


def straight_down(robot: Robot, n: int, sideways_m: float) -> tuple[Trajectory, np.ndarray, np.ndarray]:
    """Samples taking the TCP down 0.2 m from q_observe; the middle ones pushed ``sideways_m`` off the line."""
    data, fid = robot.model.createData(), robot.model.getFrameId(robot.tcp_frame)
    pin.framesForwardKinematics(robot.model, data, robot.q_observe)
    T0 = data.oMf[fid].copy()
    p_to = T0.translation - np.array([0.0, 0.0, 0.2])
    from robots.ik import solve_ik

    q = [robot.q_observe]
    for k in range(1, n):
        T = T0.copy()
        T.translation = T0.translation + (p_to - T0.translation) * k / (n - 1)
        if 0.4 * n < k < 0.6 * n:
            T.translation = T.translation + np.array([0.0, sideways_m, 0.0])
        q.append(solve_ik(robot, T, robot.tcp_frame, q[-1]).q)
    return trajectory(np.array(q), robot), T0.translation, p_to


def test_a_tcp_off_the_line_is_a_line_deviation(robot: Robot) -> None:
    config = load_config()
    traj, p_from, p_to = straight_down(robot, 30, sideways_m=0.003)
    top = p_to + np.array([0.0, 0.0, 0.1])
    task = PlacementTask(top, np.array([0.0, 0.0, 1.0]), BollardGeometry(0.2, 0.08, 0.25), sigma_m=0.01)
    line = LineSpec("descend", 0, len(traj.q), p_from, p_to, around_head=True)
    with pytest.raises(LineDeviation) as info:
        check_lines(traj, robot, [line], task, config)
    assert info.value.deviation_m == pytest.approx(0.003, abs=1e-5)
    # Within tolerance, the eye clearance is checked: a head nearly as wide as the eye fails there.
    traj_ok, _, _ = straight_down(robot, 30, sideways_m=0.0015)
    deviations, clearance, tilt = check_lines(traj_ok, robot, [line], task, config)
    assert tilt < 1e-5  # IK keeps the start orientation, and that is tool z straight down
    assert deviations["descend"] == pytest.approx(0.0015, abs=1e-5)
    assert clearance == pytest.approx(config.eye_radius_m - 0.2 - 0.0015, abs=1e-5)
    wide = replace(task, bollard=BollardGeometry(config.eye_radius_m - 0.031, 0.08, 0.25))
    with pytest.raises(InsufficientMargin):
        check_lines(traj_ok, robot, [line], wide, config)


def test_assemble_drops_shared_samples_and_refuses_gaps() -> None:
    a = np.linspace(0.0, 1.0, 5)[:, None]
    b = np.linspace(1.0, 3.0, 4)[:, None]
    z = np.zeros_like
    pieces = [Piece("a", "approach", a, z(a), z(a)), Piece("b", "descend", b, z(b), z(b))]
    traj, ranges = assemble(pieces, DT, ("j",))
    np.testing.assert_allclose(traj.q[:, 0], [0.0, 0.25, 0.5, 0.75, 1.0, 1.0 + 2 / 3, 1.0 + 4 / 3, 3.0])
    assert traj.phases == {"approach": (0, 5), "descend": (5, 8)}
    assert ranges == {"a": (0, 5), "b": (4, 8)}
    with pytest.raises(PiecesDoNotJoin):
        assemble([Piece("a", "approach", a, z(a), z(a)), Piece("b", "descend", b + 0.01, z(b), z(b))], DT, ("j",))
