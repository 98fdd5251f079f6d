"""The study's judge on eye paths with known answers: centred, touching, beside the head, released high."""

from __future__ import annotations

import numpy as np
import pytest

from mooring.cell.evaluate import judge_eye
from mooring.cell.study import Row, summarise

R_EYE, R_HEAD, DEPTH = 0.31, 0.16, 0.075
TOP = np.array([1.1, 0.0, -0.05])


def heaving(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p = TOP + np.outer(0.2 * np.sin(2 * np.pi * t / 8.0), [0.0, 0.0, 1.0])
    return p, np.tile([0.0, 0.0, 1.0], (len(t), 1))


def descent(offset_m: float, bottom_m: float, ride: bool = True) -> tuple[np.ndarray, np.ndarray, int]:
    """The eye from 0.1 m above the (moving or still) top down to ``bottom_m``, ``offset_m`` off the axis."""
    t = np.arange(0.0, 2.0, 0.004)
    h = 0.1 + (bottom_m - 0.1) * np.clip(t / 1.5, 0.0, 1.0)
    base = heaving(t)[0] if ride else np.tile(TOP, (len(t), 1))
    p = base + np.column_stack([np.full_like(t, offset_m), 0 * t, h])
    return t, p, int(np.searchsorted(t, 1.6))


def test_centred_descent_on_the_moving_head_is_placed() -> None:
    t, p, k = descent(0.01, -0.125)
    j = judge_eye(t, p, k, heaving, R_EYE, R_HEAD, DEPTH)
    assert j.placed and not j.contact
    assert j.miss_m == pytest.approx(0.01, abs=1e-9) and j.release_height_m == pytest.approx(-0.125, abs=1e-9)
    assert j.min_clearance_m == pytest.approx(R_EYE - R_HEAD - 0.01, abs=1e-9)


def test_rim_through_the_head_is_contact_but_wholly_beside_is_not() -> None:
    t, p, k = descent(0.2, -0.125)  # the rim crosses the head (0.15 < 0.2 < 0.47)
    j = judge_eye(t, p, k, heaving, R_EYE, R_HEAD, DEPTH)
    assert j.contact and not j.placed and j.min_clearance_m == pytest.approx(-0.05, abs=1e-9)
    t, p, k = descent(0.6, -0.125)  # the whole ring beside the head
    j = judge_eye(t, p, k, heaving, R_EYE, R_HEAD, DEPTH)
    assert not j.contact and not j.placed and j.min_clearance_m == float("inf")


def test_a_plan_for_a_still_head_releases_too_high_on_a_heaving_one() -> None:
    t, p, k = descent(0.0, -0.125, ride=False)  # the static plan: the head top where it was at t = 0

    def sinking(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # the head 19 cm lower at the release
        return heaving(-t)

    j = judge_eye(t, p, k, sinking, R_EYE, R_HEAD, DEPTH)
    assert j.release_height_m is not None and j.release_height_m > -DEPTH and not j.placed


def test_summary_counts() -> None:
    rows = [
        Row("calm", 0, "loop", "placed", "", True, False, 0.005, -0.12, 0.1, 3.0),
        Row("calm", 1, "loop", "aborted", "x", False, False, None, None, float("inf"), None),
        Row("calm", 0, "static", "contact", "", False, True, 0.2, -0.1, -0.05, 2.0),
    ]
    s = summarise(rows)
    assert s["calm"]["loop"] == {
        "runs": 2, "placed": 1, "contact": 0, "aborted": 1, "missed": 0, "miss_median_mm": 5.0,
        "miss_max_mm": 5.0, "time_to_place_median_s": 3.0,
    }  # fmt: skip
    assert s["calm"]["static"]["contact"] == 1 and s["calm"]["static"]["time_to_place_median_s"] is None
