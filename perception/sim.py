"""A ray-casting Ouster OS-1-64 simulator: triangle meshes in a world frame in, an organised ``Scan`` out.

Other OS-1 modes (16/32/128 beams, 512/2048 columns) come from :meth:`SimConfig.ouster_os1`.

Frames. ``world``: any right-handed frame with **+z up** (the robot's base frame is one; a lab frame is
another). ``lidar``: the Ouster sensor frame, z the spin axis; mounted looking down, the lidar's +y is
world up (the paper's convention). ``bollard``: :mod:`perception.model`'s frame (+y up, origin on the
base's bottom face under the head top's centroid).

The beam geometry is the one measured on the dataset's scans (``data/scans/*.pcd``):

- ring ``r`` (0..63) has elevation ``elevation_top_deg`` (ring 0) falling linearly to ``elevation_bottom_deg``
  (ring 63) about the lidar's x-y plane: ``elevation = asin(z / range)``;
- destaggered column ``c`` (0..1023) has azimuth ``azimuth_offset_deg - 360 c / 1024`` about +z from +x
  (``atan2(y, x)``; the columns run clockwise seen from +z);
- the file stores the *raw* (staggered) image: ``img[r, c] = raw[r, (c - shift[r]) % 1024]``, so
  ``raw[r, c] = img[r, (c + shift[r]) % 1024]`` (:func:`stagger`);
- the flat order is column-major (point ``k`` is ring ``k % 64`` of raw column ``k // 64``), with the
  fields ``x y z intensity t reflectivity ring noise range`` of the real files; no-returns are ``0 0 0``
  with range 0.

Not modelled: the beam origin's 15.8 mm offset from the spin axis (ranges are from the lidar origin),
multiple returns, beam divergence, motion during the sweep. Intensity and noise are plausible, not
calibrated (a Lambertian cosine with a range fall-off, and Poisson ambient counts).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import open3d as o3d

from configkit import Checked, ConfigError, from_mapping, read_toml, setting
from perception import rope
from perception.config import SensorConfig
from perception.errors import PerceptionError
from perception.model import BollardModel
from perception.rope import RopeEye, RopeLine
from perception.scan import Scan, field_names, ring_shifts

# The real files' fields and types (as perception.io reads data/scans/*.pcd).
SCAN_DTYPE = np.dtype([
    ("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("intensity", "<f4"), ("t", "<u4"),
    ("reflectivity", "<u2"), ("ring", "u1"), ("noise", "<u2"), ("range", "<u4"),
])  # fmt: skip


class SimError(PerceptionError):
    """The simulator cannot run as asked."""


class SimConfigError(SimError, ConfigError):
    """A simulator setting is not allowed: the project's :class:`configkit.ConfigError` (``key`` names it,
    ``value`` is what was given, ``allowed`` what would be accepted)."""

    def __init__(self, key: str, value: Any, problem: str, source: str = "", *, has_value: bool = True) -> None:
        ConfigError.__init__(self, key, value, problem, source, has_value=has_value)

    @staticmethod
    def of(exc: ConfigError) -> SimConfigError:
        """``exc`` as a ``SimConfigError`` (same file, key, value and message)."""
        return SimConfigError(exc.key, exc.value, exc.allowed, exc.source, has_value=exc.has_value)


class SimPoseError(SimError, ValueError):
    """A pose ``T_<parent>_<child>`` given to the simulator is not a rigid transform."""

    def __init__(self, frame: str, problem: str) -> None:
        self.frame = frame
        super().__init__(f"pose {frame} {problem}.")


OS1_BEAMS = (16, 32, 64, 128)  # the OS-1's beam counts (datasheet)
OS1_COLUMNS = (512, 1024, 2048)  # its columns per sweep (datasheet)
DEFAULT_REFLECTIVITY = 2000  # the ``reflectivity`` value of a mesh that gives none (typical of the lab's scans)


def _default_pixel_shift() -> tuple[int, ...]:
    return SensorConfig().pixel_shift  # the detector's default layout, so the two always agree


@dataclass(frozen=True)
class SimConfig(Checked):
    """The simulated sensor. Angles [deg], lengths [m], times [s]; defaults measured on the real scans."""

    width: int = setting(1024, ge=1, le=8192)  # columns per sweep
    height: int = setting(64, ge=2, le=512)  # rings
    elevation_top_deg: float = setting(17.3, ge=-90.0, le=90.0, unit="deg")  # ring 0
    elevation_bottom_deg: float = setting(-16.1, ge=-90.0, le=90.0, unit="deg")  # ring 63 (linear in between)
    azimuth_offset_deg: float = setting(3.19, ge=-360.0, le=360.0, unit="deg")  # destaggered column 0 from +x
    # stagger per ring; (0,) = none
    pixel_shift: tuple[int, ...] = setting(_default_pixel_shift(), ge=0, le=8192, min_length=1)
    range_sigma_m: float = setting(0.012, ge=0.0, le=1.0, unit="m")  # Gaussian range noise, 1 sigma
    dropout_probability: float = setting(0.0, ge=0.0, le=1.0)  # chance that a return is lost
    min_range_m: float = setting(0.0, ge=0.0, le=1000.0, unit="m")  # hits closer than this are no-returns
    max_range_m: float = setting(120.0, gt=0.0, le=1000.0, unit="m")  # hits farther than this are no-returns
    # sweeps per second (the ``t`` field: raw column x 1 / (rate x width) [ns])
    frame_rate_hz: float = setting(10.0, gt=0.0, le=1000.0, unit="Hz")
    # intensity falls off as (this / range)^2 beyond it
    intensity_reference_range_m: float = setting(3.0, gt=0.0, le=1000.0, unit="m")
    ambient_noise_counts: float = setting(60.0, ge=0.0, le=1e6)  # mean of the ``noise`` field (Poisson)
    # a real sensor's metadata (JSON; relative: against the project root): its beam directions (the SDK's
    # lookup table: every beam's own altitude and azimuth angle) replace the linear elevations and the
    # offset above ("": none). SimConfig.from_metadata also takes its size, stagger and rate.
    metadata: str = ""

    def __post_init__(self) -> None:
        try:
            super().__post_init__()
        except ConfigError as exc:
            raise SimConfigError.of(exc) from None
        if self.min_range_m >= self.max_range_m:
            raise SimConfigError("min_range_m", self.min_range_m, f"must be below max_range_m = {self.max_range_m}")

    @staticmethod
    def from_dict(data: dict[str, Any], source: str = "", prefix: str = "") -> SimConfig:
        """Build from a table; unknown keys and bad values raise ``SimConfigError`` naming them."""
        try:
            return from_mapping(SimConfig, data, source, prefix)
        except ConfigError as exc:
            raise SimConfigError.of(exc) from None

    @staticmethod
    def from_toml(path: str | Path) -> SimConfig:
        """Read a ``[sim]`` table (or a file holding only its keys)."""
        try:
            data = read_toml(path)
        except ConfigError as exc:
            raise SimConfigError.of(exc) from None
        if "sim" in data:
            return SimConfig.from_dict(data["sim"], str(path), "sim")
        return SimConfig.from_dict(data, str(path))

    @staticmethod
    def ouster_os1(beams: int = 64, columns: int = 1024, **settings: Any) -> SimConfig:
        """An Ouster OS-1 with ``beams`` rings (16, 32, 64 or 128) and ``columns`` per sweep (512, 1024 or 2048).

        The OS-1-64 in 1024 columns is the measured default (:class:`SimConfig`, checked against the real
        scans). Other modes keep the same vertical field of view (the datasheet's ±16.6°; measured +17.3° to
        -16.1° on the dataset's OS-1-64) with the rings evenly spread over it, and the same stagger in
        degrees: the per-ring shift of 18/12/6/0 columns at 1024 scales with the column count (9/6/3/0 at
        512, 36/24/12/0 at 2048). Further ``settings`` (e.g. ``range_sigma_m``) override the defaults.
        """
        if beams not in OS1_BEAMS:
            raise SimConfigError("height", beams, f"is not an OS-1 beam count {OS1_BEAMS}")
        if columns not in OS1_COLUMNS:
            raise SimConfigError("width", columns, f"is not an OS-1 column count {OS1_COLUMNS}")
        base = SimConfig()
        shift = tuple(int(round(s * columns / base.width)) for s in base.pixel_shift)
        return SimConfig(**{"width": columns, "height": beams, "pixel_shift": shift, **settings})

    @staticmethod
    def from_metadata(path: str | Path, **settings: Any) -> SimConfig:
        """The sensor of a metadata file: its beams x columns, per-row stagger, frame rate, beam angles
        (:func:`beam_directions` uses the metadata's own), the column-0 azimuth and the vertical field of
        view (for display) from it; further ``settings`` override the defaults (noise, dropouts)."""
        from perception.ouster.meta import load_meta

        meta = load_meta(path)
        az0 = float(np.degrees(meta.column_azimuth_rad()[0]))
        alt = meta.beam_altitude_deg
        sensor: dict[str, Any] = {
            "width": meta.columns,
            "height": meta.beams,
            "elevation_top_deg": float(alt.max()),
            "elevation_bottom_deg": float(alt.min()),
            "azimuth_offset_deg": az0,
            "pixel_shift": meta.pixel_shift,
            "frame_rate_hz": meta.frame_rate_hz,
            "metadata": str(path),
        }
        return SimConfig(**{**sensor, **settings})

    def elevations_rad(self) -> np.ndarray:
        """``(height,)`` ring elevations [rad], ring 0 first."""
        return np.radians(np.linspace(self.elevation_top_deg, self.elevation_bottom_deg, self.height))

    def azimuths_rad(self) -> np.ndarray:
        """``(width,)`` azimuths [rad] of the destaggered columns, about +z from +x."""
        return np.radians(self.azimuth_offset_deg) - 2.0 * np.pi * np.arange(self.width) / self.width


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh in the world frame: ``vertices`` [m] (V, 3), ``faces`` (F, 3) vertex indices.

    ``reflectivity`` is the value of the scan's ``reflectivity`` field for returns off this mesh.
    """

    vertices: np.ndarray
    faces: np.ndarray
    name: str
    reflectivity: int = DEFAULT_REFLECTIVITY

    def transformed(self, T_world_mesh: np.ndarray) -> Mesh:
        """This mesh's vertices (given in a frame ``mesh``) mapped into the world by ``T_world_mesh``."""
        T = check_pose(T_world_mesh, f"T_world_{self.name}")
        return dataclasses.replace(self, vertices=self.vertices @ T[:3, :3].T + T[:3, 3])


@dataclass(frozen=True)
class SimScene:
    """Meshes in the world frame (+z up). Mesh ``k`` returns geometry id ``k`` in :class:`Hits`."""

    meshes: tuple[Mesh, ...] = ()

    def with_mesh(self, mesh: Mesh) -> SimScene:
        return SimScene(self.meshes + (mesh,))

    def without(self, name: str) -> SimScene:
        """The scene without the meshes called ``name`` (e.g. the bollard, for a rejection case)."""
        if name not in self.names:
            raise SimError(f"the scene has no mesh called {name!r} (it has {list(self.names)}).")
        return SimScene(tuple(m for m in self.meshes if m.name != name))

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.meshes)


def check_pose(T: np.ndarray, frame: str) -> np.ndarray:
    """``T`` as a float (4, 4) rigid transform; ``SimPoseError`` naming ``frame`` otherwise."""
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise SimPoseError(frame, f"has shape {T.shape} or non-finite entries, not a finite 4x4 matrix")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0.0 or not np.allclose(T[3], [0, 0, 0, 1]):
        raise SimPoseError(frame, "is not a rigid transform (its rotation is not orthonormal with det +1)")
    return T


def bollard_mesh(
    model: BollardModel, T_world_bollard: np.ndarray, name: str = "bollard", reflectivity: int = DEFAULT_REFLECTIVITY
) -> Mesh:
    """The scaled CAD bollard placed in the world by ``T_world_bollard`` (bollard frame: +y up)."""
    return Mesh(model.vertices, model.faces, name, reflectivity).transformed(T_world_bollard)


def rope_meshes(eye: RopeEye, line: RopeLine | None, model: BollardModel, T_world_bollard: np.ndarray) -> list[Mesh]:
    """An eye (and its line) around the bollard ``model`` standing at ``T_world_bollard``
    (:mod:`perception.rope`'s geometry), as world meshes ``eye`` and ``line``."""
    v, f = rope.eye_mesh(eye, model)
    out = [Mesh(v, f, "eye").transformed(T_world_bollard)]
    if line is not None:
        v, f = rope.line_mesh(eye, line, model)
        out.append(Mesh(v, f, "line").transformed(T_world_bollard))
    return out


def resolution_m(config: SimConfig, range_m: float) -> float:
    """The simulated sensor's resolution [m] at ``range_m`` [m]: its larger beam spacing (rings or
    columns) times the range."""
    ring = np.radians(abs(config.elevation_top_deg - config.elevation_bottom_deg)) / max(config.height - 1, 1)
    return max(float(ring), 2.0 * np.pi / config.width) * range_m


def ground_plane(
    height: float,
    size: float,
    center_xy: tuple[float, float] = (0.0, 0.0),
    name: str = "ground",
    reflectivity: int = DEFAULT_REFLECTIVITY,
) -> Mesh:
    """A horizontal square ``size`` [m] on a side at world ``z = height`` [m], centred on ``center_xy`` [m]."""
    h = 0.5 * size
    cx, cy = center_xy
    v = np.array(
        [[cx - h, cy - h, height], [cx + h, cy - h, height], [cx + h, cy + h, height], [cx - h, cy + h, height]]
    )
    return Mesh(v, np.array([[0, 1, 2], [0, 2, 3]]), name, reflectivity)


def box(
    center: np.ndarray,
    size: np.ndarray,
    R: np.ndarray | None = None,
    name: str = "box",
    reflectivity: int = DEFAULT_REFLECTIVITY,
) -> Mesh:
    """A closed box of edge lengths ``size`` [m] along the columns of ``R`` (world axes if None), centred
    on ``center`` [m] (world frame)."""
    corners = (np.array([[(i >> k) & 1 for k in range(3)] for i in range(8)], float) - 0.5) * np.asarray(size, float)
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]  # outward
    faces = np.array([[a, b, c] for q in quads for a, b, c in ((q[0], q[1], q[2]), (q[0], q[2], q[3]))])
    T = np.eye(4)
    T[:3, :3] = np.eye(3) if R is None else R
    T[:3, 3] = center
    return Mesh(corners, faces, name, reflectivity).transformed(T)


