"""Lidar packets -> frames -> the project's organised ``Scan``.

:class:`FrameAssembler` takes the lidar packets one at a time (the SDK's ``PacketFormat`` parses each's
headers: frame id, per-column measurement id, time stamp and status; on firmware 3.x its CRC is checked)
and puts every column at its measurement id; the channel fields of a frame's packets are decoded in one
pass when its images are needed (:mod:`perception.ouster.decode`, :meth:`FrameAssembler.fill`). A frame ends when all the columns of the metadata's column window are in (at once,
not at the next frame's first packet) or when a packet of another frame comes. It is **complete** only
if every column of the window came exactly once, in order, with a valid status; otherwise its
``problems`` say what happened (columns missing, a packet duplicated, packets out of order, columns the
sensor marked invalid), and it is never to be used as a complete frame.

:func:`frame_scan` makes the ``Scan`` (the dataset's fields ``x y z intensity t reflectivity ring noise
range`` and types, :data:`perception.sim.SCAN_DTYPE`; the dataset calls the ambient near-infrared
counts ``noise``): HEIGHT = beams, WIDTH = columns, **destaggered** (a column is one azimuth, rows by
beam), column-major as the dataset; x y z in the SDK's sensor frame (``XYZLut`` without extrinsics) [m],
``range`` [mm], ``t`` the pixel's own column time [ns] since the frame's first column, ``intensity`` the
SIGNAL photons (0 for profiles without SIGNAL), no return = ``0 0 0`` and range 0.
:func:`to_lidar_frame` maps it into the project's ``lidar`` frame, :func:`lidar_scan` builds it there
directly (the transform folded into the sensor's :class:`ScanTables`); the transform is the metadata's,
in these two places of this module only.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from perception.ouster.decode import FieldDecoder
from perception.ouster.errors import OusterPacketError
from perception.ouster.meta import SensorMeta, layouts_of_size
from perception.scan import Scan
from perception.sim import SCAN_DTYPE

LEGACY_VALID = 0xFFFFFFFF  # a valid column's status on the LEGACY profile (the newer profiles: bit 0)
# a packet's column spacing may differ this much (relative) from the mode's; the bundled sensors: 3 %, and
# the OS-1's modes differ by a factor of 2
MAX_PERIOD_ERROR = 0.25


@dataclass
class AssembledFrame:
    """One frame's columns, staggered as the packets carry them; indexed by measurement id.

    ``range_mm`` ... ``signal`` are ``(beams, columns)``; ``timestamp_ns`` (columns,) the sensor's clock
    [ns]; ``valid`` (columns,) a column came with a valid status; ``seen`` it came at all; ``host_ns``
    (columns,) when its packet arrived on the host's clock [ns] (0: never).
    """

    frame_id: int
    range_mm: np.ndarray
    reflectivity: np.ndarray
    near_ir: np.ndarray
    signal: np.ndarray
    timestamp_ns: np.ndarray
    status: np.ndarray
    seen: np.ndarray
    valid: np.ndarray
    host_ns: np.ndarray
    problems: list[str] = field(default_factory=list)
    packets: int = 0
    last_column: int = -1
    count: int = 0  # columns received (a duplicate counts twice)
    # packets whose channel fields are not yet decoded into the images: (payload, first column); the
    # assembler decodes them in one pass (:meth:`FrameAssembler.fill`) when the images are needed
    pending: list[tuple[np.ndarray, int]] = field(default_factory=list, repr=False)
    # its channel fields are no longer kept (:meth:`FrameAssembler.drop_fields`: a live sweep whose window
    # was already used): its images are partial, and it is never to be made into a scan
    fields_dropped: bool = False

    @property
    def complete(self) -> bool:
        return not self.problems

    @property
    def valid_columns(self) -> int:
        return int(self.valid.sum())

    def first_last_ns(self) -> tuple[int, int]:
        """The sensor time stamps [ns] of the first and last valid column (0, 0 if none)."""
        cols = np.flatnonzero(self.valid)
        if cols.size == 0:
            return 0, 0
        return int(self.timestamp_ns[cols[0]]), int(self.timestamp_ns[cols[-1]])

    def host_first_last_ns(self) -> tuple[int, int]:
        """When the first and the last of its packets arrived, on the host's clock [ns]."""
        got = self.host_ns[self.seen]
        return (int(got.min()), int(got.max())) if got.size else (0, 0)


