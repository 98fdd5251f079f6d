"""The bollard tracker against known motion: a swell-like heave, a constant velocity, dropouts, outliers."""

from __future__ import annotations

import numpy as np
import pytest

from mooring.cell.config import TrackerConfig
from mooring.cell.tracker import BollardTracker, ConstantVelocityKF, Measurement

UP = np.array([0.0, 0.0, 1.0])
P0 = np.array([1.1, 0.0, -0.05])


def heave(t: np.ndarray) -> np.ndarray:
    """Moderate heave: 0.2 m at 8 s (peak 0.16 m/s, 0.12 m/s^2), plus a slow sway."""
    return P0 + np.stack([0.05 * np.sin(2 * np.pi * t / 60.0), 0 * t, 0.2 * np.sin(2 * np.pi * t / 8.0)], axis=-1)


def measurements(times: np.ndarray, sigma: float, seed: int) -> list[Measurement]:
    rng = np.random.default_rng(seed)
    p = heave(times) + rng.normal(0.0, sigma, (len(times), 3))
    return [Measurement(float(t), p[k], UP, sigma) for k, t in enumerate(times)]


def test_constant_velocity_is_followed_exactly() -> None:
    kf = ConstantVelocityKF(1, accel_sigma=0.01, init_rate_sigma=1.0)
    R = np.array([[1e-8]])
    for k in range(30):
        t = 0.1 * k
        if not kf.initialized:
            kf.reset(t, np.array([0.3 * t]), R)
        else:
            kf.update(t, np.array([0.3 * t]), R)
    x, _ = kf.predict(3.5)
    assert x[0] == pytest.approx(0.3 * 3.5, abs=1e-4)
    assert x[1] == pytest.approx(0.3, abs=1e-3)


@pytest.mark.parametrize("model", ["cv", "ca"])
@pytest.mark.parametrize("sigma_m, ratio", [(0.005, 0.9), (0.0005, 0.3)])
def test_swell_prediction_beats_the_last_measurement_and_is_consistent(
    model: str, sigma_m: float, ratio: float
) -> None:
    """10 Hz frames with noise; predicted 60 ms ahead (the latency to the next setpoint) after each frame.
    With 5 mm noise the filter's gain is mostly smoothing; nearly noise-free, mostly the prediction."""
    tracker = BollardTracker(TrackerConfig(model=model))
    times = np.arange(0.0, 16.0, 0.1)
    errors, held, normalised = [], [], []
    for m in measurements(times, sigma_m, seed=1):
        assert tracker.update(m).accepted
        if m.t_s < 2.0:
            continue
        pred = tracker.predict(m.t_s + 0.06)
        truth = heave(np.array([m.t_s + 0.06]))[0]
        errors.append(np.linalg.norm(pred.p_top_base - truth))
        held.append(np.linalg.norm(m.p_top_base - truth))
        e = pred.p_top_base - truth
        normalised.append(float(e @ np.linalg.solve(pred.P_pos, e)))
    assert np.median(errors) < ratio * np.median(held)  # the filter knows where the swell is going
    assert np.max(errors) < 0.02
    # consistent covariance: the 3-DoF NEES stays within its 99.9 % bound nearly always
    assert np.mean(np.array(normalised) < 16.27) > 0.95


def test_dropouts_are_bridged_by_prediction_with_growing_covariance() -> None:
    tracker = BollardTracker(TrackerConfig())
    times = np.arange(0.0, 12.0, 0.1)
    dropped = (times > 6.0) & (times < 6.8)  # eight frames lost
    sigmas = []
    for m in measurements(times, 0.005, seed=2):
        if 6.0 < m.t_s < 6.8:
            pred = tracker.predict(m.t_s)
            sigmas.append(pred.sigma_across_m())
            truth = heave(np.array([m.t_s]))[0]
            assert np.linalg.norm(pred.p_top_base - truth) < 3.0 * np.sqrt(np.trace(pred.P_pos))
            continue
        tracker.update(m)
    assert dropped.sum() == 7 and np.all(np.diff(sigmas) > 0.0)
    final = tracker.predict(12.0)
    assert np.linalg.norm(final.p_top_base - heave(np.array([12.0]))[0]) < 0.01
    assert final.age_s == pytest.approx(12.0 - times[-1])


