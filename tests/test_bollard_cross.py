"""Each bollard type's simulated scans are found by its own template and refused, with a reason, by every
other type's (3DFM, 2 m, OS-1 64 x 1024, 18 deg tilt, two views x two detector seeds)."""

from __future__ import annotations

import dataclasses
from functools import cache

import numpy as np
import pytest

from perception.bollards import BOLLARD_TYPES
from perception.config import PerceptionConfig
from perception.pipeline import BollardPerception
from perception.study import Simulated, View, perception_config, simulate_view, stable_seed

DISTANCE_M, BEAMS, COLUMNS, TILT_DEG = 2.0, 64, 1024, 18.0


@cache
def detector(template: str, seed: int) -> BollardPerception:
    base = PerceptionConfig()
    base = base.replace(bollard=dataclasses.replace(base.bollard, seed=seed))
    return BollardPerception.from_config(perception_config(template, DISTANCE_M, BEAMS, COLUMNS, base))


@cache
def view(bollard: str, repeat: int) -> Simulated:
    seed = stable_seed(0, "view", bollard, DISTANCE_M, BEAMS, COLUMNS, TILT_DEG, repeat)
    return simulate_view(View(bollard, DISTANCE_M, BEAMS, COLUMNS, TILT_DEG, repeat, seed))


@pytest.mark.parametrize("repeat, seed", [(0, 0), (1, 3)])
@pytest.mark.parametrize("bollard", BOLLARD_TYPES)
def test_each_type_finds_its_own_and_refuses_the_others(bollard: str, repeat: int, seed: int) -> None:
    sim = view(bollard, repeat)
    for template in BOLLARD_TYPES:
        det = detector(template, seed).detect(sim.scan, "3dfm")
        if template == bollard:
            assert det.found, det.reason
            assert det.p_lidar is not None
            assert np.linalg.norm(det.p_lidar - sim.p_true_lidar) < 0.015
        else:
            assert not det.found, f"the {template} detector accepted a {bollard}"
            assert det.reason, f"the {template} detector refused a {bollard} without a reason"


def test_the_beam_spacing_is_measured_on_the_grid_and_widens_the_rim_reach() -> None:
    from perception.detect import beam_spacing, denoise, region_of_interest, rim_reach_m
    from perception.sim import SimConfig

    sim = view("tee", 0)
    config = perception_config("tee", DISTANCE_M, BEAMS, COLUMNS)
    spacing = beam_spacing(denoise(region_of_interest(sim.scan, config), config))
    cfg = SimConfig.ouster_os1(BEAMS, COLUMNS)
    ring_rad = np.radians(abs(cfg.elevation_top_deg - cfg.elevation_bottom_deg) / (BEAMS - 1))
    assert spacing.ring_rad == pytest.approx(ring_rad, rel=0.05)
    assert spacing.column_rad == pytest.approx(2 * np.pi / COLUMNS, rel=0.05)
    up = np.array([0.0, 1.0, 0.0])
    # Near, the 2 cm floor; far, half the cell's diagonal x range (looking straight down at the top).
    assert rim_reach_m(np.array([0.0, -1.0, 0.0]), up, spacing, config) == config.accept.coverage_radius_m
    far = rim_reach_m(np.array([0.0, -8.0, 0.0]), up, spacing, config)
    assert far == pytest.approx(0.5 * 8.0 * np.hypot(spacing.ring_rad, spacing.column_rad))
    assert rim_reach_m(np.array([0.0, -8.0, 0.0]), up, None, config) == config.accept.coverage_radius_m


@pytest.mark.parametrize("kind, parts", [("tb50", 1), ("tee", 1), ("kidney", 1), ("double_bitt", 2)])
def test_the_head_tops_parts_are_counted_on_the_model(kind: str, parts: int) -> None:
    assert detector(kind, 0).cad.top_parts == parts
