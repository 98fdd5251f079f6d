"""The dataset's side files: scan ids, reference labels (``reference.csv``) and poses to the calibration
scan's frame (``scan_to_calibration.csv``)."""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perception.evaluation.errors import LabelFileError, ScanSetError

_SCAN_NAME = re.compile(r"^point_cloud_(\d+)\.pcd$")
_POSE_COLUMNS = tuple(f"T{r}{c}" for r in range(4) for c in range(4))


@dataclass(frozen=True)
class ReferenceLabel:
    """The reference head-top point of one scan, in that scan's lidar frame."""

    scan: int
    p_lidar: np.ndarray  # (3,) [m]
    up_lidar: np.ndarray  # (3,) unit bollard up axis
    status: str  # "ok" or "doubtful"


def scan_id(path: Path) -> int:
    """The N of ``point_cloud_N.pcd``; ``ValueError`` for any other name."""
    m = _SCAN_NAME.match(Path(path).name)
    if m is None:
        raise ValueError(f"{path} is not named point_cloud_N.pcd.")
    return int(m.group(1))


def list_scans(directory: Path) -> list[Path]:
    """Every ``point_cloud_N.pcd`` in ``directory``, in increasing N."""
    directory = Path(directory)
    if not directory.is_dir():
        raise ScanSetError(f"scan directory {directory} does not exist.", directory=directory)
    paths = [p for p in directory.iterdir() if _SCAN_NAME.match(p.name)]
    if not paths:
        raise ScanSetError(f"{directory} holds no point_cloud_N.pcd files.", directory=directory)
    return sorted(paths, key=scan_id)


def _rows(path: Path, needed: tuple[str, ...]) -> list[dict[str, str]]:
    path = Path(path)
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        missing = [c for c in needed if c not in (reader.fieldnames or [])]
        if missing:
            raise LabelFileError(f"{path} lacks the columns {missing}.", path=path)
        return list(reader)


def read_reference(path: Path) -> dict[int, ReferenceLabel]:
    """Reference labels keyed by scan id (columns ``scene, x, y, z, up_x, up_y, up_z, status``)."""
    out: dict[int, ReferenceLabel] = {}
    for i, row in enumerate(_rows(path, ("scene", "x", "y", "z", "up_x", "up_y", "up_z")), start=1):
        try:
            scan = int(row["scene"])
            p = np.array([float(row[k]) for k in ("x", "y", "z")])
            up = np.array([float(row[k]) for k in ("up_x", "up_y", "up_z")])
        except ValueError as exc:
            raise LabelFileError(f"{path} row {i} has a non-numeric value ({exc}).", path=Path(path), row=i) from exc
        out[scan] = ReferenceLabel(scan=scan, p_lidar=p, up_lidar=up, status=row.get("status", "ok") or "ok")
    return out


def read_poses(path: Path) -> dict[int, np.ndarray]:
    """4x4 transforms ``T_calib_scan`` (from each scan's lidar frame to the calibration scan's) by scan id."""
    out: dict[int, np.ndarray] = {}
    for i, row in enumerate(_rows(path, ("scene",) + _POSE_COLUMNS), start=1):
        try:
            T = np.array([float(row[c]) for c in _POSE_COLUMNS]).reshape(4, 4)
        except ValueError as exc:
            raise LabelFileError(f"{path} row {i} has a non-numeric value ({exc}).", path=Path(path), row=i) from exc
        if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0]):
            raise LabelFileError(f"{path} row {i} is not a rigid transform (last row {T[3]}).", path=Path(path), row=i)
        out[int(row["scene"])] = T
    return out
