"""The preview's status line and legend: what was found and what became of the plan, on any arm."""

from __future__ import annotations

import html
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import robots
from mooring.preview import PreviewConfig, PreviewScene, build_scene, render_html, write_html
from mooring.preview.config import AnimationStyle
from mooring.preview.legend import legend_entries, status_line
from robots.cell import load_cell
from robots.config import load_arm_config
from tests.test_preview_fixtures import (
    CHROMIUM,
    CHROMIUM_FLAGS,
    SCREENSHOT_TIMEOUT_S,
    failed_detection,
    frame_pose,
    has_chromium,
    load_scan,
    matrix_of,
    recording_visualizer,
    reference_detection,
    smooth_trajectory,
)


@pytest.fixture(scope="module")
def scan():
    return load_scan()


def test_status_line_says_what_was_found_and_the_plans_outcome(scan, abb: robots.Robot) -> None:
    det = reference_detection(scan)
    traj = smooth_trajectory(abb, np.array([0.4, 0.25, -0.2, 0.3, -0.3, 0.5]))
    traj.phases.update({"approach": (0, 100), "descend": (100, len(traj.t))})
    cell = load_cell("default")
    line = status_line(PreviewScene(scan=scan, detection=det, robot=abb, trajectory=traj, cell=cell))
    assert line.startswith("abb_irb4600 in cell default · bollard found at p_lidar = (")
    assert f"{det.n_points} top points" in line
    assert f"plan OK: {traj.duration_s:.2f} s (approach {traj.t[99]:.2f} s, descend " in line
    refused = status_line(PreviewScene(scan=scan, detection=det, robot=abb, message="out of reach"))
    assert refused.endswith("plan REFUSED: out of reach")
    missing = status_line(PreviewScene(scan=scan, detection=failed_detection(), robot=abb))
    assert "bollard NOT found (" in missing and "plan" not in missing


def test_html_page_carries_the_status_and_a_folded_legend(scan, ur10: robots.Robot) -> None:
    scene = PreviewScene(scan=scan, detection=failed_detection(), robot=ur10, cell=load_cell("ur10"))
    page, _ = render_html(scene)
    assert 'id="preview-status"' in page and '<details id="preview-legend">' in page
    assert html.escape(status_line(scene)) in page
    for label, _ in legend_entries(PreviewConfig()):
        assert html.escape(label) in page


def _shot(uri: str, png: Path) -> np.ndarray:
    with tempfile.TemporaryDirectory() as profile:
        cmd = [
            CHROMIUM, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", "--window-size=640,400",
            "--virtual-time-budget=2500", f"--screenshot={png}", uri,
        ]  # fmt: skip
        subprocess.run(cmd, check=True, capture_output=True, timeout=SCREENSHOT_TIMEOUT_S)
    return np.asarray(Image.open(png).convert("RGB")).astype(np.float64)


def test_html_page_plays_the_placement_on_open(scan, abb: robots.Robot, tmp_path: Path) -> None:
    traj = smooth_trajectory(abb, np.array([0.6, 0.3, -0.3, 0.4, -0.4, 0.6]), duration_s=4.0)
    scene = PreviewScene(scan=scan, detection=reference_detection(scan), robot=abb, trajectory=traj)
    page = write_html(tmp_path / "p.html", scene)
    assert 'id="preview-autoplay"' in page.read_text()
    still_cfg = PreviewConfig().replace(animation=AnimationStyle(autoplay_html=False))
    assert "preview-autoplay" not in render_html(scene, still_cfg)[0]
    if not has_chromium():
        pytest.skip("no chromium")
    uri = page.resolve().as_uri()
    opened, still = _shot(uri, tmp_path / "open.png"), _shot(uri + "#still", tmp_path / "still.png")
    moved = np.mean(np.abs(opened - still).sum(-1) > 30)
    assert moved > 0.01, f"only {moved:.1%} of the view changed: the arm did not move on open"


@pytest.mark.parametrize("name", robots.known_robots())
def test_the_preview_draws_the_gripper_bar_and_lidar_on_every_arm(scan, name: str) -> None:
    """The visual model's bar (``[gripper] bar_size_m``) and lidar body are drawn and posed: the bar's
    centre half its length out along the tool's z from the tool frame, at the scan's joint angles."""
    robot = robots.load(name)
    config = load_arm_config(Path(robots.__file__).parent / name / "config.toml")
    vis, rec = recording_visualizer()
    scene = PreviewScene(
        scan=scan, detection=reference_detection(scan), robot=robot, cell=load_cell(robot.observe_cell)
    )
    summary = build_scene(vis, scene)
    assert {"arm/visuals/gripper_0", f"arm/visuals/{robot.lidar_frame}_0"} <= set(summary.nodes)
    box = rec.last("set_object", "/meshcat/arm/visuals/gripper_0")["object"]["geometries"][0]
    assert box["type"] == "BoxGeometry"
    np.testing.assert_allclose([box["width"], box["height"], box["depth"]], config.tcp.bar_size_m, atol=1e-12)
    sensor = rec.last("set_object", f"/meshcat/arm/visuals/{robot.lidar_frame}_0")["object"]["geometries"][0]
    assert sensor["type"] == "CylinderGeometry" and sensor["height"] == pytest.approx(config.lidar.body_length_m)
    q = summary.arm_pose_q
    T_base_bar = matrix_of(rec.last("set_transform", "/meshcat/arm/visuals/gripper_0"))
    T_base_tool = frame_pose(robot, q, config.tcp.parent)
    expected = T_base_tool[:3, 3] + T_base_tool[:3, 2] * config.tcp.bar_size_m[2] / 2
    np.testing.assert_allclose(T_base_bar[:3, 3], expected, atol=1e-6)