def test_outliers_are_gated_and_a_persistent_jump_restarts_the_track() -> None:
    tracker = BollardTracker(TrackerConfig(reset_after_rejects=3))
    ms = measurements(np.arange(0.0, 5.0, 0.1), 0.005, seed=3)
    for m in ms[:30]:
        tracker.update(m)
    before = tracker.predict(3.0).p_top_base
    wrong = Measurement(3.0, ms[30].p_top_base + np.array([0.25, 0.0, 0.0]), UP, 0.005)
    result = tracker.update(wrong)
    assert not result.accepted and result.d2 > 100.0
    assert np.allclose(tracker.predict(3.0).p_top_base, before)  # the outlier changed nothing
    for m in ms[31:40]:
        assert tracker.update(m).accepted
    # the bollard is now truly 0.3 m away (e.g. a wrong track): three rejections, then a restart there
    jumped = [Measurement(m.t_s, m.p_top_base + np.array([0.0, 0.3, 0.0]), UP, 0.005) for m in ms[40:43]]
    results = [tracker.update(m) for m in jumped]
    assert [r.accepted for r in results[:2]] == [False, False] and results[2].reset and results[2].accepted
    assert np.linalg.norm(tracker.predict(jumped[2].t_s).p_top_base - jumped[2].p_top_base) < 1e-9


def _tilted(t: float, amplitude_deg: float = 2.0, period_s: float = 10.0) -> np.ndarray:
    angle = np.radians(amplitude_deg) * np.sin(2 * np.pi * t / period_s)
    return np.array([np.sin(angle), 0.0, np.cos(angle)])


def test_axis_tilt_is_tracked() -> None:
    """A 2 deg roll at 10 s (0.014 rad/s^2, a rough sea's at the quay), measured exactly: followed within
    0.5 deg 50 ms ahead (the filter's lag on the slow tilt; 0.5 deg moves the eye's target 1.5 mm)."""
    tracker = BollardTracker(TrackerConfig())
    for k in range(60):
        t = 0.1 * k
        tracker.update(Measurement(t, P0, _tilted(t), 0.005))
    t = 6.0 + 0.05
    assert np.degrees(np.arccos(tracker.predict(t).up_base @ _tilted(t))) < 0.5


def test_axis_tilt_noise_is_filtered() -> None:
    """The same roll measured as perception gives it (1.5 deg RMS off the true axis): each frame turns the
    predicted axis by a fraction of a degree (0.2 deg RMS; 0.9 deg when the filter trusted the axis as
    0.01 rad, which turned the eye's target and the wrist with it), and the estimate is nearer the truth
    than the measurements are."""
    rng = np.random.default_rng(3)
    tracker = BollardTracker(TrackerConfig())
    meas, est, steps = [], [], []
    for k in range(200):
        t = 0.1 * k
        true = _tilted(t)
        noisy = true + np.array([*rng.normal(0.0, np.radians(1.5) / np.sqrt(2.0), 2), 0.0])
        before = tracker.predict(t + 0.05).up_base if tracker.initialized else None
        tracker.update(Measurement(t, P0, noisy, 0.005))
        after = tracker.predict(t + 0.05).up_base
        if k >= 30 and before is not None:
            meas.append(np.degrees(np.arccos(noisy @ true / np.linalg.norm(noisy))))
            est.append(np.degrees(np.arccos(np.clip(after @ _tilted(t + 0.05), -1.0, 1.0))))
            steps.append(np.degrees(np.arccos(np.clip(before @ after, -1.0, 1.0))))
    assert np.sqrt(np.mean(np.square(meas))) == pytest.approx(1.5, rel=0.15)
    assert np.sqrt(np.mean(np.square(steps))) < 0.35
    assert np.sqrt(np.mean(np.square(est))) < 0.6 * np.sqrt(np.mean(np.square(meas)))


def test_measurements_must_not_go_back_in_time() -> None:
    tracker = BollardTracker(TrackerConfig())
    tracker.update(Measurement(1.0, P0, UP, 0.005))
    with pytest.raises(ValueError, match="older than the track"):
        tracker.update(Measurement(0.5, P0, UP, 0.005))


def test_constant_acceleration_model_estimates_the_swell_acceleration() -> None:
    """What the loop feeds forward to Ruckig: the heave's acceleration (0.2 m at 8 s: peak 0.12 m/s^2)."""
    tracker = BollardTracker(TrackerConfig(model="ca"))
    errors = []
    for m in measurements(np.arange(0.0, 16.0, 0.1), 0.001, seed=4):
        tracker.update(m)
        if m.t_s > 4.0:
            truth = -0.2 * (2 * np.pi / 8.0) ** 2 * np.sin(2 * np.pi * m.t_s / 8.0)
            errors.append(tracker.predict(m.t_s).a_base[2] - truth)
    assert np.sqrt(np.mean(np.square(errors))) < 0.04  # a third of the peak, against zero for the CV model


