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

**Detected ahead.** The receiver also tells the worker itself, on a pipe of its own (:attr:`early_writer`,
handed to the receiver by the loop), of each complete window it wrote into the ring (its :class:`~mooring.cell.sweep_slots.SharedScan`);
a free worker detects on it at once, the ROI from what the loop last advised (:class:`Advice`: the head
top it predicts for the next sweep's arrival, the arm's joints at its last cycle), instead of waiting for
the loop to take the receiver's message and send the job (``to_loop`` + ``hand_off``: 1.4-1.8 ms of the
latency's median, several ms of its tail, measured). The loop's job for that sweep then only maps the
detection into the base frame with the job's own joints (:class:`~mooring.cell.measure.Detected`). The
loop's rules stay the loop's: the newest sweep first (a detection ahead of a sweep the loop dropped is
never answered; one of a newer sweep waits for its job), incomplete windows never used (the receiver
sends only complete ones), a silent sensor and refused packets end the attempt as before; without advice
yet, or with the head not below the lidar, the worker waits for the job.
"""

from __future__ import annotations

import dataclasses
import gc
import multiprocessing
import signal
import time
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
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
from mooring.cell.measure import Detected, FrameResult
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
    """The worker's answer; ``started_s``/``done_s``: when the sweep's work began (the request taken, or
    its detection ahead, ``ahead``) and when it answered [s, ``time.monotonic``: one clock for both
    processes]."""

    result: FrameResult | None
    q_frame: np.ndarray | None
    look_shift_base: np.ndarray | None
    error: str | None = None
    started_s: float = float("nan")
    done_s: float = float("nan")
    ahead: bool = False  # its detection was made ahead of the request (the receiver's early sweep)


class Advice:
    """What the loop last knew for the next sweep's ROI, shared with the worker: ``[has head top, x, y, z
    [m] (base frame), has joints, q (nq) [rad]]`` in a locked shared array (made in the parent)."""

    def __init__(self, array: Any, nq: int) -> None:
        self.array, self.nq = array, nq

    @staticmethod
    def create(ctx: Any, nq: int) -> Advice:
        return Advice(ctx.Array("d", [0.0] * (5 + nq)), nq)

    def set_roi(self, p_roi_base: np.ndarray) -> None:
        with self.array.get_lock():
            self.array[1:4] = [float(v) for v in p_roi_base]
            self.array[0] = 1.0

    def set_joints(self, q: np.ndarray) -> None:
        with self.array.get_lock():
            self.array[5 : 5 + self.nq] = [float(v) for v in q]
            self.array[4] = 1.0

    def read(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(head top [m], joints [rad]), or None before the loop advised both."""
        with self.array.get_lock():
            values = np.array(self.array[:], float)
        if not (values[0] and values[4]):
            return None
        return values[1:4], values[5 : 5 + self.nq]


@dataclass
class Ahead:
    """The worker's detections ahead of their jobs: the newest early sweep not yet taken (``pending``), the
    detection made of one (``seq`` of its ring slot, the scan, the :class:`Detected`, when it started [s,
    monotonic]), and the newest slot a job or a detection has taken (``taken``)."""

    pending: SharedScan | None = None
    seq: int = -1
    scan: Scan | None = None
    detected: Detected | None = None
    started_s: float = float("nan")
    taken: int = -1

    def offer(self, sweep: SharedScan) -> None:
        """An early sweep: kept if newer than anything taken (the newest only)."""
        if sweep.ref.seq > self.taken:
            self.pending = sweep

    def take_pending(self) -> SharedScan | None:
        sweep, self.pending = self.pending, None
        if sweep is not None:
            self.taken = max(self.taken, sweep.ref.seq)
        return sweep

    def keep(self, seq: int, scan: Scan, detected: Detected, started_s: float) -> None:
        self.seq, self.scan, self.detected, self.started_s = seq, scan, detected, started_s

    def for_job(self, seq: int) -> tuple[Scan, Detected, float] | None:
        """The detection made ahead of the job of slot ``seq`` (then forgotten), or None; a detection of an
        older sweep is dropped (the loop went on to a newer one), one of a newer sweep kept for its job."""
        self.taken = max(self.taken, seq)
        if self.pending is not None and self.pending.ref.seq <= seq:
            self.pending = None
        if self.scan is None or self.detected is None or self.seq > seq:
            return None  # none, or of a newer sweep: kept for its own job
        found = (self.scan, self.detected, self.started_s) if self.seq == seq else None
        self.seq, self.scan, self.detected = -1, None, None  # used, or of an older sweep the loop dropped
        return found


@dataclass(frozen=True)
class _Given:
    """A planned sweep's ``make``: the frame as received."""

    frame: Frame

    def __call__(self, q_at: Any) -> Frame:
        return self.frame


