"""The one FK (``robots.kinematics``), its batch form held to it, and the one joint-limits check.

``test_robots`` holds ``Kinematics`` to an FK written from the ABB facts table (the independent oracle);
here every other way of getting a pose or a Jacobian is held to ``Kinematics``.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import robots
from robots.batch_fk import frame_jacobians, frame_placements, frame_transforms
from robots.kinematics import Kinematics, outside_limits

ARMS = ["abb", "ur10"]


@pytest.fixture(params=ARMS)
def arm(request: pytest.FixtureRequest) -> robots.Robot:
    return request.getfixturevalue(request.param)


def _samples(robot: robots.Robot, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q = rng.uniform(robot.limits.q_min, robot.limits.q_max, (n, robot.nq))
    return np.vstack([q, robot.limits.q_min, robot.limits.q_max, robot.q_observe])


@pytest.mark.parametrize("frame_attr", ["tcp_frame", "lidar_frame", "tool_frame"])
def test_batch_fk_equals_kinematics(arm: robots.Robot, frame_attr: str) -> None:
    frame = getattr(arm, frame_attr)
    q = _samples(arm, 40, seed=1)
    R, p = frame_placements(arm, q, frame)
    T = frame_transforms(arm, q, frame)
    kin = Kinematics(arm)
    for k in range(len(q)):
        T_expected = kin.fk(q[k], frame)
        np.testing.assert_allclose(p[k], T_expected[:3, 3], atol=1e-12, rtol=0)
        np.testing.assert_allclose(R[k], T_expected[:3, :3], atol=1e-12, rtol=0)
        np.testing.assert_allclose(T[k], T_expected, atol=1e-12, rtol=0)


def test_batch_jacobians_equal_kinematics(arm: robots.Robot) -> None:
    q = _samples(arm, 30, seed=2)
    R, p, J = frame_jacobians(arm, q, arm.tcp_frame)
    R_only, p_only = frame_placements(arm, q, arm.tcp_frame)
    np.testing.assert_array_equal(R, R_only)
    np.testing.assert_array_equal(p, p_only)
    kin = Kinematics(arm)
    for k in range(len(q)):
        np.testing.assert_allclose(J[k], kin.jacobian(q[k], arm.tcp_frame), atol=1e-12, rtol=0)


def test_the_solvers_unchecked_path_equals_the_checked_one(arm: robots.Robot) -> None:
    """``update`` + ``frame_placement``/``frame_jacobian`` (IK's and line tracking's inner loop) give the
    same pose and Jacobians as the checked calls, in both reference frames."""
    kin, check = Kinematics(arm), Kinematics(arm)
    fid = arm.frame_id(arm.tcp_frame)
    for q in _samples(arm, 10, seed=3):
        kin.update(q)
        T = kin.frame_placement(fid)
        np.testing.assert_allclose(T.homogeneous, check.fk(q, arm.tcp_frame), atol=1e-12, rtol=0)
        J_world = kin.frame_jacobian(fid)
        np.testing.assert_allclose(J_world, check.jacobian(q, arm.tcp_frame), atol=1e-12, rtol=0)
        # LOCAL: the same twist expressed in the frame's own axes.
        R = T.rotation
        J_local = kin.frame_jacobian(fid, pin.LOCAL)
        np.testing.assert_allclose(R @ J_local[:3], J_world[:3], atol=1e-12, rtol=0)
        np.testing.assert_allclose(R @ J_local[3:], J_world[3:], atol=1e-12, rtol=0)


def test_placements_only_are_the_full_update_s_bit_for_bit(arm: robots.Robot) -> None:
    """``update_placements`` (FK without the Jacobians: the cell's 4 ms path) gives every frame's pose
    exactly as ``update`` does, so that the loop's samples do not change with the cheaper call."""
    full, fk = Kinematics(arm), Kinematics(arm)
    for q in _samples(arm, 30, seed=5):
        full.update(q)
        fk.update_placements(q)
        for frame in (arm.tcp_frame, arm.lidar_frame, arm.tool_frame):
            fid = arm.frame_id(frame)
            np.testing.assert_array_equal(fk.frame_placement(fid).homogeneous, full.frame_placement(fid).homogeneous)


def test_joint_origins_and_geometry_placements_follow_fk(abb: robots.Robot) -> None:
    kin = Kinematics(abb)
    q = _samples(abb, 3, seed=4)[0]
    origins = kin.joint_origins(q)
    assert origins.shape == (abb.nq, 3)
    for k in range(abb.nq):
        np.testing.assert_allclose(origins[k], kin.fk(q, f"joint_{k + 1}")[:3, 3], atol=1e-12)
    data = abb.collision_model.createData()
    kin.update_geometry(q, abb.collision_model, data)
    for i, obj in enumerate(abb.collision_model.geometryObjects):
        T_joint = kin.fk(q, abb.model.names[obj.parentJoint])  # a geometry is placed relative to its joint
        np.testing.assert_allclose(data.oMg[i].homogeneous, T_joint @ obj.placement.homogeneous, atol=1e-12)


def test_outside_limits_names_the_worst_joint_and_its_bound(abb: robots.Robot) -> None:
    lim = abb.limits
    assert outside_limits(lim, abb.q_observe) is None
    assert outside_limits(lim, lim.q_min) is None and outside_limits(lim, lim.q_max) is None
    q = abb.q_observe.copy()
    q[1] = lim.q_max[1] + 0.01
    q[4] = lim.q_min[4] - 0.02
    worst = outside_limits(lim, q)
    assert worst is not None
    assert (worst.sample, worst.joint, worst.q_rad, worst.bound_rad) == (0, 4, q[4], lim.q_min[4])
    q[4] = lim.q_min[4]
    worst = outside_limits(lim, q)
    assert worst is not None and (worst.joint, worst.bound_rad) == (1, lim.q_max[1])
    # A tolerance widens the limits; per joint or for all.
    assert outside_limits(lim, q, 0.011) is None
    tol = np.full(abb.nq, 0.011)
    tol[1] = 0.009
    assert outside_limits(lim, q, tol) is not None


def test_outside_limits_over_samples_and_nan(abb: robots.Robot) -> None:
    lim = abb.limits
    q = np.tile(abb.q_observe, (20, 1))
    q[7, 2] = lim.q_max[2] + 0.001
    q[13, 5] = lim.q_min[5] - 0.1
    worst = outside_limits(lim, q)
    assert worst is not None and (worst.sample, worst.joint) == (13, 5)
    q[3, 0] = np.nan  # NaN is outside every limit, and worse than any finite excess
    worst = outside_limits(lim, q)
    assert worst is not None and (worst.sample, worst.joint) == (3, 0)


def test_frame_bias_acceleration_is_the_second_derivative_along_a_constant_rate(arm: robots.Robot) -> None:
    """With zero joint acceleration the TCP's classical acceleration is d2p/dt2 along q(t) = q + qd t."""
    kin = Kinematics(arm)
    fid = arm.frame_id(arm.tcp_frame)
    rng = np.random.default_rng(3)
    for q in _samples(arm, 4, 7)[:4]:
        qd = rng.uniform(-1.0, 1.0, arm.nq)
        h = 1e-4
        p = [kin.fk(q + s * h * qd, arm.tcp_frame)[:3, 3] for s in (-1.0, 0.0, 1.0)]
        a_fd = (p[0] - 2.0 * p[1] + p[2]) / h**2
        a = kin.frame_bias_acceleration(q, qd, fid)
        assert a[:3] == pytest.approx(a_fd, abs=1e-4 * max(1.0, float(np.abs(a_fd).max())))
