"""The closed loop's page in a real browser, like the plan's (``test_preview_browser.py``): the page that
``python -m mooring.cell --html`` wrote, rendered by headless chromium, and the live page driven by
Playwright. Where things should appear is computed here, from the log's truth, the bollard's CAD model,
the arm's kinematics (plain Pinocchio) and a pinhole model of the scene's camera, not read back from the
preview's drawing code.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image
from scipy import ndimage

import robots
from mooring.preview import LoopbackViewer, PreviewConfig
from mooring.preview.cellrun import parse_log
from mooring.preview.cellscene import BOLLARD, BOLLARD_MODEL, build_cell_scene
from robots.cell import load_cell
from tests.test_preview_browser import COLOUR_ANGLE_DEG, _angle_deg, _launch, _node_matrix
from tests.test_preview_fixtures import (
    CHROMIUM,
    VIEW_H,
    VIEW_W,
    frame_pose,
    geometry_placements,
    has_chromium,
    project,
    recording_visualizer,
    screenshot,
)
from tests.test_preview_server import alive, listening

pytestmark = [
    pytest.mark.skipif(
        not has_chromium(), reason=f"{CHROMIUM} is missing: run scripts/setup_browser.sh (installs Debian's chromium)"
    ),
    pytest.mark.xdist_group("cell_run"),  # on the worker that made the session's closed-loop run already
]


@pytest.fixture(scope="module")
def model() -> Any:
    from mooring.config import load_config
    from perception.model import load_bollard_model

    return load_bollard_model(load_config().perception.bollard)


@pytest.fixture(scope="module")
def run(cell_run_files: tuple[Path, Path]) -> dict[str, Any]:
    return json.loads(cell_run_files[0].read_text())


@pytest.fixture(scope="module")
def static(cell_run_files: tuple[Path, Path], run: dict[str, Any], model: Any, tmp_path_factory) -> tuple[Any, Any]:
    """The CLI's page at its first frame (``#still``), and the summary of the same scene (its camera)."""
    vis, _ = recording_visualizer()
    summary = build_cell_scene(vis, parse_log(run), robots.load("abb_irb4600"), load_cell(), bollard=model)
    png = tmp_path_factory.mktemp("cell_static") / "cell.png"
    screenshot(cell_run_files[1], png)
    return summary, np.asarray(Image.open(png).convert("RGB")).astype(np.float64)


def _T_base_bollard_start(run: dict[str, Any]) -> np.ndarray:
    """The bollard frame at the first sample, from the log's truth: origin at the head top on the axis, z up
    the axis (the axis is within a few degrees of the base's z: the smallest rotation, as for any frame)."""
    p = np.asarray(run["bollard_true"]["p_top_base"][0])
    u = np.asarray(run["bollard_true"]["up_base"][0])
    u /= np.linalg.norm(u)
    axis = np.cross([0.0, 0.0, 1.0], u)
    s, c = np.linalg.norm(axis), u[2]
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    T = np.eye(4)
    T[:3, :3] = np.eye(3) + K + K @ K * ((1 - c) / s**2 if s > 1e-12 else 0.0)
    T[:3, 3] = p
    return T


def _bollard_points_base(run: dict[str, Any], model: Any, v: np.ndarray) -> np.ndarray:
    """Points ``v`` of the model (bollard frame: +y up) in the base frame at the first sample."""
    top = np.array([model.top_centroid[0], model.height_m, model.top_centroid[2]])
    v_top = (v - top) @ np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]).T
    T = _T_base_bollard_start(run)
    return v_top @ T[:3, :3].T + T[:3, 3]


def _uv(summary: Any, p_base: np.ndarray) -> np.ndarray:
    cam = summary.camera
    return project(cam.eye_base, cam.target_base, cam.fov_deg, p_base, VIEW_W, VIEW_H)


