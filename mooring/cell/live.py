"""The live cell: the closed loop stepped by the controller's EGM cycles (``--egm``).

:class:`CellFeed` is the closed loop as the EGM streamer's :class:`~controller.setpoints.SampleFeed`:
every answered ``EgmRobot`` asks it for one sample, and it steps the :class:`~mooring.cell.run.CellLoop`
once. The loop's clock is the controller's: its time stamps (``header.tm``) since the stream's first
sample, not a count of answered cycles, so a cycle that was lost or not answered moves the loop's time on
with the world's (the bollard is predicted for when the arm really is there); the samples stay one per
answered cycle. Sample 0 is the start state (the arm must stand there: the
streamer's start check), then one ``step()`` per cycle until the loop has finished; the streamer then
holds the last point until the arm has settled. The streamer supervises the feedback on every cycle
(state, start, the tracking of the commanded path, timing); the loop takes the feedback as where the arm
is: the simulated lidar is cast from it and measurements are mapped into the base frame through it (as
offline through the simulated arm), and the loop reads the arm's lag from it.

Perception runs in one worker process (``mooring.cell.worker.ProcessPerception``; ``worker="thread"``: on
one worker thread, as before): a frame takes 5-30 ms here, a cycle 4 ms. Each frame is fused at the first
cycle where it is done *and* ``perception_latency_s`` after its last column has passed, so a slow frame
shows up as a longer latency in the log, never as a late cycle. In a process, the worker's C calls (the
simulated lidar's ray cast, the detection) never hold the interpreter lock the answering thread needs.
The worker is built and warmed up before the link is opened; a worker that fails aborts the attempt with
its error as the reason (the arm lifts and returns, as for any abort); it is stopped at the end, whatever
the end (placed, aborted, the link failed, Ctrl-C).

A failed link ends the attempt: the streamer holds the last commanded point, the loop is not stepped again,
and the result says ``aborted`` with the link's reason (whatever the loop had reached).
"""

from __future__ import annotations

import dataclasses
import gc
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from controller.config import ControllerConfig
from controller.streamer import EgmStreamer
from controller.supervision import StreamReport
from mooring.cell.attempts import SimWorld
from mooring.cell.config import LoopConfig, TrackerConfig
from mooring.cell.frames import Perception
from mooring.cell.motion import Outcome
from mooring.cell.ouster import LiveOusterSource
from mooring.cell.run import CellLoop, FrameSource, RunResult, SimSource
from mooring.cell.sources import RecordedSource
from mooring.cell.worker import ProcessPerception, RecordedRecipe, SimRecipe, WorkerRecipe
from mooring.pipeline import MooringPipeline

Bound = Callable[[tuple[str, int]], None]
WorkerKind = Literal["process", "thread"]
# the perception process's niceness. Measured (python -m mooring.cell.bench --live --seeds 2 --worker-nice N,
# load ~3 from other jobs): 5 made 1.6 % of the cycles late against 4.6 % at 0, but starved perception
# (110 of 737 frames skipped, latency 112 ms median, three attempts aborted by the eye's clearance gate)
WORKER_NICE = 0


class CellFeed:
    """A :class:`CellLoop` as a sample feed [deg, deg/s]: the start state first, then one step per call."""

    def __init__(self, cell: CellLoop) -> None:
        self.cell = cell
        self.started = False
        self.last_feedback_deg: np.ndarray | None = None  # the newest controller feedback [deg]
        self.t0_s: float | None = None  # the controller's time stamp of the start sample's feedback [s]

    @property
    def nq(self) -> int:
        return int(self.cell.robot.nq)

    @property
    def dt_s(self) -> float:
        return float(self.cell.loop.dt_s)

    @property
    def start_deg(self) -> np.ndarray:
        return np.degrees(self.cell.q_start)

    @property
    def samples_total(self) -> int | None:
        """Unknown up front: the loop decides cycle by cycle when the attempt is over."""
        return None

    def next(self, feedback_deg: np.ndarray, t_s: float) -> tuple[np.ndarray, np.ndarray] | None:
        """Sample 0 (the start, at rest), then the loop's next sample; None once the loop has finished.
        ``t_s`` [s]: the controller's time stamp of the feedback, the loop's clock (from the start sample's)."""
        self.last_feedback_deg = np.asarray(feedback_deg, float)
        if not self.started:
            self.started = True
            self.t0_s = t_s
            return self.start_deg, np.zeros(self.nq)
        assert self.t0_s is not None
        # the loop's state: where the arm is, and when (the controller's clock)
        sample = self.cell.step(np.radians(self.last_feedback_deg), t_s - self.t0_s)
        if sample is None:
            return None
        return np.degrees(sample.q), np.degrees(sample.qd)


