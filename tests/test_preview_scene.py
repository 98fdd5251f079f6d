"""The preview's scene, drawn into a visualizer that records commands (no server, no browser)."""

from __future__ import annotations

import matplotlib
import numpy as np
import pytest

import robots
from mooring.preview import PreviewConfig, PreviewScene, SceneError, build_scene, paths
from mooring.preview.arm import check_trajectory, resample
from mooring.preview.config import ScanStyle
from mooring.preview.points import scan_cloud, thin_evenly
from mooring.preview.shapes import torus_mesh
from planning.types import Trajectory
from robots.cell import load_cell
from tests.test_preview_fixtures import (
    VIEW_H,
    VIEW_W,
    failed_detection,
    frame_pose,
    geometry_placements,
    load_scan,
    matrix_of,
    project,
    recording_visualizer,
    reference_detection,
    smooth_trajectory,
)

DELTA_Q = np.array([0.4, 0.25, -0.2, 0.3, -0.3, 0.5])


@pytest.fixture(scope="module")
def scan():
    return load_scan()


@pytest.fixture(scope="module")
def robot():
    return robots.load("abb_irb4600")


def _viridis_index(rgb: np.ndarray) -> np.ndarray:
    lut = np.asarray(matplotlib.colormaps["viridis"](np.linspace(0.0, 1.0, 256)))[:, :3]
    return np.argmin(((rgb[:, None, :] - lut[None, :, :]) ** 2).sum(-1), axis=1)


def test_thin_evenly_keeps_order_ends_and_even_gaps():
    idx = thin_evenly(53_317, 20_000)
    assert 19_990 <= len(idx) <= 20_000
    assert idx[0] == 0 and idx[-1] == 53_316
    gaps = np.diff(idx)
    assert gaps.min() >= 1 and gaps.max() - gaps.min() <= 1
    assert np.array_equal(thin_evenly(50, 100), np.arange(50))


def test_scan_cloud_is_the_scans_points_coloured_by_height(scan):
    p_lidar, rgb = scan_cloud(scan, ScanStyle(max_points=10**6))
    valid = scan.points_xyz()
    assert len(p_lidar) == len(valid)
    np.testing.assert_array_equal(np.sort(p_lidar, axis=0), np.sort(valid, axis=0))
    k = _viridis_index(rgb)
    order = np.argsort(p_lidar[:, 1], kind="stable")
    assert np.all(np.diff(k[order]) >= 0), "colour must not decrease with height along lidar +y"
    near = np.linalg.norm(p_lidar, axis=1) < ScanStyle().range_radius_m
    lo, hi = np.percentile(p_lidar[near, 1], [2.0, 98.0])
    assert hi - lo < 0.5 * np.ptp(p_lidar[:, 1]), "the colour range is the lidar's surroundings, not the far walls"
    assert np.all(k[p_lidar[:, 1] <= lo] == 0) and np.all(k[p_lidar[:, 1] >= hi] == 255)


def test_scan_cloud_by_reflectivity_and_its_absence(scan):
    p_lidar, rgb = scan_cloud(scan, ScanStyle(max_points=10**6, colour_by="reflectivity"))
    refl = scan.image("reflectivity")[scan.valid].astype(float)
    k = _viridis_index(rgb)
    order = np.argsort(refl, kind="stable")
    assert np.all(np.diff(k[order]) >= 0)
    from perception.scan import Scan

    bare = Scan.from_xyz_image(scan.xyz)
    with pytest.raises(SceneError, match="reflectivity"):
        scan_cloud(bare, ScanStyle(colour_by="reflectivity"))
    from configkit import ConfigError

    with pytest.raises(ConfigError, match="colour_by = 'range' is not allowed"):  # refused by the config itself
        ScanStyle(colour_by="range")  # type: ignore[arg-type]


@pytest.mark.parametrize("axis", ["x", "y", "z"])
def test_torus_is_a_tube_around_a_ring_normal_to_its_axis(axis):
    R, r = 0.3, 0.02
    v, f = torus_mesh(R, r, 40, 10, axis)
    a = "xyz".index(axis)
    along = v[:, a]
    in_plane = np.delete(v, a, axis=1)
    ring_dist = np.hypot(np.linalg.norm(in_plane, axis=1) - R, along)
    np.testing.assert_allclose(ring_dist, r, atol=1e-12)
    assert f.min() == 0 and f.max() == len(v) - 1 and len(f) == 2 * 40 * 10
    tri = v[f]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    centre = tri.mean(axis=1)
    c_plane = np.delete(centre, a, axis=1)
    ring_pt = np.zeros_like(centre)
    ring_pt[:, [i for i in range(3) if i != a]] = R * c_plane / np.linalg.norm(c_plane, axis=1)[:, None]
    assert np.all(np.einsum("ij,ij->i", normal, centre - ring_pt) > 0), "faces must wind outward"


