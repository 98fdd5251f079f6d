"""The cell's event loop on one clock: frames arrive, measurements become available, every 4 ms a setpoint.

Per cycle at ``t``: frames whose columns have all arrived are processed (window mode: the azimuth window
about the predicted bollard; otherwise the whole sweep), their measurements fused once they are
available (``perception_latency_s`` after the last column used), the tracker predicts the bollard at
``t + dt`` (when the next setpoint takes effect) and ``OnlinePlacement.step`` makes that setpoint. The
latency of a frame is from the last column used to the first setpoint computed after its measurement
was fused (the setpoint's time stamp).

``CellLoop.step()`` is one cycle. ``run_loop`` steps it on the simulated clock as fast as it computes,
processing each frame at once in its own thread (deterministic: the study's path); ``mooring.cell.live``
steps it once per answered controller cycle over EGM, with the frames processed on a worker (a process,
``mooring.cell.worker``, or a thread, ``mooring.cell.frames``) and fused at the first cycle where they are
both done and available. A worker's failure aborts the attempt (lift, return; the reason names it).

Sources: ``SimSource`` (the lidar on the arm at its commanded joints, the ship moving) and
``RecordedSource`` (frames with time stamps and their recorded joints: PCD folders, ROS 2 bags).
"""

from __future__ import annotations

import bisect
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from mooring.cell.config import LoopConfig, TrackerConfig
from mooring.cell.frames import (
    DroppedFrame,
    Frame,
    FrameJob,
    FrameWork,
    InlinePerception,
    JointHistory,
    JointsAt,
    PerceivedFrame,
    Perception,
    PerceptionFailed,
    PlanKey,
    PlannedFrame,
    Processed,
    SensorNote,
    WorkerPerception,
    look_shift_base,
)
from mooring.cell.motion import OnlinePlacement, Outcome, Sample
from mooring.cell.sensor import SimLidar, column_time_s, window_columns
from mooring.cell.sensor_window import aimed_half_deg
from mooring.cell.ship import Ship
from mooring.cell.sinks import DryRun, SetpointSink
from mooring.cell.tracker import BollardTracker, Prediction
from mooring.pipeline import MooringPipeline, axis_top_bollard
from perception.sim import SimConfig
from robots.following import ArmFollower, LagReader
from robots.kinematics import Kinematics

__all__ = [
    "CellLoop", "Frame", "FrameLog", "JointsAt", "PlannedFrame", "RunResult", "SimSource", "look_shift_base", "run_loop",
]  # fmt: skip


# the stages of a live frame's latency, each from the previous stamp: the receiver building the window's
# scan (decode), the sweep reaching the worker's detection (to_worker: straight from the receiver when the
# worker detects it ahead, else through the loop: the loop taking the receiver's message, the job pickled,
# piped, unpickled), the detection, the rest of the frame's work (the measurement into the base frame, and
# for a sweep detected ahead the wait for the loop's job), the answer back to the loop and collected
# (reply), fused at the next cycle and its setpoint made (fuse_setpoint)
STAGES = ("decode", "to_worker", "detect", "frame_work", "reply", "fuse_setpoint")

LAG_EVERY = 25  # cycles between two readings of the arm's lag (100 ms at 4 ms)
LAG_WINDOW_S = 0.6  # the history each reading looks at [s]
LAG_MAX_S = 0.2  # the largest lag it can read [s]


class FrameSource(Protocol):
    def plan(
        self, k: int, azimuth_rad: float | None, window: bool, half_deg: float | None = None
    ) -> PlannedFrame | None:
        """Frame ``k`` (None when there are no more); ``azimuth_rad``: where the tracker expects the
        bollard in the lidar's azimuth at the frame's start (None before the first measurement);
        ``half_deg``: the window's half-width [deg] (None: the loop's ``window_half_deg``)."""
        ...


