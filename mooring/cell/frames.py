"""A sweep from "all its columns are in" to a processed frame: in the loop's thread, or on a worker.

A :class:`FrameJob` is made by the loop at the first cycle where the sweep's last used column has
arrived: the planned sweep, the arm's joints over it as known then (a snapshot: the commanded history,
or the recording's joints) and where the region of interest expects the head. :class:`FrameWork` turns
it into a :class:`PerceivedFrame` (the sweep itself, perception, the measurement in the base frame, and
the horizontal shift that would put the lidar over a rejected candidate). It owns its ``Kinematics``
(one ``pin.Data`` per thread).

Three ways to run it: :class:`InlinePerception` at once, in the loop's thread (the offline and dry runs:
deterministic, the loop's clock is simulated), :class:`WorkerPerception` on one worker thread, and
``mooring.cell.worker.ProcessPerception`` in one worker process (the live EGM loop: a frame takes 5-30 ms,
a cycle 4 ms, so the cycles go on while it is processed and the loop collects it, without waiting, at the
first cycle where it is done; in a process the worker's C calls never hold the loop's interpreter lock).
A worker's failure reaches the loop as :class:`PerceptionFailed` (the loop then aborts the attempt).
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from typing import Any, NamedTuple, Protocol

import numpy as np

from mooring.cell.errors import CellError
from mooring.cell.measure import Detected, FrameResult, detect_timed, process_frame, with_pixel_shift
from mooring.cell.sensor_note import SensorNote
from mooring.pipeline import MooringPipeline
from perception.config import PerceptionConfig
from perception.scan import Scan
from perception.types import Detection
from robots.kinematics import Kinematics

JointsAt = Callable[[np.ndarray], np.ndarray]


class PerceptionFailed(CellError):
    """Perception's worker failed (raised, died or never became ready): ``what`` says how, with the worker's
    own error; ``t_start_s`` [s] is the frame it was processing (None: not a frame's fault)."""

    def __init__(self, what: str, t_start_s: float | None = None) -> None:
        self.what, self.t_start_s = what, t_start_s
        at = "" if t_start_s is None else f" on the frame from t = {t_start_s:.3f} s"
        super().__init__(f"the perception worker failed{at}: {what}")


@dataclass(frozen=True)
class JointHistory:
    """The arm's joints [rad] at any time by linear interpolation in samples ``t_s`` (n,) [s], ``q`` (n, nq)
    (clamped outside them): a :data:`JointsAt` that is plain arrays, so it can be sent to a worker process."""

    t_s: np.ndarray
    q: np.ndarray

    def __call__(self, times: np.ndarray) -> np.ndarray:
        times = np.atleast_1d(times)
        return np.stack([np.interp(times, self.t_s, self.q[:, j]) for j in range(self.q.shape[1])], axis=1)


class PlanKey(NamedTuple):
    """How a source planned a frame: ``source.plan(k, azimuth_rad, window, half_deg)`` (pure: the same key
    plans the same sweep, so a worker process holding its own copy of the source re-plans it from the key);
    ``half_deg`` the window's half-width [deg] (None: the loop's ``window_half_deg``)."""

    k: int
    azimuth_rad: float | None
    window: bool
    half_deg: float | None = None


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
    """A sweep that will be ready at ``t_ready_s`` [s] (its last used column), made by ``make(q_at)``;
    ``note``: a real sensor's word on it (None: simulated or recorded); ``shared``: a live sweep's scan in
    shared memory (:class:`mooring.cell.sweep_slots.SharedScan`), which a worker process reads there
    instead of being sent the scan (``make`` reads it too)."""

    t_start_s: float
    t_ready_s: float
    make: Callable[[JointsAt], Frame]
    note: SensorNote | None = None
    shared: Any = None


@dataclass(frozen=True)
class FrameJob:
    """``planned`` is ready at the cycle ``t_s`` [s]; ``q_at`` the joints [rad] known then; the ROI expects
    the head top at ``p_roi_base`` [m] (base frame, at ``t_s``); ``key`` how the source planned it."""

    planned: PlannedFrame
    q_at: JointsAt
    t_s: float
    p_roi_base: np.ndarray
    key: PlanKey | None = None


@dataclass(frozen=True)
class PerceivedFrame:
    """A processed job: the ``frame`` (None: processed in another process, the sweep stayed there),
    perception's ``result``, the joints at the frame's start ``q_frame`` [rad] and, for a rejected
    candidate, the horizontal base-frame shift [m] that puts the lidar over it. ``stamps``: a worker's
    times of the job on ``time.monotonic`` [s] (``submitted`` by the loop, ``started`` and ``done`` by the
    worker, ``received`` back in the loop's process; empty inline)."""

    job: FrameJob
    frame: Frame | None
    result: FrameResult
    q_frame: np.ndarray
    look_shift_base: np.ndarray | None
    stamps: dict[str, float] = field(default_factory=dict)


def look_shift_base(T_base_lidar: np.ndarray, p_lidar: np.ndarray) -> np.ndarray:
    """The horizontal shift [m] (base frame, z = 0) that brings the lidar's down axis (-y) over the point
    ``p_lidar`` [m]: its offset across that axis, rotated into the base frame."""
    across_lidar = np.array([float(p_lidar[0]), 0.0, float(p_lidar[2])])
    shift = T_base_lidar[:3, :3] @ across_lidar
    shift[2] = 0.0
    return shift


def incomplete_frame(job: FrameJob, method: str) -> PerceivedFrame | None:
    """The processed job of a real sensor's incomplete sweep (never detected on: found false, the reason
    says why), or None for a sweep to process."""
    note = job.planned.note
    if note is None or note.complete:
        return None
    det = Detection(found=False, method=method, reason=f"incomplete frame, not used: {note.problem}")
    res = FrameResult(det, None, float("nan"), float("nan"), 0.0)
    return PerceivedFrame(job, None, res, job.q_at(np.array([job.planned.t_start_s]))[0], None)


class FrameWork:
    """Processes a :class:`FrameJob` with ``method`` (thread-confined: one instance per thread)."""

    def __init__(self, app: MooringPipeline, method: str) -> None:
        self.app = app
        self.method = method
        self.kin = Kinematics(app.robot)
        self._shifted: dict[tuple[int, ...], PerceptionConfig] = {}  # the site's config per sensor stagger

    def _depth_m(self, q: np.ndarray, p_roi_base: np.ndarray) -> float:
        """The head's expected depth [m] below the lidar at the joints ``q`` [rad], the ROI at ``p_roi_base``."""
        T = self.kin.fk(q, self.app.robot.lidar_frame)
        return -float((T[:3, :3].T @ (np.asarray(p_roi_base, float) - T[:3, 3]))[1])

    def _config(self, pixel_shift: tuple[int, ...] | None) -> PerceptionConfig | None:
        """The site's perception config with the sensor's stagger (made once per stagger: a checked config
        costs ms per frame); None without one."""
        if pixel_shift is None:
            return None
        stagger = tuple(pixel_shift)
        config = self._shifted.get(stagger)
        if config is None:
            config = self._shifted[stagger] = with_pixel_shift(self.app.perception.config, stagger)
        return config

    def detect_ahead(
        self, scan: Scan, pixel_shift: tuple[int, ...] | None, q: np.ndarray, p_roi_base: np.ndarray
    ) -> Detected | None:
        """Detect in a sweep before its job comes (a live sweep as soon as it is in), the ROI from the
        joints ``q`` [rad] and the head top ``p_roi_base`` [m] known then; None if the head is expected
        level with or above the lidar (the job's own processing says why)."""
        depth = self._depth_m(q, p_roi_base)
        if not depth > 0.0:
            return None
        return detect_timed(self.app, scan, self.method, depth, None, self._config(pixel_shift))

    def __call__(self, job: FrameJob, detected: Detected | None = None) -> PerceivedFrame:
        """Process ``job`` (``detected``: its sweep's detection already made, :meth:`detect_ahead`: only
        mapped into the base frame here)."""
        app, lidar = self.app, self.app.robot.lidar_frame
        unused = incomplete_frame(job, self.method)
        if unused is not None:  # never used as if complete
            return unused
        frame = job.planned.make(job.q_at)
        depth = self._depth_m(frame.q_at(np.array([job.t_s]))[0], job.p_roi_base)
        config = self._config(frame.pixel_shift)
        res = process_frame(app, frame.scan, frame.t_start_s, frame.q_at, self.method, depth, None, config, detected)
        q_frame = frame.q_at(np.array([frame.t_start_s]))[0]
        det = res.detection
        shift = None
        if not det.found and det.p_lidar is not None:
            shift = look_shift_base(self.kin.fk(q_frame, lidar), det.p_lidar)
        return PerceivedFrame(job, frame, res, q_frame, shift)


@dataclass(frozen=True)
class DroppedFrame:
    """A job never processed: the worker was still busy when a newer sweep was ready (the newest wins)."""

    job: FrameJob


Processed = PerceivedFrame | DroppedFrame


class Perception(Protocol):
    """Where the loop hands its frame jobs: ``submit`` one, ``completed`` the finished (or dropped) ones in
    submission order, never waiting; ``close`` at the end."""

    def submit(self, job: FrameJob) -> None: ...

    def completed(self) -> list[Processed]: ...

    def close(self) -> None: ...


class InlinePerception:
    """Each job processed when submitted, in the caller's thread: the offline loop's deterministic way
    (nothing is ever dropped)."""

    def __init__(self, work: FrameWork) -> None:
        self.work = work
        self._done: list[Processed] = []

    def submit(self, job: FrameJob) -> None:
        self._done.append(self.work(job))

    def completed(self) -> list[Processed]:
        done, self._done = self._done, []
        return done

    def close(self) -> None:
        pass


@dataclass
class Entry:
    """A submitted job in a :class:`NewestFirst` queue: ``seq`` its number, ``started`` once handed to
    the worker, ``dropped`` if a newer job overtook it, ``handle`` the worker's (a future, a reply)."""

    job: FrameJob
    seq: int
    started: bool = False
    dropped: bool = False
    handle: Any = None


class NewestFirst:
    """The rule of a one-job-at-a-time worker: when the worker is free it takes the newest waiting job and
    drops the older waiting ones (a perception slower than the frame rate skips frames instead of falling
    ever further behind); ``completed`` returns, in submission order and without waiting, the jobs done or
    dropped. The worker is the subclass's: ``_start`` hands it a job, ``_finished`` says whether a started
    job is done, ``_result`` gives its frame (or raises :class:`PerceptionFailed`), ``_poll`` collects
    what the worker has sent (never waits)."""

    def __init__(self) -> None:
        self._entries: deque[Entry] = deque()
        self._running: Entry | None = None
        self._seq = 0

    def _start(self, entry: Entry) -> None:
        raise NotImplementedError

    def _finished(self, entry: Entry) -> bool:
        raise NotImplementedError

    def _result(self, entry: Entry) -> PerceivedFrame:
        raise NotImplementedError

    def _poll(self) -> None:
        pass

    def submit(self, job: FrameJob) -> None:
        self._entries.append(Entry(job, self._seq))
        self._seq += 1
        self._pump()

    def _pump(self) -> None:
        """If the worker is free: start the newest waiting job, drop the older waiting ones."""
        if self._running is not None and not self._finished(self._running):
            return
        waiting = [e for e in self._entries if not e.started and not e.dropped]
        if not waiting:
            self._running = None
            return
        for e in waiting[:-1]:
            e.dropped = True
        newest = waiting[-1]
        self._start(newest)
        newest.started = True
        self._running = newest

    def completed(self) -> list[Processed]:
        self._poll()
        self._pump()
        done: list[Processed] = []
        while self._entries:
            head = self._entries[0]
            if head.dropped:
                done.append(DroppedFrame(head.job))
            elif head.started and self._finished(head):
                done.append(self._result(head))
            else:
                break
            self._entries.popleft()
        return done

    @property
    def in_flight(self) -> int:
        """Jobs submitted and not yet collected."""
        return len(self._entries)

    def _forget(self) -> None:
        self._entries.clear()
        self._running = None


class WorkerPerception(NewestFirst):
    """Jobs processed on one worker thread, one at a time, the newest first (:class:`NewestFirst`). A job's
    exception is raised by ``completed`` in the loop's thread as :class:`PerceptionFailed`. ``close``
    waits for the job in progress and drops the rest.
    """

    def __init__(self, work: Callable[[FrameJob], PerceivedFrame]) -> None:
        super().__init__()
        self.work = work
        self.pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="cell-perception")

    def _start(self, entry: Entry) -> None:
        entry.handle = self.pool.submit(self._timed, entry.job, time.monotonic())

    def _timed(self, job: FrameJob, submitted: float) -> PerceivedFrame:
        """The job on the worker thread, its ``stamps`` kept (the loop collects it as it finishes)."""
        started = time.monotonic()
        done = self.work(job)
        end = time.monotonic()
        return replace(done, stamps={"submitted": submitted, "started": started, "done": end, "received": end})

    def _finished(self, entry: Entry) -> bool:
        return bool(entry.handle.done())

    def _result(self, entry: Entry) -> PerceivedFrame:
        future: Future[PerceivedFrame] = entry.handle
        exc = future.exception()
        if exc is not None:
            raise PerceptionFailed(f"{type(exc).__name__}: {exc}", entry.job.planned.t_start_s) from exc
        return future.result()

    def close(self) -> None:
        self.pool.shutdown(wait=True, cancel_futures=True)
        self._forget()
