"""What the detection seed does not change: the templates, the refit support plane, the registered support."""

from __future__ import annotations

import numpy as np

from configkit.resources import resolve
from perception.config import PerceptionConfig
from perception.detect import PreparedTemplate, _refit_plane, registered_support
from perception.io import read_pcd
from perception.model import load_bollard_model
from perception.template import cad_template, calibration_template


def test_cad_template_and_model_do_not_follow_the_seed() -> None:
    cfg = PerceptionConfig()
    a = cad_template(load_bollard_model(cfg.with_seed(0).bollard), cfg.with_seed(0))
    b = cad_template(load_bollard_model(cfg.with_seed(7).bollard), cfg.with_seed(7))
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.top_mask, b.top_mask)
    assert a.meta == b.meta


def test_calibration_template_does_not_follow_the_seed() -> None:
    scan = read_pcd(resolve("data/scans/point_cloud_99.pcd"))
    tpls = []
    for seed in (0, 3):
        cfg = PerceptionConfig().with_seed(seed)
        cad = PreparedTemplate(cad_template(load_bollard_model(cfg.bollard), cfg), cfg.icp.coarse_template_voxel_m)
        tpls.append(calibration_template(scan, cad, cfg))
    np.testing.assert_array_equal(tpls[0].points, tpls[1].points)


def test_refit_plane_converges_to_the_same_plane_from_different_hypotheses() -> None:
    rng = np.random.default_rng(1)
    xz = rng.uniform(-0.5, 0.5, (3000, 2))
    n_true = np.array([0.3, 1.0, 0.1]) / np.linalg.norm([0.3, 1.0, 0.1])
    # A tilted floor with 4 mm noise, and a parallel layer 4 cm above it (clutter).
    y = -(n_true[0] * xz[:, 0] + n_true[2] * xz[:, 1]) / n_true[1] - 1.2 + rng.normal(0, 0.004, 3000)
    floor = np.column_stack([xz[:, 0], y, xz[:, 1]])
    layer = floor[:800] + 0.04 * n_true
    pts = np.vstack([floor, layer])
    fits = []
    for tilt in (0.0, 0.03, -0.03):  # RANSAC hypotheses on the floor, 2.4 deg either side of it
        n0 = n_true + np.array([tilt, 0.0, -tilt])
        n0 /= np.linalg.norm(n0)
        normal, c, count = _refit_plane(pts, n0, float(n0 @ floor[0]), 0.015)
        fits.append((normal, float(normal @ c), count))
    for normal, offset, count in fits:
        assert np.degrees(np.arccos(min(1.0, normal @ n_true))) < 0.5
        np.testing.assert_allclose(normal, fits[0][0], atol=1e-9)
        assert abs(offset - fits[0][1]) < 1e-9 and count == fits[0][2]
        assert 2900 <= count <= 3000  # the floor, not the layer above it


def test_registered_support_is_the_base_plane_normal_to_the_axis() -> None:
    th = np.radians(20.0)
    R_lidar_bollard = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(th), -np.sin(th)], [0.0, np.sin(th), np.cos(th)]])
    base_lidar = np.array([0.1, -1.4, 0.2])
    T_l_b = np.eye(4)
    T_l_b[:3, :3], T_l_b[:3, 3] = R_lidar_bollard, base_lidar
    plane = registered_support(np.linalg.inv(T_l_b))
    np.testing.assert_allclose(plane.normal, R_lidar_bollard[:, 1], atol=1e-12)
    assert abs(plane.height(base_lidar[None])[0]) < 1e-12
    top_lidar = base_lidar + 0.25 * R_lidar_bollard[:, 1]
    assert abs(plane.height(top_lidar[None])[0] - 0.25) < 1e-12