def _serve(conn: Connection, recipe: SweepRecipe, early: Connection | None = None, advice_array: Any = None) -> None:
    """The worker process: build, say ready, then answer each request until ``None``; meanwhile detect on
    the receiver's early sweeps (``early``) ahead of their requests, with the loop's advice."""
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

    def ring_of(shared: SharedScan) -> SweepSlots:
        name = shared.slots.name
        return rings.get(name) or rings.setdefault(name, SweepSlots.attach(shared.slots))

    advice = None if advice_array is None else Advice(advice_array, len(recipe.q_start or ()))
    ahead = Ahead()
    while True:
        if ahead.pending is None:  # nothing to detect ahead: wait for a request or an early sweep
            wait([conn] if early is None else [conn, early])
        try:
            while early is not None and early.poll():
                ahead.offer(early.recv())
        except (EOFError, OSError):  # the receiver is gone: the requests go on
            early = None
        if conn.poll():
            req = conn.recv()
            if req is None:
                return
            _answer(conn, req, work, ring_of, ahead)
            continue
        sweep = ahead.take_pending()
        advised = None if advice is None else advice.read()
        if sweep is not None and advised is not None:
            started = time.monotonic()
            try:  # in its slot, not copied; a failure here is the job's to report (it detects again)
                scan = sweep.scan(ring_of(sweep), copy=False)
                detected = work.detect_ahead(scan, sweep.pixel_shift, advised[1], advised[0])
            except Exception:
                detected = None
            if detected is not None:
                ahead.keep(sweep.ref.seq, scan, detected, started)


def _answer(conn: Connection, req: SweepRequest, work: FrameWork, ring_of: Any, ahead: Ahead) -> None:
    """Answer one request (its sweep's detection made ahead if there is one, else now)."""
    started = time.monotonic()
    try:
        ring: SweepSlots | None = None
        early = None
        if req.shared is not None:  # detected in its slot, not copied out: checked still there after
            ring = ring_of(req.shared)
            early = ahead.for_job(req.shared.ref.seq)
            scan = early[0] if early is not None else req.shared.scan(ring, copy=False)
        else:
            assert req.points is not None, "a sweep in no ring comes with its points"
            scan = Scan(points=req.points, width=req.width, height=req.height, order=req.order, source=req.source)
        frame = Frame(scan, req.t_start_s, JointHistory(req.q_t_s, req.q), req.pixel_shift)
        planned = PlannedFrame(req.t_start_s, req.t_ready_s, _Given(frame), req.note)
        job = FrameJob(planned, frame.q_at, req.t_job_s, req.p_roi_base)
        if early is not None:
            started = early[2]  # the sweep's work began with the detection ahead
        done = work(job, None if early is None else early[1])
        if ring is not None and req.shared is not None and not ring.holds(req.shared.ref):
            raise SweepOverwritten(f"sweep {req.shared.ref.seq}'s slot was written again while it was perceived")
        # the loop uses neither the head's nor the thin returns' points: not pickled back
        det = dataclasses.replace(done.result.detection, points_lidar=np.zeros((0, 3)), thin_lidar=np.zeros((0, 3)))
        result = dataclasses.replace(done.result, detection=det)
        reply = SweepReply(
            result, done.q_frame, done.look_shift_base, None, started, time.monotonic(), early is not None
        )
        conn.send(reply)
    except Exception as exc:  # the loop aborts on it, with this reason
        conn.send(SweepReply(None, None, None, f"{type(exc).__name__}: {exc}"))


class SweepProcessPerception(NewestFirst):
    """Live sweeps perceived in one worker process (see the module doc); the constructor returns once the
    worker is ready: built, and warmed up if the recipe names the sensor (``warm_up``, else None)."""

    def __init__(self, recipe: SweepRecipe, answer_timeout_s: float = ANSWER_TIMEOUT_S) -> None:
        super().__init__()
        ctx = multiprocessing.get_context("spawn")
        self.conn, child = ctx.Pipe()
        # the receiver's early sweeps (its end handed to the receiver by the loop) and the loop's advice
        early, self.early_writer = ctx.Pipe(duplex=False)
        self.advice = Advice.create(ctx, len(recipe.q_start or ()))
        args = (child, recipe, early, self.advice.array)
        self.proc = ctx.Process(target=_serve, args=args, name="sweep-perception", daemon=True)
        self.proc.start()
        child.close()
        early.close()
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

    def advise_roi(self, p_roi_base: np.ndarray) -> None:
        """The head top [m] (base frame) the loop predicts for the next sweep: its ROI if detected ahead."""
        self.advice.set_roi(p_roi_base)

    def advise_joints(self, q: np.ndarray) -> None:
        """The joints [rad] the next sweep maps through as the loop knows them now (its ROI's depth ahead)."""
        self.advice.set_joints(q)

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
        stamps = {"submitted": submitted, "started": reply.started_s, "done": reply.done_s, "received": received,
                  "ahead": float(reply.ahead)}  # fmt: skip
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
        self.early_writer.close()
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