class SimSource:
    """The simulated lidar (``mooring.cell.sensor``) at ``rate_hz``, casting the processing window."""

    def __init__(self, lidar: SimLidar, loop: LoopConfig, n_frames: int) -> None:
        self.lidar = lidar
        self.loop = loop
        self.n_frames = n_frames
        self.config: SimConfig = lidar.config

    def plan(
        self, k: int, azimuth_rad: float | None, window: bool, half_deg: float | None = None
    ) -> PlannedFrame | None:
        if k >= self.n_frames:
            return None
        t_start = k / self.config.frame_rate_hz
        az = -0.5 * np.pi if azimuth_rad is None else azimuth_rad  # before a track: straight below (-y)
        half = self.loop.window_half_deg if half_deg is None else half_deg
        cols = window_columns(az, half, self.config)
        last = float(column_time_s(cols, self.config).max()) if window else 1.0 / self.config.frame_rate_hz
        lidar = self.lidar

        shift = self.config.pixel_shift  # the simulated sensor's stagger (the site's, unless --meta says)

        def make(q_at: JointsAt) -> Frame:
            return Frame(lidar.frame(t_start, cols, q_at).scan, t_start, q_at, shift)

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
    # a real sensor's frames (mooring.cell.ouster): its frame id, completeness, valid columns, the first and
    # last column time stamps on the sensor's clock [ns], the clock offset sensor -> host and its spread [ns]
    sensor_frame_id: int | None = None
    complete: bool | None = None
    valid_columns: int | None = None
    sensor_t_first_ns: int | None = None
    sensor_t_last_ns: int | None = None
    clock_offset_ns: int | None = None
    clock_spread_ns: float | None = None
    window_columns: int | None = None  # live: the columns of the window perception was given
    detect_cpu_ms: float | None = None  # the detector thread's CPU time [ms] (detect_ms: its wall time)
    # a live sensor's frames: where the time from the arrival of the packet that made the sweep ready to the
    # first setpoint reflecting it went [ms] (:data:`STAGES`, on the host's monotonic clock)
    stages_ms: dict[str, float] | None = None
    detected_ahead: bool | None = None  # live: the worker detected it as it came, ahead of the loop's job

    def note(self, note: SensorNote | None) -> None:
        """Record a real sensor's word on the frame."""
        if note is None:
            return
        self.sensor_frame_id, self.complete, self.valid_columns = note.frame_id, note.complete, note.valid_columns
        self.sensor_t_first_ns, self.sensor_t_last_ns = note.t_first_ns, note.t_last_ns
        self.clock_offset_ns, self.clock_spread_ns = note.clock_offset_ns, note.clock_spread_ns
        self.window_columns = note.window_columns or None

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
    q_actual: list[np.ndarray] = field(default_factory=list)  # where the arm was at each sample [rad]
    lag_s: list[tuple[float, float]] = field(default_factory=list)  # (t [s], the loop's lag estimate [s])
    warm_up_ms: list[float] = field(default_factory=list)  # a live sensor's perception warm-up frames [ms]


def _dropped_log(dropped: DroppedFrame) -> FrameLog:
    """The log entry of a sweep perception never processed (live: the worker was busy)."""
    reason = "not processed: perception was still busy with an earlier frame when a newer one was ready"
    planned = dropped.job.planned
    log = FrameLog(planned.t_start_s, None, False, reason, None, None, None, None, None, None, None, None, float("nan"))
    log.t_last_column_s = planned.t_ready_s
    log.note(planned.note)
    return log


def _stages_ms(stamps: dict[str, float], setpoint_s: float, detect_ms: float) -> dict[str, float]:
    """A live frame's :data:`STAGES` [ms] from its stamps [s, monotonic] and the setpoint's time."""
    st = stamps
    return {
        "decode": 1e3 * (st["decoded"] - st["ready"]),
        "to_worker": 1e3 * (st["started"] - st["decoded"]),
        "detect": detect_ms,
        "frame_work": 1e3 * (st["done"] - st["started"]) - detect_ms,
        "reply": 1e3 * (st["collected"] - st["done"]),
        "fuse_setpoint": 1e3 * (setpoint_s - st["collected"]),
    }


def _history_lookup(t_hist: list[float], q_hist: list[np.ndarray], t_from_s: float = -np.inf) -> JointsAt:
    """The commanded joints [rad] at any time from ``t_from_s`` [s] on, interpolated in a snapshot of the
    history's tail from the last sample at or before ``t_from_s`` (a frame needs its own span only: the
    copy stays a few dozen samples, not the whole attempt, on the 4 ms path)."""
    i = max(0, bisect.bisect_right(t_hist, t_from_s) - 1)
    return JointHistory(np.array(t_hist[i:]), np.array(q_hist[i:]))


