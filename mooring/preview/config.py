"""Typed preview configuration: every colour, size, rate and address of the preview, with its default, here.

Load from TOML with :meth:`PreviewConfig.from_toml` (a ``[preview]`` table, or the file's top level); any
table or key left out keeps its default. Colours are RGB triples in [0, 1].
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from perception.config import tables_from_dict

Rgb = tuple[float, float, float]
Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class ScanStyle:
    """How the lidar scan is drawn: a downsampled, colour-mapped point cloud."""

    max_points: int = 20_000  # the valid points are thinned evenly to at most this many
    colour_by: str = "height"  # "height" (along ``height_axis_lidar``) or "reflectivity"
    height_axis_lidar: Vec3 = (0.0, 1.0, 0.0)  # world up is close to the lidar's +y in this dataset
    colormap: str = "viridis"  # a matplotlib colormap name
    clip_percentiles: tuple[float, float] = (2.0, 98.0)  # colour range, robust to outliers [%] ...
    range_radius_m: float = 2.5  # ... of the points this close to the lidar (far walls would flatten it)
    point_size_m: float = 0.015


@dataclass(frozen=True)
class DetectionStyle:
    """The detector's output: its points, its centroid and the bollard model at the estimated pose."""

    points_colour: Rgb = (1.0, 0.0, 1.0)
    point_size_m: float = 0.025
    centroid_colour: Rgb = (1.0, 0.0, 0.0)
    centroid_radius_m: float = 0.03
    bollard_colour: Rgb = (0.72, 0.74, 0.80)
    bollard_opacity: float = 0.7
    rejected_opacity: float = 0.35  # a failed detection's best candidate is drawn faint


@dataclass(frozen=True)
class EyeStyle:
    """The rope's eye: a torus at the TCP whose axis is the TCP frame's ``axis``."""

    default_diameter_m: float = 0.6  # used when the scene gives no eye diameter
    tube_radius_m: float = 0.015
    axis: str = "z"  # the TCP frame axis normal to the eye's plane
    colour: Rgb = (0.0, 0.45, 1.0)
    ring_segments: int = 48
    tube_segments: int = 12
    path_colour: Rgb = (0.0, 0.45, 1.0)  # the TCP's path over the trajectory


@dataclass(frozen=True)
class ArmStyle:
    """The arm, from its URDF's visual geometry (colours from the URDF unless overridden)."""

    colour: tuple[float, float, float, float] | None = None  # RGBA override of the URDF's colours
    root_node: str = "arm"


@dataclass(frozen=True)
class CellStyle:
    """The fixed cell: the quay box and the frames."""

    quay_colour: Rgb = (0.55, 0.55, 0.52)
    quay_opacity: float = 0.35
    triad_scale_m: float = 0.3


@dataclass(frozen=True)
class AnimationStyle:
    """The placement's animation: the trajectory resampled at ``fps`` into Meshcat animation frames."""

    fps: float = 30.0
    autoplay_live: bool = True  # the live viewer starts playing at once
    autoplay_html: bool = False  # the static page opens at the first frame (press play)
    repetitions: int = 1


@dataclass(frozen=True)
class CameraStyle:
    """A fixed camera, so that a screenshot shows the scene where one expects it.

    ``eye_base`` and ``target_base`` [m] in the robot's base frame; when None, the target is the centre of
    the scene's key points (base, lidar, detection, TCP path) and the eye lies along ``direction_base``
    far enough for them all to fit in the view (``margin`` > 1 leaves room).
    Meshcat's default camera has a 75 degree vertical field of view.
    """

    eye_base: Vec3 | None = None
    target_base: Vec3 | None = None
    direction_base: Vec3 = (1.0, -1.3, 0.9)
    margin: float = 1.15
    fov_deg: float = 75.0  # the viewer's camera (meshcat's default), used only for framing
    min_distance_m: float = 1.0


@dataclass(frozen=True)
class MessageStyle:
    """The operator's message (why detection or planning failed) as a panel fixed in front of the camera."""

    width_chars: int = 48  # line wrap
    font_px: int = 34
    image_width_px: int = 1024
    text_colour: tuple[int, int, int] = (255, 255, 255)
    panel_colour: tuple[int, int, int] = (170, 25, 25)
    panel_width: float = 1.1  # in the camera's frame, at ``panel_distance`` in front of it [m]
    panel_distance: float = 1.0
    panel_height_offset: float = 0.52  # the panel's centre above the view's centre, at that distance


@dataclass(frozen=True)
class ViewStyle:
    """The page: background and title."""

    background_top: Rgb = (0.89, 0.90, 0.92)
    background_bottom: Rgb = (0.89, 0.90, 0.92)
    title: str = "Mooring preview"
    show_grid: bool = True


@dataclass(frozen=True)
class ServerConfig:
    """The live server: loopback only; port 0 lets the OS choose a free port."""

    host: str = "127.0.0.1"
    web_port: int = 0
    zmq_port: int = 0
    start_timeout_s: float = 20.0
    stop_timeout_s: float = 5.0
    request_timeout_s: float = 60.0  # a scene command the server does not answer in this time fails
    parent_poll_s: float = 1.0  # the server exits when its parent process is gone, checked this often


@dataclass(frozen=True)
class SnapshotConfig:
    """A PNG of the static page from headless chromium (SwiftShader WebGL, no GPU, no network)."""

    browser: str = "chromium"  # an executable name on PATH, or a path
    width_px: int = 1280
    height_px: int = 800
    virtual_time_budget_ms: int = 5000  # page time the browser lets pass before the shot
    timeout_s: float = 120.0


@dataclass(frozen=True)
class PreviewConfig:
    scan: ScanStyle = field(default_factory=ScanStyle)
    detection: DetectionStyle = field(default_factory=DetectionStyle)
    eye: EyeStyle = field(default_factory=EyeStyle)
    arm: ArmStyle = field(default_factory=ArmStyle)
    cell: CellStyle = field(default_factory=CellStyle)
    animation: AnimationStyle = field(default_factory=AnimationStyle)
    camera: CameraStyle = field(default_factory=CameraStyle)
    message: MessageStyle = field(default_factory=MessageStyle)
    view: ViewStyle = field(default_factory=ViewStyle)
    server: ServerConfig = field(default_factory=ServerConfig)
    snapshot: SnapshotConfig = field(default_factory=SnapshotConfig)

    @staticmethod
    def from_dict(data: dict[str, Any]) -> PreviewConfig:
        """Build from nested tables; unknown tables or keys raise ``ValueError`` naming them."""
        return tables_from_dict(PreviewConfig, data, "preview")

    @staticmethod
    def from_toml(path: str | Path) -> PreviewConfig:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
        return PreviewConfig.from_dict(data.get("preview", data))

    def replace(self, **tables: Any) -> PreviewConfig:
        """A copy with some tables replaced, e.g. ``cfg.replace(scan=ScanStyle(max_points=5000))``."""
        return dataclasses.replace(self, **tables)
