"""Perception warmed up before a live sensor's stream is accepted: the first frame's costs paid up front.

A fresh worker's first detection costs far more than its later ones: the numba kernels are compiled (or
loaded from their cache), the CAD template's structures and the kinematics' data are built, numpy's and
open3d's first calls allocate. Live, that first frame's second (1.4 s on a fresh checkout, 0.8 s with the
kernels cached) is a second with no measurement: the loop's wait for a bollard times out, the arm starts
searching, and the latency's tail is that second. So before the sensor is listened to, the worker
processes :data:`WARM_UP_FRAMES` simulated frames of the cell's nominal scene seen from the start pose
with **that sensor's** beams (``SimConfig.from_metadata``: its beam angles, its size), cut to the live
azimuth window and destaggered as the live sweeps are, through the very :class:`FrameWork` the live
frames go through; their results are discarded and their times logged (:class:`WarmUp`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from mooring.cell.config import LoopConfig
from mooring.cell.frames import Frame, FrameJob, FrameWork, JointHistory, PlannedFrame, WorkerPerception
from mooring.pipeline import MooringPipeline
from perception.scan import Scan

WARM_UP_FRAMES = 2  # the first pays the costs, the second shows they are paid


@dataclass(frozen=True)
class WarmUp:
    """What the warm-up did: each frame's processing time [ms] and whether the bollard was found in it."""

    ms: tuple[float, ...]
    found: tuple[bool, ...]

    def describe(self) -> str:
        """One line for the log: ``2 simulated frames of the sensor's geometry: 812 ms, 21 ms (found 2 of 2)``."""
        times = ", ".join(f"{m:.0f} ms" for m in self.ms)
        return f"{len(self.ms)} simulated frames of the sensor's geometry: {times} (found {sum(self.found)} of {len(self.found)})"


class _Still:
    """A ship at rest at the quay (the warm-up's scene does not move)."""

    def dofs(self, t_s: np.ndarray) -> np.ndarray:
        return np.zeros((np.atleast_1d(t_s).size, 6))


def warm_up_job(app: MooringPipeline, meta_path: str, loop: LoopConfig, q_start: np.ndarray) -> FrameJob:
    """A frame job as a live sweep's: the cell's quay and bollard simulated with the sensor of
    ``meta_path`` from ``q_start`` [rad] (the sim's range noise), destaggered, cut to the
    ``window_half_deg`` window straight below the lidar (where the first live window is)."""
    from mooring.cell.sensor import SimLidar, window_columns
    from mooring.cell.ship import Ship
    from perception.ouster.meta import load_meta
    from perception.sim import SimConfig

    meta = load_meta(meta_path)
    config = SimConfig.from_metadata(meta_path, pixel_shift=(0,) * meta.beams)  # destaggered, as live
    ship = Ship(_Still(), tuple(float(v) for v in app.cell.quay.edge_direction))  # type: ignore[arg-type]
    lidar = SimLidar(app.robot, app.cell, app.perception.model, ship, config, seed=0)
    cols = window_columns(-0.5 * np.pi, loop.window_half_deg, config)
    history = JointHistory(np.array([0.0, 1.0]), np.vstack([q_start, q_start]))
    full = lidar.frame(0.0, cols, history).scan
    points = full.points.reshape(full.width, full.height)[cols].reshape(-1)
    scan = Scan(points=points, width=cols.size, height=full.height, order="column-major", source="<warm-up>")
    frame = Frame(scan, 0.0, history, (0,))
    planned = PlannedFrame(0.0, 0.1, lambda q_at: frame)
    return FrameJob(planned, history, 0.1, np.asarray(app.cell.p_base_head_top, float))


def warm_up(work: FrameWork, job: FrameJob, frames: int = WARM_UP_FRAMES) -> WarmUp:
    """Process ``job`` ``frames`` times with ``work`` (results discarded); their times [ms] and finds."""
    ms, found = [], []
    for _ in range(frames):
        t0 = time.perf_counter()
        done = work(job)
        ms.append(1e3 * (time.perf_counter() - t0))
        found.append(bool(done.result.detection.found))
    return WarmUp(tuple(ms), tuple(found))


class WarmThreadPerception(WorkerPerception):
    """:class:`~mooring.cell.frames.WorkerPerception` (perception on one worker thread) whose
    :class:`FrameWork` is warmed up in the constructor (``warm_up``), before any sweep is listened to."""

    def __init__(
        self, app: MooringPipeline, method: str, meta_path: str, loop: LoopConfig, q_start: np.ndarray
    ) -> None:
        work = FrameWork(app, method)
        self.warm_up: WarmUp | None = warm_up(work, warm_up_job(app, meta_path, loop, q_start))
        super().__init__(work)
