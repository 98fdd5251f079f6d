"""The preview in a real browser: the static page rendered by headless chromium, the live page driven by
Playwright. Where things should appear is computed here, from the robot's kinematics (plain Pinocchio),
the scan and a pinhole model of the summary's camera, not read back from the preview's code.
"""

from __future__ import annotations

import matplotlib
import numpy as np
import pytest
from PIL import Image
from scipy import ndimage
from scipy.spatial import cKDTree

import robots
from mooring.preview import LoopbackViewer, PreviewConfig, PreviewScene, build_scene, render_html, snapshot, write_html
from mooring.preview.config import SnapshotConfig
from mooring.preview.errors import SnapshotError
from robots.cell import load_cell
from tests.test_preview_fixtures import (
    CHROMIUM,
    CHROMIUM_FLAGS,
    VIEW_H,
    VIEW_W,
    failed_detection,
    frame_pose,
    geometry_placements,
    has_chromium,
    load_scan,
    project,
    reference_detection,
    screenshot,
    smooth_trajectory,
)
from tests.test_preview_server import alive, listening

pytestmark = pytest.mark.skipif(
    not has_chromium(), reason=f"{CHROMIUM} is missing: run scripts/setup_browser.sh (installs Debian's chromium)"
)

DELTA_Q = np.array([0.4, 0.25, -0.2, 0.3, -0.3, 0.5])
COLOUR_ANGLE_DEG = 6.0  # shading scales a lit colour; its direction in RGB stays within this
VIRIDIS_TOLERANCE = 25.0  # [0-255 units] a pixel "has a scan colour" within this of the colormap


@pytest.fixture(scope="module")
def inputs():
    scan = load_scan()
    robot = robots.load("abb_irb4600")
    traj = smooth_trajectory(robot, DELTA_Q)
    return scan, robot, traj, reference_detection(scan), load_cell()


@pytest.fixture(scope="module")
def static_page(inputs, tmp_path_factory):
    scan, robot, traj, det, cell = inputs
    out = tmp_path_factory.mktemp("static")
    page, summary = render_html(PreviewScene(scan=scan, detection=det, robot=robot, trajectory=traj, cell=cell))
    html = out / "preview.html"
    html.write_text(page, encoding="utf-8")
    png = out / "preview.png"
    screenshot(html, png)
    return summary, np.asarray(Image.open(png).convert("RGB")).astype(np.float64), html


def _pixels(summary, p_base: np.ndarray) -> np.ndarray:
    cam = summary.camera
    return project(cam.eye_base, cam.target_base, cam.fov_deg, p_base, VIEW_W, VIEW_H)


def _in_view(uv: np.ndarray) -> np.ndarray:
    return np.isfinite(uv).all(axis=1) & (uv[:, 0] >= 0) & (uv[:, 0] < VIEW_W) & (uv[:, 1] >= 0) & (uv[:, 1] < VIEW_H)


def _angle_deg(rgb: np.ndarray, colour: np.ndarray) -> np.ndarray:
    a = rgb / np.maximum(np.linalg.norm(rgb, axis=-1, keepdims=True), 1e-9)
    b = colour / np.linalg.norm(colour)
    return np.degrees(np.arccos(np.clip(a @ b, -1.0, 1.0)))


def _viridis_like(img: np.ndarray) -> np.ndarray:
    lut = np.asarray(matplotlib.colormaps["viridis"](np.linspace(0.0, 1.0, 256)))[:, :3] * 255.0
    d, _ = cKDTree(lut).query(img.reshape(-1, 3), distance_upper_bound=VIRIDIS_TOLERANCE)
    return np.isfinite(d).reshape(img.shape[:2])


def test_static_page_is_self_contained_and_titled(static_page):
    _, _, html = static_page
    text = html.read_text()
    assert "MeshCat.Viewer" in text and "<title>Mooring preview</title>" in text
    for ref in ('src="http', "src='http", 'href="http', "<link "):
        assert ref not in text, f"the page must not load anything from outside ({ref})"


def test_static_screenshot_is_not_blank(static_page):
    _, img, _ = static_page
    packed = img.astype(np.int64) @ np.array([1 << 16, 1 << 8, 1])
    colours, counts = np.unique(packed, return_counts=True)
    bg = int(colours[counts.argmax()])
    background = np.array([bg >> 16, (bg >> 8) & 255, bg & 255], dtype=np.float64)
    assert len(colours) > 500
    assert np.mean(np.abs(img - background).sum(-1) > 30) > 0.10, "less than a tenth of the view is drawn"


