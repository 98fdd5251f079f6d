"""The joints file beside a folder of scans: which arm took each scan, at which joint angles.

``joints.csv`` has one row per (robot, scan): columns ``robot, scene, q1 .. qN`` with the joint angles in
radians, in the arm's joint order. The ``robot`` column is what keeps one arm's angles from being applied
to another: a file without it, or whose row for a scan names another arm, is refused.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

import numpy as np

JOINTS_FILE = "joints.csv"


class JointsFileError(ValueError):
    """A joints file cannot give the angles asked for; ``path``, ``scene`` and ``robot`` say which."""

    def __init__(self, path: Path, scene: str, robot: str, problem: str) -> None:
        self.path = Path(path)
        self.scene = scene
        self.robot = robot
        super().__init__(f"{self.path}: {problem}")


def write_joints_csv(path: Path, robot: str, rows: Sequence[tuple[str, np.ndarray]]) -> Path:
    """Write ``rows`` of (scan file name, q [rad]) taken by arm ``robot`` to ``path``; returns the path."""
    nq = {len(q) for _, q in rows}
    if len(nq) > 1:
        raise ValueError(f"the rows for {robot!r} hold joint vectors of different lengths {sorted(nq)}")
    n = nq.pop() if nq else 0
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["robot", "scene"] + [f"q{i + 1}" for i in range(n)])
        for scene, q in rows:
            writer.writerow([robot, scene] + [f"{float(v):.9f}" for v in q])
    return path


def read_joints_csv(path: Path, scene: Path, robot: str, nq: int) -> np.ndarray:
    """The joint angles (nq,) [rad] recorded in ``path`` for the scan ``scene`` taken by arm ``robot``.

    ``JointsFileError`` (one sentence) when the file has no ``robot`` column, has no row for the scan, has
    rows for the scan taken by other arms only, or the row lacks ``q1..q<nq>`` or holds non-finite values.
    """
    path = Path(path)
    names = {scene.name, scene.stem, str(scene)}
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        columns = reader.fieldnames or []
        if "robot" not in columns or "scene" not in columns:
            raise JointsFileError(
                path,
                scene.name,
                robot,
                f"has no 'robot' and 'scene' columns, so it cannot say which arm its joint angles are for "
                f"(python -m mooring.scan_joints writes such a file for {robot})",
            )
        others: set[str] = set()
        for row in reader:
            if row.get("scene") not in names:
                continue
            if row.get("robot") != robot:
                others.add(str(row.get("robot")))
                continue
            try:
                q = np.array([float(row[f"q{i + 1}"]) for i in range(nq)])
            except (KeyError, TypeError, ValueError):
                raise JointsFileError(
                    path, scene.name, robot, f"the row for {scene.name} ({robot}) lacks numbers q1..q{nq}"
                ) from None
            extra = [c for c in columns if c.startswith("q") and c[1:].isdigit() and int(c[1:]) > nq and row.get(c)]
            if extra:
                raise JointsFileError(
                    path, scene.name, robot, f"the row for {scene.name} gives more than the {nq} joints of {robot}"
                )
            if not np.isfinite(q).all():
                raise JointsFileError(path, scene.name, robot, f"the row for {scene.name} has non-finite angles")
            return q
    if others:
        raise JointsFileError(
            path,
            scene.name,
            robot,
            f"the joint angles for {scene.name} are for {', '.join(sorted(others))}, not for {robot}",
        )
    raise JointsFileError(path, scene.name, robot, f"has no joint angles for {scene.name}")


def parse_joint_text(text: str, n: int, option: str = "--joints") -> np.ndarray:
    """``"q1,q2,..."`` in radians (or ``"deg:a1,a2,..."`` in degrees) -> (n,) array [rad]; ``ValueError``
    naming ``option`` unless it holds exactly ``n`` finite numbers."""
    unit = 1.0
    if text.startswith("deg:"):
        text, unit = text[4:], np.pi / 180.0
    try:
        q = np.array([float(v) for v in text.replace(" ", "").split(",") if v != ""])
    except ValueError:
        raise ValueError(f"{option} must be {n} comma-separated numbers, not {text!r}") from None
    if q.shape != (n,) or not np.isfinite(q).all():
        raise ValueError(f"{option} must be {n} finite comma-separated numbers, got {text!r}")
    return q * unit