def test_resample_gives_frames_at_fps_through_the_end(robot):
    traj = smooth_trajectory(robot, DELTA_Q, duration_s=2.0)
    t, q = resample(traj, 30.0)
    assert len(t) == 61
    np.testing.assert_allclose(t, np.arange(61) / 30.0)
    for j in range(robot.nq):
        np.testing.assert_allclose(q[:, j], np.interp(t, traj.t, traj.q[:, j]))
    np.testing.assert_allclose(q[-1], traj.q[-1])


def test_a_trajectory_for_other_joints_is_refused_by_name(robot):
    traj = smooth_trajectory(robot, DELTA_Q)
    names = list(traj.joint_names)
    names[2] = "elbow"
    other = Trajectory(t=traj.t, q=traj.q, qd=traj.qd, qdd=traj.qdd, dt_s=traj.dt_s, joint_names=tuple(names))
    with pytest.raises(SceneError, match="'elbow'"):
        check_trajectory(robot, other)
    short = Trajectory(
        t=traj.t, q=traj.q[:, :5], qd=traj.qd, qdd=traj.qdd, dt_s=traj.dt_s, joint_names=robot.joint_names[:5]
    )
    with pytest.raises(SceneError, match="5 joints"):
        check_trajectory(robot, short)


def test_config_loads_from_toml_and_rejects_unknown_keys(tmp_path):
    good = tmp_path / "preview.toml"
    good.write_text(
        '[preview.scan]\nmax_points = 5000\ncolour_by = "reflectivity"\n[preview.camera]\neye_base = [3.0, -2.0, 2.0]\n'
    )
    cfg = PreviewConfig.from_toml(good)
    assert cfg.scan.max_points == 5000 and cfg.scan.colour_by == "reflectivity"
    assert cfg.camera.eye_base == (3.0, -2.0, 2.0)
    assert cfg.eye == PreviewConfig().eye
    bad = tmp_path / "bad.toml"
    bad.write_text("[scan]\nmax_pointz = 5\n")
    with pytest.raises(ValueError, match="max_pointz"):
        PreviewConfig.from_toml(bad)


