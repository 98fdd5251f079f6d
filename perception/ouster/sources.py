"""Ouster frames from a capture (``.pcap``) or live from ``udp://HOST:PORT``, and the sensor's clock.

:func:`open_packets` gives the lidar packets of either source with their arrival time on the host's
clock; :class:`FrameStream` assembles them into frames (:mod:`perception.ouster.frames`) and estimates
the sensor-to-host clock offset online (:class:`ClockOffset`). A live source that stays silent for
``timeout_s`` raises :class:`SensorSilent`. The listener binds the given address only (for a real
sensor: the host address its ``udp_dest`` names; the tests: 127.0.0.1).
"""

from __future__ import annotations

import socket
import struct
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np

from perception.ouster.errors import OusterError, OusterPacketError, SensorSilent
from perception.ouster.frames import AssembledFrame, FrameAssembler, ScanTables, lidar_scan
from perception.ouster.meta import SensorMeta
from perception.ouster.pcap import read_datagrams
from perception.scan import Scan

DEFAULT_LIDAR_PORT = 7502  # the sensor's default lidar UDP port (metadata without config.udp_port_lidar)
RECV_BYTES = 65_536
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)  # Linux's value; Python does not always export it


@dataclass(frozen=True)
class Packet:
    """A lidar packet's ``payload`` and its arrival on the host's clock ``host_ns`` [ns] (a capture: the
    recording host's time stamp; live: the kernel's arrival time on ``time.monotonic_ns``'s clock); ``where``
    names it in messages."""

    payload: bytes
    host_ns: int
    where: str


def lidar_port(meta: SensorMeta) -> int:
    return int(meta.info.config.udp_port_lidar or DEFAULT_LIDAR_PORT)


def parse_udp(spec: str) -> tuple[str, int]:
    """``udp://HOST:PORT`` -> (host, port); ``ValueError`` naming the problem."""
    parts = urlsplit(spec)
    if parts.scheme != "udp" or not parts.hostname or parts.port is None:
        raise ValueError(f"{spec!r} is not udp://HOST:PORT")
    if parts.path not in ("", "/") or parts.query:
        raise ValueError(f"{spec!r} has more than udp://HOST:PORT")
    return parts.hostname, int(parts.port)


def capture_packets(path: str | Path, meta: SensorMeta) -> Iterator[Packet]:
    """The lidar packets of a capture (datagrams to the lidar port), in file order."""
    port = lidar_port(meta)
    ports: dict[int, int] = {}
    n = 0
    for d in read_datagrams(path):
        ports[d.port] = ports.get(d.port, 0) + 1
        if d.port == port:
            n += 1
            yield Packet(d.payload, d.t_ns, f"lidar packet {n} (datagram {d.index + 1})")
    if n == 0:
        seen = ", ".join(f"{c} to port {p}" for p, c in sorted(ports.items())) or "none"
        raise OusterPacketError(str(path), f"holds no datagram to the lidar port {port} (datagrams: {seen})")


def udp_packets(
    spec: str, timeout_s: float, on_bound: Callable[[tuple[str, int]], None] | None = None
) -> Iterator[Packet]:
    """Live lidar packets from ``udp://HOST:PORT`` (bound to that address only); :class:`SensorSilent`
    after ``timeout_s`` [s] without a packet. ``on_bound`` gets the bound address (port 0: a free one)
    once the socket listens, before the first packet."""
    host, port = parse_udp(spec)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 * 1024 * 1024)
        try:
            sock.bind((host, port))
        except OSError as exc:
            raise OusterError(spec, f"cannot be listened on ({(exc.strerror or str(exc)).lower()})") from None
        if on_bound is not None:
            on_bound(sock.getsockname())
        sock.settimeout(timeout_s)
        # the kernel's arrival time of each datagram (SO_TIMESTAMPNS, CLOCK_REALTIME), moved onto the
        # monotonic clock: a receiver held up (the interpreter's lock, the scheduler) still gets true arrivals
        sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
        realtime_minus_monotonic = time.time_ns() - time.monotonic_ns()
        n = 0
        while True:
            try:
                payload, ancillary, _, _ = sock.recvmsg(RECV_BYTES, socket.CMSG_SPACE(16))
            except TimeoutError:
                raise SensorSilent(spec, timeout_s) from None
            host_ns = time.monotonic_ns()
            for level, kind, data in ancillary:
                if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(data) >= 16:
                    sec, nsec = struct.unpack("qq", data[:16])
                    host_ns = min(host_ns, sec * 1_000_000_000 + nsec - realtime_minus_monotonic)
            n += 1
            yield Packet(payload, host_ns, f"lidar packet {n}")
    finally:
        sock.close()