def lively_head(t: np.ndarray) -> np.ndarray:
    """A head in a 6 s sea: 0.4 m heave, 0.3 m across (peak 0.42 and 0.31 m/s, 0.44 and 0.33 m/s^2), a
    smaller component off the peak period (5.1 s) and a slow one (7 s)."""
    w = 2 * np.pi / 6.0
    x = 1.1 + 0.3 * np.sin(w * t + 0.4) + 0.05 * np.sin(2 * np.pi * t / 5.1)
    return np.stack([x, 0.1 * np.sin(2 * np.pi * t / 7.0), 0.4 * np.sin(w * t)], axis=-1)


def _rate_errors(config: TrackerConfig, ahead_s: float = 0.15) -> tuple[float, float]:
    """RMS errors of the predicted velocity [m/s] and acceleration [m/s^2], ``ahead_s`` after each 10 Hz
    measurement (3 mm of noise, reported as perception does: 10 mm, its systematic floor), after 8 s."""
    rng = np.random.default_rng(3)
    times = np.arange(0.0, 30.0, 0.1)
    z = lively_head(times) + rng.normal(0.0, 0.003, (len(times), 3))
    tracker = BollardTracker(config)
    h = 1e-4
    ev, ea = [], []
    for k, t in enumerate(times):
        tracker.update(Measurement(float(t), z[k], UP, 0.01))
        if t > 8.0:
            ta = np.array([t + ahead_s])
            v = (lively_head(ta + h) - lively_head(ta - h))[0] / (2 * h)
            a = (lively_head(ta + h) - 2 * lively_head(ta) + lively_head(ta - h))[0] / h**2
            pred = tracker.predict(float(ta[0]))
            ev.append(pred.v_base - v)
            ea.append(pred.a_base - a)
    return float(np.sqrt(np.mean(np.sum(np.square(ev), 1)))), float(np.sqrt(np.mean(np.sum(np.square(ea), 1))))


def test_the_wave_model_follows_a_lively_head_s_rates_that_the_constant_acceleration_model_lags() -> None:
    """The rates the pursuit feeds forward: the constant-acceleration model predicts no jerk, so that
    its velocity lags a head in a 6 s sea (56 mm/s RMS here); told the sea's period, the acceleration
    turns with the sea: the velocity error is about half (30 mm/s), the acceleration's a third; a period a third too long
    (8 s) still does better than none."""
    v_ca, a_ca = _rate_errors(TrackerConfig())
    v_wave, a_wave = _rate_errors(TrackerConfig(wave_period_s=6.0))
    v_off, _ = _rate_errors(TrackerConfig(wave_period_s=8.0))
    assert v_wave < 0.65 * v_ca and a_wave < 0.4 * a_ca
    assert v_wave < v_off < 0.8 * v_ca


def test_the_wave_transition_is_the_exact_one_and_none_is_the_constant_acceleration_model() -> None:
    from scipy.linalg import expm

    from mooring.cell.tracker import KinematicKF

    w, dt = 2 * np.pi / 6.0, 0.17
    kf = KinematicKF(1, 0.5, 0.4, order=2, omega_radps=w)
    F, Q = kf._transition(dt)
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, -(w**2), 0.0]])
    np.testing.assert_allclose(F, expm(A * dt), atol=1e-12)
    F_ca, Q_ca = KinematicKF(1, 0.5, 0.4, order=2)._transition(dt)
    np.testing.assert_allclose(F_ca, expm(np.triu(A) * dt), atol=1e-12)  # the polynomial chain
    np.testing.assert_array_equal(Q, Q_ca)
    with pytest.raises(ValueError, match="order 2"):
        KinematicKF(1, 0.5, 0.4, order=1, omega_radps=w)
    with pytest.raises(ValueError, match="negative"):
        KinematicKF(1, 0.5, 0.4, order=2, omega_radps=-1.0)


@pytest.mark.parametrize("order, omega", [(1, 0.0), (2, 0.0), (2, 1.1)])
def test_the_state_alone_is_the_full_prediction_s_bit_for_bit(order: int, omega: float) -> None:
    """``predict_state`` (the tilt's, every cycle) gives exactly the state ``predict`` gives, at any time."""
    from mooring.cell.tracker import KinematicKF

    rng = np.random.default_rng(3)
    kf = KinematicKF(3, 0.4, 0.2, order, omega)
    kf.reset(0.2, rng.normal(size=3), 1e-4 * np.eye(3))
    for t in (0.3, 0.41, 0.5):
        kf.update(t, rng.normal(size=3), 1e-4 * np.eye(3))
    for t in (0.5, 0.5037, 0.61, 2.0, 0.1):
        np.testing.assert_array_equal(kf.predict_state(t), kf.predict(t)[0])