def test_scene_draws_scan_arm_eye_and_frames_in_the_base_frame(scan, robot):
    traj = smooth_trajectory(robot, DELTA_Q)
    det = reference_detection(scan)
    vis, rec = recording_visualizer()
    summary = build_scene(vis, PreviewScene(scan=scan, detection=det, robot=robot, trajectory=traj, cell=load_cell()))

    T_base_lidar = frame_pose(robot, robot.q_observe, robot.lidar_frame)
    np.testing.assert_allclose(summary.T_base_lidar, T_base_lidar, atol=1e-9)
    np.testing.assert_allclose(matrix_of(rec.last("set_transform", "/meshcat/lidar")), T_base_lidar, atol=1e-6)

    cloud = rec.last("set_object", "/meshcat/" + paths.SCAN)["object"]
    n_valid = int(scan.valid.sum())
    assert summary.n_scan_points == min(n_valid, PreviewConfig().scan.max_points)
    positions = np.frombuffer(cloud["geometries"][0]["data"]["attributes"]["position"]["array"].data, np.float32)
    shown = positions.reshape(-1, 3)
    assert len(shown) == summary.n_scan_points
    valid = {tuple(p) for p in scan.points_xyz().astype(np.float32)}
    assert all(tuple(p) in valid for p in shown[:: max(1, len(shown) // 500)])

    for name, T in geometry_placements(robot, traj.q[0]).items():
        cmd = rec.last("set_transform", f"/meshcat/arm/visuals/{name}")
        np.testing.assert_allclose(matrix_of(cmd), T, atol=1e-6, err_msg=name)

    T_tcp0 = frame_pose(robot, traj.q[0], robot.tcp_frame)
    np.testing.assert_allclose(matrix_of(rec.last("set_transform", "/meshcat/eye")), T_tcp0, atol=1e-6)
    assert rec.last("set_object", "/meshcat/" + paths.QUAY) is not None
    assert rec.last("set_object", "/meshcat/" + paths.CENTROID) is not None
    assert summary.message is None and rec.last("set_object", paths.MESSAGE) is None


def test_animation_has_frames_at_fps_and_ends_at_the_final_pose(scan, robot):
    traj = smooth_trajectory(robot, DELTA_Q, duration_s=3.0)
    vis, rec = recording_visualizer()
    summary = build_scene(vis, PreviewScene(scan=scan, robot=robot, trajectory=traj), autoplay=False)
    fps = PreviewConfig().animation.fps
    assert summary.n_animation_frames == int(np.ceil(3.0 * fps)) + 1
    anim = rec.last("set_animation", "")
    assert anim["options"]["play"] is False
    clips = {a["path"]: a["clip"] for a in anim["animations"]}
    eye = clips["/meshcat/eye"]
    assert eye["fps"] == fps
    pos = next(tr for tr in eye["tracks"] if tr["name"] == ".position")
    assert [k["time"] for k in pos["keys"]] == list(range(summary.n_animation_frames))
    p_end = frame_pose(robot, traj.q[-1], robot.tcp_frame)[:3, 3]
    np.testing.assert_allclose(pos["keys"][-1]["value"], p_end, atol=1e-9)
    link = clips["/meshcat/arm/visuals/link_3_0"]
    pos = next(tr for tr in link["tracks"] if tr["name"] == ".position")
    t_mid = (summary.n_animation_frames // 2) / fps
    q_mid = np.array([np.interp(t_mid, traj.t, traj.q[:, j]) for j in range(robot.nq)])
    expect = geometry_placements(robot, q_mid)["link_3_0"][:3, 3]
    np.testing.assert_allclose(pos["keys"][summary.n_animation_frames // 2]["value"], expect, atol=1e-9)
    np.testing.assert_allclose(summary.tcp_path_base[-1], frame_pose(robot, traj.q[-1], robot.tcp_frame)[:3, 3])


def test_camera_sees_base_lidar_arm_and_detection(scan, robot):
    det = reference_detection(scan)
    traj = smooth_trajectory(robot, DELTA_Q)
    vis, _ = recording_visualizer()
    s = build_scene(vis, PreviewScene(scan=scan, detection=det, robot=robot, trajectory=traj))
    T = s.T_base_lidar
    must_see = np.vstack([
        np.zeros(3), T[:3, 3], T[:3, :3] @ det.p_lidar + T[:3, 3],
        [M[:3, 3] for M in geometry_placements(robot, traj.q[0]).values()],
    ])  # fmt: skip
    uv = project(s.camera.eye_base, s.camera.target_base, s.camera.fov_deg, must_see, VIEW_W, VIEW_H)
    assert np.all((uv[:, 0] > 0) & (uv[:, 0] < VIEW_W) & (uv[:, 1] > 0) & (uv[:, 1] < VIEW_H)), uv


def test_a_failed_detection_is_drawn_with_its_reason(scan):
    vis, rec = recording_visualizer()
    s = build_scene(vis, PreviewScene(scan=scan, detection=failed_detection()))
    assert "nothing stands at the bollard head's height" in s.message and s.message in s.title
    panel = rec.last("set_object", paths.MESSAGE)
    assert panel is not None and panel["object"]["textures"], "the message is a textured panel on the camera"
    assert rec.last("set_object", "/meshcat/" + paths.SCAN) is not None
    np.testing.assert_array_equal(s.T_base_lidar, np.eye(4))
    s2 = build_scene(vis, PreviewScene(scan=scan, message="planner refused: out of reach"))
    assert s2.message == "planner refused: out of reach"


def test_a_trajectory_without_its_robot_is_refused(scan, robot):
    vis, _ = recording_visualizer()
    with pytest.raises(SceneError, match="robot"):
        build_scene(vis, PreviewScene(scan=scan, trajectory=smooth_trajectory(robot, DELTA_Q)))


def test_the_bollard_model_is_drawn_as_given_in_the_lidar_frame(scan):
    from mooring.preview.shapes import torus_mesh as some_mesh

    vertices, faces = some_mesh(0.15, 0.05, 16, 8, "y")
    vertices = vertices + np.array([0.0, -1.2, 0.05])
    vis, rec = recording_visualizer()
    build_scene(vis, PreviewScene(scan=scan, detection=reference_detection(scan), bollard_mesh_lidar=(vertices, faces)))
    obj = rec.last("set_object", "/meshcat/" + paths.BOLLARD)["object"]
    attrs = obj["geometries"][0]["data"]
    shown = np.frombuffer(attrs["attributes"]["position"]["array"].data, np.float32).reshape(-1, 3)
    np.testing.assert_allclose(shown, vertices, atol=1e-6)
    assert paths.BOLLARD.startswith(paths.LIDAR + "/"), "the model is drawn under the lidar node"
    with pytest.raises(SceneError, match="bollard_mesh_lidar"):
        build_scene(vis, PreviewScene(scan=scan, bollard_mesh_lidar=(vertices[:, :2], faces)))


def test_without_a_trajectory_the_arm_and_lidar_are_at_the_scans_joint_angles(scan, robot):
    q_scan = robot.q_observe + np.array([0.2, -0.1, 0.1, 0.0, 0.15, -0.3])
    vis, rec = recording_visualizer()
    summary = build_scene(vis, PreviewScene(scan=scan, robot=robot, q_scan=q_scan))
    np.testing.assert_allclose(summary.T_base_lidar, frame_pose(robot, q_scan, robot.lidar_frame), atol=1e-9)
    for name, T in geometry_placements(robot, q_scan).items():
        np.testing.assert_allclose(matrix_of(rec.last("set_transform", f"/meshcat/arm/visuals/{name}")), T, atol=1e-6)
    assert summary.n_animation_frames == 0 and rec.last("set_animation", "") is None
    with pytest.raises(SceneError, match="6 joints"):
        build_scene(vis, PreviewScene(scan=scan, robot=robot, q_scan=q_scan[:4]))