class CellLoop:
    """One placement attempt as a loop stepped once per 4 ms cycle: ``step()`` makes the next sample.

    Its clock: offline (:func:`run_loop`, stepped as fast as it computes) the number of steps times
    ``dt_s``; live (``mooring.cell.live``, stepped once per answered controller cycle) the controller's
    time stamp of its feedback, so that a cycle lost or not answered moves the loop on with the world.

    Where the arm is: the controller's feedback when :meth:`step` is given it (live), else the simulated
    arm following the commanded samples (:class:`robots.following.ArmFollower`, the site's
    ``[controller.following]``). The lidar is where the arm is, so frames map into the base frame through
    the fed-back joints; the loop reads its lag (commanded -> fed back, :func:`robots.following.estimate_lag_s`)
    every ``LAG_EVERY`` cycles over the last ``LAG_WINDOW_S`` and predicts the bollard that much further
    ahead, to where the arm will be when the setpoint takes effect. With
    ``live`` the frames are processed on a worker (``perception``, e.g. a worker process; default a worker
    thread, :class:`~mooring.cell.frames.WorkerPerception`) and fused at the first cycle where they are
    done and available; otherwise at once, deterministically. The loop owns ``perception`` (closes it).
    ``recorded_joints``: the frames carry their own joints (a recording), the commanded ones are not used
    for them. Use as a context manager (``close`` stops the worker).
    """

    def __init__(
        self,
        app: MooringPipeline,
        source: FrameSource,
        loop: LoopConfig,
        tracker_config: TrackerConfig,
        method: str,
        q_start: np.ndarray,
        recorded_joints: bool = False,
        live: bool = False,
        perception: Perception | None = None,
    ) -> None:
        self.app, self.source, self.loop, self.recorded_joints = app, source, loop, recorded_joints
        self.live = live  # on the wall clock: the live window is aimed narrower (_aim)
        self.robot = app.robot
        self.kin = Kinematics(app.robot)
        self.tracker = BollardTracker(tracker_config)
        self.q_start = np.array(q_start, float)
        self.placement = OnlinePlacement(app.robot, app.cell, app.geometry, app.config.planning, loop, self.q_start)
        if perception is None:
            work = FrameWork(app, method)
            perception = WorkerPerception(work) if live else InlinePerception(work)
        self.perception: Perception = perception
        self.perception_ok = True  # False once the worker failed: no more frames, the attempt aborted
        self.t_hist: list[float] = [0.0]
        self.q_hist: list[np.ndarray] = [self.q_start.copy()]  # commanded
        self.qa_hist: list[np.ndarray] = [self.q_start.copy()]  # where the arm was (fed back or simulated)
        self.q_actual: list[np.ndarray] = [self.q_start.copy()]  # the same for every sample, for the log
        self.arm = ArmFollower(app.config.controller.following, loop.dt_s, self.q_start)
        # the lag estimate [s]: none assumed until the arm has moved enough to read it (the start state is
        # the first sample of its window, as of the histories)
        self.lag = LagReader(loop.dt_s, LAG_EVERY, LAG_WINDOW_S, LAG_MAX_S)
        self.lag.add(0.0, self.q_start.copy(), self.q_start.copy())
        self.frames: list[FrameLog] = []
        self.pending: list[tuple[float, PerceivedFrame, FrameLog]] = []  # (t_available_s, frame, log)
        self.awaiting_setpoint: list[FrameLog] = []
        self.samples: list[Sample] = []
        self.cycle_ms: list[float] = []
        self.k_frame = 0
        self.plan_key = PlanKey(0, None, loop.window_processing)
        self.planned = source.plan(*self.plan_key)
        self._stamps: dict[int, dict[str, float]] = {}  # a live frame's log -> its stamps [s, monotonic]
        self._stopped = False  # the return itself never finished within the timeout: no more samples
        # a perception worker that detects live sweeps as they come is told where to look for the next one:
        # the head top predicted for its arrival, and the joints it maps through as known at each cycle
        self._advise_roi = getattr(self.perception, "advise_roi", None)
        self._advise_joints = getattr(self.perception, "advise_joints", None)
        self._next_sweep_s = 0.0  # when the next sweep is expected in [s]
        if self._advise_roi is not None:
            self._advise_roi(np.asarray(app.cell.p_base_head_top, float))
        if self._advise_joints is not None:
            self._advise_joints(self.q_start)

    def __enter__(self) -> CellLoop:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self.perception.close()

    @property
    def finished(self) -> bool:
        """The arm is back at rest (placed or aborted), or the attempt ran past its timeout's grace."""
        return self.placement.phase == "done" or self._stopped

    @property
    def t_s(self) -> float:
        """The loop's clock [s]: the time of the last sample (0 = the start state)."""
        return self.placement.t_s

    def step(self, q_feedback: np.ndarray | None = None, t_feedback_s: float | None = None) -> Sample | None:
        """The next 4 ms sample (frames started, collected and fused first), None once finished.
        ``q_feedback`` [rad]: where the controller reports the arm (live); None: the simulated arm.
        ``t_feedback_s`` [s]: the controller's time stamp of that feedback on the loop's clock (live):
        the loop's clock moves to it (never back); None: one ``dt_s`` per step."""
        if self.finished:
            return None
        if t_feedback_s is not None:
            self.placement.set_clock(t_feedback_s)
        t = self.placement.t_s
        self.service(t)
        self._fuse(t)
        c0 = time.perf_counter()
        t_effect = t + self.loop.dt_s + self.lag.lag_s  # when the arm will be where this setpoint puts it
        pred: Prediction | None = self.tracker.predict(t_effect) if self.tracker.initialized else None
        sample = self.placement.step(pred)
        self.cycle_ms.append(1e3 * (time.perf_counter() - c0))
        self.samples.append(sample)
        now = time.monotonic()
        for log in self.awaiting_setpoint:
            log.latency_s = sample.t_s - (log.t_last_column_s or sample.t_s)
            log.age_s = sample.t_s - (log.t_s or sample.t_s)
            stamps = self._stamps.pop(id(log), None)
            if stamps is not None:
                log.stages_ms = _stages_ms(stamps, now, log.detect_ms)
        self.awaiting_setpoint.clear()
        q_actual = self.arm.step(sample.q) if q_feedback is None else np.asarray(q_feedback, dtype=float)
        self.q_actual.append(q_actual)
        if not self.recorded_joints:
            self.t_hist.append(sample.t_s)
            self.q_hist.append(sample.q)
            self.qa_hist.append(q_actual)
            self.lag.add(sample.t_s, sample.q, q_actual)
            if self._advise_joints is not None:
                self._advise_joints(q_actual)
        if self.placement.t_s > self.loop.timeout_s + 15.0:
            self._stopped = True
        return sample

    def service(self, t_s: float) -> None:
        """Hand perception the sweeps ready by ``t_s`` [s] and collect the processed ones (their
        measurements are fused at the next cycle). :meth:`step` does it first; the live sensor loop
        also does it between two cycles, so a sweep does not wait for the next cycle to be handed over."""
        if self.finished or not self.perception_ok:
            return
        try:
            if self.planned is not None and self.planned.t_ready_s == np.inf:  # a live sensor's sweep not in
                self.planned = self.source.plan(*self.plan_key)
            self._start_frames(t_s)
            for perceived in self.perception.completed():
                self._log_frame(perceived)
        except PerceptionFailed as exc:
            self._perception_failed(exc)

    def _start_frames(self, t: float) -> None:
        """Hand every sweep whose last used column has arrived by ``t`` [s] to perception."""
        while self.planned is not None and t >= self.planned.t_ready_s:
            tracker = self.tracker
            # the ROI: where the tracker expects the head, or before a track at the cell's nominal place
            p_roi = tracker.predict(t).p_top_base if tracker.initialized else self.app.cell.p_base_head_top
            q_at = _history_lookup(self.t_hist, self.qa_hist, self.planned.t_start_s)
            self.perception.submit(FrameJob(self.planned, q_at, t, p_roi, self.plan_key))
            self.k_frame += 1
            azimuth, half = _aim(tracker, self.kin, self.qa_hist[-1], t, self.loop, self.live, self.app)
            self.plan_key = PlanKey(self.k_frame, azimuth, self.loop.window_processing, half)
            self.planned = self.source.plan(*self.plan_key)
            self._next_sweep_s = t + 1.0 / self.loop.frame_rate_hz
            self._advise()

    def _advise(self) -> None:
        """Tell a worker that detects sweeps as they come the head top predicted for the next one's
        arrival (as the job's ROI: where the tracker expects the head; before a track the cell's nominal)."""
        if self._advise_roi is not None and self.tracker.initialized:
            self._advise_roi(self.tracker.predict(max(self._next_sweep_s, self.tracker.position.t_s)).p_top_base)

    def _perception_failed(self, exc: PerceptionFailed) -> None:
        """The worker failed: no more frames; the attempt aborts with its reason (the arm lifts and
        returns on the tracker's prediction, as for any abort; an eye already released stays placed)."""
        self.perception_ok = False
        self.planned = None
        self.placement.abort(str(exc))

    def _log_frame(self, perceived: Processed) -> None:
        """Log a processed frame; queue its measurement for ``perception_latency_s`` after its last
        column; before a track, a rejected candidate makes the arm look again over it."""
        if isinstance(perceived, DroppedFrame):
            self.frames.append(_dropped_log(perceived))
            return
        res = perceived.result
        det, m = res.detection, res.measurement
        if not self.tracker.initialized and perceived.look_shift_base is not None:
            self.placement.look(perceived.q_frame, perceived.look_shift_base)
        log = FrameLog(
            perceived.job.planned.t_start_s,
            None if m is None else m.t_s,
            det.found,
            det.reason,
            None,
            None if m is None else m.p_top_base.tolist(),
            None if m is None else m.up_base.tolist(),
            None,
            None if m is None else m.sigma_m,
            None,
            None,
            None,
            res.detect_ms,
        )
        log.detect_cpu_ms = res.detect_cpu_ms
        if "ahead" in perceived.stamps:
            log.detected_ahead = bool(perceived.stamps["ahead"])
        note = perceived.job.planned.note
        log.note(note)
        self.frames.append(log)
        if m is not None and note is not None and note.host_ready_ns and perceived.stamps:
            ready, decoded = note.host_ready_ns * 1e-9, note.host_decoded_ns * 1e-9
            self._stamps[id(log)] = {
                "ready": ready,
                "decoded": decoded,
                **perceived.stamps,
                "collected": time.monotonic(),
            }
        if m is not None:
            last = perceived.job.planned.t_ready_s  # the window's last column, or the sweep's end
            log.t_last_column_s = last
            log.t_available_s = last + self.loop.perception_latency_s
            self.pending.append((log.t_available_s, perceived, log))

    def _fuse(self, t: float) -> None:
        """Fuse the measurements available by ``t`` [s] into the tracker, in order."""
        while self.pending and t >= self.pending[0][0]:
            _, perceived, log = self.pending.pop(0)
            m = perceived.result.measurement
            assert m is not None
            upd = self.tracker.update(m)
            log.accepted = upd.accepted
            log.estimate_p_top_base = self.tracker.predict(m.t_s).p_top_base.tolist()
            self.awaiting_setpoint.append(log)
            if upd.accepted:
                self._advise()

    def result(self) -> RunResult:
        """Everything so far: the samples, the outcome, the frames (a finished or stopped attempt)."""
        return RunResult(
            self.samples,
            self.placement.result,
            self.frames,
            self.q_start,
            self.loop.dt_s,
            cycle_ms=self.cycle_ms,
            q_actual=self.q_actual,
            lag_s=self.lag.log,
        )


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
    """Run one placement attempt on the simulated clock until the arm is back at rest (placed or
    aborted) or the timeout, each sample to ``sink`` (default: a dry run)."""
    sink = sink or DryRun()
    sink.open()
    try:
        with CellLoop(app, source, loop, tracker_config, method, q_start, recorded_joints) as cell:
            while (sample := cell.step()) is not None:
                sink.send(sample.t_s, sample.q, sample.qd)
    finally:
        sink.close()
    return cell.result()


