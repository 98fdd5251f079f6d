"""How the arm follows streamed setpoints (robots.following), the lag read back online, and the search's
looks (mooring.cell.motion.search_shifts)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import robots
from configkit import ConfigError, from_mapping
from mooring.cell.config import LoopConfig, replace
from mooring.cell.motion import search_shifts
from robots.following import ArmFollower, FollowingConfig, effective_lag_s, estimate_lag_s, follow
from robots.kinematics import Kinematics

DT = 0.004


def test_follower_and_batch_agree_and_hold_the_dead_time() -> None:
    cfg = FollowingConfig()
    t = np.arange(0.0, 1.0, DT)
    q_cmd = np.column_stack([np.where(t >= 0.2, 0.1, 0.0), 0.05 * np.sin(3 * t)])
    arm = ArmFollower(cfg, DT, q_cmd[0])
    stepped = np.array([arm.step(q) for q in q_cmd])
    assert np.allclose(stepped, follow(cfg, DT, q_cmd), atol=1e-15)
    step = stepped[:, 0]
    k0 = int(round(0.2 / DT))
    n = cfg.delay_cycles(DT)
    assert n == 10 and np.all(step[: k0 + n] == 0.0)  # nothing moves for the dead time
    # then the first-order filter: 1 - exp(-2 pi f t) of the step
    k = np.arange(k0 + n, k0 + n + 20)
    expected = 0.1 * (1.0 - (1.0 - cfg.alpha(DT)) ** (k - (k0 + n) + 1))
    assert np.allclose(step[k], expected, atol=1e-12)


def test_lag_is_read_back_from_commanded_and_fed_back_joints() -> None:
    t = np.arange(0.0, 0.6, DT)
    q_cmd = np.column_stack([0.2 * np.sin(2 * np.pi * t / 1.5 + k) for k in range(6)])
    for cfg in (FollowingConfig(), FollowingConfig(dead_time_s=0.08, filter_hz=10.0), FollowingConfig(0.0, 250.0)):
        q_fb = follow(cfg, DT, q_cmd)
        lag = estimate_lag_s(q_cmd, q_fb, DT)
        assert lag == pytest.approx(effective_lag_s(cfg, DT), abs=0.003), cfg
    still = np.zeros((150, 6))
    assert estimate_lag_s(still, still, DT) is None  # nothing moved: nothing to read
    assert estimate_lag_s(q_cmd[:50], q_cmd[:50], DT) is None  # shorter than twice the largest lag


@pytest.mark.parametrize(("key", "value"), [("dead_time_s", -0.01), ("dead_time_s", 1.0), ("filter_hz", 0.0)])
def test_following_settings_are_checked(key: str, value: float) -> None:
    with pytest.raises(ConfigError, match=f"controller.following.{key}"):
        from_mapping(FollowingConfig, {key: value}, "site.toml", "controller.following")


def test_search_looks_along_the_lidars_narrow_field_out_to_the_radius() -> None:
    robot = robots.load("abb_irb4600")
    kin = Kinematics(robot)
    loop = replace(LoopConfig(), search_radius_m=1.0, search_step_m=0.3)
    shifts = search_shifts(kin, robot, robot.q_observe, loop)
    z = kin.fk(robot.q_observe, robot.lidar_frame)[:3, 2]
    z_h = np.array([z[0], z[1], 0.0]) / math.hypot(z[0], z[1])
    assert len(shifts) == 6  # 0.3, 0.6, 0.9 m on either side
    for k, s in enumerate(shifts):
        assert s[2] == 0.0 and abs(abs(s @ z_h) - 0.3 * (k // 2 + 1)) < 1e-12
        assert np.linalg.norm(s - (s @ z_h) * z_h) < 1e-12
    assert np.sign(shifts[0] @ z_h) == -np.sign(shifts[1] @ z_h)
    assert search_shifts(kin, robot, robot.q_observe, replace(loop, search_radius_m=0.0)) == []