def T_world_bollard_upright(p_world: np.ndarray, yaw_rad: float = 0.0) -> np.ndarray:
    """The bollard standing upright with its base's bottom centre at ``p_world`` [m]: its +y along world
    +z, turned ``yaw_rad`` [rad] about the vertical (yaw 0: bollard +x = world +x)."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    R_yaw = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    R_up = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # bollard y -> world z
    T = np.eye(4)
    T[:3, :3] = R_yaw @ R_up
    T[:3, 3] = p_world
    return T


def T_world_lidar_looking_at(
    target_world: np.ndarray, distance_m: float, tilt_rad: float = 0.0, azimuth_rad: float = 0.0, spin_rad: float = 0.0
) -> np.ndarray:
    """The lidar ``distance_m`` [m] from ``target_world`` [m], its -y pointing at it (the dataset's sphere).

    Level (``tilt_rad = 0``): straight above the target, lidar +y = world up, its spin axis +z horizontal
    along world ``(cos spin, sin spin, 0)``. Tilted: that pose rotated about the target by ``tilt_rad``
    [rad] about the horizontal axis that moves the lidar towards world ``(cos azimuth, sin azimuth, 0)``.
    """
    z_l = np.array([np.cos(spin_rad), np.sin(spin_rad), 0.0])
    y_l = np.array([0.0, 0.0, 1.0])
    R_level = np.column_stack([np.cross(y_l, z_l), y_l, z_l])
    k = np.array([-np.sin(azimuth_rad), np.cos(azimuth_rad), 0.0])  # tilt axis (horizontal)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    R_tilt = np.eye(3) + np.sin(tilt_rad) * K + (1.0 - np.cos(tilt_rad)) * K @ K
    T = np.eye(4)
    T[:3, :3] = R_tilt @ R_level
    T[:3, 3] = np.asarray(target_world, float) + distance_m * T[:3, 1]
    return T


def beam_directions(config: SimConfig) -> np.ndarray:
    """``(height, width, 3)`` unit beam directions in the lidar frame, on the destaggered grid: the
    metadata's own beams when ``config.metadata`` names a file (its size must be the config's), else the
    linear elevations and the azimuth offset."""
    if config.metadata:
        from configkit.resources import resolve
        from perception.ouster.meta import load_meta

        meta = load_meta(resolve(config.metadata))
        if (meta.beams, meta.columns) != (config.height, config.width):
            raise SimError(
                f"the metadata {config.metadata} is of a {meta.beams} x {meta.columns} sensor, "
                f"not the configured {config.height} x {config.width}."
            )
        return meta.beam_directions_lidar()
    el, az = config.elevations_rad()[:, None], config.azimuths_rad()[None, :]
    return np.stack(np.broadcast_arrays(np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)), axis=-1)


def stagger(image: np.ndarray, pixel_shift: tuple[int, ...]) -> np.ndarray:
    """The raw image of a destaggered ``image`` (rings x columns [x channels]): ``raw[r, c] = img[r, (c +
    shift[r]) % width]``, the inverse of the reader's ``img[r, c] = raw[r, (c - shift[r]) % width]``."""
    h, w = image.shape[:2]
    idx = (np.arange(w)[None, :] + ring_shifts(pixel_shift, h)[:, None]) % w
    return image[np.arange(h)[:, None], idx]