def test_arm_is_where_its_kinematics_put_it(static_page, inputs):
    summary, img, _ = static_page
    _, robot, traj, _, _ = inputs
    placements = geometry_placements(robot, traj.q[0])
    colours = {o.name: np.asarray(o.meshColor[:3]) for o in robot.visual_model.geometryObjects}
    arm_colours = np.unique(np.array(list(colours.values())), axis=0)
    for name, T in placements.items():
        u, v = np.floor(_pixels(summary, T[:3, 3])[0]).astype(int)
        assert 0 <= u < VIEW_W and 0 <= v < VIEW_H, f"{name} projects out of the view"
        window = img[max(v - 2, 0) : v + 3, max(u - 2, 0) : u + 3].reshape(-1, 3)
        own = _angle_deg(window, colours[name]) < COLOUR_ANGLE_DEG
        if np.ptp(colours[name]) > 0.2:  # a coloured link: its own colour must show at its origin
            assert own.any(), f"{name} at pixel ({u}, {v}) shows {window[12]}, not its colour {colours[name]}"
        else:  # a grey part may be hidden behind another link, but the arm must be there (dark, not background)
            any_arm = np.any([_angle_deg(window, c) < COLOUR_ANGLE_DEG for c in arm_colours], axis=0)
            assert (any_arm & (window.max(axis=1) < 200)).any(), f"{name} at ({u}, {v}) shows {window[12]}"


def test_scan_colours_appear_where_the_scan_projects(static_page, inputs):
    summary, img, _ = static_page
    scan = inputs[0]
    T = summary.T_base_lidar
    uv = _pixels(summary, scan.points_xyz() @ T[:3, :3].T + T[:3, 3])
    ij = np.floor(uv[_in_view(uv)]).astype(int)
    assert len(ij) > 5000, "the camera must see the scan"
    projected = np.zeros(img.shape[:2], bool)
    projected[ij[:, 1], ij[:, 0]] = True
    viridis = _viridis_like(img)
    assert viridis.sum() > 1000, "the scan's colours must show"
    stray = viridis & ~ndimage.binary_dilation(projected, iterations=6)
    assert stray.sum() < 0.01 * viridis.sum(), "scan-coloured pixels appear where no scan point projects"
    rng = np.random.default_rng(0)
    pick = ij[rng.choice(len(ij), 500, replace=False)]
    near = ndimage.binary_dilation(viridis, iterations=2)[pick[:, 1], pick[:, 0]]
    assert near.mean() > 0.25, "too few projected scan points show a scan colour (thinned to 20k, some occluded)"


def test_detection_points_are_drawn_in_their_colour(static_page, inputs):
    summary, img, _ = static_page
    det = inputs[3]
    T = summary.T_base_lidar
    colour = np.asarray(PreviewConfig().detection.points_colour) * 255.0
    magenta = np.linalg.norm(img - colour, axis=-1) < 40
    uv = _pixels(summary, det.points_lidar @ T[:3, :3].T + T[:3, 3])
    ij = np.floor(uv[_in_view(uv)]).astype(int)
    assert len(ij) == len(det.points_lidar)
    assert ndimage.binary_dilation(magenta, iterations=3)[ij[:, 1], ij[:, 0]].mean() > 0.8
    projected = np.zeros(img.shape[:2], bool)
    projected[ij[:, 1], ij[:, 0]] = True
    assert (magenta & ~ndimage.binary_dilation(projected, iterations=8)).sum() == 0


def test_a_failed_detection_shows_its_reason(inputs, tmp_path):
    scan, robot, _, _, cell = inputs
    scene = PreviewScene(scan=scan, detection=failed_detection(), robot=robot, cell=cell)
    html = write_html(tmp_path / "failed.html", scene)
    text = html.read_text()
    reason = "nothing stands at the bollard head&#x27;s height"
    assert f"<title>Mooring preview: Bollard not found: {reason}</title>" in text
    assert 'id="preview-message"' in text
    png = tmp_path / "failed.png"
    screenshot(html, png)
    img = np.asarray(Image.open(png).convert("RGB")).astype(np.float64)
    style = PreviewConfig().message
    f = 0.5 * VIEW_H / np.tan(np.radians(PreviewConfig().camera.fov_deg) / 2.0)
    v = int(round(VIEW_H / 2 - f * style.panel_height_offset / style.panel_distance))
    half_w = int(0.4 * f * style.panel_width / style.panel_distance)
    strip = img[v - 2 : v + 3, VIEW_W // 2 - half_w : VIEW_W // 2 + half_w].reshape(-1, 3)
    panel = np.linalg.norm(strip - np.asarray(style.panel_colour), axis=-1) < 40
    text_px = strip.min(axis=1) > 200
    assert np.mean(panel | text_px) > 0.9, "the message panel must sit in front of the camera, above the centre"
    assert panel.mean() > 0.5


def test_snapshot_command_renders_the_page_at_the_asked_size(static_page, tmp_path):
    _, _, html = static_page
    png = snapshot.screenshot(html, tmp_path / "shot.png", SnapshotConfig(width_px=640, height_px=400))
    img = np.asarray(Image.open(png).convert("RGB"))
    assert img.shape == (400, 640, 3) and len(np.unique(img.reshape(-1, 3), axis=0)) > 100
    with pytest.raises(SnapshotError, match="no browser"):
        snapshot.screenshot(html, tmp_path / "x.png", SnapshotConfig(browser="no-such-browser"))
    with pytest.raises(SnapshotError, match="does not exist"):
        snapshot.screenshot(tmp_path / "missing.html", tmp_path / "x.png")


def _launch(playwright):
    return playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS[1:])


