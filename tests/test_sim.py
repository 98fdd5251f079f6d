"""The lidar simulator's geometry and statistics against independent computations and the real scans."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from perception.detect import destagger_index
from perception.io import read_pcd, write_pcd
from perception.sim import (
    SimConfig,
    SimConfigError,
    SimError,
    SimPoseError,
    SimScene,
    T_world_bollard_upright,
    T_world_lidar_looking_at,
    beam_directions,
    bollard_mesh,
    box,
    cast,
    ground_plane,
    simulate,
    stagger,
)

REPO = Path(__file__).resolve().parents[1]
REAL_SCAN = REPO / "data" / "scans" / "point_cloud_99.pcd"
HEIGHT_M = 1.4  # lidar above the ground in the plane cases [m]
GROUND_SIZE_M = 40.0


def level_pose(height_m: float = HEIGHT_M, spin_rad: float = 0.3) -> np.ndarray:
    return T_world_lidar_looking_at(np.zeros(3), height_m, 0.0, 0.0, spin_rad)


def independent_directions(cfg: SimConfig) -> np.ndarray:
    """Beam directions from the documented angles, written out here rather than taken from the module."""
    el = np.radians(cfg.elevation_top_deg + (cfg.elevation_bottom_deg - cfg.elevation_top_deg) * np.arange(64) / 63)
    az = np.radians(cfg.azimuth_offset_deg - 360.0 * np.arange(1024) / 1024)
    E, A = np.meshgrid(el, az, indexing="ij")
    return np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], axis=-1)


def destaggered(img: np.ndarray, shift: tuple[int, ...]) -> np.ndarray:
    """The reader's convention, ``img[r, c] = raw[r, (c - shift[r]) % W]``, via the detector's own index."""
    idx = destagger_index(img.shape[0], img.shape[1], shift)
    return img[np.arange(img.shape[0])[:, None], idx]


@pytest.fixture(scope="module")
def plane_scene() -> SimScene:
    return SimScene((ground_plane(0.0, GROUND_SIZE_M),))


@pytest.fixture(scope="module")
def exact_plane_scan(plane_scene: SimScene):
    cfg = SimConfig(range_sigma_m=0.0)
    return cfg, simulate(plane_scene, level_pose(), cfg, np.random.default_rng(0))


def test_plane_ranges_match_the_closed_form(exact_plane_scan) -> None:
    cfg, scan = exact_plane_scan
    d = independent_directions(cfg)
    xyz = destaggered(scan.xyz, cfg.pixel_shift)
    valid = destaggered(scan.valid, cfg.pixel_shift)
    # Looking down from HEIGHT_M with lidar +y = world up, a beam hits the ground at range H / (-d_y).
    down = d[..., 1] < 0
    expect = np.where(down, HEIGHT_M / np.where(down, -d[..., 1], 1.0), np.inf)
    T = level_pose()
    hit_w = T[:3, 3] + (d * np.where(np.isfinite(expect), expect, 0.0)[..., None]) @ T[:3, :3].T
    inside = np.isfinite(expect) & (np.abs(hit_w[..., :2]) < 0.5 * GROUND_SIZE_M).all(axis=-1)
    assert inside.sum() > 20000
    np.testing.assert_array_equal(valid, inside)
    r = np.linalg.norm(xyz, axis=-1)
    np.testing.assert_allclose(r[inside], expect[inside], rtol=2e-6, atol=2e-6)
    np.testing.assert_allclose(xyz[inside][:, 1], -HEIGHT_M, atol=2e-5)
    rng_mm = destaggered(scan.image("range"), cfg.pixel_shift)
    assert np.abs(rng_mm[inside] - 1e3 * expect[inside]).max() <= 0.5 + 0.01  # [mm], rounded to the mm
    assert (rng_mm[~inside] == 0).all() and (np.abs(xyz[~inside]).sum(axis=-1) == 0).all()


def test_ring_elevations_follow_the_configured_line(exact_plane_scan) -> None:
    cfg, scan = exact_plane_scan
    xyz, valid = scan.xyz, scan.valid
    el = np.degrees(np.arcsin(xyz[..., 2] / np.maximum(np.linalg.norm(xyz, axis=-1), 1e-12)))
    expect = np.linspace(17.3, -16.1, 64)
    for ring in range(64):
        if valid[ring].any():
            np.testing.assert_allclose(el[ring][valid[ring]], expect[ring], atol=1e-3)
    assert valid.any(axis=1).sum() == 64  # a wide ground under a level lidar is seen by every ring


def test_beams_point_where_the_real_sensor_points() -> None:
    """Every return of a real scan lies within one column step (0.35 deg) of the simulated beam of its
    pixel: same elevations, azimuth direction and offset, and stagger."""
    cfg = SimConfig()
    real = read_pcd(REAL_SCAN)
    xyz = destaggered(real.xyz, cfg.pixel_shift)
    valid = destaggered(real.valid, cfg.pixel_shift)
    u = xyz[valid] / np.linalg.norm(xyz[valid], axis=-1, keepdims=True)
    angle = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", u, beam_directions(cfg)[valid]), -1.0, 1.0)))
    assert valid.sum() > 40000
    assert angle.max() < 360.0 / 1024
    # Off by one column the other way would not fit: the test can tell the azimuth's sense.
    shifted = np.roll(beam_directions(cfg), 1, axis=1)[valid]
    off = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", u, shifted), -1.0, 1.0)))
    assert np.median(off) > 0.2


def test_beam_directions_are_the_documented_angles() -> None:
    cfg = SimConfig()
    np.testing.assert_allclose(beam_directions(cfg), independent_directions(cfg), atol=1e-12)


def test_layout_is_column_major_with_the_real_fields(exact_plane_scan, tmp_path: Path) -> None:
    cfg, scan = exact_plane_scan
    real = read_pcd(REAL_SCAN)
    assert scan.points.dtype == real.points.dtype
    assert (scan.width, scan.height, scan.order) == (1024, 64, "column-major")
    k = np.arange(scan.points.size)
    np.testing.assert_array_equal(scan.points["ring"], k % 64)
    # Point k is ring k % 64 of raw column k // 64: rebuild the raw x image by hand.
    raw_x = np.zeros((64, 1024), np.float32)
    raw_x[k % 64, k // 64] = scan.points["x"]
    np.testing.assert_array_equal(raw_x, scan.image("x"))
    # Firing time: one value per raw column, increasing, 1 / (10 Hz x 1024) apart.
    t = scan.image("t")
    assert (t == t[:1]).all()
    np.testing.assert_allclose(np.diff(t[0].astype(float)), 1e9 / (10.0 * 1024), atol=1.0)
    # The reader infers the order from the ring field and gets the same values back.
    back = read_pcd(write_pcd(tmp_path / "sim.pcd", scan))
    assert back.order == "column-major" and back.points.tobytes() == scan.points.tobytes()


def test_reflectivity_and_intensity_follow_the_hit_mesh(plane_scene: SimScene) -> None:
    cfg = SimConfig(range_sigma_m=0.0)
    scene = SimScene(
        (
            plane_scene.meshes[0],
            box(np.array([0.0, 0.0, 0.2]), np.array([0.6, 0.6, 0.4]), name="crate", reflectivity=500),
        )
    )
    scan = simulate(scene, level_pose(), cfg, np.random.default_rng(0))
    hits = cast(scene, level_pose(), cfg)
    refl = destaggered(scan.image("reflectivity"), cfg.pixel_shift)
    expect = np.array([2000, 500])[np.maximum(hits.mesh_index, 0)] * hits.hit
    np.testing.assert_array_equal(refl, expect)
    inten = destaggered(scan.image("intensity"), cfg.pixel_shift)
    assert (inten[~hits.hit] == 0).all() and (inten[hits.hit] > 0).all()
    # Straight down onto the crate's top (1.0 m away, normal incidence, inside the reference range).
    r, c = np.unravel_index(np.argmax(-hits.directions_lidar[..., 1]), hits.range_m.shape)
    assert hits.mesh_index[r, c] == 1
    np.testing.assert_allclose(hits.range_m[r, c] * -hits.directions_lidar[r, c, 1], HEIGHT_M - 0.4, atol=1e-5)
    np.testing.assert_allclose(inten[r, c], 500 * hits.cos_incidence[r, c], rtol=1e-6)


def test_stagger_inverts_the_readers_destagger() -> None:
    rng = np.random.default_rng(3)
    for shift in ((18, 12, 6, 0), (0,), (5, 1000, 3)):
        img = rng.random((64, 1024, 3))
        np.testing.assert_array_equal(destaggered(stagger(img, shift), shift), img)
        raw = rng.random((64, 1024))
        np.testing.assert_array_equal(stagger(destaggered(raw, shift), shift), raw)
    # Ring 0 moves by 18 columns, ring 3 not at all.
    img = np.tile(np.arange(1024.0), (64, 1))
    raw = stagger(img, (18, 12, 6, 0))
    assert raw[0, 0] == 18 and raw[1, 0] == 12 and raw[3, 0] == 0 and raw[4, 5] == 23


def test_unstaggered_config_stores_the_destaggered_image(plane_scene: SimScene) -> None:
    flat = simulate(plane_scene, level_pose(), SimConfig(range_sigma_m=0.0, pixel_shift=(0,)), np.random.default_rng(0))
    cfg = SimConfig(range_sigma_m=0.0)
    staggered = simulate(plane_scene, level_pose(), cfg, np.random.default_rng(0))
    np.testing.assert_array_equal(destaggered(staggered.xyz, cfg.pixel_shift), flat.xyz)


def test_range_noise_is_gaussian_along_the_beam(plane_scene: SimScene) -> None:
    sigma = 0.012
    cfg = SimConfig(range_sigma_m=sigma)
    scan = simulate(plane_scene, level_pose(), cfg, np.random.default_rng(7))
    hits = cast(plane_scene, level_pose(), cfg)
    xyz = destaggered(scan.xyz, cfg.pixel_shift)
    valid = destaggered(scan.valid, cfg.pixel_shift)
    assert (valid == hits.hit).all()  # no dropouts, all ranges far from the limits
    r = np.linalg.norm(xyz[valid], axis=-1)
    err = r - hits.range_m[valid]
    n = err.size
    assert n > 20000
    assert abs(err.mean()) < 4.0 * sigma / np.sqrt(n)
    assert abs(err.std() / sigma - 1.0) < 4.0 / np.sqrt(2.0 * n)
    # Gaussian tails: about 4.55 % beyond 2 sigma.
    assert abs(np.mean(np.abs(err) > 2 * sigma) - 0.0455) < 4.0 * np.sqrt(0.0455 * 0.9545 / n)
    # The noise moves points along their beams only.
    u = xyz[valid] / r[:, None]
    assert np.abs(u - hits.directions_lidar[valid]).max() < 1e-6


def test_dropout_removes_the_configured_fraction(plane_scene: SimScene) -> None:
    p = 0.3
    cfg = SimConfig(range_sigma_m=0.0, dropout_probability=p)
    scan = simulate(plane_scene, level_pose(), cfg, np.random.default_rng(11))
    hits = cast(plane_scene, level_pose(), cfg)
    valid = destaggered(scan.valid, cfg.pixel_shift)
    assert not (valid & ~hits.hit).any()
    n = int(hits.hit.sum())
    lost = 1.0 - valid.sum() / n
    assert abs(lost - p) < 4.0 * np.sqrt(p * (1 - p) / n)
    assert (destaggered(scan.image("range"), cfg.pixel_shift)[hits.hit & ~valid] == 0).all()


def test_range_limits_make_no_returns(plane_scene: SimScene) -> None:
    cfg = SimConfig(range_sigma_m=0.0, max_range_m=2.0, min_range_m=1.5)
    scan = simulate(plane_scene, level_pose(), cfg, np.random.default_rng(0))
    r = np.linalg.norm(scan.xyz[scan.valid], axis=-1)
    assert r.size > 1000 and r.min() >= 1.5 and r.max() <= 2.0
    exact = cast(plane_scene, level_pose(), cfg).range_m
    assert scan.valid.sum() == ((exact >= 1.5) & (exact <= 2.0)).sum()


def test_box_top_and_bollard_height_are_where_they_were_put() -> None:
    from perception.config import PerceptionConfig
    from perception.model import load_bollard_model

    R = np.array([[np.cos(0.5), -np.sin(0.5), 0.0], [np.sin(0.5), np.cos(0.5), 0.0], [0.0, 0.0, 1.0]])
    crate = box(np.array([0.2, -0.1, 0.3]), np.array([0.4, 0.3, 0.2]), R)
    v = crate.vertices
    np.testing.assert_allclose([v[:, 2].min(), v[:, 2].max()], [0.2, 0.4])
    tri = v[crate.faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    outward = np.einsum("ij,ij->i", normals, tri.mean(axis=1) - v.mean(axis=0))
    assert (outward > 0).all()  # closed, consistently outward
    # Volume by the divergence theorem.
    vol = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0
    np.testing.assert_allclose(vol, 0.4 * 0.3 * 0.2, rtol=1e-12)

    model = load_bollard_model(PerceptionConfig().bollard)
    T_wb = T_world_bollard_upright(np.array([1.0, 2.0, -0.3]), yaw_rad=0.7)
    mesh = bollard_mesh(model, T_wb)
    np.testing.assert_allclose(mesh.vertices[:, 2].max(), -0.3 + model.height_m, atol=1e-12)
    np.testing.assert_allclose(mesh.vertices[:, 2].min(), -0.3, atol=1e-12)
    top_w = T_wb[:3, :3] @ model.top_centroid + T_wb[:3, 3]
    np.testing.assert_allclose(top_w[:2], [1.0, 2.0], atol=1e-12)  # the axis is vertical through the base point


@pytest.mark.parametrize("tilt_deg, azimuth_deg", [(0, 0), (18, 40), (36, 250)])
def test_look_at_pose_points_minus_y_at_the_target(tilt_deg: float, azimuth_deg: float) -> None:
    target = np.array([1.1, 0.2, -0.05])
    T = T_world_lidar_looking_at(target, 1.15, np.radians(tilt_deg), np.radians(azimuth_deg), spin_rad=1.0)
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) > 0
    np.testing.assert_allclose(np.linalg.norm(T[:3, 3] - target), 1.15)
    np.testing.assert_allclose(-R[:, 1], (target - T[:3, 3]) / 1.15, atol=1e-12)
    np.testing.assert_allclose(np.degrees(np.arccos(R[2, 1])), tilt_deg, atol=1e-9)
    if tilt_deg:
        horiz = T[:2, 3] - target[:2]
        np.testing.assert_allclose(np.degrees(np.arctan2(horiz[1], horiz[0])) % 360, azimuth_deg, atol=1e-9)


def test_refusals_name_the_setting_or_frame(tmp_path: Path) -> None:
    with pytest.raises(SimConfigError, match="range_sigma_m") as err:
        SimConfig(range_sigma_m=-0.01)
    assert err.value.key == "range_sigma_m"
    with pytest.raises(SimConfigError, match="dropout_probability"):
        SimConfig(dropout_probability=1.5)
    with pytest.raises(SimConfigError, match="bogus"):
        SimConfig.from_dict({"bogus": 1})
    T = level_pose()
    T[:3, :3] *= 1.1
    with pytest.raises(SimPoseError, match="T_world_lidar") as perr:
        simulate(SimScene((ground_plane(0.0, 2.0),)), T, SimConfig(), np.random.default_rng(0))
    assert perr.value.frame == "T_world_lidar"
    with pytest.raises(SimError, match="no meshes"):
        simulate(SimScene(), level_pose(), SimConfig(), np.random.default_rng(0))
    with pytest.raises(SimError, match="'bollard'"):
        SimScene((ground_plane(0.0, 2.0),)).without("bollard")
    toml = tmp_path / "sim.toml"
    toml.write_text("[sim]\nrange_sigma_m = 0.02\npixel_shift = [0]\n")
    cfg = SimConfig.from_toml(toml)
    assert cfg.range_sigma_m == 0.02 and cfg.pixel_shift == (0,) and cfg.width == SimConfig().width