class FrameAssembler:
    """Packets in, frames out (see the module doc). ``source`` names the input in errors."""

    def __init__(self, meta: SensorMeta, source: str) -> None:
        from ouster.sdk import core

        self.meta, self.source = meta, source
        self.pf = core.PacketFormat(meta.info)
        self.has_signal = "SIGNAL" in set(self.pf.fields)
        fields = ("RANGE", "REFLECTIVITY", "NEAR_IR") + (("SIGNAL",) if self.has_signal else ())
        # the channel fields of many packets in one numpy pass at the SDK's layout, self-checked against
        # the SDK (None: the SDK's per-packet packet_field)
        self.decoder = FieldDecoder.of(self.pf, fields)
        self._mid, self._ts, self._st = (core.ColHeader.MEASUREMENT_ID, core.ColHeader.TIMESTAMP, core.ColHeader.STATUS)
        self.legacy = meta.profile == "LEGACY"
        start, end = meta.column_window
        w = meta.columns
        self.window = np.zeros(w, bool)
        self.window[np.arange(start, start + ((end - start) % w) + 1) % w] = True
        self.window_size = int(self.window.sum())
        self.current: AssembledFrame | None = None
        self.packets = 0
        self.stray_packets = 0  # packets of a frame already ended (late or duplicated after its end)
        self._ended: set[int] = set()
        self.last_stamp_ns: int | None = None  # the newest packet's last valid column time stamp [ns]
        # firmware 3.x ends a non-LEGACY packet with a CRC-64 of the rest (the SDK's ``crc``/``calculate_crc``);
        # firmware 2.x leaves those bytes unspecified (they do not hold on the bundled 2.3 capture)
        self.check_crc = not self.legacy and firmware_major(meta.firmware) >= 3 and self.pf.packet_footer_size >= 8
        self.crc_failures = 0

    def _new(self, frame_id: int) -> AssembledFrame:
        h, w = self.meta.beams, self.meta.columns
        return AssembledFrame(
            frame_id,
            np.zeros((h, w), np.uint32),
            np.zeros((h, w), np.uint16),
            np.zeros((h, w), np.uint16),
            np.zeros((h, w), np.float32),
            np.zeros(w, np.uint64),
            np.zeros(w, np.uint32),
            np.zeros(w, bool),
            np.zeros(w, bool),
            np.zeros(w, np.int64),
        )

    def add(self, payload: bytes | np.ndarray, host_ns: int, where: str = "") -> list[AssembledFrame]:
        """Take one lidar packet (``host_ns``: its arrival [ns]); returns the frames it ended (0, 1 or 2).

        Raises :class:`OusterPacketError` for a packet of another size, sensor or profile, or one whose
        column headers are impossible (corrupt); ``where`` names the packet in that message.
        """
        buf = np.frombuffer(payload, np.uint8) if isinstance(payload, bytes | bytearray) else payload
        meta, pf = self.meta, self.pf
        at = where or f"lidar packet {self.packets + 1}"
        if buf.size != meta.packet_bytes:
            sizes = layouts_of_size(meta, int(buf.size))
            of = f" (the size of a {' or a '.join(sizes)} sensor's)" if sizes else ""
            raise OusterPacketError(
                self.source,
                f"has a {buf.size}-byte {at}{of}, but the metadata ({meta.describe()}) gives "
                f"{meta.packet_bytes}-byte packets: another sensor's metadata or another UDP profile",
            )
        self.packets += 1
        if self.check_crc and pf.crc(buf) != pf.calculate_crc(buf):  # corrupt: never used, its frame incomplete
            self.crc_failures += 1
            if self.current is not None:
                self.current.problems.append(f"{at} failed its CRC (corrupt in transit), not used")
            return []
        if not self.legacy and meta.init_id and int(pf.init_id(buf)) != meta.init_id:
            raise OusterPacketError(
                self.source,
                f"has {at} from a sensor with init_id {int(pf.init_id(buf))} (serial {int(pf.prod_sn(buf))}), "
                f"but the metadata is of init_id {meta.init_id} (serial {meta.serial}): another sensor's metadata",
            )
        mids = np.asarray(pf.packet_header(self._mid, buf), np.int64)
        if mids.max() >= meta.columns or np.any(np.diff(mids) != 1):
            raise OusterPacketError(
                self.source,
                f"has {at} with measurement ids {mids.min()}..{mids.max()}, not {meta.columns_per_packet} "
                f"consecutive columns below {meta.columns} ({meta.lidar_mode}): corrupt, or another lidar mode",
            )
        fid = int(pf.frame_id(buf))
        ended: list[AssembledFrame] = []
        cur = self.current
        if cur is not None and fid != cur.frame_id:
            ended.append(self._end(cur, "a packet of the next frame came"))
            cur = None
        if cur is None:
            if fid in self._ended:
                self.stray_packets += 1
                self.current = None
                return ended
            cur = self.current = self._new(fid)
        status = np.asarray(pf.packet_header(self._st, buf), np.uint32)
        ts = np.asarray(pf.packet_header(self._ts, buf), np.uint64)
        valid = (status == LEGACY_VALID) if self.legacy else (status & 1).astype(bool)
        if valid.all() and len(ts) > 1:  # the columns' spacing is the mode's (columns x rate)
            period_s = float(ts[-1] - ts[0]) * 1e-9 / (len(ts) - 1)
            if abs(period_s / meta.column_period_s - 1.0) > MAX_PERIOD_ERROR:
                raise OusterPacketError(
                    self.source,
                    f"has {at} with columns {1e6 * period_s:.1f} us apart, but the metadata's lidar mode "
                    f"{meta.lidar_mode} fires them {1e6 * meta.column_period_s:.1f} us apart: another lidar mode",
                )
        if cur.seen[mids].any():
            cur.problems.append(f"columns {mids[0]}..{mids[-1]} came twice (a duplicated packet)")
        elif mids[0] <= cur.last_column:
            cur.problems.append(f"columns {mids[0]}..{mids[-1]} came after column {cur.last_column} (out of order)")
        cur.last_column = max(cur.last_column, int(mids[-1]))
        cols = slice(int(mids[0]), int(mids[-1]) + 1)  # consecutive (checked above): a slice, not a gather
        if cur.fields_dropped:
            pass
        elif self.decoder is not None:
            cur.pending.append((buf, int(mids[0])))
        else:
            cur.range_mm[:, cols] = pf.packet_field("RANGE", buf)
            cur.reflectivity[:, cols] = pf.packet_field("REFLECTIVITY", buf)
            cur.near_ir[:, cols] = pf.packet_field("NEAR_IR", buf)
            if self.has_signal:
                cur.signal[:, cols] = pf.packet_field("SIGNAL", buf)
        cur.timestamp_ns[cols] = ts
        cur.status[cols] = status
        cur.seen[cols] = True
        cur.valid[cols] = valid
        cur.host_ns[cols] = host_ns
        cur.count += len(mids)
        ok = np.flatnonzero(valid)
        self.last_stamp_ns = int(ts[ok[-1]]) if ok.size else None
        cur.packets += 1
        if cur.count >= self.window_size and cur.seen[self.window].all():
            ended.append(self._end(cur, None))
        return ended

    def fill(self, frame: AssembledFrame, columns: np.ndarray | None = None) -> AssembledFrame:
        """Decode ``frame``'s pending packets into its images (in arrival order: a duplicate's columns are
        the later packet's, as packet by packet); a frame in progress can be filled as often as needed.
        ``columns`` (a ``(columns,)`` mask of raw columns): only the pending packets holding one of them
        (the others stay pending), so a live window is decoded as its packets come."""
        if not frame.pending or self.decoder is None:
            return frame
        todo = frame.pending
        if columns is not None:
            per = self.meta.columns_per_packet
            hit = [bool(columns[c : c + per].any()) for _, c in todo]
            if not any(hit):
                return frame
            todo = [e for e, h in zip(todo, hit, strict=True) if h]
            frame.pending = [e for e, h in zip(frame.pending, hit, strict=True) if not h]
        else:
            frame.pending = []
        self._decode(frame, todo)
        return frame

    def drop_fields(self, frame: AssembledFrame) -> None:
        """Stop keeping ``frame``'s channel fields (its pending packets dropped, later ones not kept): a
        live sweep whose window was used needs no more decoding; the frame can no longer be made a scan."""
        frame.pending = []
        frame.fields_dropped = True

    def _decode(self, frame: AssembledFrame, pending: list[tuple[np.ndarray, int]]) -> None:
        decoder = self.decoder
        assert decoder is not None
        bufs = np.stack([b for b, _ in pending])
        n, per = bufs.shape[0], self.meta.columns_per_packet
        firsts = np.array([c for _, c in pending], np.int64)
        where: slice | np.ndarray
        if n == 1 or np.all(np.diff(firsts) == per):  # in order, once each (the usual): one slice
            where, keep = slice(int(firsts[0]), int(firsts[0]) + n * per), slice(None)
        else:
            cols = (firsts[:, None] + np.arange(per)[None, :]).reshape(-1)
            keep = cols.size - 1 - np.unique(cols[::-1], return_index=True)[1]  # each column from its latest packet
            where = cols[keep]
        images = [("RANGE", frame.range_mm), ("REFLECTIVITY", frame.reflectivity), ("NEAR_IR", frame.near_ir)]
        if self.has_signal:
            images.append(("SIGNAL", frame.signal))
        for name, image in images:
            values = decoder.decode(bufs, name)  # (n, beams, per)
            values = values.transpose(1, 0, 2).reshape(self.meta.beams, n * per)
            image[:, where] = values[:, keep]

    def flush(self) -> AssembledFrame | None:
        """The frame in progress at the end of the input (incomplete unless all its columns came)."""
        cur = self.current
        return None if cur is None else self._end(cur, "the input ended")

    def _end(self, frame: AssembledFrame, why: str | None) -> AssembledFrame:
        self.current = None
        self._ended.add(frame.frame_id)
        if len(self._ended) > 64:  # only recent frame ids matter (they wrap at 65536)
            self._ended = set(sorted(self._ended, key=lambda f: (frame.frame_id - f) % 65536)[:32])
        missing = int((self.window & ~frame.seen).sum())
        if missing:
            frame.problems.append(f"{missing} of its columns never came ({why})")
        invalid = int((self.window & frame.seen & ~frame.valid).sum())
        if invalid:
            frame.problems.append(f"the sensor marked {invalid} of its columns invalid")
        self.fill(frame)
        frame.range_mm[:, ~frame.valid] = 0
        return frame


