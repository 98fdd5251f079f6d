"""Where setpoints go: a ``SetpointSink`` gets every commanded 4 ms sample.

``DryRun`` keeps them (the default: nothing moves). ``RealTimeSink`` wraps another sink and paces it to
the wall clock. These are for the offline loop (``run_loop``), which pushes its samples as fast as it
computes them. The EGM controller link is not a sink: there the controller's cycle pulls each sample and
the loop computes it then (``mooring.cell.live``: the loop as the streamer's sample feed).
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
