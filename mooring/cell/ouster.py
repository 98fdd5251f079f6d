"""The real sensor as the cell's frame source: an Ouster capture (``--source CAPTURE.pcap --meta META.json``).

Each sweep's columns carry the sensor's own time stamps; they are mapped into the loop's time through the
sensor-to-host clock offset estimated online (:class:`perception.ouster.sources.ClockOffset`, from each
packet's arrival: the capture's record times, or live the host's clock), with the loop's clock starting at
the first sweep's first column: ``t_loop = (t_sensor + offset - host_0) * 1e-9``. A sweep is ready, in window
mode, when the columns of the destaggered azimuth window about the predicted bollard have all come (the
latest of their raw columns' time stamps), and perception then sees only that window's columns (as live);
else at its last column, the whole sweep. Each sweep's log entry records its frame
id, whether it was complete, its valid columns, its first and last column time stamps [ns, sensor clock]
and the clock offset and spread then; an incomplete sweep is logged and never used (:class:`SensorNote`).
No ray cast: the scans are the sensor's (in the lidar frame, destaggered: detected with no pixel shift),
and the joints are the commanded ones (the arm carries the sensor).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from mooring.cell.config import LoopConfig, TrackerConfig
from mooring.cell.errors import SourceError
from mooring.cell.frames import Frame, JointsAt, Perception, PlannedFrame
from mooring.cell.run import RunResult
from mooring.cell.sensor_note import SensorNote
from mooring.cell.sensor_window import raw_columns, window_columns, window_of
from mooring.cell.sinks import SetpointSink
from mooring.cell.sweep_slots import SharedScan, SweepOverwritten, SweepSlots
from mooring.pipeline import MooringPipeline
from perception.errors import PerceptionError
from perception.ouster.errors import OusterError
from perception.ouster.frames import AssembledFrame, ScanTables, lidar_scan
from perception.ouster.meta import SensorMeta, load_meta
from perception.ouster.sources import FrameStream, capture_packets
from perception.scan import Scan

if TYPE_CHECKING:
    from mooring.cell.ouster_receiver import SweepMessage


@dataclass(frozen=True)
class SensorSweep:
    """One sweep of the capture: its ``scan`` (None if incomplete), its raw columns' times on the loop's
    clock ``t_columns_s`` (columns,) [s] (NaN for a column that never came), and its :class:`SensorNote`."""

    scan: Scan | None
    t_columns_s: np.ndarray
    note: SensorNote


class OusterSource:
    """A capture's sweeps in time order as the loop's :class:`~mooring.cell.run.FrameSource`."""

    def __init__(self, spec: str, meta: SensorMeta, loop: LoopConfig) -> None:
        self.spec, self.meta, self.loop = spec, meta, loop
        self.column_azimuth_rad = meta.column_azimuth_rad()
        self.sweeps = self._read(spec, meta)
        if not self.sweeps:
            raise SourceError(spec, "holds no lidar frame")

    @staticmethod
    def _read(spec: str, meta: SensorMeta) -> list[SensorSweep]:
        stream = FrameStream(capture_packets(spec, meta), meta, spec)
        tables = ScanTables.of(meta, "lidar")
        frames: list[tuple[AssembledFrame, int, float]] = []
        try:
            for frame in stream:
                frames.append((frame, stream.clock.offset_ns, stream.clock.spread_ns))
        except PerceptionError as exc:
            raise SourceError(spec, str(exc).rstrip(".")) from None
        if not frames:
            return []
        f0, off0, _ = frames[0]
        host0 = int(f0.timestamp_ns[f0.valid][0]) + off0 if f0.valid.any() else int(f0.host_first_last_ns()[0])
        sweeps = []
        for frame, offset, spread in frames:
            t_cols = np.where(frame.valid, (frame.timestamp_ns.astype(np.int64) + offset - host0) * 1e-9, np.nan)
            if not frame.valid.any():  # nothing valid came: the sweep's time is its last packet's arrival
                t_cols[-1] = (frame.host_first_last_ns()[1] - host0) * 1e-9
            first, last = frame.first_last_ns()
            note = SensorNote(
                frame.frame_id,
                frame.complete,
                "; ".join(frame.problems) or None,
                frame.valid_columns,
                first,
                last,
                offset,
                spread,
            )
            scan = lidar_scan(frame, meta, tables, f"{spec}#{frame.frame_id}") if frame.complete else None
            sweeps.append(SensorSweep(scan, t_cols, note))
        return sweeps

    @property
    def rate_hz(self) -> float:
        return self.meta.frame_rate_hz

    def plan(
        self, k: int, azimuth_rad: float | None, window: bool, half_deg: float | None = None
    ) -> PlannedFrame | None:
        if k >= len(self.sweeps):
            return None
        sweep = self.sweeps[k]
        t_cols = sweep.t_columns_s  # valid columns only: the scan's t field counts from the first of them
        t_first = float(np.nanmin(t_cols))
        t_ready = float(np.nanmax(t_cols))
        scan = sweep.scan
        if window and scan is not None:  # perception sees the window only, as live
            az = -0.5 * np.pi if azimuth_rad is None else azimuth_rad  # before a track: straight below (-y)
            half = self.loop.window_half_deg if half_deg is None else half_deg
            columns = window_columns(self.meta, self.column_azimuth_rad, az, half)
            t_ready = float(np.nanmax(t_cols[raw_columns(self.meta, columns)]))
            scan = window_of(scan, columns)

        def make(q_at: JointsAt) -> Frame:
            if scan is None:  # an incomplete sweep: FrameWork logs it unused (SensorNote), never detects on it
                raise SourceError(self.spec, f"frame {sweep.note.frame_id} is incomplete and has no scan")
            return Frame(scan, t_first, q_at, (0,))

        return PlannedFrame(t_first, t_ready, make, sweep.note)


def ouster_source(spec: str, meta_path: str, loop: LoopConfig) -> OusterSource:
    """The capture ``spec`` with its metadata; :class:`SourceError` naming what is wrong."""
    try:
        meta = load_meta(meta_path)
    except PerceptionError as exc:
        raise SourceError(meta_path, str(exc).rstrip(".")) from None
    return OusterSource(spec, meta, loop)


@dataclass(frozen=True)
class ReadySweep:
    """A live sweep (or its azimuth window) ready for perception: its scan in the shared sweep ring
    (``scan``; None if not to be used), its first valid column's time and the arrival of the packet that
    made it ready, both on the loop's clock [s], and the :class:`SensorNote`."""

    scan: SharedScan | None
    t_first_s: float
    t_ready_s: float
    note: SensorNote