@dataclass(frozen=True)
class Hits:
    """Exact (noise-free) ray-cast results on the destaggered grid, ``(height, width)`` each."""

    range_m: np.ndarray  # distance from the lidar origin [m]; inf where nothing was hit
    mesh_index: np.ndarray  # index into ``SimScene.meshes``; -1 where nothing was hit
    cos_incidence: np.ndarray  # |cos| of the angle between the beam and the surface normal
    directions_lidar: np.ndarray  # (height, width, 3) unit beam directions, lidar frame

    @property
    def hit(self) -> np.ndarray:
        return self.mesh_index >= 0


def cast(scene: SimScene, T_world_lidar: np.ndarray, config: SimConfig) -> Hits:
    """Cast every beam of one sweep into ``scene`` from the lidar pose ``T_world_lidar`` (no noise)."""
    T = check_pose(T_world_lidar, "T_world_lidar")
    if not scene.meshes:
        raise SimError("the scene has no meshes to cast rays at.")
    rc = o3d.t.geometry.RaycastingScene()
    ids = [
        rc.add_triangles(
            o3d.core.Tensor.from_numpy(np.ascontiguousarray(mesh.vertices, np.float32)),
            o3d.core.Tensor.from_numpy(np.ascontiguousarray(mesh.faces, np.uint32)),
        )
        for mesh in scene.meshes
    ]
    mesh_of_id = np.full(max(ids) + 1, -1, np.int64)
    mesh_of_id[ids] = np.arange(len(ids))  # open3d's geometry id -> index into scene.meshes
    d_lidar = beam_directions(config)
    d_world = d_lidar.reshape(-1, 3) @ T[:3, :3].T
    rays = np.hstack([np.broadcast_to(T[:3, 3], d_world.shape), d_world]).astype(np.float32)
    ans = rc.cast_rays(o3d.core.Tensor.from_numpy(rays))
    t_hit = ans["t_hit"].numpy().astype(np.float64)
    gid = ans["geometry_ids"].numpy()
    hit = np.isfinite(t_hit) & (gid != o3d.t.geometry.RaycastingScene.INVALID_ID)
    index = np.full(gid.shape, -1, np.int64)
    index[hit] = mesh_of_id[gid[hit]]
    cos_inc = np.abs(np.einsum("ij,ij->i", ans["primitive_normals"].numpy().astype(np.float64), d_world))
    shape = (config.height, config.width)
    return Hits(
        range_m=np.where(hit, t_hit, np.inf).reshape(shape),
        mesh_index=index.reshape(shape),
        cos_incidence=np.where(hit, cos_inc, 0.0).reshape(shape),
        directions_lidar=d_lidar,
    )


