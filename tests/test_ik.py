"""Inverse kinematics: round trips, warm starts, and each refusal, checked against FK and geometry."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import robots
from robots.errors import (
    IkNoSolution,
    InvalidJointVector,
    InvalidTarget,
    NearSingularity,
    RobotConfigError,
    TargetOutOfReach,
)
from robots.ik import IkConfig, IkSolver, solve_ik
from robots.kinematics import fk, frame_jacobian

TOL = 1e-6  # [m], [rad]: the convergence the planner relies on
ABB_CONFIG = Path(robots.__file__).parent / "abb_irb4600" / "config.toml"


def _pose_error(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    """Distance [m] and rotation angle [rad] between two poses."""
    return float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3])), float(np.linalg.norm(pin.log3(T_a[:3, :3].T @ T_b[:3, :3])))


def _reachable_samples(robot: robots.Robot, frame: str, n: int, seed: int) -> list[np.ndarray]:
    """Configurations within limits whose Jacobian is well conditioned (smallest singular value > 0.05)."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        q = rng.uniform(robot.limits.q_min, robot.limits.q_max)
        if np.linalg.svd(frame_jacobian(robot, q, frame), compute_uv=False)[-1] > 0.05:
            out.append(q)
    return out


@pytest.mark.parametrize("name", ["abb_irb4600", "ur10"])
def test_round_trip_fk_ik_fk(name: str, abb: robots.Robot, ur10: robots.Robot) -> None:
    robot = abb if name == "abb_irb4600" else ur10
    rng = np.random.default_rng(11)
    frames = (robot.tcp_frame, robot.tool_frame, robot.lidar_frame)
    for k, q_true in enumerate(_reachable_samples(robot, robot.tcp_frame, 20, seed=10)):
        frame = frames[k % 3]
        T_target = fk(robot, q_true, frame)
        q_near = rng.uniform(robot.limits.q_min, robot.limits.q_max)
        result = solve_ik(robot, T_target, frame, q_near)
        e_pos, e_rot = _pose_error(fk(robot, result.q, frame), T_target)
        assert e_pos < TOL and e_rot < TOL
        assert result.error_pos_m == pytest.approx(e_pos, abs=1e-9) and result.error_rot_rad < TOL
        assert np.all(result.q >= robot.limits.q_min) and np.all(result.q <= robot.limits.q_max)


def test_warm_start_returns_the_nearby_solution(abb: robots.Robot) -> None:
    solver = IkSolver(abb, abb.tcp_frame)
    rng = np.random.default_rng(12)
    for q_true in _reachable_samples(abb, abb.tcp_frame, 10, seed=13):
        T_target = fk(abb, q_true, abb.tcp_frame)
        result = solver.solve(T_target, q_true + rng.normal(0.0, 0.01, size=6))
        assert result.seed_index == 0
        np.testing.assert_allclose(result.q, q_true, atol=1e-5)
        exact = solver.solve(T_target, q_true)
        assert exact.iterations == 0 and exact.seed_index == 0
        np.testing.assert_array_equal(exact.q, q_true)


def test_solution_is_nearest_in_whole_turns(ur10: robots.Robot) -> None:
    """UR10 wrist joints span two turns: the same pose is met a turn away, whichever is nearer q_near."""
    q_true = _reachable_samples(ur10, ur10.tool_frame, 1, seed=14)[0]
    q_true[5] = -2.0
    T_target = fk(ur10, q_true, ur10.tool_frame)
    q_near = q_true.copy()
    q_near[5] += 2 * np.pi + 0.01
    result = solve_ik(ur10, T_target, ur10.tool_frame, q_near)
    assert result.q[5] == pytest.approx(q_true[5] + 2 * np.pi, abs=1e-5)
    assert _pose_error(fk(ur10, result.q, ur10.tool_frame), T_target)[0] < TOL


def test_out_of_reach_target_is_refused_before_iterating(abb: robots.Robot) -> None:
    T_target = fk(abb, abb.q_observe, "tool0")
    T_target[:3, 3] = [2.4, 0.5, 0.9]
    # Wrist centre: 0.135 m behind the flange along tool z; reach: 2.051 m from the J1 axis at J2's height.
    p_wrist = T_target[:3, 3] - 0.135 * T_target[:3, 2]
    distance = float(np.linalg.norm(p_wrist - [0.0, 0.0, 0.495]))
    with pytest.raises(TargetOutOfReach) as info:
        solve_ik(abb, T_target, "tool0", abb.q_observe)
    err = info.value
    assert err.frame == "tool0" and err.p_target == pytest.approx((2.4, 0.5, 0.9))
    assert err.distance_m == pytest.approx(distance, abs=1e-9)
    assert err.excess_m == pytest.approx(distance - 2.051, abs=1e-9) and err.excess_m > 0
    assert "tool0" in str(err) and f"{err.excess_m:.3f}" in str(err)


