"""The simulated lidar on the moving arm: each column cast from the lidar's pose at that column's time.

The world is the quay frame (static: the quay box and the bollard mesh, one ``RaycastingScene`` built
once). The lidar's pose at time t is ``T_quay_base(t) @ T_base_lidar(q(t))`` with ``q(t)`` the arm's
commanded joints at t (interpolated between the 4 ms samples) and the ship's motion at t, so a sweep
taken while the arm and the ship move is distorted as a real one is (the sensor reports every column in
its own pose at its own time; nothing is motion-compensated).

Cost: only the azimuth window of destaggered columns about where the bollard is expected is cast
(``window_half_deg``, default +-45 deg: the bollard and the quay around it, everything perception's ROI
can use); the other columns are no-returns. Beam pattern, stagger, noise, fields and the column-major
layout are ``perception.sim``'s (the OS-1-64 measured on the dataset's scans).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import open3d as o3d

from mooring.cell.ship import Ship
from perception.model import BollardModel
from perception.scan import Scan, ring_shifts
from perception.sim import SCAN_DTYPE, SimConfig, T_world_bollard_upright, beam_directions, bollard_mesh, box, stagger
from robots.batch_fk import frame_placements
from robots.cell import Cell
from robots.robot import Robot


@dataclass(frozen=True)
class SimFrame:
    """One simulated sweep: the ``scan`` (``t`` field: ns from ``t_start_s``), its start time [s], and the
    destaggered columns that were cast (``columns``)."""

    scan: Scan
    t_start_s: float
    columns: np.ndarray


def window_columns(azimuth_rad: float, half_deg: float, config: SimConfig) -> np.ndarray:
    """Destaggered column indices whose azimuth lies within ``half_deg`` of ``azimuth_rad``, in firing order."""
    w = config.width
    centre = (np.radians(config.azimuth_offset_deg) - azimuth_rad) / (2.0 * np.pi) * w
    half = int(np.ceil(half_deg / 360.0 * w))
    return (int(np.round(centre)) + np.arange(-half, half + 1)) % w


def column_time_s(columns: np.ndarray, config: SimConfig) -> np.ndarray:
    """Firing time [s] from the sweep's start of destaggered ``columns`` for every ring: (rings, n)."""
    raw = (np.asarray(columns)[None, :] - ring_shifts(config.pixel_shift, config.height)[:, None]) % config.width
    return raw / (config.frame_rate_hz * config.width)


class SimLidar:
    """The arm's lidar in the cell on the moving ship (see module doc)."""

    def __init__(self, robot: Robot, cell: Cell, model: BollardModel, ship: Ship, config: SimConfig, seed: int) -> None:
        self.robot, self.cell, self.ship, self.config = robot, cell, ship, config
        self.rng = np.random.default_rng(seed)
        quay = cell.quay
        self.T_quay_bollard = T_world_bollard_upright(cell.p_base_bollard)
        meshes = [
            box(quay.T_base_quay[:3, 3], quay.size_m, quay.T_base_quay[:3, :3], name="quay"),
            bollard_mesh(model, self.T_quay_bollard),
        ]
        self.reflectivity = np.array([m.reflectivity for m in meshes], float)
        self.scene = o3d.t.geometry.RaycastingScene()
        for m in meshes:
            self.scene.add_triangles(
                o3d.core.Tensor(np.asarray(m.vertices, np.float32)),  # type: ignore[call-overload]
                o3d.core.Tensor(np.asarray(m.faces, np.uint32)),  # type: ignore[call-overload]
            )
        self.directions = beam_directions(config)  # (h, w, 3), lidar frame, destaggered

    def frame(self, t_start_s: float, columns: np.ndarray, q_at: Callable[[np.ndarray], np.ndarray]) -> SimFrame:
        """The sweep starting at ``t_start_s`` [s], casting destaggered ``columns`` only; ``q_at(times)``
        gives the arm's joints (n, nq) [rad] at times (n,) [s]."""
        cfg = self.config
        h, w = cfg.height, cfg.width
        dt_pix = column_time_s(columns, cfg)  # (h, n)
        times = t_start_s + dt_pix.reshape(-1)
        uniq, inverse = np.unique(times, return_inverse=True)
        R_bl, p_bl = frame_placements(self.robot, q_at(uniq), self.robot.lidar_frame)
        T_qb = self.ship.T_quay_base(uniq)
        R = T_qb[:, :3, :3] @ R_bl
        p = np.einsum("nij,nj->ni", T_qb[:, :3, :3], p_bl) + T_qb[:, :3, 3]
        d_lidar = self.directions[:, columns].reshape(-1, 3)
        d_world = np.einsum("nij,nj->ni", R[inverse], d_lidar)
        rays = np.hstack([p[inverse], d_world]).astype(np.float32)
        ans = self.scene.cast_rays(o3d.core.Tensor(rays))  # type: ignore[call-overload]
        t_hit = ans["t_hit"].numpy().astype(np.float64)
        gid = ans["geometry_ids"].numpy().astype(np.int64)
        hit = np.isfinite(t_hit) & (gid != o3d.t.geometry.RaycastingScene.INVALID_ID)
        noisy = t_hit + self.rng.normal(0.0, cfg.range_sigma_m, t_hit.shape)
        ok = hit & (noisy >= cfg.min_range_m) & (noisy <= cfg.max_range_m)
        ok &= self.rng.random(ok.shape) >= cfg.dropout_probability
        r = np.where(ok, noisy, 0.0)
        cos_inc = np.abs(np.einsum("ij,ij->i", ans["primitive_normals"].numpy().astype(np.float64), d_world))
        refl = self.reflectivity[np.where(hit, gid, 0).clip(0, len(self.reflectivity) - 1)]
        falloff = np.minimum(1.0, (cfg.intensity_reference_range_m / np.maximum(r, 1e-9)) ** 2)
        image = {name: np.zeros((h, w)) for name in ("x", "y", "z", "intensity", "reflectivity", "range")}
        xyz = d_lidar * r[:, None]
        window = {
            "x": xyz[:, 0],
            "y": xyz[:, 1],
            "z": xyz[:, 2],
            "intensity": np.where(ok, refl * cos_inc * falloff, 0.0),
            "reflectivity": np.where(ok, np.clip(refl, 0, 65535), 0),
            "range": np.where(ok, np.rint(1e3 * r), 0),
        }
        for name, values in window.items():
            image[name][:, columns] = values.reshape(h, len(columns))
        image["ring"] = np.broadcast_to(np.arange(h)[:, None], (h, w)).astype(float)
        image["noise"] = np.clip(self.rng.poisson(cfg.ambient_noise_counts, (h, w)), 0, 65535).astype(float)
        raw = {k: stagger(v, cfg.pixel_shift) for k, v in image.items()}
        raw["t"] = np.broadcast_to(np.rint(np.arange(w) * 1e9 / (cfg.frame_rate_hz * w)), (h, w))
        points = np.zeros(h * w, SCAN_DTYPE)
        for name in SCAN_DTYPE.names or ():
            points[name] = raw[name].T.reshape(-1)
        scan = Scan(points=points, width=w, height=h, order="column-major", source=f"<sim t={t_start_s:.3f} s>")
        return SimFrame(scan, t_start_s, np.asarray(columns))