@dataclass
class LiveRun:
    """A live attempt: the loop's ``result`` (as offline) and the EGM stream's ``report``."""

    result: RunResult
    report: StreamReport


@contextmanager
def frozen_heap() -> Iterator[None]:
    """Collect once, then keep every object alive so far out of the cyclic collector while inside
    (``gc.freeze``; ``gc.unfreeze`` after). A full collection over this process's heap (the models, the
    meshes, the libraries) measured 80-150 ms here, beyond the link's 100 ms timeout, and it can fall on
    any cycle; frozen, a collection only walks what the attempt itself made."""
    gc.collect()
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


def link_aborted(outcome: Outcome, link_reason: str | None) -> Outcome:
    """The attempt's outcome after a failed link: aborted with the link's reason (and the loop's own,
    had it already aborted); never placed."""
    reason = f"the controller link failed: {link_reason}"
    if outcome.outcome == "aborted" and outcome.reason:
        reason += f" (the loop had aborted: {outcome.reason})"
    return dataclasses.replace(outcome, outcome="aborted", reason=reason, events=list(outcome.events))


def live_attempt(
    app: MooringPipeline,
    source: FrameSource,
    loop: LoopConfig,
    tracker_config: TrackerConfig,
    method: str,
    q_start: np.ndarray,
    cfg: ControllerConfig,
    recorded_joints: bool = False,
    on_bound: Bound | None = None,
    worker: WorkerKind = "process",
    recipe: WorkerRecipe | None = None,
    worker_nice: int = WORKER_NICE,
) -> LiveRun:
    """One attempt stepped by the controller over EGM (binds ``cfg``'s host and port; ``on_bound`` gets the
    bound address before the stream waits for the controller). Perception on a ``worker`` process (built
    from ``recipe``; default: a recording re-opened by its path; at niceness ``worker_nice``) or thread. Raises ``OSError`` if it cannot
    bind, :class:`~mooring.cell.frames.PerceptionFailed` if the worker cannot start (before the link)."""
    perception: Perception | None = None
    if worker == "process":
        if recipe is None:
            if not isinstance(source, RecordedSource):
                raise TypeError("a perception process needs a recipe for a source other than a recording")
            recipe = WorkerRecipe.of(app, method, loop, q_start, RecordedRecipe(source.name))
        perception = ProcessPerception(dataclasses.replace(recipe, nice=worker_nice))
    try:
        cell = CellLoop(app, source, loop, tracker_config, method, q_start, recorded_joints, True, perception)
    except BaseException:
        if perception is not None:
            perception.close()
        raise
    with (
        cell,
        frozen_heap(),
        EgmStreamer(CellFeed(cell), cfg) as streamer,
    ):
        if on_bound is not None:
            on_bound(streamer.address)
        report = streamer.run()
    result = cell.result()
    if not report.ok:
        result.outcome = link_aborted(result.outcome, report.reason)
    return LiveRun(result, report)


