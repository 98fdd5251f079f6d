"""Perception in its own process: the live loop's thread never waits for the worker's interpreter lock.

On one worker thread, the simulated lidar's ray cast and the detection hold the interpreter's lock inside
their C calls, and the thread answering the controller's 4 ms cycles waits for it (``python -m
mooring.cell.bench --wake-delay``: 3.9 ms p99 beside the ray cast). :class:`ProcessPerception` has the
interface of :class:`~mooring.cell.frames.WorkerPerception` (the same "a busy worker skips to the newest
frame" rule) and runs the frames in one worker process (the "spawn" context: the parent has threads and
sockets, a fork would copy them half-made).

The worker builds its own state once, from a :class:`WorkerRecipe` of plain values (the site file, the
arm's and the cell's names, the method, the loop's settings and the source: the ship's motion and seed
of the simulator, or a recording's path), checks it against the parent's (the same arm, joints and
cell), then processes one warm-up frame (numba and Open3D's first calls; the simulated lidar's random
stream is set aside meanwhile, so the attempt's frames draw what they would inline) and says it is
ready: the constructor returns only then, before the controller link is opened. Per frame the parent
sends a :class:`FrameRequest` of small arrays (how the source plans the frame, the commanded joints over
it, the ROI's centre) and gets a :class:`FrameReply` (the detection without its points, the measurement,
the detector's time, the joints at the frame's start, the look shift). One request is in flight at a time,
so the pipe holds at most one message each way (bounded); the waiting frames stay with the parent.

A worker that raises sends the error and goes on; one that dies is seen by the next ``completed`` (its exit
code), one that hangs once a frame is ``answer_timeout_s`` old; all reach the loop as
:class:`~mooring.cell.frames.PerceptionFailed`. ``close`` (also on
Ctrl-C, which the worker ignores, and after a link failure) asks it to stop, then terminates it; it is a
daemon, so the interpreter's exit ends it too.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import signal
import time
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from mooring.cell.config import LoopConfig
from mooring.cell.frames import (
    Entry,
    FrameJob,
    FrameWork,
    JointHistory,
    NewestFirst,
    PerceivedFrame,
    PerceptionFailed,
    PlanKey,
)
from mooring.cell.measure import FrameResult
from mooring.cell.ship import ShipMotion
from mooring.pipeline import MooringPipeline

START_TIMEOUT_S = 300.0  # how long the worker may take to import, build and warm up [s]
STOP_WAIT_S = 1.0  # how long ``close`` waits for a worker to finish its frame and stop [s]
ANSWER_TIMEOUT_S = 2.0  # a frame not answered within this is the worker's failure [s] (a frame takes 5-100 ms)


@dataclass(frozen=True)
class SimRecipe:
    """The simulator's source: the ship's ``motion``, the sensor's ``seed``, ``n_frames`` sweeps."""

    motion: ShipMotion
    seed: int
    n_frames: int


@dataclass(frozen=True)
class RecordedRecipe:
    """A recording (PCD folder/glob or ROS 2 bag), re-opened by the worker from ``spec``."""

    spec: str


@dataclass(frozen=True)
class WorkerRecipe:
    """What the worker builds its state from (plain values only, pickled once at start).

    ``config_path``: the site file (None: the bundled one); ``robot``, ``cell``: names; ``joint_names`` and
    ``p_base_head_top`` [m] the parent's, checked against the worker's; ``q_start`` [rad] the warm-up
    frame's joints; ``delay_s`` [s] an extra time per frame (to rehearse a slower perception); ``nice`` the
    worker's niceness increment (0-19: the scheduler then favours the loop's process on a busy machine).
    """

    config_path: str | None
    robot: str
    cell: str
    joint_names: tuple[str, ...]
    p_base_head_top: tuple[float, float, float]
    method: str
    loop: LoopConfig
    q_start: tuple[float, ...]
    source: SimRecipe | RecordedRecipe
    delay_s: float = 0.0
    nice: int = 0

    def __post_init__(self) -> None:
        if not 0 <= self.nice <= 19:
            raise ValueError(f"the perception worker's nice = {self.nice} is not within 0..19")
        if not 0.0 <= self.delay_s < 60.0:
            raise ValueError(f"the perception worker's delay_s = {self.delay_s} s is not within [0, 60)")

    @staticmethod
    def of(
        app: MooringPipeline, method: str, loop: LoopConfig, q_start: np.ndarray, source: SimRecipe | RecordedRecipe
    ) -> WorkerRecipe:
        """The recipe that rebuilds ``app`` (from its site file and its arm's and cell's names)."""
        path = app.config.source
        return WorkerRecipe(
            None if path.startswith("<") else path,
            app.robot.name,
            app.cell.name,
            tuple(app.robot.joint_names),
            (
                float(app.cell.p_base_head_top[0]),
                float(app.cell.p_base_head_top[1]),
                float(app.cell.p_base_head_top[2]),
            ),
            method,
            loop,
            tuple(float(v) for v in q_start),
            source,
        )


