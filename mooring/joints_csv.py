"""The joints file beside a folder of scans: which arm took each scan, at which joint angles.

``joints.csv`` has one row per (robot, scan): columns ``robot, scene, q1 .. qN`` with the joint angles in
radians, in the arm's joint order. The ``robot`` column is what keeps one arm's angles from being applied
to another: a file without it, or whose row for a scan names another arm, is refused.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from perception.io import InputFileError, clip, parse_decimal, read_regular_file

JOINTS_FILE = "joints.csv"
MAX_JOINTS_FILE_BYTES = 1024 * 1024  # cap on a joints file [bytes] (the bundled one: under 2 kB)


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
    try:
        text = read_regular_file(path, MAX_JOINTS_FILE_BYTES, "joints file").decode("utf-8")
    except InputFileError as exc:
        raise JointsFileError(path, scene.name, robot, exc.problem) from None
    except UnicodeDecodeError:
        raise JointsFileError(path, scene.name, robot, "is not UTF-8 text") from None
    try:
        return _row_for(path, io.StringIO(text, newline=""), names, scene, robot, nq)
    except csv.Error as exc:
        raise JointsFileError(path, scene.name, robot, f"is not a readable CSV table ({clip(str(exc))})") from None


def _row_for(path: Path, fh: io.StringIO, names: set[str], scene: Path, robot: str, nq: int) -> np.ndarray:
    """The row of :func:`read_joints_csv` (the file's text already read and bounded)."""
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
        q = np.empty(nq)
        for i in range(nq):
            raw = row.get(f"q{i + 1}")
            if not raw:
                raise JointsFileError(path, scene.name, robot, f"the row for {scene.name} ({robot}) lacks q1..q{nq}")
            value = parse_decimal(raw)
            if value is None:
                raise JointsFileError(
                    path, scene.name, robot, f"the row for {scene.name} has q{i + 1} = {clip(raw)}, not a finite number"
                )
            q[i] = value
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


def parse_joint_text(text: str, n: int | None, option: str = "--joints") -> np.ndarray:
    """``"q1,q2,..."`` in radians (or ``"deg:a1,a2,..."`` in degrees) -> (n,) array [rad].

    ``n`` None: any number of fields (the arm, which says how many, is not loaded yet). Each field is a plain
    ASCII decimal (``-0.8``, ``1.5e-1``), spaces around it allowed; empty fields, NaN, inf, overflowing
    (``1e400``) and odd numerals (``0x1``, ``1_0``, non-ASCII digits) are refused with a ``ValueError`` naming
    ``option``.
    """
    unit = 1.0
    if text.startswith("deg:"):
        text, unit = text[4:], np.pi / 180.0
    if not text.strip():
        raise ValueError(f"{option} is empty: it takes the arm's joint angles, 'q1,...,qn' [rad]")
    fields = text.split(",")
    count = "comma-separated" if n is None else f"{n} comma-separated"
    if n is not None and len(fields) != n:
        raise ValueError(f"{option} must be {count} numbers, got {len(fields)} fields in {clip(text)}")
    q = np.empty(len(fields))
    for i, field in enumerate(fields):
        if not field.strip():
            raise ValueError(f"{option} must be {count} numbers, and field {i + 1} of {clip(text)} is empty")
        value = parse_decimal(field)
        if value is None:
            raise ValueError(
                f"{option} must be {count} finite decimal numbers, and field {i + 1}, {clip(field.strip())}, is not one"
            )
        q[i] = value
    return q * unit
