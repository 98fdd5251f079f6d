"""The stop reserve (``mooring.cell.checks.CollisionMonitor.check_stop``): a sample is refused unless a
brake from it keeps every pair outside its padding while the obstacles drift; the drift counts only as far
as it goes towards the link, and never beyond the sea's speed bound."""

from __future__ import annotations

import numpy as np
import pytest

import robots
from mooring.cell.checks import Brake, CollisionMonitor, ObstacleDrift
from mooring.cell.errors import StopReserveExceeded
from planning.collision import build_scene
from planning.config import load_config
from planning.obstacles import cell_obstacles
from planning.task import nominal_task
from robots.cell import load_cell

K = 8


@pytest.fixture()
def monitor() -> tuple[CollisionMonitor, np.ndarray]:
    robot = robots.load("abb_irb4600")
    cell = load_cell()
    scene = build_scene(robot, cell_obstacles(nominal_task(cell, 0.01), cell), load_config().collision_padding_m, 0.005)
    mon = CollisionMonitor(scene, {"bollard": 0.3, "quay": 4.3})
    mon.check(robot.q_observe, {}, 0.0)  # the gripper hangs 0.83 m above the head top
    return mon, robot.q_observe


def _brake(q: np.ndarray, drift: ObstacleDrift) -> Brake:
    """A brake through the samples ``q`` (n, nq) [rad], with its exact bounds."""
    return Brake(np.abs(q - q[0]).max(axis=0), float(drift.towards(None).max()), lambda: (q, drift))


def _still(q: np.ndarray, drift: ObstacleDrift) -> Brake:
    return _brake(np.tile(q, (K + 1, 1)), drift)


def _drift(dz_m: float, bound_m: float = 10.0) -> ObstacleDrift:
    t = np.linspace(0.0, 1.0, K + 1)
    return ObstacleDrift(np.outer(t, [0.0, 0.0, dz_m]), np.zeros(K + 1), bound_m * t)


def test_a_head_rising_into_the_gripper_during_the_brake_refuses_the_sample(monitor) -> None:
    mon, q = monitor
    with pytest.raises(StopReserveExceeded) as refused:
        mon.check_stop(_still(q, _drift(+1.0)), 0.5)
    assert refused.value.other in ("bollard", "quay")  # the quay rises with the head, towards the base links
    assert refused.value.travel_m > refused.value.slack_m > 0.0
    mon.check_stop(_still(q, _drift(+0.6)), 0.5)  # a rise within every gap (the smallest: 0.68 m) is fine


def test_a_head_sinking_away_costs_no_reserve(monitor) -> None:
    """The same drift downwards moves the head and the quay away from every link: no refusal (an
    isotropic bound would have refused it)."""
    mon, q = monitor
    mon.check_stop(_still(q, _drift(-1.0)), 0.5)
    assert float(np.linalg.norm(_drift(-1.0).shift_m, axis=1).max()) > 0.83


def test_the_sea_speed_bound_caps_a_wild_prediction(monitor) -> None:
    mon, q = monitor
    mon.check_stop(_still(q, _drift(+1.0, bound_m=0.5)), 0.5)  # 0.5 m at most: the 0.81 m gap holds
    with pytest.raises(StopReserveExceeded):
        mon.check_stop(_still(q, _drift(+1.0, bound_m=0.9)), 0.5)


def test_the_arm_s_own_brake_travel_counts(monitor) -> None:
    """Standing obstacles, the arm's brake carrying it on: the shoulder's travel takes the arm down into the
    cell (joint 2 by 1.2 rad: planning's path check finds contact on the way)."""
    mon, q = monitor
    path = q + np.linspace(0.0, 1.0, K + 1)[:, None] * np.array([0.0, 1.2, 0.0, 0.0, 0.0, 0.0])
    mon.check_stop(_brake(path[:2], ObstacleDrift.standing(2)), 0.5)  # a short brake: fine
    with pytest.raises(StopReserveExceeded):
        mon.check_stop(_brake(path, ObstacleDrift.standing(K + 1)), 0.5)


def test_towards_is_the_drift_against_the_separation() -> None:
    drift = _drift(+0.4)
    assert drift.towards(np.array([0.0, 0.0, -1.0]))[-1] == pytest.approx(0.4)  # link above a rising head
    assert drift.towards(np.array([0.0, 0.0, 1.0]))[-1] == pytest.approx(0.0)  # link below it
    assert drift.towards(None)[-1] == pytest.approx(0.4)


def test_the_filter_s_rate_uncertainty_widens_the_drift_only_when_asked() -> None:
    """``reserve_sigma_factor`` k adds k (sigma_v t + sigma_a t^2 / 2) in any direction; 0 (the default)
    leaves the prediction's drift as it was."""
    from mooring.cell.config import LoopConfig
    from mooring.cell.motion import OnlinePlacement
    from mooring.cell.tracker import Prediction
    from planning.task import nominal_bollard

    robot, cell = robots.load("abb_irb4600"), load_cell()
    t = np.array([0.0, 0.2, 0.4])
    sigma_v, sigma_a = 0.03, 0.2
    pred = Prediction(0.0, cell.p_base_head_top, np.array([0.0, 0.0, 0.1]), np.array([0.0, 0.0, 1.0]),
                      1e-6 * np.eye(3), 0.05, P_vel=sigma_v**2 * np.eye(3), P_acc=sigma_a**2 * np.eye(3))  # fmt: skip
    margins = {}
    for k in (0.0, 2.0):
        loop = LoopConfig(reserve_sigma_factor=k)
        op = OnlinePlacement(robot, cell, nominal_bollard(cell), load_config(), loop, robot.q_observe)
        drift = op._drift(pred, t)
        assert drift.shift_m[:, 2] == pytest.approx(0.1 * t)  # the prediction itself is the same
        margins[k] = drift.margin_m
    assert margins[2.0] - margins[0.0] == pytest.approx(2.0 * (sigma_v * t + 0.5 * sigma_a * t**2))