@dataclass(frozen=True)
class FrameRequest:
    """One frame for the worker: planned by ``key``, starting ``t_start_s`` and ready ``t_ready_s`` [s] (as
    the parent planned it: checked), the commanded joints ``q_hist`` (n, nq) [rad] at ``t_hist`` (n,) [s],
    the loop's time ``t_s`` [s] and the ROI's head top ``p_roi_base`` [m]."""

    seq: int
    key: PlanKey
    t_start_s: float
    t_ready_s: float
    t_hist: np.ndarray
    q_hist: np.ndarray
    t_s: float
    p_roi_base: np.ndarray


@dataclass(frozen=True)
class FrameReply:
    """A processed frame: perception's ``result`` (the detection without its points), the joints at the
    frame's start ``q_frame`` [rad], the look shift [m] (base frame) or None."""

    seq: int
    result: FrameResult
    q_frame: np.ndarray
    look_shift_base: np.ndarray | None


def _describe(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


class _WorkerState:
    """The worker process's pipeline, source and frame work (built once)."""

    def __init__(self, recipe: WorkerRecipe) -> None:
        self.recipe = recipe
        app = MooringPipeline.from_config(recipe.config_path, robot=recipe.robot, cell=recipe.cell)
        if tuple(app.robot.joint_names) != recipe.joint_names or not np.allclose(
            app.cell.p_base_head_top, recipe.p_base_head_top, rtol=0.0, atol=1e-12
        ):
            raise ValueError(
                f"the worker's arm {app.robot.name!r} ({', '.join(app.robot.joint_names)}) and cell {app.cell.name!r} "
                f"are not the loop's (joints {', '.join(recipe.joint_names)}, head top {recipe.p_base_head_top})"
            )
        self.lidar: Any = None
        if isinstance(recipe.source, SimRecipe):
            from mooring.cell.attempts import sim_world
            from mooring.cell.run import SimSource

            world = sim_world(app, recipe.source.motion, recipe.loop, recipe.source.seed)
            self.lidar = world.lidar
            self.source: Any = SimSource(world.lidar, recipe.loop, recipe.source.n_frames)
        else:
            from mooring.cell.sources import open_source

            self.source, _ = open_source(recipe.source.spec, app.robot, recipe.loop)
        self.app = app
        self.work = FrameWork(app, recipe.method)

    def warm_up(self) -> float:
        """Process frame 0 at the start joints once (compiles and caches what the first frame needs), with
        the simulated lidar's random stream set aside; returns its wall-clock time [ms]."""
        t0 = time.perf_counter()
        key = PlanKey(0, None, self.recipe.loop.window_processing)
        planned = self.source.plan(*key)
        if planned is None:
            return 0.0
        q = np.array(self.recipe.q_start, float)[None, :]
        job = FrameJob(planned, JointHistory(np.array([0.0]), q), planned.t_ready_s, self.app.cell.p_base_head_top)
        rng = None if self.lidar is None else self.lidar.rng
        if self.lidar is not None:
            self.lidar.rng = np.random.default_rng()
        try:
            self.work(job)
        finally:
            if self.lidar is not None:
                self.lidar.rng = rng
        return 1e3 * (time.perf_counter() - t0)

    def process(self, req: FrameRequest) -> FrameReply:
        planned = self.source.plan(*req.key)
        if (
            planned is None
            or abs(planned.t_start_s - req.t_start_s) > 1e-9
            or abs(planned.t_ready_s - req.t_ready_s) > 1e-9
        ):
            got = "no frame" if planned is None else f"t = {planned.t_start_s:.6f} .. {planned.t_ready_s:.6f} s"
            raise ValueError(
                f"the worker's source plans frame {req.key.k} as {got}, the loop as "
                f"t = {req.t_start_s:.6f} .. {req.t_ready_s:.6f} s"
            )
        if self.recipe.delay_s > 0.0:
            time.sleep(self.recipe.delay_s)
        job = FrameJob(planned, JointHistory(req.t_hist, req.q_hist), req.t_s, req.p_roi_base, req.key)
        done = self.work(job)
        det = dataclasses.replace(done.result.detection, points_lidar=np.zeros((0, 3)))
        return FrameReply(req.seq, dataclasses.replace(done.result, detection=det), done.q_frame, done.look_shift_base)


def serve(conn: Connection, recipe: WorkerRecipe) -> None:
    """The worker process's main: build, warm up, say ready, then answer requests until told to stop or
    the parent's end of the pipe closes. Ctrl-C is the parent's to handle (it terminates the worker)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        if recipe.nice:
            os.nice(recipe.nice)
        state = _WorkerState(recipe)
        warm_ms = state.warm_up()
    except Exception as exc:
        conn.send(("error", -1, _describe(exc)))
        return
    conn.send(("ready", -1, warm_ms))
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg[0] == "stop":
            return
        req: FrameRequest = msg[1]
        try:
            reply = state.process(req)
        except Exception as exc:
            conn.send(("failed", req.seq, _describe(exc)))
            continue
        conn.send(("done", req.seq, reply))


class ProcessPerception(NewestFirst):
    """Frame jobs processed in one worker process, one at a time, the newest first (the rule of
    :class:`~mooring.cell.frames.WorkerPerception`): ``submit`` queues a job and sends it if the worker is
    free; ``completed`` collects the worker's answer without waiting, then sends the newest waiting job
    and drops the older ones, and returns the jobs done or dropped in submission order. Raises
    :class:`PerceptionFailed` if the worker cannot start, raised on a frame, or died. The constructor
    returns once the worker is ready (warm); use as a context manager or call ``close``."""

    def __init__(
        self, recipe: WorkerRecipe, start_timeout_s: float = START_TIMEOUT_S, answer_timeout_s: float = ANSWER_TIMEOUT_S
    ) -> None:
        ctx = multiprocessing.get_context("spawn")
        self._conn, child = ctx.Pipe(duplex=True)
        self.process = ctx.Process(target=serve, args=(child, recipe), name="cell-perception", daemon=True)
        super().__init__()
        self._sent_at = 0.0  # when the job in flight was sent (monotonic clock) [s]
        self.answer_timeout_s = answer_timeout_s
        self.warm_up_ms = float("nan")  # the worker's warm-up frame [ms]
        self.process.start()
        child.close()
        try:
            self._await_ready(start_timeout_s)
        except BaseException:
            self.close()
            raise

    def __enter__(self) -> ProcessPerception:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _await_ready(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self._conn.poll(0.05):
                try:
                    kind, _, payload = self._conn.recv()
                except (EOFError, OSError):
                    break
                if kind == "ready":
                    self.warm_up_ms = float(payload)
                    return
                raise PerceptionFailed(f"it could not start: {payload}")
            if not self.process.is_alive():
                break
        if self.process.is_alive():
            raise PerceptionFailed(f"it was not ready within {timeout_s:g} s")
        raise PerceptionFailed(f"it exited with code {self.process.exitcode} before it was ready")

    def submit(self, job: FrameJob) -> None:
        if job.key is None or not isinstance(job.q_at, JointHistory):
            raise TypeError("a job for the perception process needs its plan key and a JointHistory")
        super().submit(job)

    def _poll(self) -> None:
        """The worker's answer to the job in flight, if it has come (never waits)."""
        running = self._running
        if running is None or running.handle is not None:
            return
        t_start = running.job.planned.t_start_s
        try:
            if not self._conn.poll(0):
                if not self.process.is_alive():
                    raise PerceptionFailed(f"it died (exit code {self.process.exitcode})", t_start)
                if time.monotonic() - self._sent_at > self.answer_timeout_s:
                    raise PerceptionFailed(f"it has not answered for {self.answer_timeout_s:g} s", t_start)
                return
            kind, seq, payload = self._conn.recv()
        except (EOFError, OSError) as exc:
            raise PerceptionFailed(self._died(exc), t_start) from None
        if kind == "failed":
            raise PerceptionFailed(str(payload), t_start)
        if kind != "done" or seq != running.seq:
            raise PerceptionFailed(f"it answered {kind!r} for job {seq}, not job {running.seq}", t_start)
        running.handle = payload

    def _start(self, entry: Entry) -> None:
        """Send the job to the worker."""
        job, hist = entry.job, entry.job.q_at
        assert job.key is not None and isinstance(hist, JointHistory)
        req = FrameRequest(
            entry.seq,
            job.key,
            job.planned.t_start_s,
            job.planned.t_ready_s,
            hist.t_s,
            hist.q,
            job.t_s,
            np.asarray(job.p_roi_base, float),
        )
        try:
            self._conn.send(("job", req))
        except OSError as exc:
            raise PerceptionFailed(self._died(exc), job.planned.t_start_s) from None
        self._sent_at = time.monotonic()

    def _finished(self, entry: Entry) -> bool:
        return entry.handle is not None

    def _result(self, entry: Entry) -> PerceivedFrame:
        r: FrameReply = entry.handle
        return PerceivedFrame(entry.job, None, r.result, r.q_frame, r.look_shift_base)

    def _died(self, exc: BaseException) -> str:
        """Why the pipe broke: the worker's exit code (waited for briefly: this is the failure path)."""
        self.process.join(0.1)
        code = self.process.exitcode
        if code is None:
            return f"its pipe broke while it still runs ({_describe(exc)})"
        return f"it died (exit code {code})"

    def close(self) -> None:
        """Stop the worker (asked, then terminated, then killed) and drop the jobs left; idempotent."""
        self._forget()
        proc = self.process
        if proc.is_alive():
            try:
                self._conn.send(("stop", None))
            except (BrokenPipeError, OSError):
                pass
            proc.join(STOP_WAIT_S)
        if proc.is_alive():
            proc.terminate()
            proc.join(STOP_WAIT_S)
        if proc.is_alive():
            proc.kill()
            proc.join(STOP_WAIT_S)
        self._conn.close()