def test_target_needing_a_joint_beyond_its_limit_has_no_solution(tmp_path: Path) -> None:
    """With joint_1 limited to +-0.5 rad, a wrist centre at azimuth 2.0 rad needs q1 = 2.0 or 2.0 - pi
    (the arm's plane contains the J1 axis): both outside, so no seed may converge."""
    text = ABB_CONFIG.read_text().replace(
        "j_max = [20.0, 20.0, 20.0, 30.0, 30.0, 40.0]",
        "j_max = [20.0, 20.0, 20.0, 30.0, 30.0, 40.0]\n"
        "q_min = [-0.5, -1.570, -3.141, -6.981, -2.181, -6.981]\nq_max = [0.5, 2.617, 1.308, 6.981, 2.094, 6.981]",
    )
    path = tmp_path / "config.toml"
    path.write_text(text)
    strict = robots.load("abb_irb4600", config=path)
    free = robots.load("abb_irb4600")
    q_true = np.array([2.0, 0.4, -0.3, 0.5, 1.0, 0.2])
    T_target = fk(free, q_true, "rope_tcp")
    assert _pose_error(fk(free, solve_ik(free, T_target, "rope_tcp", q_true).q, "rope_tcp"), T_target)[0] < TOL
    with pytest.raises(IkNoSolution) as info:
        solve_ik(strict, T_target, "rope_tcp", strict.q_observe)
    err = info.value
    assert err.frame == "rope_tcp" and err.n_seeds == 1 + IkConfig().n_random_seeds
    assert err.best_error_pos_m > TOL


def test_target_reachable_only_at_a_singularity_is_refused(abb: robots.Robot) -> None:
    """Wrist centre on the J1 axis (shoulder singularity): every solution has a rank-deficient Jacobian."""
    R = pin.rpy.rpyToMatrix(0.3, np.pi / 2, 0.2)
    T_target = np.eye(4)
    T_target[:3, :3] = R
    T_target[:3, 3] = np.array([0.0, 0.0, 1.8]) + 0.135 * R[:, 2]
    with pytest.raises(NearSingularity) as info:
        solve_ik(abb, T_target, "tool0", abb.q_observe)
    assert info.value.sigma_min < info.value.threshold == IkConfig().sigma_min


def test_bad_q_near_is_rejected(abb: robots.Robot) -> None:
    with pytest.raises(InvalidJointVector):
        solve_ik(abb, np.eye(4), "tool0", np.zeros(5))


def test_ik_config_from_toml(tmp_path: Path) -> None:
    path = tmp_path / "ik.toml"
    path.write_text("[ik]\nn_random_seeds = 4\ntol_pos_m = 1e-7\n")
    config = IkConfig.from_toml(path)
    assert (config.n_random_seeds, config.tol_pos_m, config.tol_rot_rad) == (4, 1e-7, IkConfig().tol_rot_rad)
    path.write_text("[ik]\nseeds = 4\n")
    with pytest.raises(RobotConfigError, match="seeds"):
        IkConfig.from_toml(path)


@pytest.mark.parametrize(
    "bad", [np.eye(3), np.full((4, 4), np.nan), np.diag([1.0, 1.0, 2.0, 1.0]), np.diag([1.0, 1.0, -1.0, 1.0])]
)
def test_target_that_is_not_a_rigid_transform_is_rejected(abb: robots.Robot, bad: np.ndarray) -> None:
    with pytest.raises(InvalidTarget) as info:
        solve_ik(abb, bad, "tool0", abb.q_observe)
    assert info.value.frame == "tool0"


def test_ik_config_types_are_checked(tmp_path: Path) -> None:
    path = tmp_path / "ik.toml"
    path.write_text("[ik]\nn_random_seeds = 4.5\n")
    with pytest.raises(RobotConfigError, match="n_random_seeds"):
        IkConfig.from_toml(path)
