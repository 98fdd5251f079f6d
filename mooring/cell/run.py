"""The cell's event loop on one clock: frames arrive, measurements become available, every 4 ms a setpoint.

Per cycle at ``t``: frames whose columns have all arrived are processed (window mode: the azimuth window
about the predicted bollard; otherwise the whole sweep), their measurements fused once they are
available (``perception_latency_s`` after the last column used), the tracker predicts the bollard at
``t + dt`` (when the next setpoint takes effect) and ``OnlinePlacement.step`` makes that setpoint. The
latency of a frame is from the last column used to the first setpoint computed after its measurement
was fused (the setpoint's time stamp).

Sources: ``SimSource`` (the lidar on the arm at its commanded joints, the ship moving) and
``RecordedSource`` (frames with time stamps and their recorded joints: PCD folders, ROS 2 bags).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from mooring.cell.config import LoopConfig, TrackerConfig
from mooring.cell.measure import FrameResult, process_frame
from mooring.cell.motion import OnlinePlacement, Outcome, Sample
from mooring.cell.sensor import SimLidar, column_time_s, window_columns
from mooring.cell.ship import Ship
from mooring.cell.sinks import DryRun, SetpointSink
from mooring.cell.tracker import BollardTracker, Prediction
from mooring.pipeline import MooringPipeline, axis_top_bollard
from perception.scan import Scan
from perception.sim import SimConfig
from robots.kinematics import Kinematics

JointsAt = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class Frame:
    """A sweep to process: ``scan`` started at ``t_start_s`` [s]; ``q_at`` the arm's joints at any time in
    it; ``pixel_shift`` the stagger to assume (None: the site configuration's)."""

    scan: Scan
    t_start_s: float
    q_at: JointsAt
    pixel_shift: tuple[int, ...] | None = None


@dataclass(frozen=True)
class PlannedFrame:
    """A sweep that will be ready at ``t_ready_s`` [s] (its last used column), made by ``make(q_at)``."""

    t_start_s: float
    t_ready_s: float
    make: Callable[[JointsAt], Frame]


class FrameSource(Protocol):
    def plan(self, k: int, azimuth_rad: float | None, window: bool) -> PlannedFrame | None:
        """Frame ``k`` (None when there are no more); ``azimuth_rad``: where the tracker expects the
        bollard in the lidar's azimuth at the frame's start (None before the first measurement)."""
        ...


class SimSource:
    """The simulated lidar (``mooring.cell.sensor``) at ``rate_hz``, casting the processing window."""

    def __init__(self, lidar: SimLidar, loop: LoopConfig, n_frames: int) -> None:
        self.lidar = lidar
        self.loop = loop
        self.n_frames = n_frames
        self.config: SimConfig = lidar.config

    def plan(self, k: int, azimuth_rad: float | None, window: bool) -> PlannedFrame | None:
        if k >= self.n_frames:
            return None
        t_start = k / self.config.frame_rate_hz
        az = -0.5 * np.pi if azimuth_rad is None else azimuth_rad  # before a track: straight below (-y)
        cols = window_columns(az, self.loop.window_half_deg, self.config)
        last = float(column_time_s(cols, self.config).max()) if window else 1.0 / self.config.frame_rate_hz
        lidar = self.lidar

        def make(q_at: JointsAt) -> Frame:
            return Frame(lidar.frame(t_start, cols, q_at).scan, t_start, q_at)

        return PlannedFrame(t_start, t_start + last, make)


@dataclass
class FrameLog:
    """One frame in the log."""

    t_start_s: float
    t_s: float | None  # the measurement's time (the head columns' mean) [s]
    found: bool
    reason: str | None
    accepted: bool | None
    p_top_base: list[float] | None  # the measurement [m]
    up_base: list[float] | None
    estimate_p_top_base: list[float] | None  # the filter's estimate after fusing it [m]
    sigma_m: float | None
    t_last_column_s: float | None
    t_available_s: float | None
    latency_s: float | None  # from the last column used to the first setpoint reflecting it [s]
    detect_ms: float
    age_s: float | None = None  # the bollard's columns' age at that setpoint (t_s to setpoint) [s]

    def as_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass
class RunResult:
    """Everything a run produced: the samples, the outcome, the frames, the truth (simulator)."""

    samples: list[Sample]
    outcome: Outcome
    frames: list[FrameLog]
    q_start: np.ndarray
    dt_s: float
    truth: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None
    cycle_ms: list[float] = field(default_factory=list)


def _history_lookup(t_hist: list[float], q_hist: list[np.ndarray]) -> JointsAt:
    T = np.array(t_hist)
    Q = np.array(q_hist)

    def q_at(times: np.ndarray) -> np.ndarray:
        times = np.atleast_1d(times)
        return np.stack([np.interp(times, T, Q[:, j]) for j in range(Q.shape[1])], axis=1)

    return q_at


def run_loop(
    app: MooringPipeline,
    source: FrameSource,
    loop: LoopConfig,
    tracker_config: TrackerConfig,
    method: str,
    q_start: np.ndarray,
    sink: SetpointSink | None = None,
    recorded_joints: bool = False,
) -> RunResult:
    """Run one placement attempt until the arm is back at rest (placed or aborted) or the timeout."""
    import time

    sink = sink or DryRun()
    robot = app.robot
    kin = Kinematics(robot)
    tracker = BollardTracker(tracker_config)
    placement = OnlinePlacement(robot, app.cell, app.geometry, app.config.planning, loop, q_start)
    t_hist, q_hist = [0.0], [np.array(q_start, float)]
    frames: list[FrameLog] = []
    pending: list[tuple[float, FrameResult, FrameLog]] = []
    awaiting_setpoint: list[FrameLog] = []
    samples: list[Sample] = []
    cycle_ms: list[float] = []
    k = 0
    planned = source.plan(0, None, loop.window_processing)
    sink.open()
    try:
        while placement.phase != "done":
            t = placement.t_s
            while planned is not None and t >= planned.t_ready_s:
                q_at = _history_lookup(t_hist, q_hist)
                frame = planned.make(q_at)
                # the ROI: where the tracker expects the head, or before a track at the cell's nominal place
                p_now = tracker.predict(t).p_top_base if tracker.initialized else app.cell.p_base_head_top
                T = kin.fk(frame.q_at(np.array([t]))[0], robot.lidar_frame)
                depth = -float((T[:3, :3].T @ (p_now - T[:3, 3]))[1])
                res = process_frame(app, frame.scan, frame.t_start_s, frame.q_at, method, depth, frame.pixel_shift)
                det = res.detection
                if not tracker.initialized and not det.found and det.p_lidar is not None:
                    q_frame = frame.q_at(np.array([frame.t_start_s]))[0]
                    placement.look(q_frame, look_shift_base(kin.fk(q_frame, robot.lidar_frame), det.p_lidar))
                log = FrameLog(
                    frame.t_start_s,
                    None if res.measurement is None else res.measurement.t_s,
                    det.found,
                    det.reason,
                    None,
                    None if res.measurement is None else res.measurement.p_top_base.tolist(),
                    None if res.measurement is None else res.measurement.up_base.tolist(),
                    None,
                    None if res.measurement is None else res.measurement.sigma_m,
                    None,
                    None,
                    None,
                    res.detect_ms,
                )
                frames.append(log)
                if res.measurement is not None:
                    last = planned.t_ready_s  # the window's last column, or the sweep's end
                    log.t_last_column_s = last
                    log.t_available_s = last + loop.perception_latency_s
                    pending.append((log.t_available_s, res, log))
                k += 1
                planned = source.plan(k, _azimuth(tracker, kin, robot, q_hist[-1], k, source), loop.window_processing)
            while pending and t >= pending[0][0]:
                _, res, log = pending.pop(0)
                assert res.measurement is not None
                upd = tracker.update(res.measurement)
                log.accepted = upd.accepted
                log.estimate_p_top_base = tracker.predict(res.measurement.t_s).p_top_base.tolist()
                awaiting_setpoint.append(log)
            c0 = time.perf_counter()
            pred: Prediction | None = tracker.predict(t + loop.dt_s) if tracker.initialized else None
            sample = placement.step(pred)
            cycle_ms.append(1e3 * (time.perf_counter() - c0))
            samples.append(sample)
            sink.send(sample.t_s, sample.q, sample.qd)
            for log in awaiting_setpoint:
                log.latency_s = sample.t_s - (log.t_last_column_s or sample.t_s)
                log.age_s = sample.t_s - (log.t_s or sample.t_s)
            awaiting_setpoint.clear()
            if not recorded_joints:
                t_hist.append(sample.t_s)
                q_hist.append(sample.q)
            if placement.t_s > loop.timeout_s + 15.0:  # the return itself never finished: stop logging
                break
    finally:
        sink.close()
    return RunResult(samples, placement.result, frames, np.array(q_start, float), loop.dt_s, cycle_ms=cycle_ms)


def look_shift_base(T_base_lidar: np.ndarray, p_lidar: np.ndarray) -> np.ndarray:
    """The horizontal shift [m] (base frame, z = 0) that brings the lidar's down axis (-y) over the point
    ``p_lidar`` [m]: its offset across that axis, rotated into the base frame."""
    across_lidar = np.array([float(p_lidar[0]), 0.0, float(p_lidar[2])])
    shift = T_base_lidar[:3, :3] @ across_lidar
    shift[2] = 0.0
    return shift


def _azimuth(
    tracker: BollardTracker, kin: Kinematics, robot: object, q: np.ndarray, k: int, source: FrameSource
) -> float | None:
    """The predicted bollard's azimuth in the lidar frame at the current joints (for the window)."""
    if not tracker.initialized:
        return None
    pred = tracker.predict(tracker.position.t_s)
    T = kin.fk(q, kin.robot.lidar_frame)
    p = T[:3, :3].T @ (pred.p_top_base - T[:3, 3])
    return float(np.arctan2(p[1], p[0]))


def truth_for(
    app: MooringPipeline, ship: Ship, lidar: SimLidar
) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """The true head top on the axis and the axis in the moving base frame, at any times."""
    T = lidar.T_quay_bollard
    p_quay_top = T[:3, :3] @ axis_top_bollard(app.perception.model) + T[:3, 3]
    up_quay = T[:3, :3] @ np.array([0.0, 1.0, 0.0])  # the bollard frame's +y is its axis

    def truth(t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return ship.bollard_in_base(t_s, p_quay_top, up_quay)

    return truth