RECEIVER_START_TIMEOUT_S = 60.0  # the receiver process's imports and set-up [s]
RECEIVER_BIND_TIMEOUT_S = 5.0  # from "listen" to its socket bound [s]


class LiveOusterSource:
    """``udp://HOST:PORT``: a receiver **process** (:mod:`mooring.cell.ouster_receiver`, started by
    :meth:`start`) takes the packets as they come (bound to that address only), assembles them and, in
    window mode, writes a sweep's window into the shared sweep ring (:mod:`mooring.cell.sweep_slots`) as
    soon as the raw columns of the azimuth window about the predicted bollard are in (the rest of the sweep
    is not waited for, nor decoded); otherwise at the sweep's end. Its messages (a few hundred bytes per
    sweep) are read here whenever the loop plans a frame. The loop's clock is the host's
    ``time.monotonic`` from the sensor's first packet (or :meth:`rebase`); each column time stamp maps into
    it through the online clock offset, and a sweep is ready at the arrival of the packet that completed its
    window. A sensor silent for ``timeout_s`` ends the source (``failure``: :class:`SensorSilent`): the loop
    aborts, and the cell exits 5. A pending sweep (not yet in) is planned as never ready until it is."""

    def __init__(
        self,
        spec: str,
        meta: SensorMeta,
        loop: LoopConfig,
        timeout_s: float,
        on_listening: Callable[[tuple[str, int]], None] | None = None,
    ) -> None:
        self.spec, self.meta, self.loop, self.timeout_s = spec, meta, loop, timeout_s
        self.rate_hz = meta.frame_rate_hz
        self.ready: list[ReadySweep] = []
        self.window = loop.window_processing
        self.half_deg = loop.window_half_deg
        self._failure: Exception | None = None  # SensorSilent, or the packets' refusal
        self.t0_ns = 0
        self.bound: list[tuple[str, int]] = []
        self.on_listening = on_listening
        self.heard = False  # the sensor's first packet came
        self._proc: Any = None
        self._conn: Any = None
        self._slots: SweepSlots | None = None
        self._control: Any = None
        self._asked: tuple[float | None, float] | None = None
        self._started = False  # the receiver process said it is ready
        self.worker_feed: Any = None  # the perception worker's early-sweep pipe, handed to the receiver

    def feed_worker(self, connection: Any) -> None:
        """Have the receiver (started after this) also send each complete sweep's slot straight to the
        perception worker on ``connection`` (:attr:`mooring.cell.sensor_worker.SweepProcessPerception.early_writer`;
        None: not)."""
        self.worker_feed = connection

    @property
    def failure(self) -> Exception | None:
        """What ended the sensor (silent past its timeout, refused packets, the receiver gone), or None."""
        self._drain()
        return self._failure

    def start(self, wait_for_sensor: bool = True) -> None:
        """Start the receiver process, listen, and wait for the sensor's first packet (at most its timeout):
        the loop's clock starts with it (a live attempt begins when the sensor is heard). ``wait_for_sensor``
        False: return once listening (the loop's clock is then set by :meth:`rebase`, e.g. at the
        controller's first cycle)."""
        import multiprocessing

        from mooring.cell.ouster_receiver import ReceiverArgs, ReceiverControl, serve

        ctx = multiprocessing.get_context("spawn")  # the parent has threads and sockets: no fork
        self._slots = SweepSlots.create(self.meta.beams * self.meta.columns)
        self._control = ReceiverControl.create(ctx, self.half_deg)
        self._conn, child = ctx.Pipe()
        args = ReceiverArgs(self.spec, self.meta.source, self.timeout_s, self.window, self._slots.spec)
        self._proc = ctx.Process(
            target=serve, args=(child, args, self._control.array, self.worker_feed), name="ouster-receiver"
        )
        self._proc.daemon = True
        self._proc.start()
        child.close()
        self._await(lambda: self._started, RECEIVER_START_TIMEOUT_S)
        if self._failure is None and not self._started:
            self._failure = OusterError(
                self.spec, f"'s receiver process did not start in {RECEIVER_START_TIMEOUT_S:g} s"
            )
        if self._failure is None:
            self._conn.send("listen")
            self._await(lambda: bool(self.bound), RECEIVER_BIND_TIMEOUT_S)
            if self._failure is None and not self.bound:
                self._failure = OusterError(self.spec, f"was not listened on within {RECEIVER_BIND_TIMEOUT_S:g} s")
        if self.on_listening is not None and self.bound:
            self.on_listening(self.bound[0])
        if not wait_for_sensor:
            return
        self._await(lambda: self.heard, self.timeout_s + 0.5)  # (a silent sensor: the failure is set by then)
        if not self.t0_ns:
            self.t0_ns = time.monotonic_ns()

    def _await(self, done: Callable[[], bool], timeout_s: float) -> None:
        """Read the receiver's messages until ``done()``, a failure, or ``timeout_s`` [s]."""
        deadline = time.monotonic() + timeout_s
        while not done() and self._failure is None and (left := deadline - time.monotonic()) > 0:
            self._drain(min(left, 0.05))

    @property
    def connection(self) -> Any:
        """The receiver's pipe (readable when it has sent something), or None before :meth:`start`."""
        return self._conn

    def drain(self) -> None:
        """Take in what the receiver has sent (never waits)."""
        self._drain()

    def _drain(self, wait_s: float = 0.0) -> None:
        """Take in the receiver's messages (waiting at most ``wait_s`` [s] for the first)."""
        conn = self._conn
        if conn is None:
            return
        try:
            while conn.poll(wait_s):
                wait_s = 0.0
                kind, body = conn.recv()
                self._take(kind, body)
        except (EOFError, OSError):
            self._conn = None
            conn.close()
            if self._failure is None:
                self._proc.join(0.1)
                self._failure = OusterError(self.spec, f"'s receiver process ended (exit {self._proc.exitcode})")

    def _take(self, kind: str, body: Any) -> None:
        from mooring.cell.ouster_receiver import failure_of

        if kind == "sweep":
            self._ready(body)
        elif kind == "first":
            self.heard = True
            if not self.t0_ns:  # (not yet rebased onto the controller's first cycle)
                self.t0_ns = int(body)
        elif kind == "ready":
            self._started = True
        elif kind == "bound":
            self.bound.append((str(body[0]), int(body[1])))
        elif kind == "failed":
            self._failure = failure_of(body, self.spec)

    def _ready(self, m: SweepMessage) -> None:
        note = m.note
        assert self._slots is not None
        scan = None
        if note.complete and m.ref is not None:
            scan = SharedScan(self._slots.spec, m.ref, m.width, m.height, m.source)
        first, arrival = note.t_first_ns, note.host_ready_ns
        t_first = (first + note.clock_offset_ns - self.t0_ns) * 1e-9 if first else (arrival - self.t0_ns) * 1e-9
        self.ready.append(ReadySweep(scan, t_first, (arrival - self.t0_ns) * 1e-9, note))

    def rebase(self, t0_ns: int) -> None:
        """Put the loop's clock's zero at ``t0_ns`` [ns, ``time.monotonic_ns``] (the EGM loop's first
        cycle); the sweeps already in move with it (those from before it have negative times)."""
        self._drain()
        d = (t0_ns - self.t0_ns) * 1e-9 if self.t0_ns else 0.0
        self.ready = [dataclasses.replace(r, t_first_s=r.t_first_s - d, t_ready_s=r.t_ready_s - d) for r in self.ready]
        self.t0_ns = t0_ns

    def close(self) -> None:
        """Stop the receiver (asked, then terminated) and remove the sweep ring; idempotent."""
        if self._proc is not None:
            self._drain()
            self._control.stop()  # it ends at its next packet, else it is terminated
            self._proc.join(timeout=0.2)
            if self._proc.is_alive():
                self._proc.terminate()
                self._proc.join(timeout=1.0)
            self._proc = None
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        if self._slots is not None:
            self._slots.close()
            self._slots = None

    def _ask(self, azimuth_rad: float | None, half_deg: float) -> None:
        """Tell the receiver the window for the next sweep (only when it changes)."""
        asked = (azimuth_rad, half_deg)
        if self._control is not None and asked != self._asked:
            self._control.set_window(*asked)
            self._asked = asked

    def plan(
        self, k: int, azimuth_rad: float | None, window: bool, half_deg: float | None = None
    ) -> PlannedFrame | None:
        from mooring.cell.frames import PerceptionFailed

        self._drain()
        self._ask(azimuth_rad, self.half_deg if half_deg is None else half_deg)
        sweep = self.ready[k] if k < len(self.ready) else None
        if sweep is None:
            if self._failure is not None:
                raise PerceptionFailed(f"the sensor at {self.spec} failed: {self._failure}")
            return PlannedFrame(np.inf, np.inf, _never, None)  # not yet in: planned again next cycle
        shared, t_first, slots = sweep.scan, sweep.t_first_s, self._slots

        def make(q_at: JointsAt) -> Frame:
            if shared is None or slots is None:
                raise SourceError(self.spec, f"frame {sweep.note.frame_id} is incomplete and has no scan")
            try:
                scan = shared.scan(slots)
            except SweepOverwritten as exc:
                raise SourceError(self.spec, f"frame {sweep.note.frame_id}: {exc}") from None
            return Frame(scan, t_first, q_at, shared.pixel_shift)

        return PlannedFrame(t_first, sweep.t_ready_s, make, sweep.note, shared)


