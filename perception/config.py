"""Typed perception configuration: every tunable number of the per-frame path, with its default, in one place.

Load from TOML with :meth:`PerceptionConfig.from_toml`; any table or key left out keeps its default.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

REPO_ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class BollardConfig:
    """The bollard model: a CAD mesh and how it maps to the real bollard."""

    mesh: str = "data/bollard/TMS-SGI-TB50_Bollard.obj"  # relative paths resolve against the repo root
    mesh_unit_m: float = 0.001  # the mesh's length unit [m] (the CAD model is in millimetres)
    mesh_up_axis: str = "y"  # the mesh's up axis
    scale: float = 0.62  # real size / CAD size (0.60-0.70 plausible for the lab replica)
    sample_spacing_m: float = 0.005  # surface sampling of the template [m] (at scale)
    top_normal_min_cos: float = 0.9  # a face belongs to the top if normal . up >= this
    plane_ransac_threshold_m: float = 0.004  # RANSAC inlier band for the head's top plane [m] (at scale)
    template_bottom_fraction: float = 0.5  # the 3DFM template spans the model from this fraction of its height up
    seed: int = 0  # sampling and RANSAC seed (templates are deterministic)


def tables_from_dict(cls: type, data: dict[str, Any], what: str) -> Any:
    """A config dataclass whose fields are dataclass tables, from nested dicts (TOML tables).

    Tables and keys left out keep their defaults; TOML arrays become tuples; unknown tables or keys raise
    ``ValueError`` naming them (``what`` names the configuration in the message).
    """
    tables = {f.name: f for f in dataclasses.fields(cls)}
    unknown_tables = set(data) - set(tables)
    if unknown_tables:
        raise ValueError(f"{what} config has unknown tables: {sorted(unknown_tables)}")
    kwargs = {}
    for name, table in data.items():
        table_cls = tables[name].default_factory  # type: ignore[misc]
        unknown = set(table) - {g.name for g in dataclasses.fields(table_cls)}
        if unknown:
            raise ValueError(f"{what} config [{name}] has unknown keys: {sorted(unknown)}")
        kwargs[name] = table_cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in table.items()})
    return cls(**kwargs)


@dataclass(frozen=True)
class SensorConfig:
    """The lidar's image layout.

    ``pixel_shift`` is the per-ring column offset of a non-destaggered Ouster image (cycled over the
    rings; OS-1-64 in 1024x10 mode: 18, 12, 6, 0): the destaggered image is
    ``img[r, c] = raw[r, (c - shift[r]) % width]``. Use ``[0]`` for images already destaggered.
    """

    pixel_shift: tuple[int, ...] = (18, 12, 6, 0)


@dataclass(frozen=True)
class RoiConfig:
    """Where to look: the prior on the head top's position in the lidar frame.

    The lidar looks down at the bollard, so the head top is expected ``expected_depth_m`` below the
    lidar along its -y axis (the paper says 1.4 m; the dataset's scans show 1.13-1.17 m), within
    ``depth_tolerance_m``, and within ``lateral_radius_m`` of the -y axis.
    """

    expected_depth_m: float = 1.15
    depth_tolerance_m: float = 0.40
    lateral_radius_m: float = 0.65
    min_range_m: float = 0.3  # returns closer than this are the sensor's own housing or the arm [m]


@dataclass(frozen=True)
class DenoiseConfig:
    """Organised outlier removal: a point needs ``min_neighbours`` of its 8 grid neighbours within reach."""

    neighbour_distance_m: float = 0.04
    min_neighbours: int = 3


@dataclass(frozen=True)
class SupportConfig:
    """The surface the bollard stands on (quay, table): a RANSAC plane below the head top."""

    ransac_iterations: int = 64
    ransac_threshold_m: float = 0.015
    max_points: int = 2000  # RANSAC works on at most this many ROI points
    max_tilt_deg: float = 50.0  # the support's normal is within this angle of the lidar's +y
    min_inlier_fraction: float = 0.15


@dataclass(frozen=True)
class SegmentConfig:
    """Cutting the head out of the scan, from heights above the support plane."""

    height_tolerance_m: float = 0.03  # slack on the template's height band above the support [m]
    cluster_distance_m: float = 0.03  # points closer than this join one cluster [m]
    min_points: int = 60
    max_candidates: int = 3  # clusters registered per frame, largest first


@dataclass(frozen=True)
class IcpConfig:
    """Scan-to-template ICP (point-to-plane, trimmed), with a yaw search about the up axis."""

    yaw_hypotheses: int = 8  # coarse starts, evenly spaced about the support's normal
    refine_hypotheses: int = 2  # the best distinct coarse results refined on the full template
    refine_margin: float = 0.05  # ... if their coarse score is within this of the best's
    coarse_iterations: int = 8
    coarse_source_points: int = 150
    coarse_template_voxel_m: float = 0.012  # the coarse stage matches against a thinned template [m]
    fine_iterations: int = 15
    max_correspondence_m: float = 0.05
    fine_correspondence_m: float = 0.03
    max_source_points: int = 600  # fine stage: most of a candidate's points (less noise in the pose)
    shape_iterations: int = 8  # CAD refinement of a pose before its shape check
    convergence_m: float = 2e-4


@dataclass(frozen=True)
class AcceptConfig:
    """When a candidate is the bollard: its fit to the template's shape and size."""

    inlier_distance_m: float = 0.03  # about 3 sigma of the OS-1's range noise at 1.2 m
    min_fitness: float = 0.8  # fraction of the candidate's points within inlier distance of the template
    max_rmse_m: float = 0.02  # 1.5x the fit's floor set by the OS-1's range noise here (RMSE 8-13.5 mm)
    min_top_coverage: float = 0.5  # fraction of the template's top surface seen in the scan
    coverage_radius_m: float = 0.02  # a top point counts as seen with a scan point this close [m] (~2x spacing)
    min_top_points: int = 40
    min_shape_fitness: float = 0.85  # fraction of the candidate's points within inlier distance of the CAD model
    min_relief_ratio: float = 0.88  # (plane RMS / model RMS) of the top points: the model must explain the top
    #   about as well as a plane or better (real scans 0.96-1.18, a head-sized box 0.74-0.82: between them)
    clear_above_m: float = 0.04  # free space above the head: no returns this far above its top [m]
    clear_ring_m: tuple[float, float] = (0.04, 0.12)  # free ring around the head, beyond its radius [m]
    max_clear_violations: float = 0.05  # allowed fraction (of the candidate's size) of returns in free space
    systematic_sigma_m: float = 0.01  # 1-sigma bias of the reported point beyond its statistical spread [m]:
    #   the registration's agreement with the dataset's reference labels (median ~1.2 cm, README)


@dataclass(frozen=True)
class PerceptionConfig:
    sensor: SensorConfig = field(default_factory=SensorConfig)
    bollard: BollardConfig = field(default_factory=BollardConfig)
    roi: RoiConfig = field(default_factory=RoiConfig)
    denoise: DenoiseConfig = field(default_factory=DenoiseConfig)
    support: SupportConfig = field(default_factory=SupportConfig)
    segment: SegmentConfig = field(default_factory=SegmentConfig)
    icp: IcpConfig = field(default_factory=IcpConfig)
    accept: AcceptConfig = field(default_factory=AcceptConfig)

    @staticmethod
    def from_dict(data: dict[str, Any]) -> PerceptionConfig:
        """Build from nested tables; unknown tables or keys raise ``ValueError`` naming them."""
        return tables_from_dict(PerceptionConfig, data, "perception")

    @staticmethod
    def from_toml(path: str | Path) -> PerceptionConfig:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
        return PerceptionConfig.from_dict(data.get("perception", data))

    def replace(self, **tables: Any) -> PerceptionConfig:
        """A copy with some tables replaced, e.g. ``cfg.replace(bollard=dataclasses.replace(cfg.bollard, scale=0.65))``."""
        return dataclasses.replace(self, **tables)

    def mesh_path(self) -> Path:
        p = Path(self.bollard.mesh)
        return p if p.is_absolute() else REPO_ROOT / p
