"""Tracking the bollard in the moving base frame: a constant-velocity Kalman filter, gated.

State per tracked quantity: value and rate, ``x = [p (n), v (n)]``; the motion model is white
acceleration of spectral density ``sigma_a^2`` (discrete: ``Q = sigma_a^2 [[dt^3/3, dt^2/2], [dt^2/2,
dt]]`` per axis). Two filters: the head-top point ``p_top_base`` (3 DoF, [m]) and the axis as its tilt
``(up_x / up_z, up_y / up_z)`` (2 DoF, [-]). A position measurement whose squared Mahalanobis distance
``d2 = y^T S^-1 y`` (innovation ``y``, its covariance ``S``) exceeds the gate is rejected (an outlier: a
wrong detection, a bad joint time stamp); after ``reset_after_rejects`` rejections in a row the filter
starts again from the latest measurement (the world did jump, or the track was wrong). Between
measurements the state is only predicted, with its covariance growing: the loop reads the prediction
at every 4 ms cycle, at the time the next setpoint takes effect.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mooring.cell.config import TrackerConfig


class KinematicKF:
    """A Kalman filter of ``n`` independent axes, each a chain of ``order + 1`` derivatives (value, rate,
    and for ``order = 2`` acceleration) driven by white noise of the highest derivative's rate (spectral
    density ``sigma^2``), with a full measurement covariance on the values.

    With ``omega_radps`` > 0 (order 2 only) the acceleration is not a random walk but turns with the
    sea: ``da/dt = -omega^2 v + w``, exact for any sinusoid of that frequency about a fixed point (the
    constant-acceleration model's ``da/dt = w`` predicts no jerk at all, so that its rates lag a lively
    head's). Its transition is exact (``expm``); its process noise is the constant-acceleration model's
    (their difference is of order ``(omega dt)^2``, under 4 % over the 0.2 s the loop predicts ahead at
    ``omega`` = 1 rad/s).

    The state is held at ``t_s`` (the last update); ``predict(t)`` gives it at any later time without
    changing it. Units are the caller's: value [u], rate [u/s], ``sigma`` [u/s^(order+1) / sqrt(Hz)].
    """

    def __init__(self, n: int, sigma: float, init_rate_sigma: float, order: int = 1, omega_radps: float = 0.0) -> None:
        if order not in (1, 2):
            raise ValueError(f"order must be 1 (constant velocity) or 2 (constant acceleration), not {order}")
        if omega_radps < 0.0 or (omega_radps > 0.0 and order != 2):
            raise ValueError(f"a wave frequency ({omega_radps:g} rad/s) needs order 2 and must not be negative")
        self.n = n
        self.order = order
        self.omega_radps = float(omega_radps)
        self.m = order + 1  # states per axis
        self.sigma = float(sigma)
        self.init_rate_sigma = float(init_rate_sigma)
        self.t_s = float("nan")
        self.x = np.zeros(self.m * n)
        self.P = np.eye(self.m * n)
        self.H = np.hstack([np.eye(n)] + [np.zeros((n, n))] * order)

    @property
    def initialized(self) -> bool:
        return bool(np.isfinite(self.t_s))

    def reset(self, t_s: float, z: np.ndarray, R: np.ndarray) -> None:
        """Start from the measurement ``z`` (n,) with covariance ``R`` (n, n) at ``t_s`` [s], at rest."""
        n = self.n
        self.t_s = float(t_s)
        self.x = np.concatenate([np.asarray(z, float), np.zeros(self.order * n)])
        self.P = np.zeros((self.m * n, self.m * n))
        self.P[:n, :n] = R
        self.P[n : 2 * n, n : 2 * n] = self.init_rate_sigma**2 * np.eye(n)
        if self.order == 2:  # the acceleration: as uncertain as a rate change of init_rate_sigma per second
            self.P[2 * n :, 2 * n :] = self.init_rate_sigma**2 * np.eye(n)

    def _transition(self, dt: float, noise: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """F and Q over ``dt`` [s]: per axis ``f[i, j] = dt^(j-i) / (j-i)!`` and the white-noise integral
        ``q dt^(2o+1-i-j) / ((o-i)! (o-j)! (2o+1-i-j))``, laid out block-diagonally over the axes
        (Q None without ``noise``)."""
        if not hasattr(self, "_blocks"):
            o, m, n = self.order, self.m, self.n
            i, j = np.meshgrid(np.arange(m), np.arange(m), indexing="ij")
            fact = np.array([math.factorial(k) for k in range(2 * m + 2)], dtype=float)
            upper = j >= i
            self._f_exp = np.where(upper, j - i, 0)
            self._f_coef = np.where(upper, 1.0 / fact[np.abs(j - i)], 0.0)
            self._q_exp = 2 * o + 1 - i - j
            self._q_coef = 1.0 / (fact[o - i] * fact[o - j] * self._q_exp)
            d = np.arange(n)
            self._blocks = ((i.ravel()[:, None] * n + d).ravel(), (j.ravel()[:, None] * n + d).ravel())
        f = self._f_coef * dt**self._f_exp if self.omega_radps == 0.0 else _wave_transition(self.omega_radps, dt)
        size = self.m * self.n
        F = np.zeros((size, size))
        F[self._blocks] = np.repeat(f.ravel(), self.n)
        if not noise:
            return F, None
        qb = self.sigma**2 * self._q_coef * dt**self._q_exp
        Q = np.zeros((size, size))
        Q[self._blocks] = np.repeat(qb.ravel(), self.n)
        return F, Q

    def predict(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """State (m n,) and covariance at ``t_s`` (>= the last update's time) [s]."""
        dt = max(0.0, float(t_s) - self.t_s)
        F, Q = self._transition(dt)
        assert Q is not None
        return F @ self.x, F @ self.P @ F.T + Q

    def predict_state(self, t_s: float) -> np.ndarray:
        """The state (m n,) at ``t_s`` [s] alone, as :meth:`predict` gives it (its covariance not made)."""
        F, _ = self._transition(max(0.0, float(t_s) - self.t_s), noise=False)
        return F @ self.x

    def innovation(self, t_s: float, z: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """Innovation ``y`` (n,), its covariance ``S`` (n, n) and squared Mahalanobis distance of ``z`` at ``t_s``."""
        x, P = self.predict(t_s)
        y = np.asarray(z, float) - self.H @ x
        S = self.H @ P @ self.H.T + R
        return y, S, float(y @ np.linalg.solve(S, y))

    def update(self, t_s: float, z: np.ndarray, R: np.ndarray) -> None:
        """Fuse ``z`` (n,) with covariance ``R`` measured at ``t_s`` [s] (Joseph form, stays symmetric)."""
        x, P = self.predict(t_s)
        y = np.asarray(z, float) - self.H @ x
        S = self.H @ P @ self.H.T + R
        K = np.linalg.solve(S, self.H @ P).T
        I_KH = np.eye(len(x)) - K @ self.H
        self.x = x + K @ y
        self.P = I_KH @ P @ I_KH.T + K @ R @ K.T
        self.t_s = float(t_s)


def _wave_transition(omega_radps: float, dt: float) -> np.ndarray:
    """``expm(A dt)`` of one axis of the wave model ``(p, v, a)' = (v, a, -omega^2 v)`` (3, 3)."""
    w = omega_radps
    c, s = math.cos(w * dt), math.sin(w * dt)
    return np.array([[1.0, s / w, (1.0 - c) / w**2], [0.0, c, s / w], [0.0, -w * s, c]])


def ConstantVelocityKF(n: int, accel_sigma: float, init_rate_sigma: float) -> KinematicKF:
    """The constant-velocity filter (white acceleration of density ``accel_sigma^2``)."""
    return KinematicKF(n, accel_sigma, init_rate_sigma, order=1)


@dataclass(frozen=True)
class Measurement:
    """One frame's bollard in the base frame at the time ``t_s`` [s] of the columns that saw it:
    head-top point ``p_top_base`` (3,) [m], axis ``up_base`` (3,), perception's 1-sigma ``sigma_m`` [m]."""

    t_s: float
    p_top_base: np.ndarray
    up_base: np.ndarray
    sigma_m: float


@dataclass(frozen=True)
class Prediction:
    """The tracker's belief at ``t_s`` [s]: head top ``p_top_base`` (3,) [m] and its velocity ``v_base``
    (3,) [m/s] and acceleration ``a_base`` (3,) [m/s^2] (zero for the constant-velocity model), axis
    ``up_base`` (3,) (unit), position covariance ``P_pos`` (3, 3) [m^2], the time
    since the last accepted measurement ``age_s`` [s], and the axis' rate of change ``up_rate_base`` (3,)
    [1/s]."""

    t_s: float
    p_top_base: np.ndarray
    v_base: np.ndarray
    up_base: np.ndarray
    P_pos: np.ndarray
    age_s: float
    up_rate_base: np.ndarray = field(default_factory=lambda: np.zeros(3))
    a_base: np.ndarray = field(default_factory=lambda: np.zeros(3))
    P_vel: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))  # velocity covariance [m^2/s^2]
    P_acc: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))  # acceleration covariance [m^2/s^4]

    def sigma_across_m(self) -> float:
        """The largest 1-sigma [m] of the head top across its axis (what the eye's margin must absorb)."""
        u = self.up_base
        a = np.array([0.0, -u[2], u[1]]) if abs(u[0]) < 0.9 else np.array([u[2], 0.0, -u[0]])  # e_x or e_y x u
        a /= np.sqrt(a @ a)
        b = np.array([u[1] * a[2] - u[2] * a[1], u[2] * a[0] - u[0] * a[2], u[0] * a[1] - u[1] * a[0]])
        P = self.P_pos
        pa, pb = P @ a, P @ b
        s_aa, s_bb, s_ab = float(a @ pa), float(b @ pb), float(a @ pb)
        largest = 0.5 * (s_aa + s_bb) + np.sqrt(0.25 * (s_aa - s_bb) ** 2 + s_ab**2)  # 2x2 eigenvalue
        return float(np.sqrt(max(largest, 0.0)))


