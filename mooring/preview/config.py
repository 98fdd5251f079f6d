"""Typed preview configuration: every colour, size, rate and address of the preview, with its default, here.

The ``[preview]`` section of the site file (:mod:`mooring.config`), or :meth:`PreviewConfig.from_toml`
(a ``[preview]`` table, or the file's top level); any table or key left out keeps its default. Read by
the project's one loader (:mod:`configkit`): bad keys and values are refused. Colours are RGB triples
in [0, 1].
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from configkit import Checked, from_mapping, read_toml, setting

Rgb = tuple[float, float, float]
Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class ScanStyle(Checked):
    """How the lidar scan is drawn: a downsampled, colour-mapped point cloud."""

    max_points: int = setting(20_000, ge=1, le=1_000_000)  # the valid points are thinned evenly to at most this many
    colour_by: Literal["height", "reflectivity"] = "height"  # "height" (along ``height_axis_lidar``) or "reflectivity"
    height_axis_lidar: Vec3 = setting(
        (0.0, 1.0, 0.0), ge=-1.0, le=1.0
    )  # world up is close to the lidar's +y in this dataset
    colormap: str = "viridis"  # a matplotlib colormap name
    clip_percentiles: tuple[float, float] = setting(
        (2.0, 98.0), ge=0.0, le=100.0
    )  # colour range, robust to outliers [%] ...
    range_radius_m: float = setting(
        2.5, gt=0.0, le=1000.0, unit="m"
    )  # ... of the points this close to the lidar (far walls would flatten it)
    point_size_m: float = setting(0.015, gt=0.0, le=1.0, unit="m")


@dataclass(frozen=True)
class DetectionStyle(Checked):
    """The detector's output: its points, its centroid and the bollard model at the estimated pose."""

    points_colour: Rgb = setting((1.0, 0.0, 1.0), ge=0.0, le=1.0)
    point_size_m: float = setting(0.025, gt=0.0, le=1.0, unit="m")
    centroid_colour: Rgb = setting((1.0, 0.0, 0.0), ge=0.0, le=1.0)
    centroid_radius_m: float = setting(0.03, gt=0.0, le=1.0, unit="m")
    bollard_colour: Rgb = setting((0.40, 0.44, 0.54), ge=0.0, le=1.0)  # slate: shows against the background and scan
    bollard_opacity: float = setting(0.9, ge=0.0, le=1.0)
    rejected_opacity: float = setting(0.35, ge=0.0, le=1.0)  # a failed detection's best candidate is drawn faint
    occupant_colour: Rgb = setting((1.0, 0.55, 0.0), ge=0.0, le=1.0)  # rope already on the bollard: eyes, lines
    occupant_point_size_m: float = setting(0.02, gt=0.0, le=1.0, unit="m")  # an eye's returns
    occupant_line_radius_m: float = setting(0.015, gt=0.0, le=1.0, unit="m")  # a line leading away, drawn as a rod


@dataclass(frozen=True)
class EyeStyle(Checked):
    """The rope's eye: a torus at the TCP whose axis is the TCP frame's ``axis``."""

    default_diameter_m: float = setting(0.6, gt=0.0, le=10.0, unit="m")  # used when the scene gives no eye diameter
    tube_radius_m: float = setting(0.015, gt=0.0, le=1.0, unit="m")
    axis: Literal["x", "y", "z"] = "z"  # the TCP frame axis normal to the eye's plane
    colour: Rgb = setting((0.0, 0.45, 1.0), ge=0.0, le=1.0)
    ring_segments: int = setting(48, ge=3, le=1024)
    tube_segments: int = setting(12, ge=3, le=256)
    path_colour: Rgb = setting((0.0, 0.45, 1.0), ge=0.0, le=1.0)  # the TCP's path over the trajectory


@dataclass(frozen=True)
class ArmStyle(Checked):
    """The arm, from its URDF's visual geometry (colours from the URDF unless overridden)."""

    colour: tuple[float, float, float, float] | None = setting(
        None, ge=0.0, le=1.0
    )  # RGBA override of the URDF's colours
    root_node: str = "arm"


@dataclass(frozen=True)
class CellStyle(Checked):
    """The fixed cell: the quay box and the frames."""

    quay_colour: Rgb = setting((0.55, 0.55, 0.52), ge=0.0, le=1.0)
    quay_opacity: float = setting(0.35, ge=0.0, le=1.0)
    triad_scale_m: float = setting(0.3, gt=0.0, le=10.0, unit="m")


@dataclass(frozen=True)
class AnimationStyle(Checked):
    """The placement's animation: the trajectory resampled at ``fps`` into Meshcat animation frames."""

    fps: float = setting(30.0, gt=0.0, le=240.0, unit="1/s")
    autoplay_live: bool = True  # the live viewer starts playing at once
    autoplay_html: bool = True  # the static page plays the placement once on open (page.html#still: first frame)
    repetitions: int = setting(1, ge=1, le=1000)