def simulate(
    scene: SimScene, T_world_lidar: np.ndarray, config: SimConfig, rng: np.random.Generator, source: str = "<simulated>"
) -> Scan:
    """One simulated sweep from the lidar pose ``T_world_lidar`` as a column-major, staggered ``Scan``.

    Each hit's range gets Gaussian noise (``range_sigma_m``) along its beam; hits outside
    ``[min_range_m, max_range_m]`` (after noise) and a random ``dropout_probability`` of the rest are
    no-returns (``x y z = 0 0 0``, range 0). Coordinates are in the lidar frame [m].
    """
    return scan_from_hits(cast(scene, T_world_lidar, config), scene, config, rng, source)


def scan_from_hits(hits: Hits, scene: SimScene, config: SimConfig, rng: np.random.Generator, source: str) -> Scan:
    """The sweep of :func:`simulate` from exact ``hits`` already cast into ``scene`` (noise, dropouts, layout).

    ``simulate(scene, T, config, rng)`` equals ``scan_from_hits(cast(scene, T, config), scene, config, rng, ...)``;
    keeping the hits tells a caller which pixels saw which mesh (e.g. how many returns the bollard gave).
    """
    shape = hits.range_m.shape
    noisy = hits.range_m + rng.normal(0.0, config.range_sigma_m, shape) if config.range_sigma_m > 0 else hits.range_m
    ok = hits.hit & (noisy >= config.min_range_m) & (noisy <= config.max_range_m)
    ok &= rng.random(shape) >= config.dropout_probability
    r = np.where(ok, noisy, 0.0)
    xyz = hits.directions_lidar * r[..., None]
    refl = np.array([m.reflectivity for m in scene.meshes], float)[np.maximum(hits.mesh_index, 0)]
    falloff = np.minimum(1.0, (config.intensity_reference_range_m / np.maximum(r, 1e-9)) ** 2)
    fields = {
        "x": xyz[..., 0],
        "y": xyz[..., 1],
        "z": xyz[..., 2],
        "intensity": np.where(ok, refl * hits.cos_incidence * falloff, 0.0),
        "reflectivity": np.where(ok, np.clip(refl, 0, np.iinfo(np.uint16).max), 0),
        "ring": np.broadcast_to(np.arange(config.height)[:, None], shape),
        "noise": np.clip(rng.poisson(config.ambient_noise_counts, shape), 0, np.iinfo(np.uint16).max),
        "range": np.where(ok, np.rint(1e3 * r), 0),
    }
    raw = {k: stagger(np.asarray(v), config.pixel_shift) for k, v in fields.items()}
    # Firing time of each raw column [ns] from the sweep's start (the ring field is the same in both layouts).
    raw["t"] = np.broadcast_to(np.rint(np.arange(config.width) * 1e9 / (config.frame_rate_hz * config.width)), shape)
    points = np.zeros(config.height * config.width, SCAN_DTYPE)
    for name in field_names(SCAN_DTYPE):
        points[name] = raw[name].T.reshape(-1)  # column-major: point k = ring k % H of raw column k // H
    return Scan(points=points, width=config.width, height=config.height, order="column-major", source=source)