def _never(q_at: JointsAt) -> Frame:
    raise SourceError("udp", "a sweep not yet received cannot be made")


SERVICE_S = 0.001  # between two cycles the live loop looks for ready sweeps and answers at least this often [s]


@dataclass
class SensorRun:
    """A live sensor run: the loop's ``result`` and how late its cycles ran against the wall clock [ms]."""

    result: RunResult
    late_ms: list[float]
    failure: Exception | None = None  # the sensor's end while the loop ran (silent, refused packets)


def run_sensor_loop(
    app: MooringPipeline,
    source: LiveOusterSource,
    loop: LoopConfig,
    tracker_config: TrackerConfig,
    method: str,
    q_start: np.ndarray,
    sink: SetpointSink | None = None,
    perception: Perception | None = None,
    frames_at_start: bool = False,
) -> SensorRun:
    """The loop on the wall clock, one step every ``dt_s`` from the source's start (perception on
    ``perception``, e.g. :class:`~mooring.cell.sensor_worker.SweepProcessPerception`, default a worker
    thread, :class:`~mooring.cell.warmup.WarmThreadPerception`; the newest sweep first; either warmed up
    before the sensor is listened to, its times in the result's ``warm_up_ms``), each sample to ``sink`` (default: a dry run), until the arm is back at
    rest. A loop that falls behind the wall clock steps at once (its lateness is logged, never skipped). The
    heap built so far is kept out of the cyclic collector while it runs (``mooring.cell.live.frozen_heap``).

    ``frames_at_start``: the sweeps were taken with the arm at ``q_start`` whatever it does now (a replayed
    recording, e.g. :mod:`mooring.cell.sensor_bench`'s, whose scene was made from that pose): they are
    mapped into the base frame through ``q_start`` (the loop's ``recorded_joints``), so the recorded
    bollard stands still in the base frame while the arm moves, instead of moving with the arm."""
    import select
    import time

    from mooring.cell.live import frozen_heap
    from mooring.cell.run import CellLoop
    from mooring.cell.sinks import DryRun
    from mooring.cell.warmup import WarmThreadPerception

    sink = sink or DryRun()
    if perception is None:
        perception = WarmThreadPerception(app, method, source.meta.source, loop, q_start)
    warmed = getattr(perception, "warm_up", None)
    late: list[float] = []
    sink.open()
    try:
        with (
            CellLoop(
                app, source, loop, tracker_config, method, q_start, frames_at_start, live=True, perception=perception
            ) as cell,
            frozen_heap(),  # no full collection of the models' heap (90 ms here) on the loop's or receiver's path
        ):
            # between cycles the loop sleeps until the receiver or the worker process sends something (a
            # sweep in, an answer back: no polling period on the latency's path), at most SERVICE_S
            worker = getattr(perception, "connection", None)
            source.feed_worker(getattr(perception, "early_writer", None))  # the worker detects sweeps ahead
            try:
                source.start()  # (inside: its receiver process and sweep ring are closed whatever happens)
                dt_ns, k = int(round(loop.dt_s * 1e9)), 0
                while True:
                    due = source.t0_ns + k * dt_ns
                    while (wait := due - time.monotonic_ns()) > 0:  # between cycles: sweeps in, answers out
                        cell.service((time.monotonic_ns() - source.t0_ns) * 1e-9)
                        source.drain()  # (nothing left unread to wake the wait at once)
                        pipes = [c for c in (source.connection, worker if cell.perception_ok else None) if c]
                        if pipes:  # (select: a microsecond timeout; connection.wait's poll rounds up to 1 ms)
                            select.select(pipes, [], [], min(wait * 1e-9, SERVICE_S))
                        else:
                            time.sleep(min(wait * 1e-9, SERVICE_S))
                    late.append((time.monotonic_ns() - due) * 1e-6)
                    # the sweeps in by now go to perception even when the loop runs late (fused, as ever,
                    # once the loop's clock has passed their arrival)
                    cell.service((time.monotonic_ns() - source.t0_ns) * 1e-9)
                    sample = cell.step()
                    if sample is None:
                        break
                    sink.send(sample.t_s, sample.q, sample.qd)
                    k += 1
            finally:
                failure = source.failure  # what ended the sensor while the loop ran (not its closing)
                source.close()
    finally:
        sink.close()
    result = cell.result()
    result.warm_up_ms = [] if warmed is None else list(warmed.ms)
    return SensorRun(result, late, failure)


def live_ouster_source(
    spec: str,
    meta_path: str,
    loop: LoopConfig,
    timeout_s: float,
    on_listening: Callable[[tuple[str, int]], None] | None = None,
) -> LiveOusterSource:
    """A live sensor at ``udp://HOST:PORT`` with its metadata; :class:`SourceError` naming what is wrong."""
    from perception.ouster.sources import parse_udp

    if not 0.05 <= timeout_s <= 60.0:
        raise SourceError(spec, f"--sensor-timeout {timeout_s:g} must be within 0.05-60 s")
    try:
        parse_udp(spec)
        meta = load_meta(meta_path)
    except (PerceptionError, ValueError) as exc:
        raise SourceError(meta_path, str(exc).rstrip(".")) from None
    return LiveOusterSource(spec, meta, loop, timeout_s, on_listening)
