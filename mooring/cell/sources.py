"""Recorded frames: a folder or glob of PCD files with time stamps and joints, or a ROS 2 bag.

PCD recordings: the files (``DIR`` means ``DIR/*.pcd``) and, beside them, ``frames.csv`` with a header
``file,t_s,<joint names...>``: each file's sweep start time [s] and the arm's joints [rad] then (linearly
interpolated in between). The files keep the dataset's layout (staggered, the site's ``pixel_shift``).

ROS 2 bags (``.mcap`` file or a rosbag2 folder with ``.db3``/``.mcap``, read with ``rosbags``): every
``sensor_msgs/msg/PointCloud2`` of an Ouster driver (organised, ``height`` rings x ``width`` columns,
row-major, with ``x y z`` and the per-point time ``t`` [ns] from the header stamp, i.e. the sweep's start)
and ``sensor_msgs/msg/JointState`` (positions by name, interpolated at any time). ouster-ros publishes
destaggered clouds, so perception runs on them with no pixel shift.
"""

from __future__ import annotations

import csv
import glob
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mooring.cell.config import LoopConfig
from mooring.cell.errors import SourceError
from mooring.cell.run import Frame, JointsAt, PlannedFrame
from mooring.cell.sensor import column_time_s, window_columns
from perception.io import PcdError, read_pcd
from perception.scan import Scan
from perception.sim import SimConfig
from robots.robot import Robot

_PC2_TYPES = {1: "i1", 2: "u1", 3: "<i2", 4: "<u2", 5: "<i4", 6: "<u4", 7: "<f4", 8: "<f8"}


@dataclass(frozen=True)
class RecordedFrame:
    t_start_s: float  # on the recording's clock, from its first frame [s]
    load: Callable[[], Scan]


def _lookup(t: np.ndarray, q: np.ndarray) -> JointsAt:
    def q_at(times: np.ndarray) -> np.ndarray:
        times = np.atleast_1d(times)
        return np.stack([np.interp(times, t, q[:, j]) for j in range(q.shape[1])], axis=1)

    return q_at


class RecordedSource:
    """Frames in time order with the recorded joints; the loop's clock starts at the first frame."""

    def __init__(
        self,
        name: str,
        frames: list[RecordedFrame],
        q_at: JointsAt,
        loop: LoopConfig,
        pixel_shift: tuple[int, ...] | None,
    ) -> None:
        if not frames:
            raise SourceError(name, "holds no frames")
        self.name, self.frames, self.q_at, self.loop, self.pixel_shift = name, frames, q_at, loop, pixel_shift
        starts = np.array([f.t_start_s for f in frames])
        self.rate_hz = float(1.0 / np.median(np.diff(starts))) if len(starts) > 1 else loop.frame_rate_hz

    def plan(
        self, k: int, azimuth_rad: float | None, window: bool, half_deg: float | None = None
    ) -> PlannedFrame | None:
        if k >= len(self.frames):
            return None
        rec = self.frames[k]
        scan = rec.load()
        config = SimConfig(
            width=scan.width, height=scan.height, frame_rate_hz=self.rate_hz, pixel_shift=self.pixel_shift or (0,)
        )
        if window:
            half = self.loop.window_half_deg if half_deg is None else half_deg
            cols = window_columns(-0.5 * np.pi if azimuth_rad is None else azimuth_rad, half, config)
            last = float(column_time_s(cols, config).max())
        else:
            last = 1.0 / self.rate_hz
        q_at, shift = self.q_at, self.pixel_shift

        def make(_: JointsAt) -> Frame:
            return Frame(scan, rec.t_start_s, q_at, shift)

        return PlannedFrame(rec.t_start_s, rec.t_start_s + last, make)


def pcd_source(spec: str, robot: Robot, loop: LoopConfig) -> tuple[RecordedSource, np.ndarray]:
    """PCD files (a folder or a glob) with their ``frames.csv``; returns the source and the first joints."""
    path = Path(spec)
    files = sorted(path.glob("*.pcd")) if path.is_dir() else sorted(Path(p) for p in glob.glob(spec))
    if not files:
        raise SourceError(spec, "matches no PCD files")
    table_path = files[0].parent / "frames.csv"
    if not table_path.is_file():
        raise SourceError(spec, f"has no {table_path} (file,t_s,<joint names>) beside the PCD files")
    with table_path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    header = [c.strip() for c in rows[0]] if rows else []
    names = list(robot.joint_names)
    if header[:2] != ["file", "t_s"] or header[2:] != names:
        raise SourceError(str(table_path), f"its header must be file,t_s,{','.join(names)}")
    by_file: dict[str, tuple[float, np.ndarray]] = {}
    for row in rows[1:]:
        if not row:
            continue
        try:
            values = np.array([float(v) for v in row[1:]])
        except ValueError:
            raise SourceError(str(table_path), f"row {row!r} holds a value that is not a number") from None
        if values.shape != (1 + len(names),) or not np.isfinite(values).all():
            raise SourceError(str(table_path), f"row {row!r} needs t_s and {len(names)} finite joint angles")
        by_file[row[0].strip()] = (float(values[0]), values[1:])
    missing = [f.name for f in files if f.name not in by_file]
    if missing:
        raise SourceError(str(table_path), f"has no row for {missing[0]}")
    entries = sorted((by_file[f.name][0], f, by_file[f.name][1]) for f in files)
    t = np.array([e[0] for e in entries])
    if np.any(np.diff(t) <= 0.0):
        raise SourceError(str(table_path), "its frame times t_s must increase strictly")
    t0 = float(t[0])
    q = np.array([e[2] for e in entries])

    def loader(f: Path) -> Callable[[], Scan]:
        def load() -> Scan:
            try:
                return read_pcd(f)
            except PcdError as exc:
                raise SourceError(str(f), str(exc)) from exc

        return load

    frames = [RecordedFrame(float(ti - t0), loader(f)) for ti, f, _ in entries]
    return RecordedSource(spec, frames, _lookup(t - t0, q), loop, None), q[0]


