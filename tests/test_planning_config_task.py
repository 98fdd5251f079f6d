"""Planning configuration loading, the placement poses and the eye-margin refusal."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from planning.config import ConfigError, load_config
from planning.errors import InsufficientMargin
from planning.task import BollardGeometry, PlacementTask, eye_rotation, placement_poses

BOLLARD = BollardGeometry(head_radius_m=0.20, head_depth_m=0.08, height_m=0.25)


def test_defaults_load_and_a_user_file_overrides_a_subset(tmp_path: Path) -> None:
    default = load_config()
    assert default.dt_s == 0.004
    assert default.eye_radius_m == pytest.approx(0.5 * default.eye_diameter_m)
    user = tmp_path / "planning.toml"
    user.write_text("clearance_m = 0.2\n[line]\nv_mps = 0.1\n")
    config = load_config(user)
    assert config.clearance_m == 0.2 and config.line.v_mps == 0.1
    assert config.line.a_mps2 == default.line.a_mps2 and config.dt_s == default.dt_s


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("clearence_m = 0.2\n", "clearence_m"),
        ("[line]\nv_mps = 'fast'\n", "line.v_mps"),
        ('synchronization = "x"\n', "synchronization"),
    ],
)
def test_bad_user_files_are_refused_naming_the_key(tmp_path: Path, text: str, key: str) -> None:
    user = tmp_path / "bad.toml"
    user.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(user)
    assert info.value.key == key


def test_eye_rotation_points_tool_z_down_the_axis_with_the_nearest_yaw() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        up = rng.normal(size=3) * [0.2, 0.2, 1.0]
        up /= np.linalg.norm(up)
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        R_start = q * np.sign(np.linalg.det(q))
        R = eye_rotation(up, R_start)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(R[:, 2], -up, atol=1e-12)
        # Brute force over the yaw about the axis: no yaw is closer to the start (larger trace).
        x0, y0 = R[:, 0], np.cross(-up, R[:, 0])
        yaws = np.linspace(-np.pi, np.pi, 3601)
        xs = np.cos(yaws)[:, None] * x0 + np.sin(yaws)[:, None] * y0
        ys = np.cross(-up, xs)
        traces = xs @ R_start[:, 0] + ys @ R_start[:, 1] + (-up) @ R_start[:, 2]
        best = float(traces.max())
        assert np.trace(R_start.T @ R) >= best - 1e-5


def test_poses_lie_on_the_axis_at_clearance_release_depth_and_retreat_height() -> None:
    config = load_config()
    up = np.array([0.1, 0.0, 1.0]) / np.linalg.norm([0.1, 0.0, 1.0])
    top = np.array([1.4, 0.1, -0.05])
    task = PlacementTask(top, up, BOLLARD, sigma_m=0.01)
    poses = placement_poses(task, np.eye(3), config)
    np.testing.assert_allclose(poses.T_base_above.translation, top + config.clearance_m * up)
    depth = BOLLARD.head_depth_m + config.release_depth_m
    np.testing.assert_allclose(poses.T_base_release.translation, top - depth * up)
    np.testing.assert_allclose(poses.T_base_retreat.translation, top + config.retreat_height_m * up)
    for T in (poses.T_base_above, poses.T_base_release, poses.T_base_retreat):
        np.testing.assert_allclose(T.rotation[:, 2], -up, atol=1e-12)
    assert poses.eye_margin_m == pytest.approx(config.eye_radius_m - BOLLARD.head_radius_m)


def test_an_eye_smaller_than_the_head_plus_margin_is_refused_with_both_numbers() -> None:
    config = load_config()
    sigma = 0.01
    required = config.sigma_factor * sigma + config.collision_padding_m
    eye_diameter = 2 * (BOLLARD.head_radius_m + required - 0.001)  # 1 mm short
    task = PlacementTask(np.zeros(3), np.array([0.0, 0.0, 1.0]), BOLLARD, sigma_m=sigma)
    with pytest.raises(InsufficientMargin) as info:
        placement_poses(task, np.eye(3), replace(config, eye_diameter_m=eye_diameter))
    assert info.value.margin_m == pytest.approx(required - 0.001)
    assert info.value.required_m == pytest.approx(required)
    message = str(info.value)
    assert f"{(required - 0.001) * 1e3:.1f} mm" in message and f"{required * 1e3:.1f} mm" in message
    # 1 mm larger than needed passes.
    placement_poses(task, np.eye(3), replace(config, eye_diameter_m=eye_diameter + 0.004))


def test_a_task_needs_an_axis() -> None:
    with pytest.raises(ValueError):
        PlacementTask(np.zeros(3), np.zeros(3), BOLLARD, sigma_m=0.01)


def test_a_detection_in_the_lidar_frame_becomes_a_task_in_the_base_frame() -> None:
    from planning.task import task_from_detection

    # Lidar looking down: its -y is world -z, its +z along base +x; placed 1.15 m above a point.
    T_base_lidar = np.eye(4)
    T_base_lidar[:3, :3] = np.column_stack([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    T_base_lidar[:3, 3] = [1.4, 0.0, 1.1]
    task = task_from_detection(np.array([0.0, -1.15, 0.0]), np.array([0.0, 1.0, 0.0]), 0.012, T_base_lidar, BOLLARD)
    np.testing.assert_allclose(task.p_base_top, [1.4, 0.0, -0.05], atol=1e-12)
    np.testing.assert_allclose(task.up_base, [0.0, 0.0, 1.0], atol=1e-12)
    assert task.sigma_m == 0.012 and task.bollard == BOLLARD
