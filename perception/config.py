"""Typed perception configuration: every tunable number of the per-frame path, with its default and its
allowed range, in one place.

Read the ``[perception]`` section of a site file with :meth:`PerceptionConfig.from_toml` (through the
project's one loader, :mod:`configkit`): any table or key left out keeps its default; unknown keys,
wrong types and out-of-range values are refused with :class:`configkit.ConfigError`. Work-setting values
(iterations, point counts, hypotheses) are capped so that no configuration makes a frame take seconds.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from configkit import Checked, ConfigError, from_mapping, load, read_toml, setting

BollardType = Literal["tb50", "tee", "kidney", "double_bitt"]  # the dataset's and perception/bollards' types


@dataclass(frozen=True)
class BollardConfig(Checked):
    """The bollard model: a CAD mesh and how it maps to the real bollard."""

    type: BollardType = "tb50"  # bollard type: "tb50" (the dataset's, the
    #   mesh below) or a generated one (data/bollards/<type>.obj, full size: scale = 1.0; see perception/bollards)
    mesh: str = setting("data/bollard/TMS-SGI-TB50_Bollard.obj", path="file")  # relative: against the project root
    mesh_unit_m: float = setting(
        0.001, gt=0.0, le=1.0, unit="m"
    )  # the mesh's length unit [m] (the CAD model is in millimetres)
    mesh_up_axis: Literal["x", "y", "z"] = "y"  # the mesh's up axis
    scale: float = setting(0.62, ge=0.05, le=20.0)  # real size / CAD size (0.60-0.70 plausible for the lab replica)
    sample_spacing_m: float = setting(
        0.005, ge=0.001, le=0.1, unit="m"
    )  # surface sampling of the template [m] (at scale)
    top_normal_min_cos: float = setting(0.9, ge=0.0, le=1.0)  # a face belongs to the top if normal . up >= this
    plane_ransac_threshold_m: float = setting(
        0.004, gt=0.0, le=0.1, unit="m"
    )  # RANSAC inlier band for the head's top plane [m] (at scale)
    template_bottom_fraction: float = setting(
        0.5, ge=0.0, lt=1.0
    )  # the 3DFM template spans the model from this fraction of its height up
    seed: int = setting(0, ge=0, lt=2**32)  # the per-frame random seed: the support's RANSAC (``--seed`` on the
    #   CLIs; the templates use a fixed sampling seed); a given seed is deterministic, and the answer does not
    #   depend on it (measured)


@dataclass(frozen=True)
class SensorConfig(Checked):
    """The lidar's image layout.

    ``pixel_shift`` is the per-ring column offset of a non-destaggered Ouster image (cycled over the
    rings; OS-1-64 in 1024x10 mode: 18, 12, 6, 0): the destaggered image is
    ``img[r, c] = raw[r, (c - shift[r]) % width]``. Use ``[0]`` for images already destaggered.
    """

    pixel_shift: tuple[int, ...] = setting((18, 12, 6, 0), ge=0, le=4096, min_length=1)


@dataclass(frozen=True)
class RoiConfig(Checked):
    """Where to look: the prior on the head top's position in the lidar frame.

    The lidar looks down at the bollard, so the head top is expected ``expected_depth_m`` below the
    lidar along its -y axis (the paper says 1.4 m; the dataset's scans show 1.13-1.17 m), within
    ``depth_tolerance_m``, and within ``lateral_radius_m`` of the -y axis.
    """

    expected_depth_m: float = setting(1.15, gt=0.0, le=100.0, unit="m")
    depth_tolerance_m: float = setting(0.40, gt=0.0, le=100.0, unit="m")
    lateral_radius_m: float = setting(0.65, gt=0.0, le=100.0, unit="m")
    min_range_m: float = setting(
        0.3, ge=0.0, le=10.0, unit="m"
    )  # returns closer than this are the sensor's own housing or the arm [m]


@dataclass(frozen=True)
class DenoiseConfig(Checked):
    """Organised outlier removal: a point needs ``min_neighbours`` of its 8 grid neighbours within reach."""

    neighbour_distance_m: float = setting(0.04, gt=0.0, le=1.0, unit="m")
    min_neighbours: int = setting(3, ge=0, le=8)


@dataclass(frozen=True)
class SupportConfig(Checked):
    """The surface the bollard stands on (quay, table): a RANSAC plane below the head top."""

    ransac_iterations: int = setting(
        256, ge=1, le=2000
    )  # plane hypotheses (the registration no longer hangs on the plane's exact tilt)
    ransac_threshold_m: float = setting(0.015, gt=0.0, le=0.5, unit="m")
    max_points: int = setting(2000, ge=3, le=20_000)  # RANSAC works on at most this many ROI points
    max_tilt_deg: float = setting(
        50.0, ge=0.0, le=90.0, unit="deg"
    )  # the support's normal is within this angle of the lidar's +y
    min_inlier_fraction: float = setting(
        0.0, ge=0.0, le=1.0
    )  # optional gate on the plane's share of the ROI (0: off; clutter makes it a lottery: 0.09-0.17 over seeds)
    min_inlier_points: int = setting(
        100, ge=3, le=100_000
    )  # the support needs this many ROI returns on it (an absolute count)
    max_planes: int = setting(3, ge=1, le=8)  # distinct planes tried, most supported first, until one holds the bollard
    distinct_deg: float = setting(
        10.0, gt=0.0, le=90.0, unit="deg"
    )  # a plane is another surface if tilted more than this from an earlier one ...
    distinct_offset_m: float = setting(0.05, gt=0.0, le=1.0, unit="m")  # ... or more than this above or below it [m]


@dataclass(frozen=True)
class SegmentConfig(Checked):
    """Cutting the head out of the scan, from heights above the support plane."""

    height_tolerance_m: float = setting(
        0.03, ge=0.0, le=1.0, unit="m"
    )  # slack on the template's height band above the support [m]
    cluster_distance_m: float = setting(0.03, gt=0.0, le=1.0, unit="m")  # points closer than this join one cluster [m]
    min_points: int = setting(60, ge=1, le=100_000)
    max_candidates: int = setting(3, ge=1, le=10)  # clusters registered per frame, largest first


@dataclass(frozen=True)
class IcpConfig(Checked):
    """Scan-to-template ICP (point-to-plane, trimmed), with a yaw search about the up axis."""

    yaw_hypotheses: int = setting(8, ge=1, le=36)  # coarse starts, evenly spaced about the support's normal
    refine_hypotheses: int = setting(
        8, ge=1, le=36
    )  # distinct coarse results refined on the full template (every one, up to this)
    refine_margin: float = setting(
        0.15, ge=0.0, le=1.0
    )  # ... if their coarse score is within this of the best's (the 120 deg basins of the rounded-triangle
    #   head score within 0.01 of each other on the coarse template)
    refine_source_points: int = setting(
        200, ge=3, le=2000
    )  # every distinct start is refined with this many source points ...
    refine_iterations: int = setting(6, ge=1, le=50)  # ... for this many iterations
    final_hypotheses: int = setting(
        0, ge=0, le=8
    )  # the best refined this many get a fine stage (0: the best goes straight to the re-cut, whose registration
    #   is the fine stage)
    recut_margin_m: float = setting(
        0.03, ge=0.0, le=0.5, unit="m"
    )  # re-cut: ROI points within the head's radius plus this of the registered axis
    reseat: bool = False  # register (yaw search, refinement, re-cut) a second time about the support the first
    #   registration stands the bollard on (its base plane, normal to its axis) instead of the RANSAC plane:
    #   MFCM's median to the labels 1.03 -> 0.83 cm (15 scans x 5 seeds; 3DFM unchanged) but one scan's seed
    #   spread 2.8 -> 6.5 mm and +4-5 ms CPU per frame (README, Perception); off by default for the speed
    recut_rounds: int = setting(2, ge=0, le=5)  # re-cut and re-register this many times once the pose is known
    coarse_iterations: int = setting(8, ge=1, le=50)
    coarse_source_points: int = setting(150, ge=3, le=2000)
    coarse_template_voxel_m: float = setting(
        0.012, ge=0.001, le=0.2, unit="m"
    )  # the coarse stage matches against a thinned template [m]
    fine_iterations: int = setting(15, ge=1, le=50)
    calibration_iterations: int = setting(
        4, ge=1, le=50
    )  # MFCM: the calibration surface refines the CAD's pose for this many iterations. It shows the head from
    #   above only: the first steps settle the top's height, further ones slide the pose along what it leaves
    #   loose (15 scans x seeds 0-4, 15 -> 4: median to the labels 1.05 -> 0.81 cm, seed spread 2.9 -> 1.4 mm,
    #   viewpoint RMS 0.97 -> 0.83 cm; seeds 5-14: median 1.04 -> 0.82 cm, but the worst scan's seed spread
    #   3.3 -> 4.0 mm; docs/perception.md, "The calibration refinement's iterations")
    max_correspondence_m: float = setting(0.05, gt=0.0, le=1.0, unit="m")
    fine_correspondence_m: float = setting(0.03, gt=0.0, le=1.0, unit="m")
    max_source_points: int = setting(
        600, ge=3, le=5000
    )  # fine stage: most of a candidate's points (less noise in the pose)
    shape_iterations: int = setting(8, ge=0, le=50)  # CAD refinement of a pose before its shape check
    convergence_m: float = setting(2e-4, gt=0.0, le=0.1, unit="m")


@dataclass(frozen=True)
class AcceptConfig(Checked):
    """When a candidate is the bollard: its fit to the template's shape and size."""

    inlier_distance_m: float = setting(
        0.03, gt=0.0, le=0.5, unit="m"
    )  # about 3 sigma of the OS-1's range noise at 1.2 m
    min_fitness: float = setting(
        0.8, ge=0.0, le=1.0
    )  # fraction of the candidate's points within inlier distance of the template
    max_rmse_m: float = setting(
        0.02, gt=0.0, le=0.5, unit="m"
    )  # 1.5x the fit's floor set by the OS-1's range noise here (RMSE 8-13.5 mm)
    min_top_coverage: float = setting(0.5, ge=0.0, le=1.0)  # fraction of the template's top surface seen in the scan
    coverage_radius_m: float = setting(
        0.02, gt=0.0, le=0.5, unit="m"
    )  # a top point counts as seen with a scan point this close [m] (~2x spacing)
    min_top_points: int = setting(40, ge=1, le=100_000)
    min_shape_fitness: float = setting(
        0.85, ge=0.0, le=1.0
    )  # fraction of the candidate's points within inlier distance of the CAD model
    #   (real scans 0.91-0.96; the head-sized box median 0.83)
    min_rim_coverage: float = setting(
        0.8, ge=0.0, le=1.0
    )  # fraction of the top's outer rim (outer quarter of its radius) seen: the top's outline and size:
    #   real scans 0.94-1.00; balls of 0.24-0.33 m 0.30-0.63 (they fill the middle, not the rim)
    rim_radius_fraction: float = setting(
        0.75, gt=0.0, lt=1.0
    )  # the rim is the template's top points beyond this fraction of its radius
    min_relief_ratio: float = setting(
        0.97, ge=0.0, le=10.0
    )  # (plane RMS / model RMS) of the top points: the model must explain the top about as well as a plane
    #   or better (15 real scans x 5 seeds x 2 methods 1.09-1.23; a head-sized box ray-cast into the bundled
    #   scans median 0.80, p95 0.89: between them)
    max_see_through: float = setting(
        0.12, ge=0.0, le=1.0
    )  # fraction of the model's surface facing the lidar that the scan may see past (see detect.view_check)
    #   (15 real scans x 2 seeds x 2 methods: median 0.1 %, max 8.1 %; another type's head under a template,
    #   simulated: 13 % and more)
    clear_above_m: float = setting(
        0.04, ge=0.0, le=1.0, unit="m"
    )  # free space above the head: no returns this far above its top [m]
    clear_ring_m: tuple[float, float] = setting(
        (0.04, 0.12), ge=0.0, le=2.0, unit="m"
    )  # free ring around the head, beyond its radius [m]
    max_clear_violations: float = setting(
        0.05, ge=0.0, le=1.0
    )  # allowed fraction (of the candidate's size) of returns in free space
    systematic_sigma_m: float = setting(
        0.01, ge=0.0, le=1.0, unit="m"
    )  # 1-sigma bias of the reported point beyond its statistical spread [m]:
    #   the registration's agreement with the dataset's reference labels (median ~1.2 cm, README)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.clear_ring_m[0] < self.clear_ring_m[1]:
            raise ConfigError("clear_ring_m", self.clear_ring_m, "must be [inner, outer] with inner < outer")


@dataclass(frozen=True)
class OccupantConfig(Checked):
    """Rope already on the bollard (another ship's eye and line): how thin returns are told apart and how
    eyes and lines are found around a found bollard (:mod:`perception.thin`, :mod:`perception.occupants`)."""

    min_tube_diameter_m: float = setting(
        0.016, gt=0.0, le=0.5, unit="m"
    )  # the thinnest rope looked for [m]; must not be below the sensor's resolution (below)
    max_tube_diameter_m: float = setting(0.040, gt=0.0, le=0.5, unit="m")  # the thickest rope [m]
    sensor_resolution_m: float = setting(
        0.0107, gt=0.0, le=0.5, unit="m"
    )  # the lidar's coarsest beam spacing at the working range [m] (OS-1-64: 33.4 deg over 63 ring gaps,
    #   9.3 mrad, x 1.15 m): the smallest rope width the beams resolve
    thin_step_m: float = setting(
        0.05, ge=0.02, le=1.0, unit="m"
    )  # a thin return has returns this much farther on both sides [m] (4x the range noise)
    thin_width_factor: float = setting(
        1.5, ge=1.0, le=5.0
    )  # ... within this many rope diameters (the thickest) of it on the image
    min_thin_points: int = setting(12, ge=1, le=10_000)  # a thin part holds at least this many returns ...
    min_thin_extent_m: float = setting(0.10, ge=0.0, le=5.0, unit="m")  # ... spread over at least this [m]
    neighbourhood_radius_m: float = setting(
        1.0, gt=0.0, le=5.0, unit="m"
    )  # occupants are looked for within this of the bollard's axis [m]
    model_distance_m: float = setting(
        0.02, gt=0.0, le=0.2, unit="m"
    )  # returns this close to the bollard model's surface are the bollard's [m]
    min_height_m: float = setting(
        0.035, ge=-0.5, le=0.5, unit="m"
    )  # a rope return is at least this above the quay (the bollard's foot plane) [m]: clutter below it is not rope
    ground_cell_m: float = setting(0.06, gt=0.0, le=1.0, unit="m")  # cell of the local ground's height map [m]
    eye_reach_m: float = setting(
        0.30, gt=0.0, le=5.0, unit="m"
    )  # lines are sought among the rope returns beyond this from the axis (where they lead away) [m]
    min_eye_sectors: float = setting(
        0.35, gt=0.0, le=1.0
    )  # an eye surrounds the post: its returns run round at least this share of the 16 sectors about the
    #   axis without a gap (of more than one sector) ...
    min_sector_points: int = setting(3, ge=1, le=1000)  # ... a sector counting with this many of them ...
    max_sector_jump_m: float = setting(
        0.12, gt=0.0, le=1.0, unit="m"
    )  # ... and its returns' median distance from the axis within this of the previous sector's [m]
    loop_reach_m: float = setting(
        0.03, ge=0.0, le=0.2, unit="m"
    )  # returns this close to a found eye's loop (the circle through its returns) are the eye's, left out
    #   when the bollard is detected again (the half of the thickest rope plus the range noise) [m]
    min_loop_points: int = setting(
        40, ge=3, le=100_000
    )  # an eye found as a round loop about its own centre (occupants.find_loop) has at least this many
    #   returns near its circle (clutter beside the free scans' bollards: 42 near one, over 3 sectors)
    min_eye_points: int = setting(20, ge=3, le=100_000)  # an eye has at least this many rope returns ...
    eye_band_m: float = setting(
        0.05, gt=0.0, le=1.0, unit="m"
    )  # ... within a band this thick about its (tilted) plane [m] (the thickest rope plus range noise)
    max_eye_tilt_deg: float = setting(45.0, ge=0.0, le=80.0, unit="deg")  # ... tilted at most this [deg]
    min_line_points: int = setting(30, ge=2, le=100_000)  # a line has at least this many thin returns ...
    min_line_length_m: float = setting(0.20, gt=0.0, le=5.0, unit="m")  # ... spread over at least this [m]
    max_line_width_m: float = setting(
        0.03, gt=0.0, le=1.0, unit="m"
    )  # ... each within this of their fitted straight line [m]
    max_line_miss_m: float = setting(
        0.25, gt=0.0, le=5.0, unit="m"
    )  # ... whose horizontal track passes within this of the bollard's axis (it leads away from it) [m]

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.min_tube_diameter_m < self.sensor_resolution_m:
            raise ConfigError(
                "min_tube_diameter_m",
                self.min_tube_diameter_m,
                f"is below the sensor's resolution (sensor_resolution_m = {self.sensor_resolution_m} m)",
            )
        if not self.min_tube_diameter_m <= self.max_tube_diameter_m:
            raise ConfigError(
                "min_tube_diameter_m",
                self.min_tube_diameter_m,
                f"must not exceed max_tube_diameter_m ({self.max_tube_diameter_m})",
            )


@dataclass(frozen=True)
class PerceptionConfig(Checked):
    sensor: SensorConfig = field(default_factory=SensorConfig)
    bollard: BollardConfig = field(default_factory=BollardConfig)
    roi: RoiConfig = field(default_factory=RoiConfig)
    denoise: DenoiseConfig = field(default_factory=DenoiseConfig)
    support: SupportConfig = field(default_factory=SupportConfig)
    segment: SegmentConfig = field(default_factory=SegmentConfig)
    icp: IcpConfig = field(default_factory=IcpConfig)
    accept: AcceptConfig = field(default_factory=AcceptConfig)
    occupants: OccupantConfig = field(default_factory=OccupantConfig)

    @staticmethod
    def from_dict(data: dict[str, Any], source: str = "", prefix: str = "perception") -> PerceptionConfig:
        """Build from the ``[perception]`` section's tables; refuses bad keys and values with ``ConfigError``."""
        return from_mapping(PerceptionConfig, data, source, prefix)

    @staticmethod
    def from_toml(path: str | Path) -> PerceptionConfig:
        """The ``[perception]`` section of a site file (the same loader and rules as the application's).

        A file without that section whose top level holds perception's tables (``[roi]``, ...) is read
        as the section itself; the site file's other sections belong to the application, which checks them.
        """
        data = read_toml(path)
        if "perception" not in data and set(data) & {f.name for f in dataclasses.fields(PerceptionConfig)}:
            return from_mapping(PerceptionConfig, data, str(path), "")
        return load(PerceptionConfig, path, "perception")

    def replace(self, **tables: Any) -> PerceptionConfig:
        """A copy with some tables replaced, e.g. ``cfg.replace(bollard=dataclasses.replace(cfg.bollard, scale=0.65))``."""
        return dataclasses.replace(self, **tables)

    def with_seed(self, seed: int) -> PerceptionConfig:
        """A copy whose random seed (``bollard.seed``: the per-frame RANSAC) is ``seed``;
        ``ConfigError`` naming the value unless it is an integer in the seed's range."""
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
            raise ConfigError("bollard.seed", seed, "must be an integer")
        return dataclasses.replace(self, bollard=dataclasses.replace(self.bollard, seed=int(seed)))

    def mesh_path(self) -> Path:
        """The configured bollard type's mesh file (:func:`perception.bollards.mesh_path`)."""
        from perception.bollards import mesh_path

        return mesh_path(self.bollard)
