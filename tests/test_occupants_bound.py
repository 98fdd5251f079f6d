"""``perception.occupants.find_eye`` skips its plane search when the returns cannot run round enough sectors.

The bound (:func:`perception.occupants.arc_bound`) is the arc of the sectors that hold enough of *all* the
returns; a plane's band holds a subset of them, so no eye the search finds runs round more. Checked here on
partial loops of every length, tilted, with clutter beside them, for several seeds: the search never finds
an arc longer than the bound, and where the bound is short the search finds nothing, so skipping it leaves
every answer as it was.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from perception.config import PerceptionConfig
from perception.occupants import N_SECTORS, _eye_search, _sectors, arc_bound, find_eye
from perception.types import EyeSeen


def _partial_loop(rng: np.random.Generator, span_deg: float, tilt_deg: float, n: int) -> np.ndarray:
    """``n`` returns [m] (bollard frame, +y up) on a circle of 0.2-0.4 m about the axis over ``span_deg``,
    its plane tilted by ``tilt_deg`` about x, 15 cm above the quay, 5 mm of noise."""
    a = np.radians(rng.uniform(0.0, 360.0) + np.linspace(0.0, span_deg, n))
    r = rng.uniform(0.2, 0.4)
    p = np.column_stack([r * np.cos(a), np.zeros(n), r * np.sin(a)])
    t = np.radians(tilt_deg)
    p[:, 1] = 0.15 + p[:, 2] * np.sin(t)
    p[:, 2] *= np.cos(t)
    return p + rng.normal(0.0, 0.005, p.shape)


def _clutter(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` returns [m] in a patch 0.3 m wide beside the bollard, on one side."""
    c = rng.uniform(-0.6, 0.6, 3) * np.array([1.0, 0.0, 1.0]) + np.array([0.0, 0.2, 0.0])
    return c + rng.uniform(-0.15, 0.15, (n, 3))


@pytest.mark.parametrize("seed", range(4))
def test_the_search_never_runs_round_more_than_the_bound(seed: int) -> None:
    base = PerceptionConfig()
    config = dataclasses.replace(base, bollard=dataclasses.replace(base.bollard, seed=seed))
    occ = config.occupants
    rng = np.random.default_rng(100 + seed)
    short = found = 0
    for span_deg in (40.0, 80.0, 110.0, 140.0, 200.0, 300.0):
        for tilt_deg in (0.0, 20.0):
            for n_clutter in (0, 25):
                parts = [_partial_loop(rng, span_deg, tilt_deg, 60)]
                if n_clutter:
                    parts.append(_clutter(rng, n_clutter))
                p_b = np.vstack(parts)
                sectors = _sectors(p_b)
                bound = arc_bound(sectors, occ.min_sector_points)
                eye = _eye_search(p_b, sectors, config)
                if eye is not None:
                    found += 1
                    assert eye.sector_share * N_SECTORS <= bound
                if bound / N_SECTORS < occ.min_eye_sectors:
                    short += 1
                    assert eye is None
                    assert find_eye(p_b, config) is None
                else:
                    assert _same_eye(find_eye(p_b, config), eye)
    assert short > 0 and found > 0  # both sides of the bound were exercised


def _same_eye(a: EyeSeen | None, b: EyeSeen | None) -> bool:
    """Both None, or every field equal (``EyeSeen`` holds arrays)."""
    if a is None or b is None:
        return a is b
    return all(np.array_equal(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))


def test_the_bound_counts_a_bridged_sector_and_wraps_round() -> None:
    # three returns in each of sectors 14, 15, 1 and 2 (sector 0 empty, bridged): a run of 5 across sector 0
    sectors = np.repeat(np.array([14, 15, 1, 2]), 3)
    assert arc_bound(sectors, 3) == 5
    assert arc_bound(sectors, 4) == 0  # no sector holds four
    assert arc_bound(np.repeat(np.arange(N_SECTORS), 3), 3) == N_SECTORS
