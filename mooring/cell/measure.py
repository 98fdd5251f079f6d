"""From one frame to one measurement in the base frame: detection, the columns' time, the joints then.

The detection is in the lidar frame of the columns that saw the bollard. Those columns fired within a few
milliseconds of each other; their time (the mean of the ``t`` field over the returns on the head,
``t_meas``) is when the measurement holds, and the arm's joints at that time map it into the base frame
(``MooringPipeline.to_base``). The region of interest follows the tracker: the head top is expected
where the prediction puts it in the lidar frame (the arm moves down towards it during the placement).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mooring.cell.tracker import Measurement
from mooring.pipeline import MooringPipeline
from perception.config import PerceptionConfig
from perception.detect import detect
from perception.scan import Scan
from perception.types import Detection

_HEAD_BALL_EXTRA_M = 0.05  # returns within the head's radius plus this of the detection count as the head's


@dataclass(frozen=True)
class FrameResult:
    """One processed frame: the ``detection``, the ``measurement`` (None if not found), the time span of
    the head's columns [s] (absolute), the detector's wall-clock time [ms] and its thread's CPU time
    ``detect_cpu_ms`` [ms] (the work, without the time the thread was scheduled out)."""

    detection: Detection
    measurement: Measurement | None
    t_first_s: float
    t_last_s: float
    detect_ms: float
    detect_cpu_ms: float = float("nan")


def with_pixel_shift(config: PerceptionConfig, pixel_shift: tuple[int, ...]) -> PerceptionConfig:
    """``config`` with the sensor's stagger replaced (made once per stagger: a checked config costs)."""
    return dataclasses.replace(config, sensor=dataclasses.replace(config.sensor, pixel_shift=tuple(pixel_shift)))


def perceive(
    app: MooringPipeline,
    scan: Scan,
    method: str,
    expected_depth_m: float | None,
    pixel_shift: tuple[int, ...] | None,
    config: PerceptionConfig | None = None,
) -> Detection:
    """Detect with ``config`` (default: the site's), the ROI's expected depth [m] and the stagger
    replaced if given."""
    cfg = app.perception.config if config is None else config
    if expected_depth_m is not None:
        cfg = dataclasses.replace(cfg, roi=dataclasses.replace(cfg.roi, expected_depth_m=float(expected_depth_m)))
    if pixel_shift is not None:
        cfg = with_pixel_shift(cfg, pixel_shift)
    template = app.perception.cad if method == "3dfm" else app.perception.calibration
    if template is None:
        raise ValueError("MFCM needs a calibration template; the configuration has none")
    return detect(scan, template, cfg, method=method)


def head_times(scan: Scan, p_lidar: np.ndarray, radius_m: float) -> np.ndarray:
    """The ``t`` values [s] (from the sweep's start) of the returns within ``radius_m`` of ``p_lidar``, in
    the scan's point order (on the float32 coordinates the detector already made: no float64 image of
    the whole scan on the per-frame path)."""
    x, y, z = scan.flat_xyz32()
    p = np.asarray(p_lidar, np.float32)
    d2 = np.square(x - p[0])
    d2 += np.square(y - p[1])
    d2 += np.square(z - p[2])
    near = np.flatnonzero(d2 < np.float32(radius_m) ** 2)
    hit = (x[near] != 0.0) | (y[near] != 0.0) | (z[near] != 0.0)  # a no-return is 0 0 0
    return scan.points["t"][near[hit]].astype(np.float64) * 1e-9


@dataclass(frozen=True)
class Detected:
    """A detection with its wall-clock and CPU time [ms]; made ahead of its frame's job, a live sweep
    detected as soon as it was in (:func:`process_frame` then only maps it)."""

    detection: Detection
    ms: float
    cpu_ms: float


def detect_timed(
    app: MooringPipeline,
    scan: Scan,
    method: str,
    expected_depth_m: float | None,
    pixel_shift: tuple[int, ...] | None = None,
    config: PerceptionConfig | None = None,
) -> Detected:
    """:func:`perceive`, timed (wall clock and the thread's CPU time)."""
    t0, c0 = time.perf_counter(), time.thread_time()
    det = perceive(app, scan, method, expected_depth_m, pixel_shift, config)
    return Detected(det, 1e3 * (time.perf_counter() - t0), 1e3 * (time.thread_time() - c0))


def process_frame(
    app: MooringPipeline,
    scan: Scan,
    t_start_s: float,
    q_at: Callable[[np.ndarray], np.ndarray],
    method: str,
    expected_depth_m: float | None = None,
    pixel_shift: tuple[int, ...] | None = None,
    config: PerceptionConfig | None = None,
    detected: Detected | None = None,
) -> FrameResult:
    """Detect the bollard in ``scan`` (swept from ``t_start_s`` [s]) and map it into the base frame with
    the joints ``q_at(t)`` [rad] at the head columns' time (``config``: as :func:`perceive`'s);
    ``detected``: its detection already made (:class:`Detected`), only mapped here."""
    if detected is not None:
        return _measured(app, scan, t_start_s, q_at, detected)
    if expected_depth_m is not None and not expected_depth_m > 0.0:
        # the head is predicted level with or above the lidar (the arm lifted, the ship heaved up): the
        # detector looks below the lidar only, so this frame cannot see it; not found, with the reason
        reason = (
            f"the bollard's head is expected {max(0.0, -float(expected_depth_m)):.3f} m above the lidar, "
            "not below it where the detector looks"
        )
        return FrameResult(Detection(found=False, method=method, reason=reason), None, float("nan"), float("nan"), 0.0)
    return _measured(app, scan, t_start_s, q_at, detect_timed(app, scan, method, expected_depth_m, pixel_shift, config))


def _measured(
    app: MooringPipeline,
    scan: Scan,
    t_start_s: float,
    q_at: Callable[[np.ndarray], np.ndarray],
    detected: Detected,
) -> FrameResult:
    """The detection in ``scan`` mapped into the base frame at its head columns' time (see :func:`process_frame`)."""
    det, ms, cpu_ms = detected.detection, detected.ms, detected.cpu_ms
    if not det.found or det.p_lidar is None:
        return FrameResult(det, None, float("nan"), float("nan"), ms, cpu_ms)
    times = head_times(scan, det.p_lidar, app.geometry.head_radius_m + _HEAD_BALL_EXTRA_M)
    if times.size == 0:
        return FrameResult(det, None, float("nan"), float("nan"), ms, cpu_ms)
    t_meas = t_start_s + float(times.mean())
    q = q_at(np.array([t_meas]))[0]
    target = app.to_base(det, q)
    m = Measurement(t_meas, target.p_base_axis_top, target.up_base, float(det.sigma_m))
    return FrameResult(det, m, t_start_s + float(times.min()), t_start_s + float(times.max()), ms, cpu_ms)