@dataclass(frozen=True)
class CameraStyle(Checked):
    """A fixed camera, so that a screenshot shows the scene where one expects it.

    ``eye_base`` and ``target_base`` [m] in the robot's base frame; when None, the target is the centre of
    the scene's key points (base, lidar, detection, TCP path) and the eye lies along ``direction_base``
    far enough for them all to fit in the view (``margin`` > 1 leaves room).
    Meshcat's default camera has a 75 degree vertical field of view.
    """

    eye_base: Vec3 | None = setting(None, ge=-1000.0, le=1000.0, unit="m")
    target_base: Vec3 | None = setting(None, ge=-1000.0, le=1000.0, unit="m")
    direction_base: Vec3 = setting((1.0, -1.3, 0.9), ge=-1000.0, le=1000.0)
    margin: float = setting(1.15, gt=0.0, le=100.0)
    fov_deg: float = setting(
        75.0, gt=1.0, lt=179.0, unit="deg"
    )  # the viewer's camera (meshcat's default), used only for framing
    min_distance_m: float = setting(1.0, gt=0.0, le=1000.0, unit="m")


@dataclass(frozen=True)
class MessageStyle(Checked):
    """The operator's message (why detection or planning failed) as a panel fixed in front of the camera."""

    width_chars: int = setting(48, ge=8, le=1000)  # line wrap
    font_px: int = setting(34, ge=4, le=512)
    image_width_px: int = setting(1024, ge=16, le=8192)
    text_colour: tuple[int, int, int] = setting((255, 255, 255), ge=0, le=255)
    panel_colour: tuple[int, int, int] = setting((170, 25, 25), ge=0, le=255)
    panel_width: float = setting(
        1.1, gt=0.0, le=100.0
    )  # in the camera's frame, at ``panel_distance`` in front of it [m]
    panel_distance: float = setting(1.0, gt=0.0, le=100.0)
    panel_height_offset: float = setting(
        0.52, ge=-100.0, le=100.0
    )  # the panel's centre above the view's centre, at that distance


@dataclass(frozen=True)
class ViewStyle(Checked):
    """The page: background and title."""

    background_top: Rgb = setting((0.89, 0.90, 0.92), ge=0.0, le=1.0)
    background_bottom: Rgb = setting((0.89, 0.90, 0.92), ge=0.0, le=1.0)
    title: str = "Mooring preview"
    show_grid: bool = True


@dataclass(frozen=True)
class ServerConfig(Checked):
    """The live server: loopback only; port 0 lets the OS choose a free port."""

    host: str = setting("127.0.0.1", min_length=1)  # a loopback address (the server refuses others)
    web_port: int = setting(0, ge=0, le=65535)
    zmq_port: int = setting(0, ge=0, le=65535)
    start_timeout_s: float = setting(20.0, gt=0.0, le=600.0, unit="s")
    stop_timeout_s: float = setting(5.0, gt=0.0, le=600.0, unit="s")
    request_timeout_s: float = setting(
        60.0, gt=0.0, le=600.0, unit="s"
    )  # a scene command the server does not answer in this time fails
    parent_poll_s: float = setting(
        1.0, gt=0.0, le=60.0, unit="s"
    )  # the server exits when its parent process is gone, checked this often


@dataclass(frozen=True)
class SnapshotConfig(Checked):
    """A PNG of the static page from headless chromium (SwiftShader WebGL, no GPU, no network)."""

    browser: str = "chromium"  # an executable name on PATH, or a path
    width_px: int = setting(1280, ge=16, le=8192)
    height_px: int = setting(800, ge=16, le=8192)
    virtual_time_budget_ms: int = setting(5000, ge=0, le=600_000)  # page time the browser lets pass before the shot
    timeout_s: float = setting(120.0, gt=0.0, le=600.0, unit="s")


@dataclass(frozen=True)
class PreviewConfig(Checked):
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
    def from_dict(data: dict[str, Any], source: str = "", prefix: str = "preview") -> PreviewConfig:
        """Build from nested tables; refuses bad keys and values with ``configkit.ConfigError``."""
        return from_mapping(PreviewConfig, data, source, prefix)

    @staticmethod
    def from_toml(path: str | Path) -> PreviewConfig:
        """The ``[preview]`` table of the file (or its top level when it has none)."""
        data = read_toml(path)
        if "preview" in data:
            return PreviewConfig.from_dict(data["preview"], str(path), "preview")
        return PreviewConfig.from_dict(data, str(path), "")

    def replace(self, **tables: Any) -> PreviewConfig:
        """A copy with some tables replaced, e.g. ``cfg.replace(scan=ScanStyle(max_points=5000))``."""
        return dataclasses.replace(self, **tables)