def test_the_page_shows_the_whole_bollard_where_the_truth_puts_it(static, run, model) -> None:
    """Bollard-coloured pixels where the CAD mesh projects: at the head and also down the post and at the
    base (not a floating head), and none far from the mesh's projection."""
    summary, img = static
    cfg = PreviewConfig()
    slate = (_angle_deg(img, np.asarray(cfg.detection.bollard_colour)) < COLOUR_ANGLE_DEG) & (img.max(axis=-1) > 25)
    # the eye ring's edges, its blue blended into the light background, come near the slate's hue: masked
    robot = robots.load("abb_irb4600")
    T_base_eye = frame_pose(robot, np.asarray(run["q"][0]), robot.tool_frame) @ np.asarray(run["T_tool0_eye"])
    theta = np.linspace(0.0, 2.0 * np.pi, 720)
    r = run["eye_inner_radius_m"] + cfg.eye.tube_radius_m
    ring = np.stack([r * np.cos(theta), r * np.sin(theta), np.zeros_like(theta), np.ones_like(theta)], axis=1)
    ring_ij = np.floor(_uv(summary, (ring @ T_base_eye.T)[:, :3])).astype(int)
    ring_ij = ring_ij[(ring_ij[:, 0] >= 0) & (ring_ij[:, 0] < VIEW_W) & (ring_ij[:, 1] >= 0) & (ring_ij[:, 1] < VIEW_H)]
    eye = np.zeros(img.shape[:2], bool)
    eye[ring_ij[:, 1], ring_ij[:, 0]] = True
    slate &= ~ndimage.binary_dilation(eye, iterations=12)
    surface, _ = model.sample(0.004, np.random.default_rng(0))  # the mesh's surface, 4 mm apart
    uv = _uv(summary, _bollard_points_base(run, model, surface))
    assert np.isfinite(uv).all() and (uv[:, 0] >= 0).all() and (uv[:, 0] < VIEW_W).all()
    assert (uv[:, 1] >= 0).all() and (uv[:, 1] < VIEW_H).all(), "the camera frames the whole bollard"
    ij = np.floor(uv).astype(int)
    hull = np.zeros(img.shape[:2], bool)
    hull[ij[:, 1], ij[:, 0]] = True
    hull = ndimage.binary_closing(ndimage.binary_dilation(hull, iterations=3), iterations=6)
    assert slate.sum() > 200, "the bollard's colour must show"
    assert (slate & ~ndimage.binary_dilation(hull, iterations=6)).sum() < 0.02 * slate.sum()
    near = ndimage.binary_dilation(slate, iterations=4)
    z_top = model.height_m - surface[:, 1]  # depth below the head top [m]
    head = z_top < model.head_depth_m
    head_px = np.zeros(img.shape[:2], bool)
    head_px[ij[head, 1], ij[head, 0]] = True
    head_px = ndimage.binary_dilation(ndimage.binary_closing(head_px, iterations=4), iterations=4)
    for name, band in (
        ("head", z_top < 0.5 * model.head_depth_m),
        ("post", (z_top > model.head_depth_m + 0.03) & (z_top < model.height_m - 0.06)),
        ("base", z_top > model.height_m - 0.02),
    ):
        if name == "base":  # only where the head does not cover it (the camera looks down): a floating head fails
            band &= ~head_px[ij[:, 1], ij[:, 0]]
        assert band.sum() > 20, name
        seen = near[ij[band, 1], ij[band, 0]].mean()
        assert seen > 0.3, f"the bollard's {name} is not drawn where it projects ({seen:.0%} of its points)"


def test_the_page_shows_the_arm_where_its_kinematics_put_it(static, run) -> None:
    summary, img = static
    robot = robots.load("abb_irb4600")
    colours = {o.name: np.asarray(o.meshColor[:3]) for o in robot.visual_model.geometryObjects}
    arm_colours = np.unique(np.array(list(colours.values())), axis=0)
    tol = 2.0 * COLOUR_ANGLE_DEG  # a strongly lit orange clips at 255 and turns its hue a little more
    own = 0
    for name, T in geometry_placements(robot, np.asarray(run["q"][0])).items():
        u, v = np.floor(_uv(summary, T[:3, 3])[0]).astype(int)
        assert 0 <= u < VIEW_W and 0 <= v < VIEW_H, f"{name} projects out of the view"
        window = img[max(v - 2, 0) : v + 3, max(u - 2, 0) : u + 3].reshape(-1, 3)
        any_arm = np.any([_angle_deg(window, c) < tol for c in arm_colours], axis=0)
        assert any_arm.any(), f"{name} at ({u}, {v}) shows {window[12]}, no part of the arm"  # maybe another link
        own += bool(np.ptp(colours[name]) > 0.2 and (_angle_deg(window, colours[name]) < tol).any())
    assert own >= 2, "the coloured links show their own colours at their origins"


def test_live_page_plays_the_run_and_keeps_the_eye_on_the_head(run, model) -> None:
    """The live page: the whole bollard's mesh is there with every vertex, it rides the truth, and at the
    end of the animation the eye sits where it was let go on the moving head."""
    from playwright.sync_api import sync_playwright

    robot = robots.load("abb_irb4600")
    with LoopbackViewer() as viewer:
        server = viewer.pid
        summary = build_cell_scene(viewer.vis, parse_log(run), robot, load_cell(), bollard=model, autoplay=False)
        with sync_playwright() as pw:
            browser = _launch(pw)
            page = browser.new_page(viewport={"width": VIEW_W, "height": VIEW_H})
            page.goto(viewer.url)
            page.wait_for_function(
                "() => { const b = viewer.scene.getObjectByName('model'); return b && b.children.length > 0; }",
                timeout=60_000,
            )
            n_vertices = page.evaluate(
                "() => viewer.scene.getObjectByName('model').children[0].geometry.attributes.position.count"
            )
            assert n_vertices == len(model.vertices)
            assert BOLLARD_MODEL in summary.nodes
            np.testing.assert_allclose(_node_matrix(page, ["meshcat", BOLLARD]), _T_base_bollard_start(run), atol=1e-5)
            fps = PreviewConfig().animation.fps
            duration = page.evaluate("() => viewer.animator.duration")
            assert duration == pytest.approx((summary.n_animation_frames - 1) / fps, rel=1e-6)
            page.evaluate(
                "d => { viewer.animator.play(); viewer.animator.pause(); viewer.animator.seek(d); }", duration
            )
            eye = np.asarray(
                page.evaluate("() => viewer.scene_tree.find(['meshcat', 'eye']).object.position.toArray()")
            )
            p_top_end = np.asarray(run["bollard_true"]["p_top_base"][-1])
            radial = np.linalg.norm((eye - p_top_end)[:2])
            assert radial < run["eye_inner_radius_m"] - run["head_radius_m"], "the eye is left around the head"
            assert p_top_end[2] - eye[2] > run["head_depth_m"] - 0.02, "below the head's underside, on the post"
            sockets = listening(server)
            assert sockets and all(host == "127.0.0.1" for host, _ in sockets), sockets
            browser.close()
    assert not alive(server)
