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
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mooring.cell.config import LoopConfig, TrackerConfig
from mooring.cell.errors import SourceError
from mooring.cell.frames import Frame, JointsAt, Perception, PlannedFrame, SensorNote
from mooring.cell.run import RunResult
from mooring.cell.sinks import SetpointSink
from mooring.pipeline import MooringPipeline
from perception.errors import PerceptionError
from perception.ouster.frames import AssembledFrame, ScanTables, lidar_scan
from perception.ouster.meta import SensorMeta, load_meta
from perception.ouster.sources import FrameStream, capture_packets
from perception.scan import Scan


@dataclass(frozen=True)
class SensorSweep:
    """One sweep of the capture: its ``scan`` (None if incomplete), its raw columns' times on the loop's
    clock ``t_columns_s`` (columns,) [s] (NaN for a column that never came), and its :class:`SensorNote`."""

    scan: Scan | None
    t_columns_s: np.ndarray
    note: SensorNote


def window_columns(meta: SensorMeta, column_azimuth_rad: np.ndarray, azimuth_rad: float, half_deg: float) -> np.ndarray:
    """Destaggered columns whose azimuth [rad] (lidar frame) is within ``half_deg`` of ``azimuth_rad``, in
    column order round the window (across the image's wrap: ..., 1022, 1023, 0, 1, ...)."""
    d = np.angle(np.exp(1j * (column_azimuth_rad - azimuth_rad)))
    cols = np.flatnonzero(np.abs(d) <= np.radians(half_deg))
    if cols.size == 0:
        return cols
    w = meta.columns
    centre = int(np.argmin(np.abs(d)))
    return cols[np.argsort((cols - centre + w // 2) % w)]


def window_of(scan: Scan, columns: np.ndarray) -> Scan:
    """The destaggered ``columns`` of a column-major sweep, in that order, as a narrower organised scan (its
    ``t`` still from the sweep's first column)."""
    points = scan.points.reshape(scan.width, scan.height)[np.asarray(columns, np.int64)].reshape(-1)
    return Scan(points=points, width=len(columns), height=scan.height, order="column-major", source=scan.source)


def raw_columns(meta: SensorMeta, columns: np.ndarray) -> np.ndarray:
    """The raw (packet) columns that hold the destaggered ``columns`` on any row: ``(c - shift[r]) % w``."""
    shift = np.unique(np.asarray(meta.pixel_shift, np.int64))
    return np.unique((np.asarray(columns)[None, :] - shift[:, None]) % meta.columns)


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

    def plan(self, k: int, azimuth_rad: float | None, window: bool) -> PlannedFrame | None:
        if k >= len(self.sweeps):
            return None
        sweep = self.sweeps[k]
        t_cols = sweep.t_columns_s  # valid columns only: the scan's t field counts from the first of them
        t_first = float(np.nanmin(t_cols))
        t_ready = float(np.nanmax(t_cols))
        scan = sweep.scan
        if window and scan is not None:  # perception sees the window only, as live
            az = -0.5 * np.pi if azimuth_rad is None else azimuth_rad  # before a track: straight below (-y)
            half = self.loop.window_half_deg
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
    """A live sweep (or its azimuth window) ready for perception: the ``scan`` (None if not to be used),
    its first valid column's time and the arrival of the packet that made it ready, both on the loop's
    clock [s], and the :class:`SensorNote`."""

    scan: Scan | None
    t_first_s: float
    t_ready_s: float
    note: SensorNote


class LiveOusterSource:
    """``udp://HOST:PORT``: a receiver thread takes the packets as they come (bound to that address only),
    assembles them and, in window mode, hands the loop a sweep as soon as the raw columns of the azimuth
    window about the predicted bollard are in (the rest of the sweep is not waited for); otherwise at the
    sweep's end. The loop's clock is the host's ``time.monotonic`` from :meth:`start`; each column time
    stamp maps into it through the online clock offset, and a sweep is ready at the arrival of the packet
    that completed its window. A sensor silent for ``timeout_s`` ends the source (``silent``): the loop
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
        self.column_azimuth_rad = meta.column_azimuth_rad()
        self.tables = ScanTables.of(meta, "lidar")  # the window's points straight into the lidar frame
        self.rate_hz = meta.frame_rate_hz
        self.ready: list[ReadySweep] = []
        self.lock = threading.Lock()
        self.azimuth_rad: float | None = None
        self.window = loop.window_processing
        self.failure: Exception | None = None  # SensorSilent, or the packets' refusal
        self.t0_ns = 0
        self.thread = threading.Thread(target=self._receive, name="ouster-receiver", daemon=True)
        self.stop = threading.Event()
        self.bound: list[tuple[str, int]] = []
        self.on_listening = on_listening
        self.listening = threading.Event()
        self.first_packet = threading.Event()

    def start(self, wait_for_sensor: bool = True) -> None:
        """Start listening and wait for the sensor's first packet (at most its timeout): the loop's clock
        starts with it (a live attempt begins when the sensor is heard). ``wait_for_sensor`` False: return
        once listening (the loop's clock is then set by :meth:`rebase`, e.g. at the controller's first cycle)."""
        self.thread.start()
        self.listening.wait(timeout=2.0)
        if self.on_listening is not None and self.bound:
            self.on_listening(self.bound[0])
        if not wait_for_sensor:
            return
        self.first_packet.wait(timeout=self.timeout_s + 0.5)  # (a silent sensor: the failure is set by then)
        with self.lock:
            if not self.t0_ns:
                self.t0_ns = time.monotonic_ns()

    def rebase(self, t0_ns: int) -> None:
        """Put the loop's clock's zero at ``t0_ns`` [ns, ``time.monotonic_ns``] (the EGM loop's first
        cycle); the sweeps already in move with it (those from before it have negative times)."""
        with self.lock:
            d = (t0_ns - self.t0_ns) * 1e-9 if self.t0_ns else 0.0
            self.ready = [
                dataclasses.replace(r, t_first_s=r.t_first_s - d, t_ready_s=r.t_ready_s - d) for r in self.ready
            ]
            self.t0_ns = t0_ns

    def close(self) -> None:
        self.stop.set()  # the receiver (a daemon thread) ends at its next packet or its socket's timeout
        self.thread.join(timeout=0.2)

    def _window(self, azimuth_rad: float | None) -> tuple[np.ndarray, np.ndarray]:
        """The window's destaggered columns (in order) and the raw columns that hold them."""
        az = -0.5 * np.pi if azimuth_rad is None else azimuth_rad
        cols = window_columns(self.meta, self.column_azimuth_rad, az, self.loop.window_half_deg)
        return cols, raw_columns(self.meta, cols)

    def _receive(self) -> None:
        from perception.ouster.sources import FrameStream, udp_packets

        def bound(address: tuple[str, int]) -> None:
            self.bound.append(address)
            self.listening.set()

        stream = FrameStream(udp_packets(self.spec, self.timeout_s, bound), self.meta, self.spec)
        asm, clock = stream.assembler, stream.clock
        emitted: set[int] = set()
        cols, raw = self._window(None)
        try:
            for packet in stream.packets:
                if self.stop.is_set():
                    return
                if not self.first_packet.is_set():
                    with self.lock:
                        if not self.t0_ns:  # (not yet rebased onto the controller's first cycle)
                            self.t0_ns = packet.host_ns
                    self.first_packet.set()
                for frame in asm.add(packet.payload, packet.host_ns, packet.where):
                    if frame.frame_id not in emitted:  # not used as a window: the whole sweep
                        self._emit(frame, packet.host_ns, clock.offset_ns, clock.spread_ns)
                    emitted.discard(frame.frame_id)
                if asm.last_stamp_ns is not None:
                    clock.update(asm.last_stamp_ns, packet.host_ns)
                cur = asm.current
                if self.window and cur is not None and cur.frame_id not in emitted:
                    with self.lock:
                        cols, raw = self._window(self.azimuth_rad)
                    if cur.seen[raw].all():
                        emitted.add(cur.frame_id)
                        snap = _snapshot(asm.fill(cur), raw)
                        self._emit(snap, packet.host_ns, clock.offset_ns, clock.spread_ns, cols)
        except Exception as exc:  # SensorSilent, or packets refused (another sensor, corrupt): ends the source
            self.failure = exc
            self.first_packet.set()

    def _emit(
        self,
        frame: AssembledFrame,
        arrival_ns: int,
        offset_ns: int,
        spread_ns: float,
        columns: np.ndarray | None = None,
    ) -> None:
        """Queue a sweep for the loop: the whole one, or (``columns``) its window as a narrower image."""
        first, last = frame.first_last_ns()
        note = SensorNote(
            frame.frame_id, frame.complete, "; ".join(frame.problems) or None, frame.valid_columns,
            first, last, offset_ns, spread_ns,
        )  # fmt: skip
        scan = None
        if frame.complete:
            scan = lidar_scan(frame, self.meta, self.tables, f"{self.spec}#{frame.frame_id}", columns)
        note = dataclasses.replace(note, host_ready_ns=int(arrival_ns), host_decoded_ns=time.monotonic_ns())
        with self.lock:  # (the clock's zero may move: rebase)
            t_first = (first + offset_ns - self.t0_ns) * 1e-9 if first else (arrival_ns - self.t0_ns) * 1e-9
            self.ready.append(ReadySweep(scan, t_first, (arrival_ns - self.t0_ns) * 1e-9, note))

    def plan(self, k: int, azimuth_rad: float | None, window: bool) -> PlannedFrame | None:
        from mooring.cell.frames import PerceptionFailed

        with self.lock:
            self.azimuth_rad = azimuth_rad
            sweep = self.ready[k] if k < len(self.ready) else None
        if sweep is None:
            if self.failure is not None:
                raise PerceptionFailed(f"the sensor at {self.spec} failed: {self.failure}")
            return PlannedFrame(np.inf, np.inf, _never, None)  # not yet in: planned again next cycle
        scan, t_first = sweep.scan, sweep.t_first_s

        def make(q_at: JointsAt) -> Frame:
            if scan is None:
                raise SourceError(self.spec, f"frame {sweep.note.frame_id} is incomplete and has no scan")
            return Frame(scan, t_first, q_at, (0,))

        return PlannedFrame(t_first, sweep.t_ready_s, make, sweep.note)


def _never(q_at: JointsAt) -> Frame:
    raise SourceError("udp", "a sweep not yet received cannot be made")


def _snapshot(frame: AssembledFrame, raw: np.ndarray) -> AssembledFrame:
    """A copy of a sweep in progress holding only the window's raw columns (the rest no-returns), complete
    if those came, valid, once and in order and nothing went wrong before."""
    import copy

    snap = copy.copy(frame)
    keep = np.zeros(frame.valid.shape, bool)
    keep[raw] = True
    snap.valid = frame.valid & keep
    snap.seen = frame.seen & keep
    snap.range_mm = np.where(snap.valid[None, :], frame.range_mm, 0).astype(np.uint32)
    snap.problems = list(frame.problems)
    if not frame.valid[raw].all():
        snap.problems.append(f"the sensor marked {int((~frame.valid[raw]).sum())} of the window's columns invalid")
    return snap


SERVICE_S = 0.001  # between two cycles the live loop hands over ready sweeps and collects answers this often [s]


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
            source.start()
            try:
                dt_ns, k = int(round(loop.dt_s * 1e9)), 0
                while True:
                    due = source.t0_ns + k * dt_ns
                    while (wait := due - time.monotonic_ns()) > 0:  # between cycles: sweeps in, answers out
                        cell.service((time.monotonic_ns() - source.t0_ns) * 1e-9)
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