@dataclass(frozen=True)
class UpdateResult:
    """What became of a measurement: ``accepted``, its squared Mahalanobis distance ``d2`` (NaN when it
    started the track), and ``reset`` when it (re)started the filter."""

    accepted: bool
    d2: float
    reset: bool


def _tilt(up: np.ndarray) -> np.ndarray:
    return np.array([up[0] / up[2], up[1] / up[2]])


class BollardTracker:
    """The bollard's head top and axis in the base frame, from gated measurements (see module doc)."""

    def __init__(self, config: TrackerConfig) -> None:
        self.config = config
        order = 2 if config.model == "ca" else 1
        sigma = config.jerk_sigma_mps3 if order == 2 else config.accel_sigma_mps2
        omega = 2.0 * math.pi / config.wave_period_s if config.wave_period_s > 0.0 else 0.0
        self.position = KinematicKF(3, sigma, config.init_speed_sigma_mps, order, omega)
        self.tilt = KinematicKF(2, config.tilt_accel_sigma_radps2, 0.1, order=1)
        self.rejects_in_a_row = 0

    @property
    def initialized(self) -> bool:
        return self.position.initialized

    def _R(self, m: Measurement) -> tuple[np.ndarray, np.ndarray]:
        sigma = max(float(m.sigma_m) if np.isfinite(m.sigma_m) else 0.0, self.config.meas_sigma_floor_m)
        return sigma**2 * np.eye(3), self.config.tilt_sigma_rad**2 * np.eye(2)

    def update(self, m: Measurement) -> UpdateResult:
        """Fuse one measurement (times must not go backwards); gated as described in the module doc."""
        up = np.asarray(m.up_base, float) / np.linalg.norm(m.up_base)
        R_pos, R_tilt = self._R(m)
        if self.position.initialized and m.t_s < self.position.t_s:
            raise ValueError(f"measurement at t = {m.t_s:.4f} s is older than the track ({self.position.t_s:.4f} s)")
        if not self.position.initialized:
            self.position.reset(m.t_s, m.p_top_base, R_pos)
            self.tilt.reset(m.t_s, _tilt(up), R_tilt)
            return UpdateResult(True, float("nan"), True)
        _, _, d2 = self.position.innovation(m.t_s, m.p_top_base, R_pos)
        if d2 > self.config.gate_chi2:
            self.rejects_in_a_row += 1
            if self.rejects_in_a_row >= self.config.reset_after_rejects:
                self.position.reset(m.t_s, m.p_top_base, R_pos)
                self.tilt.reset(m.t_s, _tilt(up), R_tilt)
                self.rejects_in_a_row = 0
                return UpdateResult(True, d2, True)
            return UpdateResult(False, d2, False)
        self.rejects_in_a_row = 0
        self.position.update(m.t_s, m.p_top_base, R_pos)
        self.tilt.update(m.t_s, _tilt(up), R_tilt)
        return UpdateResult(True, d2, False)

    def predict(self, t_s: float) -> Prediction:
        """The belief at ``t_s`` [s] (not before the last accepted measurement); ``ValueError`` before any."""
        if not self.initialized:
            raise ValueError("the tracker has no measurement yet")
        x, P = self.position.predict(t_s)
        tx = self.tilt.predict_state(t_s)  # (the tilt's covariance is not part of the belief)
        w = np.array([tx[0], tx[1], 1.0])
        w_norm = math.sqrt(w.dot(w))  # (np.linalg.norm's own arithmetic, once)
        up = w / w_norm
        up_rate = (np.eye(3) - np.outer(up, up)) @ np.array([tx[2], tx[3], 0.0]) / w_norm
        return Prediction(
            t_s=float(t_s),
            p_top_base=x[:3],
            v_base=x[3:6],
            up_base=up,
            P_pos=P[:3, :3],
            age_s=float(t_s) - self.position.t_s,
            up_rate_base=up_rate,
            a_base=x[6:9] if self.position.order == 2 else np.zeros(3),
            P_vel=P[3:6, 3:6],
            P_acc=P[6:9, 6:9] if self.position.order == 2 else np.zeros((3, 3)),
        )
