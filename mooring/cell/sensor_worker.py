"""Perception of a live sensor's sweeps in its own process: the loop's and the receiver's threads never wait
for the detection's interpreter lock.

:class:`SweepProcessPerception` has the interface of :class:`~mooring.cell.frames.WorkerPerception` (the
"a busy worker skips to the newest sweep" rule, :class:`~mooring.cell.frames.NewestFirst`). Unlike
``mooring.cell.worker.ProcessPerception``, which re-plans each frame from a recipe of its source, a live
sweep exists once: the parent sends where the sweep is in the shared sweep ring the receiver wrote it into
(:mod:`mooring.cell.sweep_slots`; the worker detects on its points in their slot, not copied, and
refuses the sweep if the receiver came round to the slot meanwhile: no pickled megabyte, no copy), or the sweep itself
if it is in no ring, with the commanded joints over it and the ROI's centre; the worker (built once from the site file, the arm's and the
cell's names and the method, in the "spawn" context) runs :class:`~mooring.cell.frames.FrameWork` on it and
answers the detection, the measurement and the look shift. A worker that raises sends its error; one that
dies or leaves a sweep unanswered for ``answer_timeout_s`` reaches the loop as
:class:`~mooring.cell.frames.PerceptionFailed` (the attempt aborts).
"""

from __future__ import annotations

import dataclasses
import gc
import multiprocessing
import signal
import time
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from mooring.cell.frames import (
    Entry,
    Frame,
    FrameJob,
    FrameWork,
    JointHistory,
    NewestFirst,
    PerceivedFrame,
    PerceptionFailed,
    PlannedFrame,
    SensorNote,
    incomplete_frame,
)
from mooring.cell.measure import FrameResult
from mooring.cell.sweep_slots import SharedScan, SweepOverwritten, SweepSlots
from mooring.cell.warmup import WarmThreadPerception, WarmUp
from perception.scan import Scan

START_TIMEOUT_S = 300.0  # import, build and warm up [s]
ANSWER_TIMEOUT_S = 2.0  # a sweep not answered within this is the worker's failure [s]


@dataclass(frozen=True)
class SweepRecipe:
    """How the worker builds its pipeline: the site file (None: the default), the arm, the cell, the method;
    with the sensor's metadata file ``meta`` and the start pose ``q_start`` [rad], it warms up on simulated
    frames of that sensor before it says it is ready (:mod:`mooring.cell.warmup`)."""

    config: str | None
    robot: str | None
    cell: str | None
    method: str
    meta: str | None = None
    q_start: tuple[float, ...] | None = None


@dataclass(frozen=True)
class SweepRequest:
    """One sweep to perceive: its scan's points and layout, its start [s], pixel shift, note, and the job's
    joints (``t_s``, ``q``), cycle time ``t_job_s`` [s] and ROI centre ``p_roi_base`` [m]. A live sweep in
    the shared sweep ring comes as ``shared`` (:class:`~mooring.cell.sweep_slots.SharedScan`) and no
    ``points``: the worker copies it out of the ring itself."""

    points: np.ndarray | None
    width: int
    height: int
    order: str
    source: str
    t_start_s: float
    t_ready_s: float
    pixel_shift: tuple[int, ...] | None
    note: SensorNote | None
    q_t_s: np.ndarray
    q: np.ndarray
    t_job_s: float
    p_roi_base: np.ndarray
    shared: SharedScan | None = None


@dataclass(frozen=True)
class SweepReply:
    """The worker's answer; ``started_s``/``done_s``: when it took the request and when it answered
    [s, ``time.monotonic``: one clock for both processes]."""

    result: FrameResult | None
    q_frame: np.ndarray | None
    look_shift_base: np.ndarray | None
    error: str | None = None
    started_s: float = float("nan")
    done_s: float = float("nan")


@dataclass(frozen=True)
class _Given:
    """A planned sweep's ``make``: the frame as received."""

    frame: Frame

    def __call__(self, q_at: Any) -> Frame:
        return self.frame


