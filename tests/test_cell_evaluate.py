"""The study's judge on eye paths with known answers: centred, touching, beside the head, released high."""

from __future__ import annotations

import numpy as np
import pytest

from mooring.cell.evaluate import judge_eye
from mooring.cell.study import Attempt, summarise, wilson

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
        Attempt("calm", 0, "placed", "", False, 5.0, 8.0, 3.0, "contact", "", True, 200.0, 2.0),
        Attempt("calm", 1, "aborted", "no bollard seen", False, None, None, None, "placed", "", False, 10.0, 2.5),
    ]
    s = summarise(rows)["calm"]
    assert s["attempts"] == 2
    assert (s["loop"]["placed"], s["loop"]["contact"], s["loop"]["aborted"], s["loop"]["missed"]) == (1, 0, 1, 0)
    assert s["loop"]["rate"] == 0.5 and s["loop"]["wilson_95"] == wilson(1, 2)
    assert s["loop"]["miss_mm"]["median"] == 5.0 and s["loop"]["tracking_rms_mm"]["max"] == 8.0
    assert s["loop"]["time_to_release_s"]["median"] == 3.0
    assert s["loop"]["not_placed_reasons"] == {"no bollard seen": 1}
    assert s["static"]["placed"] == 1 and s["static"]["contact"] == 1


def test_wilson_interval() -> None:
    lo, hi = wilson(198, 200)  # the textbook figures: 99.0 %, 96.4-99.7 %
    assert lo == pytest.approx(0.9643, abs=5e-4) and hi == pytest.approx(0.9973, abs=5e-4)
    assert wilson(0, 10)[0] == 0.0 and wilson(10, 10)[1] == 1.0
    assert wilson(0, 0) == (0.0, 1.0)
