"""Planning with rope already on the bollard: the release above the existing eye, lines leading away as
obstacles, a line in the way of the approach, and the eye path verified on the samples."""

from __future__ import annotations

import re
from dataclasses import replace

import numpy as np
import pytest

from configkit import ConfigError
from planning.bench import load_robot
from planning.config import OccupantsConfig, PlanningConfig, load_config
from planning.errors import OccupantTooClose, OccupiedBollard
from planning.obstacles import cell_obstacles
from planning.occupancy import check_occupants, eye_ring
from planning.planner import plan_placement
from planning.task import (
    PlacementTask,
    RopeLineObstacle,
    TaskOccupants,
    nominal_task,
    occupant_top_m,
    release_depth_m,
)
from planning.verify import tcp_poses
from robots.cell import Cell, load_cell
from robots.robot import Robot

SIGMA_M = 0.01


@pytest.fixture(scope="module")
def robot() -> Robot:
    return load_robot("abb_irb4600", None)


@pytest.fixture(scope="module")
def cell() -> Cell:
    return load_cell()


@pytest.fixture(scope="module")
def config() -> PlanningConfig:
    return load_config()


@pytest.fixture(scope="module")
def free(cell: Cell) -> PlacementTask:
    return nominal_task(cell, SIGMA_M)


def _with(task: PlacementTask, eye_top_m: float | None = None, lines: tuple = ()) -> PlacementTask:
    return replace(task, occupants=TaskOccupants(eye_top_m=eye_top_m, lines=lines))


def _foot(task: PlacementTask) -> np.ndarray:
    return task.p_base_top - task.bollard.height_m * task.up_base


def _line(
    task: PlacementTask,
    azimuth_rad: float,
    rise_rad: float,
    start_height_m: float,
    length_m: float = 1.5,
    start_radius_m: float | None = None,
) -> RopeLineObstacle:
    """A line from ``start_radius_m`` of the axis (default the head's radius plus 5 cm), ``start_height_m``
    above the foot, leading away along ``azimuth_rad`` (base frame, about +z from +x), rising ``rise_rad``,
    ``length_m`` long."""
    d = np.array([np.cos(rise_rad) * np.cos(azimuth_rad), np.cos(rise_rad) * np.sin(azimuth_rad), np.sin(rise_rad)])
    h = np.array([np.cos(azimuth_rad), np.sin(azimuth_rad), 0.0])
    r0 = task.bollard.head_radius_m + 0.05 if start_radius_m is None else start_radius_m
    a = _foot(task) + start_height_m * task.up_base + r0 * h
    return RopeLineObstacle(p_base_from=a, p_base_to=a + length_m * d, rise_rad=rise_rad)


def _eye_heights(plan, robot: Robot, task: PlacementTask) -> np.ndarray:
    """The eye ring's lowest point above the foot at every sample (along the axis) [m]."""
    R, p = tcp_poses(robot, plan.trajectory.q)
    ring = eye_ring(R, p, 0.31)
    return ((ring - _foot(task)) @ task.up_base).min(axis=1)


def test_release_rises_above_an_existing_eye(free, robot, cell, config) -> None:
    plain = plan_placement(free, robot, robot.q_observe, cell, config)
    top = 0.19  # an eye taut under the head (underside 0.173 m): its top 0.19 m above the quay
    task = _with(free, eye_top_m=top)
    plan = plan_placement(task, robot, robot.q_observe, cell, config)
    low_free = _eye_heights(plain, robot, free).min()
    low = _eye_heights(plan, robot, task).min()
    clearance = config.occupants.eye_clearance_m
    assert low_free < top  # without the eye the release would go below the eye's top ...
    assert low == pytest.approx(top + clearance, abs=2e-3)  # ... with it, it stops its clearance above
    assert release_depth_m(task, config) < release_depth_m(free, config)


def test_an_eye_too_high_for_the_head_is_refused_with_the_reason(free, robot, cell, config) -> None:
    task = _with(free, eye_top_m=free.bollard.height_m - 0.01)
    with pytest.raises(OccupiedBollard, match="rope already on it reaches"):
        plan_placement(task, robot, robot.q_observe, cell, config)