def open_packets(spec: str, meta: SensorMeta, timeout_s: float = 1.0) -> Iterator[Packet]:
    """A capture file or ``udp://HOST:PORT``."""
    return udp_packets(spec, timeout_s) if spec.startswith("udp://") else capture_packets(spec, meta)


class ClockOffset:
    """The sensor clock's offset from the host's, estimated online from packet arrivals.

    A packet's last column is stamped ``t_sensor`` and arrives at ``t_host = t_sensor + offset + delay``
    with a delay >= 0 (transport, the host's scheduling), so the smallest ``t_host - t_sensor`` over the
    last ``window`` packets estimates ``offset`` (plus the smallest delay); ``spread_ns`` is the median
    of the delays above it (how late a packet typically is). ``host_ns(t_sensor)`` maps a column time.
    """

    def __init__(self, window: int = 256) -> None:
        self.samples: deque[int] = deque(maxlen=window)

    def update(self, t_sensor_ns: int, t_host_ns: int) -> None:
        self.samples.append(int(t_host_ns) - int(t_sensor_ns))

    @property
    def ready(self) -> bool:
        return bool(self.samples)

    @property
    def offset_ns(self) -> int:
        return min(self.samples)

    @property
    def spread_ns(self) -> float:
        d = np.asarray(self.samples, np.int64)
        return float(np.median(d - d.min())) if d.size else float("nan")

    def host_ns(self, t_sensor_ns: np.ndarray | int) -> np.ndarray:
        return np.asarray(t_sensor_ns, np.int64) + self.offset_ns


@dataclass
class StreamStats:
    packets: int = 0
    frames: int = 0
    complete: int = 0


class FrameStream:
    """Frames from a packet iterator, with the clock offset updated at every packet."""

    def __init__(self, packets: Iterator[Packet], meta: SensorMeta, source: str) -> None:
        self.packets, self.meta, self.source = packets, meta, source
        self.assembler = FrameAssembler(meta, source)
        self.clock = ClockOffset()
        self.stats = StreamStats()
        self.last_packet: Packet | None = None

    def __iter__(self) -> Iterator[AssembledFrame]:
        asm = self.assembler
        for packet in self.packets:
            self.stats.packets += 1
            self.last_packet = packet
            ended = asm.add(packet.payload, packet.host_ns, packet.where)
            if asm.last_stamp_ns is not None:
                self.clock.update(asm.last_stamp_ns, packet.host_ns)
            for frame in ended:
                self._count(frame)
                yield frame
        last = asm.flush()
        if last is not None:
            self._count(last)
            yield last

    def _count(self, frame: AssembledFrame) -> None:
        self.stats.frames += 1
        self.stats.complete += int(frame.complete)


def capture_scans(path: str | Path, meta: SensorMeta) -> list[tuple[AssembledFrame, Scan]]:
    """The complete frames of a capture and their scans in the lidar frame (destaggered), in order; the
    incomplete ones are left out (never used as if complete)."""
    tables = ScanTables.of(meta, "lidar")
    out: list[tuple[AssembledFrame, Scan]] = []
    for frame in FrameStream(capture_packets(path, meta), meta, str(path)):
        if frame.complete:
            out.append((frame, lidar_scan(frame, meta, tables, f"{path}#{len(out)}")))
    return out
