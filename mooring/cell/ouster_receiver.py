"""The live sensor's receiver in its own process: packets in, each sweep's azimuth window out, as it comes.

Why a process: on a thread beside the loop's, every packet (640 a second on an OS-1-128 at 10 Hz) and
every window's scan waited for the interpreter's lock the loop's thread held through its 4 ms cycles, and
the loop waited for the receiver's: ``python -m mooring.cell.sensor_bench``'s ``decode`` stage (the
packet's arrival to the window's scan queued) was 7.7-8.5 ms median for about 1 ms of work (docs/sensor.md).

What it does per packet (:func:`receive`): assemble it (:class:`perception.ouster.frames.FrameAssembler`:
the headers checked and book-kept), update the clock offset, and, in window mode, decode at once the
channel fields of a packet that holds one of the window's raw columns (the others are never decoded) and
project its points straight into the lidar frame through the sensor's tables, **into a slot of the shared
sweep ring** (:mod:`mooring.cell.sweep_slots`; :class:`WindowProjection`); once the window's raw columns
are all in, its ``t`` field is written, and a small message tells the loop's process (the frame's note, the arrival of the packet that completed the
window, the slot). The rest of that sweep's fields are then dropped, not decoded. The window follows the
loop: its predicted azimuth and half-width are read, at every packet, from a small shared array the
loop's process writes (:class:`ReceiverControl`). A sweep that ends before its window was used (the
window holds the sweep's last column, or the sweep is incomplete) is sent as it ended: its window if that
came, else incomplete (never used). A complete sweep's slot is also sent, first, straight to the
perception worker when the loop handed the receiver the worker's pipe (``to_worker``: the worker detects
on it ahead of the loop's job, :mod:`mooring.cell.sensor_worker`).

The parent is :class:`mooring.cell.ouster.LiveOusterSource`.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from mooring.cell.sensor_note import SensorNote
from mooring.cell.sensor_window import Window, WindowCache, window_view
from mooring.cell.sweep_slots import SharedScan, SlotRef, SlotsSpec, SweepSlots
from perception.ouster.errors import OusterError, OusterMetaError, OusterPacketError, SensorSilent
from perception.ouster.frames import AssembledFrame, ScanTables, lidar_scan
from perception.ouster.meta import SensorMeta
from perception.ouster.sources import FrameStream, Packet

_ERRORS: dict[str, type[OusterError]] = {
    c.__name__: c for c in (OusterError, OusterMetaError, OusterPacketError)
}  # fmt: skip


@dataclass(frozen=True)
class ReceiverArgs:
    """What the receiver process is given: the ``udp://HOST:PORT`` to listen on, the metadata file, the
    silence timeout [s], window mode, and the sweep ring to write into."""

    spec: str
    meta_path: str
    timeout_s: float
    window: bool
    slots: SlotsSpec


@dataclass(frozen=True)
class SweepMessage:
    """A sweep ready for the loop: the sensor's word on it (``note``: frame id, completeness and the
    problem, valid columns, first and last valid column time stamps [ns, sensor clock], the clock offset
    and spread [ns], the arrival of the packet that made it ready and when its scan was written [ns,
    ``time.monotonic_ns``], the columns written), and, if complete, where the scan is (``ref``) and its
    layout."""

    note: SensorNote
    ref: SlotRef | None
    width: int
    height: int
    source: str


class ReceiverControl:
    """The window the loop asks for, shared with the receiver process: ``[stop, has azimuth, azimuth
    [rad], half-width [deg]]`` in a locked shared array (made in the parent, handed to the child)."""

    def __init__(self, array: Any) -> None:
        self.array = array

    @staticmethod
    def create(ctx: Any, half_deg: float) -> ReceiverControl:
        return ReceiverControl(ctx.Array("d", [0.0, 0.0, 0.0, float(half_deg)]))

    def set_window(self, azimuth_rad: float | None, half_deg: float) -> None:
        with self.array.get_lock():
            self.array[1] = 0.0 if azimuth_rad is None else 1.0
            self.array[2] = 0.0 if azimuth_rad is None else float(azimuth_rad)
            self.array[3] = float(half_deg)

    def window(self) -> tuple[float | None, float]:
        with self.array.get_lock():
            has, az, half = self.array[1], self.array[2], self.array[3]
        return (az if has else None), half

    def stop(self) -> None:
        self.array[0] = 1.0

    @property
    def stopped(self) -> bool:
        return bool(self.array[0])


def failure_message(exc: BaseException) -> tuple[str, str, Any]:
    """An exception of the receiver as plain values for the pipe (:func:`failure_of` rebuilds it)."""
    if isinstance(exc, SensorSilent):
        return ("SensorSilent", exc.source, exc.timeout_s)
    if isinstance(exc, OusterError) and type(exc).__name__ in _ERRORS:
        return (type(exc).__name__, exc.source, exc.problem)
    return ("other", "", f"{type(exc).__name__}: {exc}")


def failure_of(message: tuple[str, str, Any], spec: str) -> Exception:
    kind, source, detail = message
    if kind == "SensorSilent":
        return SensorSilent(source, float(detail))
    if kind in _ERRORS:
        return _ERRORS[kind](source, str(detail))
    return OusterError(spec, f"'s receiver failed ({detail})")


class WindowProjection:
    """A sweep's window projected into its ring slot **as its packets come** (the points of each raw column
    once it is decoded), so that at the window's last packet only that packet's columns are left (and the
    ``t`` field, which counts from the window's first valid column): the same points as
    :func:`perception.ouster.frames.lidar_scan` of the whole window then, value for value, without its
    whole projection on the latency's path (about 1 ms live). For one sweep (``frame_id``) and one
    ``window``; started again if either changes."""

    def __init__(self, tables: ScanTables, frame_id: int, window: Window, out: np.ndarray) -> None:
        self.tables, self.frame_id, self.window = tables, frame_id, window
        runs = tables.points_of(window.columns)
        self.k = np.concatenate([np.arange(r.start, r.stop) for r in runs])  # the tables' points, scan order
        self.src = tables.src[self.k]  # their staggered pixels
        self.src_column = tables.src_column[self.k]  # their raw columns
        self.points = out[: self.k.size]
        self.done = np.zeros(tables.src_column.max() + 1, bool)  # raw columns projected

    def add(self, frame: AssembledFrame) -> None:
        """Project the window's points of the raw columns decoded since the last call (``frame.seen``)."""
        new = frame.seen & self.window.raw_mask & ~self.done
        if not new.any():
            return
        self.done |= new
        idx = np.flatnonzero(new[self.src_column])
        t, k, src = self.tables, self.k[idx], self.src[idx]
        rng = frame.range_mm.reshape(-1)[src]
        r = rng.astype(np.float32)
        hit = (rng > 0).astype(np.float32)
        v, o = np.empty(idx.size, np.float32), np.empty(idx.size, np.float32)
        pts = self.points
        for i, name in enumerate("xyz"):  # as tables_scan: direction * range + offset (0 0 0: no return)
            np.multiply(t.direction[i, k], r, out=v)
            np.multiply(t.offset[i, k], hit, out=o)
            v += o
            v += np.float32(0.0)
            pts[name][idx] = v
        pts["intensity"][idx] = frame.signal.reshape(-1)[src]
        pts["reflectivity"][idx] = frame.reflectivity.reshape(-1)[src]
        pts["ring"][idx] = t.ring[k]
        pts["noise"][idx] = frame.near_ir.reshape(-1)[src]
        pts["range"][idx] = rng

    def complete(self, view: AssembledFrame) -> bool:
        """Whether every raw column of the window was projected (then only ``t`` is left)."""
        return bool(self.done[self.window.raw].all()) and view.frame_id == self.frame_id

    def finish(self, view: AssembledFrame) -> int:
        """Write the ``t`` field (from the window view's first valid column, as ``tables_scan``); the points."""
        t0 = view.first_last_ns()[0]
        t_cols = np.where(view.valid, view.timestamp_ns.astype(np.int64) - t0, 0).astype(np.uint32)
        self.points["t"] = t_cols[self.src_column]
        return int(self.k.size)


class SweepWriter:
    """Writes a sweep's scan (whole or its window) into the ring and makes its :class:`SweepMessage`; a
    window projected as it came (:meth:`projection`) is only finished."""

    def __init__(self, meta: SensorMeta, spec: str, slots: SweepSlots) -> None:
        self.meta, self.spec, self.slots = meta, spec, slots
        self.tables = ScanTables.of(meta, "lidar")  # the points straight into the lidar frame
        self.seq = 0
        self._projection: WindowProjection | None = None

    def projection(self, frame: AssembledFrame, window: Window) -> WindowProjection:
        """The projection into the next slot of ``frame``'s ``window`` (started again for another sweep or
        window; the slot is marked being written)."""
        p = self._projection
        if p is None or p.frame_id != frame.frame_id or p.window is not window:
            p = self._projection = WindowProjection(self.tables, frame.frame_id, window, self.slots.writable(self.seq))
        return p

    def message(
        self, frame: AssembledFrame, arrival_ns: int, offset_ns: int, spread_ns: float, columns: np.ndarray | None
    ) -> SweepMessage:
        first, last = frame.first_last_ns()
        ref, width, height = None, 0, 0
        source = f"{self.spec}#{frame.frame_id}"
        projected, self._projection = self._projection, None
        if frame.complete:
            if (
                projected is not None
                and columns is not None
                and projected.complete(frame)
                and (projected.window.columns is columns)
            ):
                n = projected.finish(frame)
                width, height = columns.size, self.meta.beams
            else:
                out = self.slots.writable(self.seq)
                scan = lidar_scan(frame, self.meta, self.tables, source, columns, out=out)
                n, width, height = scan.points.size, scan.width, scan.height
            ref = self.slots.publish(self.seq, n)
            self.seq += 1
        note = SensorNote(
            frame.frame_id, frame.complete, "; ".join(frame.problems) or None, frame.valid_columns, first, last,
            int(offset_ns), float(spread_ns), host_ready_ns=int(arrival_ns), host_decoded_ns=time.monotonic_ns(),
            window_columns=width,
        )  # fmt: skip
        return SweepMessage(note, ref, width, height, source)


def receive(
    packets: Iterator[Packet],
    meta: SensorMeta,
    spec: str,
    window: bool,
    asked: Callable[[], tuple[float | None, float]],
    writer: SweepWriter,
    send: Callable[[tuple[str, Any]], None],
    stopped: Callable[[], bool] = lambda: False,
    to_worker: Callable[[Any], None] | None = None,
) -> None:
    """The receiver's loop (see the module doc): ``asked()`` gives the window (azimuth [rad] or None,
    half-width [deg]); ``send`` gets ``("first", arrival_ns)`` at the first packet and ``("sweep",
    SweepMessage)`` per sweep; ``to_worker``, if given, each complete sweep's slot
    (:class:`~mooring.cell.sweep_slots.SharedScan`) just before. Ends when ``stopped()``; raises what the
    packets raise (silent, refused)."""

    def out(msg: SweepMessage) -> None:
        if to_worker is not None and msg.ref is not None:
            try:
                to_worker(SharedScan(writer.slots.spec, msg.ref, msg.width, msg.height, msg.source))
            except OSError:  # the worker is gone: the loop's job for the sweep says so
                pass
        send(("sweep", msg))

    stream = FrameStream(packets, meta, spec)
    asm, clock = stream.assembler, stream.clock
    windows = WindowCache(meta)
    emitted: set[int] = set()  # sweeps whose window was sent
    first = True
    for packet in stream.packets:
        if stopped():
            return
        if first:
            send(("first", packet.host_ns))
            first = False
        ended = asm.add(packet.payload, packet.host_ns, packet.where)
        win: Window | None = windows.get(*asked()) if window else None
        for frame in ended:
            if frame.frame_id in emitted:
                emitted.discard(frame.frame_id)
                continue
            if win is None:  # the whole sweep
                msg = writer.message(frame, packet.host_ns, clock.offset_ns, clock.spread_ns, None)
            else:  # ended before its window was sent: its window as it came
                writer.projection(frame, win).add(frame)  # (its last packets: decoded as it ended)
                view = window_view(frame, win)
                msg = writer.message(view, packet.host_ns, clock.offset_ns, clock.spread_ns, win.columns)
            out(msg)
        if asm.last_stamp_ns is not None:
            clock.update(asm.last_stamp_ns, packet.host_ns)
        cur = asm.current
        if win is not None and cur is not None and cur.frame_id not in emitted:
            asm.fill(cur, win.raw_mask)  # the window's packets decoded, and projected, as they come
            writer.projection(cur, win).add(cur)
            if cur.seen[win.raw].all():
                emitted.add(cur.frame_id)
                view = window_view(cur, win)
                out(writer.message(view, packet.host_ns, clock.offset_ns, clock.spread_ns, win.columns))
                asm.drop_fields(cur)  # the rest of the sweep is not decoded


def serve(conn: Connection, args: ReceiverArgs, control_array: Any, worker: Connection | None = None) -> None:
    """The receiver process's main: attach, say ready, wait for ``"listen"``, then receive until stopped
    (the parent also terminates it), the sensor is silent or its packets are refused (sent as
    ``("failed", ...)``, :func:`failure_message`); ``worker``: the perception worker's early-sweep pipe."""
    from perception.ouster.meta import load_meta
    from perception.ouster.sources import udp_packets

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops it
    control = ReceiverControl(control_array)
    try:
        meta = load_meta(args.meta_path)
        slots = SweepSlots.attach(args.slots)
        writer = SweepWriter(meta, args.spec, slots)
    except Exception as exc:
        conn.send(("failed", failure_message(exc)))
        return
    conn.send(("ready", None))
    try:
        if conn.recv() != "listen":
            return
    except (EOFError, OSError):
        return

    def bound(address: tuple[str, int]) -> None:
        conn.send(("bound", tuple(address)))

    try:
        packets = udp_packets(args.spec, args.timeout_s, bound)
        to_worker = None if worker is None else worker.send
        receive(
            packets, meta, args.spec, args.window, control.window, writer, conn.send, lambda: control.stopped, to_worker
        )
    except Exception as exc:  # silent, refused packets, or the socket: the loop aborts on it
        try:
            conn.send(("failed", failure_message(exc)))
        except OSError:
            pass