def test_the_sampled_eye_path_is_checked_against_the_eye(free, robot, cell, config) -> None:
    """Verification is independent of the release rule: a plan made for a lower eye fails the check
    against a higher one."""
    plan = plan_placement(_with(free, eye_top_m=0.10), robot, robot.q_observe, cell, config)
    with pytest.raises(OccupantTooClose, match="existing eye"):
        check_occupants(plan.trajectory, robot, _with(free, eye_top_m=0.14), config)
    # and with a clearance below the padding the planner's own plan is refused by the check
    tight = replace(config, occupants=replace(config.occupants, eye_clearance_m=0.005))
    with pytest.raises(OccupantTooClose):
        plan_placement(_with(free, eye_top_m=0.12), robot, robot.q_observe, cell, tight)


def test_a_line_rising_through_the_eyes_circle_raises_the_release(free, robot, cell, config) -> None:
    """A taut line leaving the neck crosses the circle the new eye comes down on: the release stops its
    clearance above the line there (or is refused when that is over the head)."""
    line = _line(free, azimuth_rad=0.0, rise_rad=np.radians(8.0), start_height_m=0.12)
    task = _with(free, eye_top_m=0.13, lines=(line,))
    top = occupant_top_m(task, config)
    assert top is not None and top > 0.13 + config.occupants.line_radius_m  # the line, higher than the eye there
    plan = plan_placement(task, robot, robot.q_observe, cell, config)
    assert check_occupants(plan.trajectory, robot, task, config).to_lines_m >= config.collision_padding_m
    steep = _with(free, eye_top_m=0.13, lines=(_line(free, 0.0, np.radians(40.0), 0.15),))
    with pytest.raises(OccupiedBollard, match="rope already on it reaches"):
        plan_placement(steep, robot, robot.q_observe, cell, config)


def test_a_line_leading_away_is_an_obstacle_and_kept_clear(free, robot, cell, config) -> None:
    line = _line(free, azimuth_rad=0.0, rise_rad=0.0, start_height_m=0.03)  # slack, on the quay, away from the ship
    task = _with(free, eye_top_m=0.05, lines=(line,))
    names = [o.name for o in cell_obstacles(task, cell, config.occupants)]
    assert "rope line 1" in names
    plan = plan_placement(task, robot, robot.q_observe, cell, config)
    clearance = check_occupants(plan.trajectory, robot, task, config)
    assert clearance.to_lines_m >= config.collision_padding_m
    assert clearance.above_eye_m >= config.collision_padding_m


def test_a_taut_line_across_the_approach_is_refused_with_the_reason(free, robot, cell, config) -> None:
    """A line rising steeply towards the robot (the ship) from an eye's far point outside the new eye's
    circle (0.4 m from the axis, at the foot) crosses where every approach side comes down: refused, each
    side's reason named; the same line rising 20 deg is planned round."""
    foot = _foot(free)
    towards_base = float(np.arctan2(-foot[1], -foot[0]))
    line = _line(free, towards_base, np.radians(65.0), start_height_m=0.05, length_m=0.6, start_radius_m=0.4)
    task = _with(free, eye_top_m=0.07, lines=(line,))
    with pytest.raises(OccupiedBollard, match="every approach side") as err:
        plan_placement(task, robot, robot.q_observe, cell, config)
    sides = re.findall(r"side [+-]\d+ deg", str(err.value))
    assert len(sides) == len(config.occupants.approach_yaws_deg)
    assert "rope line 1" in str(err.value)
    low = _line(free, towards_base, np.radians(20.0), start_height_m=0.05, length_m=0.6, start_radius_m=0.4)
    plan = plan_placement(_with(free, eye_top_m=0.07, lines=(low,)), robot, robot.q_observe, cell, config)
    assert plan.report.min_collision_distance_m >= config.collision_padding_m


def test_occupant_settings_are_validated() -> None:
    with pytest.raises(ConfigError, match="eye_clearance_m"):
        OccupantsConfig(eye_clearance_m=-0.01)
    with pytest.raises(ConfigError, match="line_radius_m"):
        OccupantsConfig(line_radius_m=0.0)
    with pytest.raises(ConfigError):
        PlanningConfig.from_dict({"occupants": {"eye_clearance_m": -1.0}})
