"""How an arm follows streamed joint setpoints: a dead time, then a first-order low-pass filter.

Field reports on ABB's EGM: the arm follows a streamed joint reference 40-50 ms late, through a
low-pass filter on the reference (20 Hz by default). Per joint, at the controller's period ``dt``:
``q_actual[k] = q_actual[k-1] + alpha (q_cmd[k - n] - q_actual[k-1])`` with ``n = round(dead_time / dt)``
and ``alpha = 1 - exp(-2 pi f dt)``. For setpoints that change slowly against the filter the arm is
where it was commanded ``dead_time + 1/(2 pi f)`` ago (:func:`effective_lag_s`).

One model for the offline loop's simulated arm and the loopback controller simulator; its settings are
the site file's ``[controller.following]``. :func:`estimate_lag_s` reads the lag back from commanded and
fed-back joints, as the loop does online.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from configkit import Checked, setting


@dataclass(frozen=True)
class FollowingConfig(Checked):
    """The arm's response to a streamed setpoint; site file ``[controller.following]``.

    ``dead_time_s``: from the setpoint's cycle to the arm starting to move on it [s]; ``filter_hz``: the
    controller's low-pass filter on the reference, first order [Hz]."""

    dead_time_s: float = setting(0.040, ge=0.0, le=0.25, unit="s")
    filter_hz: float = setting(20.0, ge=1.0, le=250.0, unit="Hz")

    def delay_cycles(self, dt_s: float) -> int:
        """The dead time in whole controller cycles of ``dt_s`` [s]."""
        return int(round(self.dead_time_s / dt_s))

    def alpha(self, dt_s: float) -> float:
        """The filter's gain per cycle of ``dt_s`` [s]."""
        return 1.0 - math.exp(-2.0 * math.pi * self.filter_hz * dt_s)


def effective_lag_s(config: FollowingConfig, dt_s: float) -> float:
    """How late the arm is on a slowly changing setpoint [s]: the dead time plus the filter's time
    constant of the discrete filter at ``dt_s`` (``dt (1 - alpha) / alpha``)."""
    a = config.alpha(dt_s)
    return config.delay_cycles(dt_s) * dt_s + dt_s * (1.0 - a) / a


class ArmFollower:
    """The simulated arm: :meth:`step` takes the cycle's commanded joints [rad] and gives where the arm is
    at that cycle (the start state ``q0`` until the dead time has passed)."""

    def __init__(self, config: FollowingConfig, dt_s: float, q0: np.ndarray) -> None:
        self.config = config
        self.alpha = config.alpha(dt_s)
        q = np.array(q0, dtype=float)
        self._queue: deque[np.ndarray] = deque([q.copy()] * config.delay_cycles(dt_s))
        self.q = q

    def step(self, q_cmd: np.ndarray) -> np.ndarray:
        """The arm's joints [rad] at this cycle, given its commanded joints ``q_cmd`` [rad]."""
        self._queue.append(np.array(q_cmd, dtype=float))
        delayed = self._queue.popleft()
        self.q = self.q + self.alpha * (delayed - self.q)
        return self.q.copy()


def follow(config: FollowingConfig, dt_s: float, q_cmd: np.ndarray, q0: np.ndarray | None = None) -> np.ndarray:
    """Where the arm is (n, nq) [rad] along commanded samples ``q_cmd`` (n, nq) [rad] every ``dt_s`` [s],
    at rest at ``q0`` (default the first sample) before them: :class:`ArmFollower` for a whole trajectory."""
    from scipy.signal import lfilter  # here, not at the top: scipy.signal imports scipy.spatial (40 ms), and
    # this module is imported by every site configuration (the controller's section), the one-shot plan's too

    q_cmd = np.asarray(q_cmd, dtype=float)
    start = q_cmd[0] if q0 is None else np.asarray(q0, dtype=float)
    n = config.delay_cycles(dt_s)
    delayed = np.vstack([np.tile(start, (n, 1)), q_cmd])[: len(q_cmd)]
    a = config.alpha(dt_s)
    # y[k] = (1 - a) y[k-1] + a x[k], starting from y[-1] = start
    y, _ = lfilter([a], [1.0, -(1.0 - a)], delayed, axis=0, zi=((1.0 - a) * start)[None, :])
    return np.asarray(y)


def estimate_lag_s(
    q_cmd: np.ndarray, q_fb: np.ndarray, dt_s: float, max_lag_s: float = 0.2, min_motion_rad: float = 1e-3
) -> float | None:
    """The delay [s] (a whole number of cycles of ``dt_s``, at most ``max_lag_s``) that best maps the
    commanded joints ``q_cmd`` (n, nq) onto the fed-back ones ``q_fb`` (n, nq) of the same cycles, in the
    least-squares sense over the window; None when the window moved less than ``min_motion_rad`` (nothing
    to read a lag from) or is shorter than the largest lag tried."""
    q_cmd = np.asarray(q_cmd, dtype=float)
    q_fb = np.asarray(q_fb, dtype=float)
    m = int(round(max_lag_s / dt_s))
    n = len(q_cmd)
    if n <= 2 * m or float(np.ptp(q_fb, axis=0).max()) < min_motion_rad:
        return None
    fb = q_fb[m:]
    # every delay d at once: window j of the commanded samples starts at j, so delay d is window m - d
    windows = np.lib.stride_tricks.sliding_window_view(q_cmd, n - m, axis=0)  # (m + 1, nq, n - m)
    cost = np.einsum("dqk,dqk->d", *(2 * [windows[::-1] - fb.T[None]]))
    d = int(np.argmin(cost))
    if 0 < d < m:  # the parabola through the three costs about the minimum: a sub-cycle estimate
        c0, c1, c2 = cost[d - 1], cost[d], cost[d + 1]
        denom = c0 - 2.0 * c1 + c2
        frac = 0.5 * (c0 - c2) / denom if denom > 0 else 0.0
        return (d + float(np.clip(frac, -0.5, 0.5))) * dt_s
    return d * dt_s


class LagReader:
    """The arm's lag read online: :meth:`add` takes each cycle's commanded and fed-back joints [rad] and,
    every ``every`` cycles, reads the lag (:func:`estimate_lag_s`) over the last ``window_s`` [s] of them
    (at most ``max_lag_s`` [s]); ``lag_s`` [s] is the latest reading (0 until the arm has moved enough
    to read one), ``log`` the ``(t [s], lag [s])`` readings."""

    def __init__(self, dt_s: float, every: int = 25, window_s: float = 0.6, max_lag_s: float = 0.2) -> None:
        self.dt_s, self.every, self.max_lag_s = dt_s, every, max_lag_s
        n = int(round(window_s / dt_s))
        self._cmd: deque[np.ndarray] = deque(maxlen=n)
        self._fb: deque[np.ndarray] = deque(maxlen=n)
        self._count = 0
        self.lag_s = 0.0
        self.log: list[tuple[float, float]] = []

    def add(self, t_s: float, q_cmd: np.ndarray, q_fb: np.ndarray) -> float:
        """One cycle at ``t_s`` [s]; the lag estimate [s] after it."""
        self._cmd.append(q_cmd)
        self._fb.append(q_fb)
        self._count += 1
        if self._count % self.every == 0:
            lag = estimate_lag_s(np.array(self._cmd), np.array(self._fb), self.dt_s, self.max_lag_s)
            if lag is not None:  # kept when the arm stood too still to tell
                self.lag_s = lag
                self.log.append((t_s, lag))
        return self.lag_s
