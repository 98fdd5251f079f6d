"""The plan in the controller's units: joint setpoints [deg] and speed references [deg/s] every 4 ms.

``Setpoints`` is a finished plan; ``SampleFeed`` is what the EGM streamer reads a sample at a time from
(``SetpointsFeed`` adapts a finished plan; ``mooring.cell`` feeds its closed loop, computed cycle by cycle).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from controller.errors import ControllerError


class SetpointOutOfLimits(ControllerError):
    """A setpoint lies outside the arm's joint limits (names the joint, the sample and the numbers)."""

    def __init__(self, joint: int, sample: int, value_deg: float, lo_deg: float, hi_deg: float) -> None:
        self.joint, self.sample, self.value_deg = joint, sample, value_deg
        super().__init__(
            f"setpoint {sample} of joint {joint + 1} is {value_deg:.3f} deg, outside its limits "
            f"[{lo_deg:.3f}, {hi_deg:.3f}] deg: nothing is streamed"
        )


@dataclass(frozen=True)
class Setpoints:
    """``q_deg`` (N, nq) [deg] and ``qd_deg_s`` (N, nq) [deg/s] at the period ``dt_s`` [s]."""

    q_deg: np.ndarray
    qd_deg_s: np.ndarray
    dt_s: float

    @staticmethod
    def from_trajectory(q_rad: np.ndarray, qd_rad_s: np.ndarray, dt_s: float) -> Setpoints:
        q = np.degrees(np.asarray(q_rad, float))
        qd = np.degrees(np.asarray(qd_rad_s, float))
        if q.ndim != 2 or q.shape != qd.shape or len(q) < 1 or not (np.isfinite(q).all() and np.isfinite(qd).all()):
            raise ValueError("setpoints need finite q and qd arrays of the same shape (N, nq)")
        return Setpoints(q, qd, float(dt_s))

    def __len__(self) -> int:
        return len(self.q_deg)

    @property
    def nq(self) -> int:
        return int(self.q_deg.shape[1])

    def feed(self) -> SetpointsFeed:
        """The plan as a :class:`SampleFeed` (from its first sample)."""
        return SetpointsFeed(self)

    def check_limits(self, q_min_deg: np.ndarray, q_max_deg: np.ndarray) -> None:
        """``SetpointOutOfLimits`` for the first sample outside [q_min, q_max] [deg]."""
        bad = (self.q_deg < q_min_deg) | (self.q_deg > q_max_deg)
        if bad.any():
            sample, joint = (int(v) for v in np.argwhere(bad)[0])
            raise SetpointOutOfLimits(
                joint, sample, float(self.q_deg[sample, joint]), float(q_min_deg[joint]), float(q_max_deg[joint])
            )


class SampleFeed(Protocol):
    """Where :class:`~controller.streamer.EgmStreamer` takes its setpoints from, one per answered
    controller cycle.

    ``nq`` joints, the period ``dt_s`` [s] between samples (must equal the controller's cycle), the
    position the arm must stand at when the stream starts ``start_deg`` (nq,) [deg], and ``samples_total``
    (None when unknown up front, as for a closed loop computing each sample when asked). ``next`` gets the
    newest joint feedback [deg] and the controller's time stamp of it ``t_s`` [s] (its ``header.tm``
    since its first message: the controller's clock, which also counts cycles that were not answered),
    and returns the next ``(q_deg, qd_deg_s)`` (nq,) [deg], [deg/s], or None
    when the motion is over (the streamer then holds the last point until the arm has settled).

    A feed with work of its own between two cycles (a closed loop taking in a sensor's sweeps and a worker's
    answers) may also have ``wakers()``: the objects with a ``fileno`` (pipes, sockets) it takes data in
    from, and ``between_cycles()``: called when one of them is readable while the streamer waits for the
    controller's next cycle (it must not wait, and must take in what woke it). The streamer then waits on
    them too (:func:`wakers`), so that work does not wait for the next cycle.
    """

    @property
    def nq(self) -> int: ...

    @property
    def dt_s(self) -> float: ...

    @property
    def start_deg(self) -> np.ndarray: ...

    @property
    def samples_total(self) -> int | None: ...

    def next(self, feedback_deg: np.ndarray, t_s: float) -> tuple[np.ndarray, np.ndarray] | None: ...


def wakers(feed: SampleFeed) -> list[Any]:
    """What a feed takes data in from between two cycles (:class:`SampleFeed`'s ``wakers``; none by default)."""
    handles = getattr(feed, "wakers", None)
    return [] if handles is None else list(handles())


class SetpointsFeed:
    """A fixed :class:`Setpoints` array as a :class:`SampleFeed`: its samples in order, then None."""

    def __init__(self, setpoints: Setpoints) -> None:
        self.setpoints = setpoints
        self.index = 0  # the next sample to hand out

    @property
    def nq(self) -> int:
        return self.setpoints.nq

    @property
    def dt_s(self) -> float:
        return self.setpoints.dt_s

    @property
    def start_deg(self) -> np.ndarray:
        return self.setpoints.q_deg[0]

    @property
    def samples_total(self) -> int | None:
        return len(self.setpoints)

    def next(self, feedback_deg: np.ndarray, t_s: float) -> tuple[np.ndarray, np.ndarray] | None:
        """Sample ``index`` (the feedback and its time are not used: the plan is fixed), None after the last."""
        if self.index >= len(self.setpoints):
            return None
        k = self.index
        self.index += 1
        return self.setpoints.q_deg[k], self.setpoints.qd_deg_s[k]
