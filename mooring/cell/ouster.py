"""The real sensor as the cell's frame source: an Ouster capture (``--source CAPTURE.pcap --meta META.json``).

Each sweep's columns carry the sensor's own time stamps; they are mapped into the loop's time through the
sensor-to-host clock offset estimated online (:class:`perception.ouster.sources.ClockOffset`, from each
packet's arrival: the capture's record times, or live the host's clock), with the loop's clock starting at
the first sweep's first column: ``t_loop = (t_sensor + offset - host_0) * 1e-9``. A sweep is ready, in window
mode, when the columns of the destaggered azimuth window about the predicted bollard have all come (the
latest of their raw columns' time stamps), else at its last column. Each sweep's log entry records its frame
id, whether it was complete, its valid columns, its first and last column time stamps [ns, sensor clock]
and the clock offset and spread then; an incomplete sweep is logged and never used (:class:`SensorNote`).
No ray cast: the scans are the sensor's (in the lidar frame, destaggered: detected with no pixel shift),
and the joints are the commanded ones (the arm carries the sensor).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mooring.cell.config import LoopConfig
from mooring.cell.errors import SourceError
from mooring.cell.frames import Frame, JointsAt, PlannedFrame, SensorNote
from perception.errors import PerceptionError
from perception.ouster.frames import AssembledFrame, lidar_scan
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
    """Destaggered columns whose azimuth [rad] (lidar frame) is within ``half_deg`` of ``azimuth_rad``."""
    d = np.angle(np.exp(1j * (column_azimuth_rad - azimuth_rad)))
    return np.flatnonzero(np.abs(d) <= np.radians(half_deg))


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
        lut = meta.xyz_lut()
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
            scan = lidar_scan(frame, meta, lut, source=f"{spec}#{frame.frame_id}") if frame.complete else None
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
        if window and sweep.scan is not None:
            az = -0.5 * np.pi if azimuth_rad is None else azimuth_rad  # before a track: straight below (-y)
            half = self.loop.window_half_deg
            cols = raw_columns(self.meta, window_columns(self.meta, self.column_azimuth_rad, az, half))
            t_ready = float(np.nanmax(t_cols[cols]))
        scan = sweep.scan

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