def _aim(
    tracker: BollardTracker,
    kin: Kinematics,
    q: np.ndarray,
    t_s: float,
    loop: LoopConfig,
    live: bool,
    app: MooringPipeline,
) -> tuple[float | None, float | None]:
    """The next window: the tracked bollard's azimuth in the lidar frame at the current joints ``q`` [rad]
    (None before a track) and, live, its half-width [deg] as the head predicted one sweep after ``t_s``
    [s] needs (:func:`~mooring.cell.sensor_window.aimed_half_deg`; None: the loop's ``window_half_deg``)."""
    if not tracker.initialized:
        return None, None
    T = kin.fk(q, kin.robot.lidar_frame)
    R, o = T[:3, :3], T[:3, 3]
    p = R.T @ (tracker.predict(tracker.position.t_s).p_top_base - o)
    azimuth = float(np.arctan2(p[1], p[0]))
    if not (live and loop.window_processing):
        return azimuth, None
    nxt = tracker.predict(max(t_s, tracker.position.t_s) + 1.0 / loop.frame_rate_hz)
    sigma_m = float(np.sqrt(max(0.0, float(np.linalg.eigvalsh(nxt.P_pos)[-1]))))
    p_next = R.T @ (nxt.p_top_base - o)
    return azimuth, aimed_half_deg(loop, p_next, azimuth, sigma_m, app.geometry.head_radius_m)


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
