"""A fixed viewpoint: where the camera is, what it looks at, and how that is set in Meshcat.

Meshcat 0.3.2's orbit controls always look at the viewer's origin, and its camera sits under
``/Cameras/default/rotated`` in y-up coordinates: a z-up offset (dx, dy, dz) is (dx, dz, -dy) there.
So to look at ``target`` the drawing's root ``/meshcat`` (the base frame) and the grid are shifted by
``-target``; the camera is then placed at ``eye - target``. Orbiting turns about the target.
"""

from __future__ import annotations

from dataclasses import dataclass

import meshcat
import numpy as np

from mooring.preview.config import CameraStyle


@dataclass(frozen=True)
class CameraPose:
    """Eye and target [m] in the robot's base frame (z up) and the vertical field of view [deg]."""

    eye_base: np.ndarray
    target_base: np.ndarray
    fov_deg: float


def frame_points(points_base: np.ndarray, style: CameraStyle) -> CameraPose:
    """The configured camera, or one that fits ``points_base`` (N, 3) [m] in the view along ``direction_base``."""
    pts = np.atleast_2d(np.asarray(points_base, dtype=np.float64))
    if style.target_base is not None:
        target = np.asarray(style.target_base, dtype=np.float64)
    else:
        target = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    if style.eye_base is not None:
        return CameraPose(np.asarray(style.eye_base, dtype=np.float64), target, style.fov_deg)
    radius = float(np.max(np.linalg.norm(pts - target, axis=1))) if len(pts) else 0.0
    distance = max(style.min_distance_m, style.margin * radius / np.sin(np.radians(style.fov_deg) / 2.0))
    direction = np.asarray(style.direction_base, dtype=np.float64)
    return CameraPose(target + distance * direction / np.linalg.norm(direction), target, style.fov_deg)


def apply_camera(vis: meshcat.Visualizer, pose: CameraPose) -> None:
    """Point Meshcat's default camera from ``pose.eye_base`` at ``pose.target_base``.

    ``vis`` is the drawing's root (``/meshcat``), whose transform this sets.
    """
    T_view_base = np.eye(4)
    T_view_base[:3, 3] = -pose.target_base
    vis.set_transform(T_view_base)
    vis["/Grid"].set_transform(T_view_base)
    vis["/Cameras/default"].set_transform(np.eye(4))
    dx, dy, dz = pose.eye_base - pose.target_base
    vis["/Cameras/default/rotated/<object>"].set_property("position", [float(dx), float(dz), float(-dy)])