def live_sim_attempt(
    app: MooringPipeline,
    world: SimWorld,
    loop: LoopConfig,
    tracker_config: TrackerConfig,
    method: str,
    q_start: np.ndarray,
    cfg: ControllerConfig,
    on_bound: Bound | None = None,
    worker: WorkerKind = "process",
    worker_nice: int = WORKER_NICE,
) -> LiveRun:
    """:func:`live_attempt` on the simulated ship and lidar (as ``attempts.loop_attempt`` offline); the
    worker process builds its own lidar from the world's ship motion and seed."""
    n_frames = int(np.ceil((loop.timeout_s + 15.0) * loop.frame_rate_hz))
    source = SimSource(world.lidar, loop, n_frames)
    recipe = WorkerRecipe.of(app, method, loop, q_start, SimRecipe(world.ship.motion, world.seed, n_frames))
    run = live_attempt(
        app, source, loop, tracker_config, method, q_start, cfg, False, on_bound, worker, recipe, worker_nice
    )
    run.result.truth = world.truth
    return run


class SensorFeed(CellFeed):
    """:class:`CellFeed` on a live sensor: at the controller's first cycle the loop's clock starts, and the
    sensor's sweeps are put on it (:meth:`~mooring.cell.ouster.LiveOusterSource.rebase`)."""

    def __init__(self, cell: CellLoop, source: LiveOusterSource) -> None:
        super().__init__(cell)
        self.source = source

    def next(self, feedback_deg: np.ndarray, t_s: float) -> tuple[np.ndarray, np.ndarray] | None:
        if not self.started:  # the sweeps' clock and the loop's (the controller's stamps) both start here
            self.source.rebase(time.monotonic_ns())
        return super().next(feedback_deg, t_s)

    def wakers(self) -> list[Any]:
        """The receiver's and the perception worker's pipes, while the loop runs: the streamer wakes on
        them between two of the controller's cycles (:meth:`between_cycles`)."""
        cell = self.cell
        if cell.finished:
            return []
        worker = getattr(cell.perception, "connection", None) if cell.perception_ok else None
        return [c for c in (self.source.connection, worker) if c is not None]

    def between_cycles(self) -> None:
        """A sweep in or an answer back between two cycles: handed to perception, or collected, now (as
        :func:`mooring.cell.ouster.run_sensor_loop` does between its cycles), on the loop's clock."""
        self.cell.service((time.monotonic_ns() - self.source.t0_ns) * 1e-9)
        self.source.drain()  # (nothing left unread to wake the wait at once)


def live_sensor_attempt(
    app: MooringPipeline,
    source: LiveOusterSource,
    loop: LoopConfig,
    tracker_config: TrackerConfig,
    method: str,
    q_start: np.ndarray,
    cfg: ControllerConfig,
    perception: Perception,
    on_bound: Bound | None = None,
    frames_at_start: bool = False,
) -> tuple[LiveRun, Exception | None]:
    """One attempt on a live sensor stepped by the controller over EGM: the sensor is listened to, then the
    EGM sensor bound (``on_bound`` gets its address); the loop's clock starts at the controller's first
    cycle, and the sweeps map into the base frame through the fed-back joints (the sensor is on the arm;
    ``frames_at_start``: through ``q_start``, a replayed recording's, as
    :func:`mooring.cell.ouster.run_sensor_loop`'s).
    ``perception`` (warmed up, :func:`mooring.cell.sensor_worker.sensor_perception`) is the loop's; returns
    the run and the sensor's end while the loop ran (silent past its timeout, refused packets), or None."""
    try:
        cell = CellLoop(app, source, loop, tracker_config, method, q_start, frames_at_start, True, perception)
    except BaseException:
        perception.close()
        raise
    with cell:
        source.feed_worker(getattr(perception, "early_writer", None))  # the worker detects sweeps ahead
        try:
            source.start(wait_for_sensor=False)
            with frozen_heap(), EgmStreamer(SensorFeed(cell, source), cfg) as streamer:
                if on_bound is not None:
                    on_bound(streamer.address)
                report = streamer.run()
        finally:
            failure = source.failure
            source.close()
    result = cell.result()
    warmed = getattr(perception, "warm_up", None)
    result.warm_up_ms = [] if warmed is None else list(warmed.ms)
    if not report.ok:
        result.outcome = link_aborted(result.outcome, report.reason)
    return LiveRun(result, report), failure