def firmware_major(firmware: str) -> int:
    """The major version of a firmware string (``v2.3.0``, ``ousteros-image-prod-aries-v3.1.0+...``); 0 if
    none can be read."""
    import re

    m = re.search(r"v(\d+)\.\d+", firmware or "")
    return int(m.group(1)) if m else 0


def destagger_gather(meta: SensorMeta) -> np.ndarray:
    """``(beams * columns,)`` flat index into a staggered ``(beams, columns)`` image of each point of the
    destaggered, column-major scan: point ``k = c * beams + r`` is raw pixel ``(r, (c - shift[r]) % columns)``
    (the SDK's ``destagger``; :mod:`perception.ouster.check` holds the two equal)."""
    h, w = meta.beams, meta.columns
    c, r = np.divmod(np.arange(h * w), h)
    return r * w + (c - np.asarray(meta.pixel_shift, np.int64)[r]) % w


@dataclass(frozen=True)
class ScanTables:
    """One sensor's per-point tables in the destaggered, column-major scan order (made once): ``src`` the
    flat staggered pixel of each point (:func:`destagger_gather`), its raw column ``src_column`` and beam
    ``ring``, and the affine map ``xyz = direction * range + offset`` [m per mm, m] (each ``(3, points)``,
    an axis per row) of its pixel in the
    target frame (``frame``: "sensor", the SDK's ``XYZLut`` as :class:`XyzLut` reads it; "lidar", with
    ``T_lidar_sensor`` folded in, so the window of a sweep is projected straight into the lidar frame).
    float32, as the scan stores x y z."""

    frame: str
    src: np.ndarray
    src_column: np.ndarray
    ring: np.ndarray
    direction: np.ndarray
    offset: np.ndarray
    beams: int

    @staticmethod
    def of(meta: SensorMeta, frame: str = "lidar") -> ScanTables:
        lut = meta.xyz_lut()
        src = destagger_gather(meta)
        direction, offset = lut.direction[src], lut.offset[src]
        if frame == "lidar":
            T = meta.T_lidar_sensor
            direction, offset = direction @ T[:3, :3].T, offset @ T[:3, :3].T + T[:3, 3]
        elif frame != "sensor":
            raise ValueError(f"frame must be 'sensor' or 'lidar', not {frame!r}")
        return ScanTables(
            frame, src, src % meta.columns, (src // meta.columns).astype(np.uint8),
            np.ascontiguousarray(direction.T, np.float32), np.ascontiguousarray(offset.T, np.float32), meta.beams,
        )  # fmt: skip

    def points_of(self, columns: np.ndarray | None) -> list[slice]:
        """The scan points of the destaggered ``columns`` (in that order), or all (None), as slices of the
        tables' point order, one per run of consecutive columns (a window is one run, or two across the
        image's wrap): the tables are read as views, not gathered point by point."""
        if columns is None:
            return [slice(None)]
        cols = np.asarray(columns, np.int64)
        if cols.size == 0:
            return [slice(0, 0)]
        breaks = np.flatnonzero(np.diff(cols) != 1) + 1
        starts, stops = np.concatenate([[0], breaks]), np.concatenate([breaks, [cols.size]])
        b = self.beams
        return [slice(int(cols[i]) * b, (int(cols[j - 1]) + 1) * b) for i, j in zip(starts, stops, strict=True)]


def _runs(table: np.ndarray, runs: list[slice]) -> np.ndarray:
    """``table``'s points (its last axis) over ``runs`` (:meth:`ScanTables.points_of`): a view for one run."""
    if len(runs) == 1:
        return table[..., runs[0]]
    return np.concatenate([table[..., r] for r in runs], axis=-1)


def tables_scan(
    frame: AssembledFrame,
    tables: ScanTables,
    source: str = "<ouster>",
    columns: np.ndarray | None = None,
    out: np.ndarray | None = None,
) -> Scan:
    """The frame as a destaggered, column-major ``Scan`` in ``tables.frame`` (see the module doc), from
    the sensor's :class:`ScanTables`; ``columns``: only these destaggered columns, in this order (an
    azimuth window: a narrower organised image, WIDTH = their count), else all. ``out``: the points are
    written there (a :data:`~perception.sim.SCAN_DTYPE` array of at least that many points, e.g. shared
    memory) and the scan holds a view of it."""
    if frame.fields_dropped:
        raise ValueError(f"frame {frame.frame_id}'s channel fields were dropped: it cannot be made a scan")
    runs = tables.points_of(columns)
    src = _runs(tables.src, runs)
    rng = frame.range_mm.reshape(-1)[src]
    t0 = frame.first_last_ns()[0]
    t_cols = np.where(frame.valid, frame.timestamp_ns.astype(np.int64) - t0, 0).astype(np.uint32)
    if out is None:
        points = np.empty(src.size, SCAN_DTYPE)
    elif out.dtype != SCAN_DTYPE or out.size < src.size:
        raise ValueError(f"out holds {out.size} points of {out.dtype}, not {src.size} of the scan's type")
    else:
        points = out[: src.size]
    r = rng.astype(np.float32)
    hit = (rng > 0).astype(np.float32)  # no return -> 0 0 0: the offset too is left out
    v, o = np.empty(src.size, np.float32), np.empty(src.size, np.float32)
    direction, offset = _runs(tables.direction, runs), _runs(tables.offset, runs)
    for i, name in enumerate("xyz"):
        np.multiply(direction[i], r, out=v)
        np.multiply(offset[i], hit, out=o)
        v += o
        v += np.float32(0.0)  # -0.0 (a negative direction times no range) -> +0.0
        points[name] = v
    points["intensity"] = frame.signal.reshape(-1)[src]
    points["t"] = t_cols[_runs(tables.src_column, runs)]
    points["reflectivity"] = frame.reflectivity.reshape(-1)[src]
    points["ring"] = _runs(tables.ring, runs)
    points["noise"] = frame.near_ir.reshape(-1)[src]
    points["range"] = rng
    return Scan(points=points, width=src.size // tables.beams, height=tables.beams, order="column-major", source=source)


def frame_scan(
    frame: AssembledFrame,
    meta: SensorMeta,
    tables: ScanTables | None = None,
    source: str = "<ouster>",
    columns: np.ndarray | None = None,
) -> Scan:
    """The frame as a destaggered, column-major ``Scan`` in the sensor frame (see the module doc), through
    ``tables`` (:class:`ScanTables` of the sensor frame, made once per sensor; made here if not given).
    ``columns``: only these destaggered columns, in this order (an azimuth window: a narrower organised
    image, WIDTH = their count), else all."""
    return tables_scan(frame, _tables(meta, tables, "sensor"), source, columns)


def _tables(meta: SensorMeta, tables: ScanTables | None, frame: str) -> ScanTables:
    if tables is None:
        return ScanTables.of(meta, frame)
    if tables.frame != frame or tables.beams != meta.beams or tables.src.size != meta.beams * meta.columns:
        raise ValueError(f"the tables are of another sensor or of the {tables.frame} frame, not the {frame} frame")
    return tables


def to_lidar_frame(scan: Scan, meta: SensorMeta) -> Scan:
    """``scan`` (sensor frame) with x y z in the project's ``lidar`` frame: ``p_lidar = T_lidar_sensor
    p_sensor`` (the metadata's ``lidar_to_sensor_transform`` inverted; for an OS-1: a half turn about z
    and 36.18 mm down). The one place the two frames meet; no-returns stay ``0 0 0``."""
    T = meta.T_lidar_sensor
    p = np.stack([scan.points["x"], scan.points["y"], scan.points["z"]], axis=1).astype(np.float64)
    none = ~(np.abs(p).sum(axis=1) > 0.0)
    q = p @ T[:3, :3].T + T[:3, 3]
    q[none] = 0.0
    points = scan.points.copy()
    for i, name in enumerate("xyz"):
        points[name] = q[:, i]
    return Scan(points=points, width=scan.width, height=scan.height, order=scan.order, source=scan.source)


def lidar_scan(
    frame: AssembledFrame,
    meta: SensorMeta,
    tables: ScanTables | None = None,
    source: str = "<ouster>",
    columns: np.ndarray | None = None,
    out: np.ndarray | None = None,
) -> Scan:
    """The frame (or its ``columns``) as perception takes it: :func:`frame_scan` in the lidar frame
    (destaggered: detect with ``pixel_shift = (0,)``): ``to_lidar_frame(frame_scan(...))``'s points, but
    projected straight into the lidar frame through ``tables`` (:class:`ScanTables` of the lidar frame,
    made once per sensor; made here if not given); ``out``: as :func:`tables_scan`'s."""
    return tables_scan(frame, _tables(meta, tables, "lidar"), source, columns, out)
