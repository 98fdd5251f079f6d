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
