"""One row of the evaluation: a method's detection on one scan, and ``results.csv``."""

from __future__ import annotations

import csv
import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from perception.types import Detection


@dataclass(frozen=True)
class ScanResult:
    """A method's result on one scan: the detected head-top point in the scan's lidar frame and its errors."""

    scan: int
    method: str
    found: bool
    reason: str = ""
    x: float = math.nan  # p_lidar [m]
    y: float = math.nan
    z: float = math.nan
    paper_error_m: float = math.nan  # Algorithm 1 step 11: registration residual |c - o_i| [m]
    true_error_m: float = math.nan  # distance to the reference label [m] (NaN without a reference)
    n_points: int = 0
    fitness: float = math.nan
    rmse_m: float = math.nan
    sigma_m: float = math.nan
    calibration: bool = False  # this is the calibration scan (MFCM's template source)
    detect_ms: float = math.nan  # wall time of the detect call [ms]
    seed: int = 0  # the detector's random seed
    up_x: float = math.nan  # the reported bollard axis (unit, lidar frame)
    up_y: float = math.nan
    up_z: float = math.nan

    @staticmethod
    def from_detection(
        scan: int, method: str, det: Detection, *, calibration: bool, detect_ms: float, seed: int = 0
    ) -> ScanResult:
        p = det.p_lidar if det.found and det.p_lidar is not None else np.full(3, math.nan)
        up = det.normal_lidar if det.found and det.normal_lidar is not None else np.full(3, math.nan)
        return ScanResult(
            scan=scan,
            method=method,
            found=bool(det.found),
            reason=det.reason or "",
            x=float(p[0]),
            y=float(p[1]),
            z=float(p[2]),
            paper_error_m=float(det.paper_error_m) if det.found else math.nan,
            n_points=int(det.n_points),
            fitness=float(det.fitness),
            rmse_m=float(det.rmse_m),
            sigma_m=float(det.sigma_m),
            calibration=calibration,
            detect_ms=detect_ms,
            seed=seed,
            up_x=float(up[0]),
            up_y=float(up[1]),
            up_z=float(up[2]),
        )

    @staticmethod
    def failed(scan: int, method: str, reason: str, *, calibration: bool, seed: int = 0) -> ScanResult:
        """A row for a scan the method could not run on (unreadable scan, detector refusal)."""
        return ScanResult(scan=scan, method=method, found=False, reason=reason, calibration=calibration, seed=seed)

    @property
    def p_lidar(self) -> np.ndarray:
        return np.array([self.x, self.y, self.z])

    @property
    def up_lidar(self) -> np.ndarray:
        return np.array([self.up_x, self.up_y, self.up_z])


_LEADING = ("scan", "method", "seed", "found", "x", "y", "z")
CSV_COLUMNS: tuple[str, ...] = _LEADING + tuple(f.name for f in fields(ScanResult) if f.name not in _LEADING)


def write_results_csv(path: Path, results: list[ScanResult]) -> None:
    """One row per scan x method x seed, sorted so; NaN is written as an empty cell."""
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=CSV_COLUMNS)
        writer.writeheader()
        for r in sorted(results, key=lambda r: (r.scan, r.method, r.seed)):
            row = asdict(r)
            writer.writerow({k: ("" if isinstance(v, float) and math.isnan(v) else v) for k, v in row.items()})
