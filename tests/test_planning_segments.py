"""Ruckig rest-to-rest segments on toy problems, against closed-form time-optimal durations."""

from __future__ import annotations

import numpy as np
import pytest

from planning.errors import TrajectoryGenerationFailed
from planning.segments import dwell, rest_to_rest

DT = 0.004


def closed_form_duration(distance: float, v: float, a: float, j: float) -> float:
    """Time-optimal rest-to-rest duration [s] when both the velocity and acceleration limits are reached."""
    assert v >= a * a / j and distance >= v * (v / a + a / j), "the closed form needs both limits reached"
    return distance / v + v / a + a / j


def test_one_dof_duration_is_the_closed_form_minimum_rounded_up_to_dt() -> None:
    seg = rest_to_rest("toy", np.zeros(1), np.ones(1), np.array([1.0]), np.array([2.0]), np.array([10.0]), DT)
    expected = closed_form_duration(1.0, 1.0, 2.0, 10.0)  # 1.7 s
    assert seg.min_duration_s == pytest.approx(expected, abs=1e-9)
    assert expected - 1e-9 <= seg.duration_s <= expected + DT
    assert seg.duration_s == pytest.approx(round(seg.duration_s / DT) * DT, abs=1e-12)


def test_samples_start_and_end_at_rest_on_the_grid_within_limits() -> None:
    p0, p1 = np.array([0.0, 1.0, -0.5]), np.array([1.2, -0.3, 0.4])
    v, a, j = np.array([1.0, 1.5, 2.0]), np.array([3.0, 3.0, 4.0]), np.array([20.0, 30.0, 30.0])
    seg = rest_to_rest("toy", p0, p1, v, a, j, DT)
    np.testing.assert_allclose(seg.t, np.arange(len(seg.t)) * DT)
    np.testing.assert_allclose(seg.pos[0], p0, atol=1e-12)
    np.testing.assert_allclose(seg.pos[-1], p1, atol=1e-12)
    np.testing.assert_allclose(seg.vel[[0, -1]], 0.0, atol=1e-9)
    held = np.concatenate([np.repeat(seg.pos[:1], 3, 0), seg.pos, np.repeat(seg.pos[-1:], 3, 0)])
    for order, limit in ((1, v), (2, a), (3, j)):
        d = np.diff(held, n=order, axis=0) / DT**order
        assert np.all(np.abs(d) <= limit * (1 + 1e-6)), f"order {order} exceeds the limits"


def test_phase_synchronisation_moves_on_the_straight_line_and_takes_the_slowest_dofs_time() -> None:
    p0, p1 = np.zeros(2), np.array([1.0, 0.1])
    v, a, j = np.array([1.0, 1.0]), np.array([2.0, 2.0]), np.array([10.0, 10.0])
    seg = rest_to_rest("toy", p0, p1, v, a, j, DT, synchronization="phase")
    assert seg.synchronization == "phase"
    # DoF 0 needs the closed-form 1.7 s; DoF 1 alone would need far less: the segment takes DoF 0's time.
    assert seg.min_duration_s == pytest.approx(closed_form_duration(1.0, 1.0, 2.0, 10.0), abs=1e-9)
    ratio = seg.pos[:, 1] / 0.1
    np.testing.assert_allclose(seg.pos[:, 0], ratio, atol=1e-9)


def test_time_synchronisation_is_reported_when_asked_for() -> None:
    seg = rest_to_rest("toy", np.zeros(2), np.array([1.0, 0.1]), 1.0, 2.0, 10.0, DT, synchronization="time")
    assert seg.synchronization == "time"


def test_invalid_limits_raise_naming_the_segment() -> None:
    with pytest.raises(TrajectoryGenerationFailed) as info:
        rest_to_rest("approach", np.zeros(1), np.ones(1), np.array([-1.0]), np.array([1.0]), np.array([1.0]), DT)
    assert info.value.segment == "approach"
    assert "velocity" in str(info.value)


def test_dwell_holds_still_for_whole_periods() -> None:
    seg = dwell("release", np.array([0.1, 0.2]), 0.3, DT)
    assert seg.duration_s == pytest.approx(0.3)
    assert len(seg.t) == 76
    np.testing.assert_array_equal(seg.pos, np.tile([0.1, 0.2], (76, 1)))