def _open(browser, url: str):
    page = browser.new_page(viewport={"width": VIEW_W, "height": VIEW_H})
    page.goto(url)
    page.wait_for_function(
        "() => { const s = viewer.scene.getObjectByName('scan'); return s && s.children.length > 0; }",
        timeout=60_000,
    )
    return page


def _node_matrix(page, path: list[str]) -> np.ndarray:
    js = "p => { const o = viewer.scene_tree.find(p).object; o.updateMatrix(); return o.matrix.toArray(); }"
    return np.asarray(page.evaluate(js, path)).reshape(4, 4).T


def test_live_page_shows_the_scene_and_plays_the_placement(inputs):
    from playwright.sync_api import sync_playwright

    scan, robot, traj, det, cell = inputs
    with LoopbackViewer() as viewer:
        server = viewer.pid
        summary = build_scene(
            viewer.vis, PreviewScene(scan=scan, detection=det, robot=robot, trajectory=traj, cell=cell), autoplay=False
        )
        with sync_playwright() as pw:
            browser = _launch(pw)
            page = _open(browser, viewer.url)
            n_shown = page.evaluate(
                "() => viewer.scene.getObjectByName('scan').children[0].geometry.attributes.position.count"
            )
            assert n_shown == summary.n_scan_points
            for name in ("centroid", "points", "quay", "eye", "tcp_path", "base_triad", "triad"):
                assert page.evaluate("n => viewer.scene.getObjectByName(n) !== undefined", name), name
            for name, T in geometry_placements(robot, traj.q[0]).items():
                M = _node_matrix(page, ["meshcat", "arm", "visuals", name])
                np.testing.assert_allclose(M, T, atol=1e-5, err_msg=name)
            n_actions = page.evaluate("() => viewer.animator.actions.length")
            n_geoms = len(robot.visual_model.geometryObjects) + len(robot.collision_model.geometryObjects)
            assert n_actions == n_geoms + 1  # every arm geometry node and the eye
            fps = PreviewConfig().animation.fps
            duration = page.evaluate("() => viewer.animator.duration")
            assert duration == pytest.approx((summary.n_animation_frames - 1) / fps, rel=1e-6)
            # Actions take effect once played (as with the page's play button); then scrub to the end.
            scrub = "d => { viewer.animator.play(); viewer.animator.pause(); viewer.animator.seek(d); }"
            page.evaluate(scrub, duration)
            T_end = frame_pose(robot, traj.q[-1], robot.tcp_frame)
            eye = page.evaluate("() => viewer.scene_tree.find(['meshcat', 'eye']).object.position.toArray()")
            np.testing.assert_allclose(eye, T_end[:3, 3], atol=1e-5)
            link = geometry_placements(robot, traj.q[-1])["link_4_0"]
            np.testing.assert_allclose(_node_matrix(page, ["meshcat", "arm", "visuals", "link_4_0"]), link, atol=1e-5)
            sockets = listening(server)
            assert sockets and all(host == "127.0.0.1" for host, _ in sockets), sockets
            browser.close()
    assert not alive(server)


def test_live_page_shows_the_operator_message_on_the_camera(inputs):
    from playwright.sync_api import sync_playwright

    scan = inputs[0]
    with LoopbackViewer() as viewer:
        summary = build_scene(viewer.vis, PreviewScene(scan=scan, detection=failed_detection()))
        with sync_playwright() as pw:
            browser = _launch(pw)
            page = _open(browser, viewer.url)
            on_camera = page.evaluate(
                "() => { const m = viewer.scene.getObjectByName('message'); return !!m && m.parent === viewer.camera; }"
            )
            assert on_camera, "the message panel must ride on the camera"
            has_texture = page.evaluate("() => !!viewer.scene.getObjectByName('message').children[0].material.map")
            assert has_texture
            browser.close()
    assert summary.message.startswith("Bollard not found")
