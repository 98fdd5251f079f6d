"""Shared inputs and independent checks for the preview's tests (no tests here).

A real bundled scan, a detection made from the dataset's reference label (not from perception's code), a
smooth joint trajectory, a pinhole projection written from the camera definition, a visualizer that only
records the commands it is sent, and the headless-chromium command of the platform notes.
"""

from __future__ import annotations

import csv
import shutil
import subprocess
import tempfile
from pathlib import Path

import meshcat
import numpy as np
import pinocchio as pin

from perception.io import read_pcd
from perception.scan import Scan
from perception.types import Detection
from planning.types import Trajectory
from robots.robot import Robot

REPO = Path(__file__).resolve().parents[1]
SCAN_ID = 99
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]  # fmt: skip
VIEW_W, VIEW_H = 1280, 800
SCREENSHOT_TIMEOUT_S = 120.0


def has_chromium() -> bool:
    return Path(CHROMIUM).is_file() or shutil.which("chromium") == CHROMIUM


def load_scan(scan_id: int = SCAN_ID) -> Scan:
    return read_pcd(REPO / "data" / "scans" / f"point_cloud_{scan_id}.pcd")


def reference_detection(scan: Scan, scan_id: int = SCAN_ID) -> Detection:
    """A found detection at the dataset's reference label: its point, axis, and the scan's head-top points."""
    with open(REPO / "data" / "reference.csv", newline="") as fh:
        row = next(r for r in csv.DictReader(fh) if int(r["scene"]) == scan_id)
    p = np.array([float(row[k]) for k in ("x", "y", "z")])
    up = np.array([float(row[k]) for k in ("up_x", "up_y", "up_z")])
    up /= np.linalg.norm(up)
    pts = scan.points_xyz()
    d = pts - p
    along = d @ up
    radial = np.linalg.norm(d - along[:, None] * up, axis=1)
    top = pts[(np.abs(along) < 0.03) & (radial < 0.15)]
    return Detection(found=True, method="reference", p_lidar=p, normal_lidar=up, points_lidar=top, n_points=len(top))


def failed_detection() -> Detection:
    return Detection(found=False, method="3dfm", reason="nothing stands at the bollard head's height")


def smooth_trajectory(robot: Robot, delta_q: np.ndarray, duration_s: float = 3.0, dt_s: float = 0.01) -> Trajectory:
    """From ``robot.q_observe`` to ``q_observe + delta_q`` with a quintic (rest-to-rest) time law."""
    t = np.arange(0.0, duration_s + 0.5 * dt_s, dt_s)
    s = t / duration_s
    blend = 10 * s**3 - 15 * s**4 + 6 * s**5
    q = robot.q_observe + blend[:, None] * np.asarray(delta_q)[None, :]
    qd = np.gradient(q, dt_s, axis=0)
    return Trajectory(t=t, q=q, qd=qd, qdd=np.gradient(qd, dt_s, axis=0), dt_s=dt_s, joint_names=robot.joint_names)


def geometry_placements(robot: Robot, q: np.ndarray) -> dict[str, np.ndarray]:
    """``T_base_geometry`` of every visual geometry object at ``q``, by name (plain Pinocchio)."""
    data = robot.model.createData()
    gdata = robot.visual_model.createData()
    pin.forwardKinematics(robot.model, data, q)
    pin.updateGeometryPlacements(robot.model, data, robot.visual_model, gdata)
    return {obj.name: gdata.oMg[i].homogeneous.copy() for i, obj in enumerate(robot.visual_model.geometryObjects)}


def frame_pose(robot: Robot, q: np.ndarray, frame: str) -> np.ndarray:
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    return data.oMf[robot.model.getFrameId(frame)].homogeneous.copy()


def project(eye: np.ndarray, target: np.ndarray, fov_deg: float, p: np.ndarray, w: int, h: int) -> np.ndarray:
    """Pixels (u right, v down) of points ``p`` (N, 3) seen from ``eye`` looking at ``target``, z up."""
    forward = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    d = np.atleast_2d(p) - eye
    x, y, z = d @ right, d @ up, d @ forward
    f = 0.5 * h / np.tan(np.radians(fov_deg) / 2.0)
    uv = np.stack([w / 2.0 + f * x / z, h / 2.0 - f * y / z], axis=-1)
    uv[z <= 0] = np.nan
    return uv


def screenshot(html: Path, png: Path) -> None:
    """Render ``html`` with headless chromium (SwiftShader WebGL) into ``png``."""
    with tempfile.TemporaryDirectory() as profile:
        cmd = [
            CHROMIUM, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", f"--window-size={VIEW_W},{VIEW_H}",
            "--virtual-time-budget=5000", f"--screenshot={png}", html.resolve().as_uri() + "#still",  # the first frame, not the playing animation
        ]  # fmt: skip
        subprocess.run(cmd, check=True, capture_output=True, timeout=SCREENSHOT_TIMEOUT_S)


class RecordingWindow:
    """Stands in for meshcat's ZMQ window: keeps every lowered command, answers nothing."""

    def __init__(self) -> None:
        self.commands: list[dict] = []

    def send(self, command: object) -> None:
        self.commands.append(command.lower())  # type: ignore[attr-defined]

    def last(self, kind: str, path: str) -> dict | None:
        hits = [c for c in self.commands if c["type"] == kind and c.get("path") == path]
        return hits[-1] if hits else None


def recording_visualizer() -> tuple[meshcat.Visualizer, RecordingWindow]:
    window = RecordingWindow()
    return meshcat.Visualizer(window=window), window


def matrix_of(command: dict) -> np.ndarray:
    """A set_transform command's 4x4 matrix (meshcat sends it column-major)."""
    return np.asarray(command["matrix"], dtype=np.float64).reshape(4, 4).T
