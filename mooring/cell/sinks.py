"""Where setpoints go: a ``SetpointSink`` gets every commanded 4 ms sample.

``DryRun`` keeps them (the default: nothing moves). ``RealTimeSink`` wraps another sink and paces it to
the wall clock (a controller link must not be fed faster than it runs). The EGM link of the controller
issue plugs in here: any object with ``open``/``send``/``close`` as below does.
"""

from __future__ import annotations

import time
from typing import Protocol

import numpy as np


class SetpointSink(Protocol):
    """Receiver of commanded joint setpoints: ``t_s`` [s] on the loop's clock, ``q`` [rad], ``qd`` [rad/s]."""

    def open(self) -> None: ...

    def send(self, t_s: float, q: np.ndarray, qd: np.ndarray) -> None: ...

    def close(self) -> None: ...


class DryRun:
    """Keeps the setpoints in memory (``t``, ``q``); sends nothing anywhere."""

    def __init__(self) -> None:
        self.t: list[float] = []
        self.q: list[np.ndarray] = []

    def open(self) -> None:
        pass

    def send(self, t_s: float, q: np.ndarray, qd: np.ndarray) -> None:
        self.t.append(float(t_s))
        self.q.append(np.array(q, float))

    def close(self) -> None:
        pass


class RealTimeSink:
    """Forwards to ``inner`` no faster than the wall clock: sample ``t_s`` leaves at ``start + t_s``."""

    def __init__(self, inner: SetpointSink) -> None:
        self.inner = inner
        self.start = float("nan")

    def open(self) -> None:
        self.inner.open()
        self.start = time.monotonic()

    def send(self, t_s: float, q: np.ndarray, qd: np.ndarray) -> None:
        delay = self.start + t_s - time.monotonic()
        if delay > 0.0:
            time.sleep(delay)
        self.inner.send(t_s, q, qd)

    def close(self) -> None:
        self.inner.close()


class EgmSink:
    """The controller link of ``mooring.controller``: the attempt's setpoints streamed over EGM.

    The loop runs on the simulator's (or the recording's) clock, ahead of real time, so this sink collects
    the commanded samples and, when the attempt is over (``close``), streams them with
    ``mooring.controller.streamer.EgmStreamer``: one sample per controller cycle, with its supervision
    (state, start position, tracking, timing). ``report`` is its ``StreamReport``. Online streaming, where
    each controller cycle pulls the loop's next sample, needs the streamer to take samples from a callback;
    it does not yet.
    """

    def __init__(self, cfg: object, q_start: np.ndarray, dt_s: float, on_bound: object = None) -> None:
        self.cfg = cfg
        self.dt_s = dt_s
        self.q: list[np.ndarray] = [np.array(q_start, float)]
        self.qd: list[np.ndarray] = [np.zeros(len(q_start))]
        self.on_bound = on_bound  # called with the streamer's (host, port) once it listens (tests start a controller)
        self.report: object = None

    def open(self) -> None:
        pass

    def send(self, t_s: float, q: np.ndarray, qd: np.ndarray) -> None:
        self.q.append(np.array(q, float))
        self.qd.append(np.array(qd, float))

    def close(self) -> None:
        from mooring.controller.setpoints import Setpoints
        from mooring.controller.streamer import EgmStreamer

        setpoints = Setpoints.from_trajectory(np.array(self.q), np.array(self.qd), self.dt_s)
        with EgmStreamer(setpoints, self.cfg) as streamer:  # type: ignore[arg-type]
            if callable(self.on_bound):
                self.on_bound(streamer.address)
            self.report = streamer.run()
