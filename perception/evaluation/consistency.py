"""Three ways to judge a detector without trusting one number: agreement with reference labels,
repeatability on identical poses, and consistency across viewpoints (detections mapped into one frame).

Inputs are detections keyed by scan id: ``p_by_scan[i]`` is the (3,) head-top point [m] found in scan
i's lidar frame, absent when the detector found nothing. Pure numpy.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Agreement:
    """Distances [m] between detections and reference points, both in each scan's lidar frame."""

    per_scan_m: dict[int, float]
    missing: list[int]  # labelled scans without a detection (they fail the target)
    median_m: float | None
    worst_m: float | None
    target_median_m: float
    target_worst_m: float

    @property
    def passed(self) -> bool:
        return (
            self.median_m is not None
            and self.worst_m is not None
            and not self.missing
            and self.median_m <= self.target_median_m
            and self.worst_m <= self.target_worst_m
        )

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["per_scan_m"] = {str(k): v for k, v in self.per_scan_m.items()}
        d["passed"] = self.passed
        return d


@dataclass(frozen=True)
class Repeatability:
    """Spread of detections over scans of one session taken from one pose (``i % period == phase``)."""

    session: tuple[int, int]  # inclusive scan-id range
    scans: list[int]  # the scans used (pose matches, detection found)
    missing: list[int]  # scans of the pose without a detection
    std_mm: list[float] | None  # sample std (ddof=1) per lidar axis x, y, z [mm]; None below 2 scans
    target_std_mm: float

    @property
    def passed(self) -> bool | None:
        if self.std_mm is None:
            return None
        return not self.missing and max(self.std_mm) <= self.target_std_mm

    def as_dict(self) -> dict[str, Any]:
        return {**asdict(self), "session": list(self.session), "passed": self.passed}


@dataclass(frozen=True)
class Viewpoint:
    """Detections of one session mapped into the calibration scan's frame: a viewpoint-invariant
    detector puts them all on one point."""

    scans: list[int]  # scans used (in the session, with a pose and a detection)
    missing: list[int]  # scans of the session with a pose but no detection
    p_calib_mean: list[float] | None  # (3,) mean of the mapped detections [m]
    per_scan_m: dict[int, float]  # distance of each mapped detection from the mean [m]
    rms_m: float | None  # sqrt(mean |p_i - mean|^2) [m]; None below 2 scans
    worst_m: float | None
    target_rms_m: float
    target_worst_m: float

    @property
    def passed(self) -> bool | None:
        if self.rms_m is None or self.worst_m is None:  # both are None below 2 scans
            return None
        return not self.missing and self.rms_m <= self.target_rms_m and self.worst_m <= self.target_worst_m

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["per_scan_m"] = {str(k): v for k, v in self.per_scan_m.items()}
        d["passed"] = self.passed
        return d


def agreement(
    p_by_scan: dict[int, np.ndarray],
    p_ref_by_scan: dict[int, np.ndarray],
    *,
    target_median_m: float,
    target_worst_m: float,
) -> Agreement:
    """Distance of each detection to its scan's reference point, over the labelled scans."""
    labelled = sorted(p_ref_by_scan)
    found = [i for i in labelled if i in p_by_scan]
    d = {i: float(np.linalg.norm(np.asarray(p_by_scan[i]) - np.asarray(p_ref_by_scan[i]))) for i in found}
    values = np.array(list(d.values()))
    return Agreement(
        per_scan_m=d,
        missing=[i for i in labelled if i not in p_by_scan],
        median_m=float(np.median(values)) if values.size else None,
        worst_m=float(values.max()) if values.size else None,
        target_median_m=target_median_m,
        target_worst_m=target_worst_m,
    )


def repeatability(
    p_by_scan: dict[int, np.ndarray],
    scans: list[int],
    *,
    session: tuple[int, int],
    period: int,
    phase: int,
    target_std_mm: float,
) -> Repeatability:
    """Per-axis sample std [mm] of the detections on the scans of ``session`` with ``i % period == phase``.

    ``scans`` are the ids evaluated (a pose's scans outside it are neither used nor missing).
    """
    pose = [i for i in sorted(scans) if session[0] <= i <= session[1] and i % period == phase]
    used = [i for i in pose if i in p_by_scan]
    std = None
    if len(used) >= 2:
        P = np.array([p_by_scan[i] for i in used], dtype=np.float64)
        std = (P.std(axis=0, ddof=1) * 1000.0).tolist()
    return Repeatability(
        session=(int(session[0]), int(session[1])),
        scans=used,
        missing=[i for i in pose if i not in p_by_scan],
        std_mm=std,
        target_std_mm=target_std_mm,
    )


def map_points(T_calib_scan: np.ndarray, p_scan: np.ndarray) -> np.ndarray:
    """(3,) point of a scan's lidar frame expressed in the calibration frame, ``T @ [p; 1]``."""
    T = np.asarray(T_calib_scan, dtype=np.float64)
    return T[:3, :3] @ np.asarray(p_scan, dtype=np.float64) + T[:3, 3]


def viewpoint(
    p_by_scan: dict[int, np.ndarray],
    T_calib_by_scan: dict[int, np.ndarray],
    scans: list[int],
    *,
    session: tuple[int, int],
    target_rms_m: float,
    target_worst_m: float,
) -> Viewpoint:
    """RMS and worst distance [m] of the session's detections, mapped into the calibration frame, from
    their mean. Only scans in ``scans`` that lie in ``session`` and have a pose are considered."""
    posed = [i for i in sorted(scans) if session[0] <= i <= session[1] and i in T_calib_by_scan]
    used = [i for i in posed if i in p_by_scan]
    rms = worst = mean = None
    per_scan: dict[int, float] = {}
    if len(used) >= 2:
        P = np.array([map_points(T_calib_by_scan[i], p_by_scan[i]) for i in used])
        centre = P.mean(axis=0)
        d = np.linalg.norm(P - centre, axis=1)
        per_scan = {i: float(v) for i, v in zip(used, d, strict=True)}
        rms, worst, mean = float(np.sqrt(np.mean(d**2))), float(d.max()), centre.tolist()
    return Viewpoint(
        scans=used,
        missing=[i for i in posed if i not in p_by_scan],
        p_calib_mean=mean,
        per_scan_m=per_scan,
        rms_m=rms,
        worst_m=worst,
        target_rms_m=target_rms_m,
        target_worst_m=target_worst_m,
    )
