"""A real sensor's azimuth window about the predicted bollard: its columns, raw columns and views.

Light on imports (numpy and the scan only): the live receiver's process uses it too. The window is a set
of **destaggered** columns (a column is one azimuth, :meth:`perception.ouster.meta.SensorMeta.column_azimuth_rad`);
the packets carry **raw** columns, and a destaggered column's pixels come from the raw columns
``(c - shift[r]) % w`` of the metadata's per-row stagger, so the window is in once those raw columns are.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from perception.ouster.frames import AssembledFrame
from perception.ouster.meta import SensorMeta
from perception.scan import Scan

if TYPE_CHECKING:
    from mooring.cell.config import LoopConfig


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


@dataclass(frozen=True)
class Window:
    """One window: its destaggered ``columns`` (in order), the ``raw`` columns holding them and those as a
    ``(columns,)`` mask ``raw_mask``."""

    columns: np.ndarray
    raw: np.ndarray
    raw_mask: np.ndarray


class WindowCache:
    """The window for a predicted azimuth [rad] (None: before a track, straight below the lidar, -y) and
    half-width [deg], made once per distinct pair (the receiver asks at every packet)."""

    def __init__(self, meta: SensorMeta) -> None:
        self.meta = meta
        self.column_azimuth_rad = meta.column_azimuth_rad()
        self._key: tuple[float, float] | None = None
        self._window: Window | None = None

    def get(self, azimuth_rad: float | None, half_deg: float) -> Window:
        az = -0.5 * np.pi if azimuth_rad is None else float(azimuth_rad)
        key = (az, float(half_deg))
        if self._window is None or key != self._key:
            cols = window_columns(self.meta, self.column_azimuth_rad, az, half_deg)
            raw = raw_columns(self.meta, cols)
            mask = np.zeros(self.meta.columns, bool)
            mask[raw] = True
            self._key, self._window = key, Window(cols, raw, mask)
        return self._window


def window_view(frame: AssembledFrame, window: Window) -> AssembledFrame:
    """A sweep (in progress or ended) seen through the window's raw columns only: the others not seen and
    not valid; complete if the window's columns came, valid, once and in order, and nothing went wrong
    before. No image is copied: a window's scan reads the window's pixels only (use it before the
    assembler writes the next packet into the sweep)."""
    view = copy.copy(frame)
    view.valid = frame.valid & window.raw_mask
    view.seen = frame.seen & window.raw_mask
    view.problems = list(frame.problems)
    missing = int((~frame.seen[window.raw]).sum())
    if missing:
        view.problems.append(f"{missing} of the window's columns never came")
    bad = int((frame.seen[window.raw] & ~frame.valid[window.raw]).sum())
    if bad:
        view.problems.append(f"the sensor marked {bad} of the window's columns invalid")
    return view


def aimed_half_deg(
    loop: LoopConfig, p_lidar: np.ndarray, centre_rad: float, sigma_m: float, head_radius_m: float
) -> float:
    """The half-width [deg] of a window centred on azimuth ``centre_rad`` [rad] that holds the head whose
    top is predicted at ``p_lidar`` [m] (lidar frame) with a largest 1-sigma of ``sigma_m`` [m]: the angle
    the head's radius [m] plus ``loop.window_margin_m`` plus ``loop.window_sigma_factor`` sigmas subtends
    at the head top's distance from the spin axis (the head top is the head's nearest part, so its angle is
    the widest), plus the angle from the centre to the predicted azimuth; within ``window_min_half_deg`` ..
    ``window_half_deg``."""
    rho = float(np.hypot(p_lidar[0], p_lidar[1]))
    reach = head_radius_m + loop.window_margin_m + loop.window_sigma_factor * max(0.0, float(sigma_m))
    spread = 180.0 if reach >= rho else float(np.degrees(np.arcsin(reach / rho)))
    drift = abs(float(np.degrees(np.angle(np.exp(1j * (np.arctan2(p_lidar[1], p_lidar[0]) - centre_rad))))))
    return float(np.clip(drift + spread, loop.window_min_half_deg, loop.window_half_deg))