def cloud_to_scan(msg: Any, source: str) -> Scan:
    """A ``sensor_msgs/msg/PointCloud2`` (organised, row-major) as a ``Scan`` with its own fields."""
    fields = msg.fields
    h, w, step = int(msg.height), int(msg.width), int(msg.point_step)
    if h < 2 or w < 2:
        raise SourceError(source, f"a PointCloud2 of {h} x {w} points is not an organised lidar frame")
    names = [f.name for f in fields]
    for needed in ("x", "y", "z", "t"):
        if needed not in names:
            raise SourceError(source, f"PointCloud2 has no field {needed!r} (it has {names})")
    dtype = np.dtype(
        {
            "names": names,
            "formats": [_PC2_TYPES[int(f.datatype)] for f in fields],
            "offsets": [int(f.offset) for f in fields],
            "itemsize": step,
        }
    )
    data = np.frombuffer(bytes(msg.data), dtype=dtype, count=h * w)
    points = np.zeros(h * w, np.dtype([(n, dtype.fields[n][0]) for n in names]))  # type: ignore[index]
    for n in names:
        points[n] = data[n]
    xyz = np.stack([points["x"], points["y"], points["z"]], axis=1)
    finite = np.isfinite(xyz).all(axis=1)
    for n in ("x", "y", "z"):
        points[n][~finite] = 0.0
    return Scan(points=points, width=w, height=h, order="row-major", source=source)


def bag_source(spec: str, robot: Robot, loop: LoopConfig) -> tuple[RecordedSource, np.ndarray]:
    """A ROS 2 bag with Ouster ``PointCloud2`` frames and ``JointState``; the source and the first joints."""
    try:
        from rosbags.highlevel import AnyReader
    except ImportError:
        raise SourceError(spec, "reading ROS 2 bags needs the rosbags package") from None
    path = Path(spec)
    if not path.exists():
        raise SourceError(spec, "does not exist")
    clouds: list[tuple[float, Any]] = []
    joints: list[tuple[float, np.ndarray]] = []
    names = list(robot.joint_names)
    try:
        with AnyReader([path]) as reader:
            for conn, _, raw in reader.messages():
                if conn.msgtype == "sensor_msgs/msg/PointCloud2":
                    msg: Any = reader.deserialize(raw, conn.msgtype)
                    clouds.append((msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec, msg))
                elif conn.msgtype == "sensor_msgs/msg/JointState":
                    msg = reader.deserialize(raw, conn.msgtype)
                    index = {n: i for i, n in enumerate(msg.name)}
                    if all(n in index for n in names):
                        q = np.array([float(msg.position[index[n]]) for n in names])
                        joints.append((msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec, q))
    except SourceError:
        raise
    except Exception as exc:  # rosbags raises its own error types for broken bags
        raise SourceError(spec, f"is not a readable ROS 2 bag ({exc})") from exc
    if not clouds:
        raise SourceError(spec, "holds no sensor_msgs/msg/PointCloud2 messages")
    if not joints:
        raise SourceError(spec, f"holds no sensor_msgs/msg/JointState with the joints {', '.join(names)}")
    clouds.sort(key=lambda c: c[0])
    joints.sort(key=lambda j: j[0])
    t0 = clouds[0][0]
    t_j = np.array([j[0] for j in joints]) - t0
    q_j = np.array([j[1] for j in joints])

    def loader(msg: Any, k: int) -> Callable[[], Scan]:
        return lambda: cloud_to_scan(msg, f"{spec}#{k}")

    frames = [RecordedFrame(t - t0, loader(m, k)) for k, (t, m) in enumerate(clouds)]
    q0 = _lookup(t_j, q_j)(np.array([0.0]))[0]
    return RecordedSource(spec, frames, _lookup(t_j, q_j), loop, (0,)), q0


def open_source(spec: str, robot: Robot, loop: LoopConfig) -> tuple[RecordedSource, np.ndarray]:
    """A bag (``.mcap``, ``.db3`` or a rosbag2 folder with ``metadata.yaml``) or PCD files."""
    path = Path(spec)
    if path.suffix in (".mcap", ".db3") or (path.is_dir() and (path / "metadata.yaml").is_file()):
        return bag_source(str(path.parent if path.suffix == ".db3" else path), robot, loop)
    return pcd_source(spec, robot, loop)