def _serve(conn: Connection, recipe: SweepRecipe) -> None:
    """The worker process: build, say ready, then answer each request until ``None``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops it
    from mooring.pipeline import MooringPipeline

    try:
        app = MooringPipeline.from_config(recipe.config, robot=recipe.robot, cell=recipe.cell)
        work = FrameWork(app, recipe.method)
        warmed = None
        if recipe.meta is not None and recipe.q_start is not None:
            from mooring.cell.warmup import warm_up, warm_up_job

            job = warm_up_job(app, recipe.meta, app.config.cell.loop, np.asarray(recipe.q_start, float))
            warmed = warm_up(work, job)
    except Exception as exc:
        conn.send(("failed", f"{type(exc).__name__}: {exc}"))
        return
    gc.collect()  # what the build and the warm-up left: out of the cyclic collector from here on, so no
    gc.freeze()  # full collection over the models' heap (90 ms here) falls on a sweep's detection
    conn.send(("ready", warmed))
    rings: dict[str, SweepSlots] = {}  # the shared sweep rings attached so far, by name
    while True:
        req = conn.recv()
        started = time.monotonic()
        if req is None:
            return
        try:
            ring: SweepSlots | None = None
            if req.shared is not None:  # detected in its slot, not copied out: checked still there after
                name = req.shared.slots.name
                ring = rings.get(name) or rings.setdefault(name, SweepSlots.attach(req.shared.slots))
                scan = req.shared.scan(ring, copy=False)
            else:
                scan = Scan(points=req.points, width=req.width, height=req.height, order=req.order, source=req.source)
            frame = Frame(scan, req.t_start_s, JointHistory(req.q_t_s, req.q), req.pixel_shift)
            planned = PlannedFrame(req.t_start_s, req.t_ready_s, _Given(frame), req.note)
            job = FrameJob(planned, frame.q_at, req.t_job_s, req.p_roi_base)
            done = work(job)
            if ring is not None and req.shared is not None and not ring.holds(req.shared.ref):
                raise SweepOverwritten(f"sweep {req.shared.ref.seq}'s slot was written again while it was perceived")
            # the loop uses neither the head's nor the thin returns' points: not pickled back
            det = dataclasses.replace(done.result.detection, points_lidar=np.zeros((0, 3)), thin_lidar=np.zeros((0, 3)))
            result = dataclasses.replace(done.result, detection=det)
            conn.send(SweepReply(result, done.q_frame, done.look_shift_base, None, started, time.monotonic()))
        except Exception as exc:  # the loop aborts on it, with this reason
            conn.send(SweepReply(None, None, None, f"{type(exc).__name__}: {exc}"))


class SweepProcessPerception(NewestFirst):
    """Live sweeps perceived in one worker process (see the module doc); the constructor returns once the
    worker is ready: built, and warmed up if the recipe names the sensor (``warm_up``, else None)."""

    def __init__(self, recipe: SweepRecipe, answer_timeout_s: float = ANSWER_TIMEOUT_S) -> None:
        super().__init__()
        ctx = multiprocessing.get_context("spawn")
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_serve, args=(child, recipe), name="sweep-perception", daemon=True)
        self.proc.start()
        child.close()
        self.answer_timeout_s = answer_timeout_s
        self.method = recipe.method
        self._sent_at: float | None = None
        self._submitted = float("nan")
        self._received: dict[int, tuple[float, float]] = {}  # entry seq -> (submitted, received) [s, monotonic]
        if not self.conn.poll(START_TIMEOUT_S):
            self.close()
            raise PerceptionFailed("the sweep worker did not start")
        kind, detail = self.conn.recv()
        if kind != "ready":
            self.close()
            raise PerceptionFailed(f"the sweep worker could not start: {detail}")
        self.warm_up: WarmUp | None = detail

    @property
    def connection(self) -> Connection:
        """The worker's pipe: readable when its answer has come (the live loop waits on it)."""
        return self.conn

    def _start(self, entry: Entry) -> None:
        job = entry.job
        unused = incomplete_frame(job, self.method)
        if unused is not None:  # never sent, never detected on
            entry.handle = SweepReply(unused.result, unused.q_frame, None)
            return
        self._submitted = time.monotonic()
        hist: Any = job.q_at
        if not isinstance(hist, JointHistory):
            t = np.array([job.planned.t_start_s, job.t_s])
            hist = JointHistory(t, job.q_at(t))
        shared: SharedScan | None = job.planned.shared
        if shared is not None:  # in the shared ring: the worker reads it there
            req = SweepRequest(
                None, shared.width, shared.height, "column-major", shared.source, job.planned.t_start_s,
                job.planned.t_ready_s, shared.pixel_shift, job.planned.note, hist.t_s, hist.q, job.t_s,
                np.asarray(job.p_roi_base), shared,
            )  # fmt: skip
        else:
            frame = job.planned.make(job.q_at)
            s = frame.scan
            req = SweepRequest(
                s.points, s.width, s.height, s.order, s.source, frame.t_start_s, job.planned.t_ready_s,
                frame.pixel_shift, job.planned.note, hist.t_s, hist.q, job.t_s, np.asarray(job.p_roi_base),
            )  # fmt: skip
        try:
            self.conn.send(req)
        except OSError as exc:
            raise PerceptionFailed(f"the sweep worker is gone ({exc})", job.planned.t_start_s) from None
        self._sent_at = time.monotonic()

    def _poll(self) -> None:
        running = self._running
        if running is None or running.handle is not None:
            return
        try:
            if self.conn.poll():
                running.handle = self.conn.recv()
                self._received[running.seq] = (self._submitted, time.monotonic())
                self._sent_at = None
        except (EOFError, OSError):
            raise PerceptionFailed("the sweep worker died", running.job.planned.t_start_s) from None
        if running.handle is None:
            if not self.proc.is_alive():
                raise PerceptionFailed(f"the sweep worker died (exit {self.proc.exitcode})")
            if self._sent_at is not None and time.monotonic() - self._sent_at > self.answer_timeout_s:
                raise PerceptionFailed(f"the sweep worker left a sweep unanswered for {self.answer_timeout_s:g} s")

    def _finished(self, entry: Entry) -> bool:
        return entry.handle is not None

    def _result(self, entry: Entry) -> PerceivedFrame:
        reply: SweepReply = entry.handle
        if reply.error is not None or reply.result is None or reply.q_frame is None:
            raise PerceptionFailed(reply.error or "no result", entry.job.planned.t_start_s)
        submitted, received = self._received.pop(entry.seq, (float("nan"), float("nan")))
        stamps = {"submitted": submitted, "started": reply.started_s, "done": reply.done_s, "received": received}
        return PerceivedFrame(entry.job, None, reply.result, reply.q_frame, reply.look_shift_base, stamps)

    def close(self) -> None:
        try:
            self.conn.send(None)
        except OSError:
            pass
        self.proc.join(timeout=1.0)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(timeout=1.0)
        self.conn.close()
        self._forget()


def sensor_perception(
    where: str, app: Any, recipe: SweepRecipe, loop: Any
) -> SweepProcessPerception | WarmThreadPerception:
    """Perception of a live sensor's sweeps, warmed up on ``recipe``'s sensor and start pose before it is
    returned: in a worker process (``where`` = "process") or on a worker thread of ``app`` ("thread")."""
    if recipe.meta is None or recipe.q_start is None:
        raise ValueError("a live sensor's perception needs the sensor's metadata and the start pose to warm up")
    if where == "process":
        return SweepProcessPerception(recipe)
    return WarmThreadPerception(app, recipe.method, recipe.meta, loop, np.asarray(recipe.q_start, float))
