"""Perception against independent truth: the CAD template's geometry, the plane and ICP steps, simulated
scans with a known bollard pose, rejections, and the bundled real scans.

Simulated cases: the world is z up (perception.sim), the bollard stands on a ground plane at z = 0, the
lidar is ``distance`` from the bollard's highest point on its axis and looks at it (tilted about it like
the dataset's viewing sphere). The truth is the CAD model's head-top centroid under the placed pose.
"""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from perception.config import PerceptionConfig
from perception.detect import Plane, support_plane
from perception.icp import TemplateMatcher
from perception.io import read_pcd
from perception.model import BollardModel
from perception.pipeline import BollardPerception
from perception.scan import Scan
from perception.sim import (
    Mesh,
    SimConfig,
    SimScene,
    T_world_bollard_upright,
    T_world_lidar_looking_at,
    bollard_mesh,
    box,
    ground_plane,
    simulate,
)
from perception.types import Detection

REPO = Path(__file__).resolve().parents[1]
SCANS = sorted((REPO / "data" / "scans").glob("point_cloud_*.pcd"))
CALIBRATION = REPO / "data" / "templates" / "calibration_99.npz"
CONFIG = PerceptionConfig()
UP_MIN_COS = 0.9  # a face is up-facing if normal . up >= this (the reference labels' definition)

# Tolerances on the reported head-top centroid in simulated scans (range noise 12 mm). Measured over
# 27 poses x 6 noise seeds (`examples/simulate_scan.py --sweep`; seed 0 is this file's): 3DFM max 12.5 mm,
# p95 9.5, median 3.3; MFCM (template from one simulated level scan) max 17.6 mm, p95 13.0, median 7.3.
# Up axis: max 4.0 deg for both. 3DFM meets the 1.5 cm goal with 1.2x margin; MFCM does not meet it, so
# its bound is 2.5 cm (1.4x its worst case).
TOL_3DFM_M = 0.015
TOL_MFCM_M = 0.025
TOL_NORMAL_DEG = 5.0
# The bundled scans against their reference labels (README: +-1 cm height, +-2 cm horizontal): measured
# max 17.5 mm (3DFM) and 20.0 mm (MFCM).
TOL_LABELS_M = 0.03

DISTANCES_M = (1.0, 1.15, 1.3)
TILTS_DEG = (0.0, 18.0, 36.0)
YAWS_DEG = (0.0, 50.0, 120.0)
SIM_CASES = [(d, t, y) for d in DISTANCES_M for t in TILTS_DEG for y in YAWS_DEG]


# ---------------------------------------------------------------- independent geometry of the CAD mesh


def obj_triangles(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and fanned triangles of an OBJ file, parsed here (not by perception.model)."""
    verts, tris = [], []
    for line in path.read_text().splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "v":
            verts.append([float(t) for t in parts[1:4]])
        elif parts[0] == "f":
            ids = [int(p.split("/")[0]) - 1 for p in parts[1:]]
            tris += [[ids[0], ids[i], ids[i + 1]] for i in range(1, len(ids) - 1)]
    return np.array(verts), np.array(tris)


class MeshGeometry:
    """The OBJ at the configured scale, +y up, y = 0 at its lowest point; the head and its top faces."""

    def __init__(self, config: PerceptionConfig) -> None:
        v, f = obj_triangles(config.mesh_path())
        v = v * config.bollard.mesh_unit_m * config.bollard.scale
        v[:, 1] -= v[:, 1].min()
        tri = v[f]
        cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        area = 0.5 * np.linalg.norm(cross, axis=1)
        ok = area > 0
        self.vertices = v
        self.normals = cross[ok] / (2 * area[ok, None])
        self.areas = area[ok]
        self.centres = tri[ok].mean(axis=1)
        self.underside = self._head_underside(v)
        self.top = (self.normals[:, 1] >= UP_MIN_COS) & (self.centres[:, 1] >= self.underside)
        self.top_area = float(self.areas[self.top].sum())
        self.top_centroid = (self.centres[self.top] * self.areas[self.top, None]).sum(0) / self.top_area
        self.head = v[v[:, 1] >= self.underside]

    @staticmethod
    def _head_underside(v: np.ndarray, slab_m: float = 0.005) -> float:
        """Going up from mid-height: the first slab whose x-extent exceeds 80 % of the widest slab there."""
        y_max = v[:, 1].max()
        levels = np.arange(0.5 * y_max, y_max, slab_m)
        slabs = [v[(v[:, 1] >= y) & (v[:, 1] < y + slab_m), 0] for y in levels]
        width = np.array([np.ptp(s) if len(s) else 0.0 for s in slabs])
        return float(levels[np.flatnonzero(width > 0.8 * width.max())[0]])


@pytest.fixture(scope="module")
def mesh() -> MeshGeometry:
    return MeshGeometry(CONFIG)


@pytest.fixture(scope="module")
def perception() -> BollardPerception:
    """The bundled configuration: 3DFM from the CAD, MFCM from the bundled real calibration template."""
    return BollardPerception.from_config(CONFIG, calibration=CALIBRATION)


@pytest.fixture(scope="module")
def model(perception: BollardPerception) -> BollardModel:
    return perception.model


# ---------------------------------------------------------------- simulated scenes


def simulated_view(
    model: BollardModel,
    distance_m: float,
    tilt_deg: float,
    yaw_deg: float,
    seed: int,
    extra: tuple[Mesh, ...] = (),
    with_bollard: bool = True,
) -> tuple[Scan, np.ndarray, np.ndarray]:
    """A scan of the bollard (yawed ``yaw_deg``) on the ground, from ``distance_m`` above its axis top,
    tilted ``tilt_deg`` towards an azimuth tied to the case; returns the scan and the true head-top
    centroid and up axis in the lidar frame."""
    T_world_bollard = T_world_bollard_upright(np.zeros(3), np.radians(yaw_deg))
    R, t = T_world_bollard[:3, :3], T_world_bollard[:3, 3]
    axis_top_world = R @ np.array([0.0, model.height_m, 0.0]) + t
    meshes = (ground_plane(0.0, 8.0),) + ((bollard_mesh(model, T_world_bollard),) if with_bollard else ()) + extra
    azimuth = np.radians((2.3 * yaw_deg + 30.0 + 7.0 * seed) % 360.0)
    T_world_lidar = T_world_lidar_looking_at(axis_top_world, distance_m, np.radians(tilt_deg), azimuth, spin_rad=0.4)
    scan = simulate(SimScene(meshes), T_world_lidar, SimConfig(), np.random.default_rng(seed))
    T_lidar_world = np.linalg.inv(T_world_lidar)
    p_lidar = T_lidar_world[:3, :3] @ (R @ model.top_centroid + t) + T_lidar_world[:3, 3]
    up_lidar = T_lidar_world[:3, :3] @ np.array([0.0, 0.0, 1.0])
    return scan, p_lidar, up_lidar


@pytest.fixture(scope="module")
def sim_perception(model: BollardModel) -> BollardPerception:
    """MFCM calibrated on a simulated level scan from 1.15 m (the dataset's calibration pose)."""
    calibration_scan, _, _ = simulated_view(model, 1.15, 0.0, 0.0, seed=999)
    return BollardPerception.from_config(CONFIG, calibration=calibration_scan)


@pytest.fixture(scope="module")
def sim_results(
    perception: BollardPerception, sim_perception: BollardPerception, model: BollardModel
) -> dict[tuple[float, float, float], tuple[Detection, Detection, np.ndarray, np.ndarray]]:
    out = {}
    for i, (d, t, y) in enumerate(SIM_CASES):
        scan, p_true, up_true = simulated_view(model, d, t, y, seed=i)
        out[d, t, y] = (perception.detect(scan, "3dfm"), sim_perception.detect(scan, "mfcm"), p_true, up_true)
    return out


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)), -1.0, 1.0))))


# ---------------------------------------------------------------- template extraction


def test_model_frame_is_the_scaled_mesh_with_the_axis_through_the_top_centroid(
    model: BollardModel, mesh: MeshGeometry
) -> None:
    shift = np.array([mesh.top_centroid[0], 0.0, mesh.top_centroid[2]])
    np.testing.assert_allclose(model.vertices, mesh.vertices - shift, atol=1e-12)
    np.testing.assert_allclose(model.height_m, mesh.vertices[:, 1].max(), atol=1e-12)


def test_cad_template_top_area_centroid_and_normal(perception: BollardPerception, mesh: MeshGeometry) -> None:
    tpl = perception.cad.template
    assert tpl.kind == "cad"
    np.testing.assert_allclose(tpl.meta["top_area_m2"], mesh.top_area, rtol=1e-9)
    expect = mesh.top_centroid - np.array([mesh.top_centroid[0], 0.0, mesh.top_centroid[2]])
    np.testing.assert_allclose(tpl.centroid, expect, atol=1e-9)
    np.testing.assert_allclose(tpl.normal, [0.0, 1.0, 0.0])
    # The sampled top points: all on up-facing surface of the head, as many as the area needs, centred.
    top, top_n = tpl.points[tpl.top_mask], tpl.normals[tpl.top_mask]
    assert (top_n[:, 1] >= UP_MIN_COS).all() and (top[:, 1] >= mesh.underside).all()
    spacing = float(tpl.meta["spacing_m"])
    np.testing.assert_allclose(len(top) * spacing**2, mesh.top_area, rtol=0.1)
    sem = top.std(axis=0) / np.sqrt(len(top))
    assert (np.abs(top.mean(axis=0) - expect) < 4.0 * sem + 1e-9).all()


def test_model_height_and_head_size_match_the_meshs_head(
    model: BollardModel, mesh: MeshGeometry, perception: BollardPerception
) -> None:
    head = mesh.head - np.array([mesh.top_centroid[0], 0.0, mesh.top_centroid[2]])
    np.testing.assert_allclose(model.head_underside_m, mesh.underside, atol=0.012)  # both are slab searches
    # "The horizontal radius enclosing the head, about the axis": on the mesh's vertices 0.158 m. The model
    # measures it the same way but on its own underside, so the two agree to the slab search's step.
    radius = np.linalg.norm(head[:, [0, 2]], axis=1).max()
    assert radius - 0.002 <= model.head_radius_m <= radius + 0.002
    # The cell's nominal head footprint (robots/cells/default.toml) is this head's bounding box.
    from robots.cell import load_cell

    extent = np.ptp(head[:, [0, 2]], axis=0)
    np.testing.assert_allclose(extent, load_cell().bollard.head_size_m, atol=0.01)
    # The template's top: its long extent against the mesh's top faces.
    top_faces = mesh.centres[mesh.top]
    assert perception.cad.top_extent_m <= np.ptp(top_faces[:, [0, 2]], axis=0).max() + 0.01
    assert perception.cad.top_extent_m >= 0.8 * np.ptp(top_faces[:, [0, 2]], axis=0).max()


# ---------------------------------------------------------------- plane and ICP steps


def test_support_plane_recovers_a_noisy_plane_among_outliers() -> None:
    rng = np.random.default_rng(5)
    tilt = np.radians(20.0)
    normal = np.array([np.sin(tilt) * np.cos(0.7), np.cos(tilt), np.sin(tilt) * np.sin(0.7)])
    offset = -1.4  # normal . p = offset [m]
    e1 = np.cross(normal, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    n_in, n_out = 3000, 1300
    uv = rng.uniform(-1.0, 1.0, (n_in, 2))
    inliers = offset * normal + uv[:, :1] * e1 + uv[:, 1:] * e2 + rng.normal(0.0, 0.005, (n_in, 1)) * normal
    outliers = rng.uniform([-1.0, -1.2, -1.0], [1.0, -0.6, 1.0], (n_out, 3))  # above the plane
    pts = rng.permutation(np.vstack([inliers, outliers]))
    plane = support_plane(pts, CONFIG, rng)
    assert isinstance(plane, Plane)
    assert angle_deg(plane.normal, normal) < 1.0
    assert abs(plane.offset - offset) < 0.005
    assert plane.normal[1] > 0  # oriented towards the lidar
    np.testing.assert_allclose(plane.inlier_fraction, n_in / (n_in + n_out), atol=0.05)
    np.testing.assert_allclose(plane.height(offset * normal + 0.3 * normal), 0.3, atol=0.005)


def test_support_plane_refuses_a_wall() -> None:
    """A plane 70 deg from the lidar's +y is beyond max_tilt_deg (50): nothing to stand on."""
    rng = np.random.default_rng(6)
    tilt = np.radians(70.0)
    normal = np.array([np.sin(tilt), np.cos(tilt), 0.0])
    e1 = np.array([0.0, 0.0, 1.0])
    e2 = np.cross(normal, e1)
    uv = rng.uniform(-1.0, 1.0, (2000, 2))
    pts = -1.2 * normal + uv[:, :1] * e1 + uv[:, 1:] * e2
    assert support_plane(pts, CONFIG, rng) is None


def _rigid(rx: float, ry: float, rz: float, t: np.ndarray) -> np.ndarray:
    w = np.array([rx, ry, rz])
    th = np.linalg.norm(w)
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]]) / th
    T = np.eye(4)
    T[:3, :3] = np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K
    T[:3, 3] = t
    return T


@pytest.mark.parametrize("motion", [
    (0.02, -0.03, 0.04, [0.01, -0.015, 0.02]),   # about 3 deg and 2.7 cm
    (0.0, 0.05, 0.0, [0.0, 0.0, 0.0]),          # a pure yaw about the axis of 2.9 deg
])  # fmt: skip
def test_icp_recovers_a_small_rigid_motion_of_the_templates_own_points(
    perception: BollardPerception, motion: tuple
) -> None:
    tpl = perception.cad.template
    matcher = TemplateMatcher(tpl.points, tpl.normals)
    rng = np.random.default_rng(2)
    src_b = tpl.points[rng.choice(len(tpl.points), 600, replace=False)]
    T_bollard_src = _rigid(*motion[:3], np.array(motion[3]))
    T_src_bollard = np.linalg.inv(T_bollard_src)
    src = src_b @ T_src_bollard[:3, :3].T + T_src_bollard[:3, 3]
    res = matcher.align(src, np.eye(4), max_dist=0.05, iterations=60, convergence_m=1e-7)
    moved = src @ res.T[:3, :3].T + res.T[:3, 3]
    assert np.linalg.norm(moved - src_b, axis=1).max() < 0.001
    assert res.fitness == 1.0 and res.rmse_m < 0.001


# ---------------------------------------------------------------- simulated known truth


@pytest.mark.parametrize("case", SIM_CASES, ids=[f"{d}m-tilt{t:.0f}-yaw{y:.0f}" for d, t, y in SIM_CASES])
def test_3dfm_finds_the_head_top_centroid_in_simulated_scans(sim_results, case) -> None:
    det, _, p_true, up_true = sim_results[case]
    assert det.found, det.reason
    assert np.linalg.norm(det.p_lidar - p_true) < TOL_3DFM_M
    assert angle_deg(det.normal_lidar, up_true) < TOL_NORMAL_DEG


@pytest.mark.parametrize("case", SIM_CASES, ids=[f"{d}m-tilt{t:.0f}-yaw{y:.0f}" for d, t, y in SIM_CASES])
def test_mfcm_from_a_simulated_calibration_finds_the_head_top_centroid(sim_results, case) -> None:
    _, det, p_true, up_true = sim_results[case]
    assert det.found, det.reason
    assert det.method == "mfcm"
    assert np.linalg.norm(det.p_lidar - p_true) < TOL_MFCM_M
    assert angle_deg(det.normal_lidar, up_true) < TOL_NORMAL_DEG


def test_simulated_calibration_template_is_the_heads_top(
    sim_perception: BollardPerception, model: BollardModel
) -> None:
    tpl = sim_perception.calibration.template
    assert tpl.kind == "calibration" and tpl.top_mask.sum() >= CONFIG.accept.min_top_points
    # MFCM reports the CAD's head-top centroid, carried over by the calibration's 3DFM alignment.
    np.testing.assert_allclose(tpl.centroid, model.top_centroid, atol=1e-12)
    # The template's own top points (the paper's centroid) lie on the CAD's top: off by no more than the
    # 3DFM registration that placed the calibration scan in the bollard frame (known here: the scan is
    # simulated), plus 5 mm for the visible points' centroid against the area-weighted one.
    scan, p_true, _ = simulated_view(model, 1.15, 0.0, 0.0, seed=999)
    registration_error = np.linalg.norm(sim_perception.detect(scan, "3dfm").p_lidar - p_true)
    visible = np.array(tpl.meta["visible_top_centroid_m"])
    np.testing.assert_allclose(visible, tpl.points[tpl.top_mask].mean(axis=0), atol=1e-12)
    assert np.linalg.norm(visible - model.top_centroid) < registration_error + 0.005
    np.testing.assert_allclose(tpl.points[:, 1].max(), model.height_m, atol=0.01)


# ---------------------------------------------------------------- rejections


@pytest.mark.parametrize("tilt_deg", [0.0, 36.0])
def test_ground_without_bollard_is_not_found(
    perception: BollardPerception, model: BollardModel, tilt_deg: float
) -> None:
    scan, _, _ = simulated_view(model, 1.15, tilt_deg, 30.0, seed=3, with_bollard=False)
    for method in ("3dfm", "mfcm"):
        det = perception.detect(scan, method)
        assert not det.found and det.reason


def _box_on_ground(size: tuple[float, float, float], yaw: float = 0.3) -> Mesh:
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return box(np.array([0.0, 0.0, 0.5 * size[2]]), np.array(size), R, name="box")


@pytest.mark.parametrize("tilt_deg", [0.0, 18.0, 36.0])
def test_flat_box_of_the_bollards_footprint_is_not_found(
    perception: BollardPerception, model: BollardModel, tilt_deg: float
) -> None:
    scan, _, _ = simulated_view(
        model, 1.15, tilt_deg, 0.0, seed=4, extra=(_box_on_ground((0.35, 0.3, 0.08)),), with_bollard=False
    )
    for method in ("3dfm", "mfcm"):
        det = perception.detect(scan, method)
        assert not det.found and det.reason


HEAD_BOX_M = (0.31, 0.24, 0.25)  # the head's footprint (robots/cells/default.toml) and the bollard's height


@pytest.fixture(scope="module")
def head_box(perception: BollardPerception, model: BollardModel) -> dict[str, list[Detection]]:
    """Detections of the box alone on the ground, seen from 1.15 m at tilts 0/18/36 deg, turned 0/0.3/0.9 rad."""
    scans = [
        simulated_view(model, 1.15, tilt, 0.0, seed=5, with_bollard=False, extra=(_box_on_ground(HEAD_BOX_M, yaw),))[0]
        for tilt in (0.0, 18.0, 36.0)
        for yaw in (0.0, 0.3, 0.9)
    ]
    return {m: [perception.detect(scan, m) for scan in scans] for m in ("3dfm", "mfcm")}


def test_head_sized_box_is_rejected_by_3dfm(head_box: dict[str, list[Detection]]) -> None:
    dets = head_box["3dfm"]
    assert not any(d.found for d in dets), [f"{d.fitness:.2f}/{1e3 * d.rmse_m:.1f}mm" for d in dets if d.found]


def test_head_sized_box_is_rejected_by_mfcm(head_box: dict[str, list[Detection]]) -> None:
    dets = head_box["mfcm"]
    assert not any(d.found for d in dets), [f"{d.fitness:.2f}/{1e3 * d.rmse_m:.1f}mm" for d in dets if d.found]


def test_head_sized_box_rejections_say_why(head_box: dict[str, list[Detection]]) -> None:
    """Where the box is rejected, the reason is the fit (not a missing support or an empty ROI)."""
    dets = head_box["3dfm"] + head_box["mfcm"]
    rejected = [d for d in dets if not d.found]
    assert rejected
    assert all("fit" in d.reason or "cover" in d.reason for d in rejected), [d.reason for d in rejected]


# ---------------------------------------------------------------- real data


def reference_labels() -> dict[str, np.ndarray]:
    with open(REPO / "data" / "reference.csv", newline="") as fh:
        return {row["scene"]: np.array([float(row[k]) for k in "xyz"]) for row in csv.DictReader(fh)}


def without_bollard(
    scan: Scan, det: Detection, model: BollardModel, radius_m: float = 0.35, above_m: float = 0.02
) -> Scan:
    """``scan`` with every return within ``radius_m`` of the detected head axis and more than ``above_m``
    above the bollard's base set to the no-return ``0 0 0``."""
    xyz = scan.xyz
    rel = xyz - det.p_lidar
    along = rel @ det.normal_lidar
    radial = np.linalg.norm(rel - along[..., None] * det.normal_lidar, axis=-1)
    cut = scan.valid & (radial < radius_m) & (along + model.top_centroid[1] > above_m)
    points = scan.points.copy()
    rings, cols = np.nonzero(cut)
    flat = cols * scan.height + rings if scan.order == "column-major" else rings * scan.width + cols
    for name in "xyz":
        points[name][flat] = 0.0
    cut_scan = Scan(points=points, width=scan.width, height=scan.height, order=scan.order, source=scan.source + "#cut")
    assert cut_scan.valid.sum() == scan.valid.sum() - cut.sum()
    return cut_scan


@pytest.fixture(scope="module")
def real_scans() -> dict[str, Scan]:
    return {p.stem: read_pcd(p) for p in SCANS}


@pytest.mark.parametrize("name", [p.stem for p in SCANS])
def test_every_bundled_scan_is_found_by_both_methods(perception: BollardPerception, real_scans, name: str) -> None:
    labels = reference_labels()
    scan = real_scans[name]
    for method in ("3dfm", "mfcm"):
        det = perception.detect(scan, method)
        assert det.found, f"{method}: {det.reason}"
        assert np.linalg.norm(det.p_lidar - labels[name.split("_")[-1]]) < TOL_LABELS_M


def test_mfcm_refines_on_the_calibration_surface_for_its_own_iteration_count(real_scans) -> None:
    """``icp.calibration_iterations`` bounds MFCM's last step (the calibration surface's ICP), not the CAD's
    re-cut registrations (``fine_iterations``); 3DFM never aligns on the calibration surface."""
    from configkit import ConfigError

    icp = dataclasses.replace(CONFIG.icp, calibration_iterations=3, fine_iterations=11)
    bp = BollardPerception.from_config(dataclasses.replace(CONFIG, icp=icp), calibration=CALIBRATION)
    asked: list[int] = []
    done: list[int] = []
    original = bp.calibration.matcher.align

    def spy(src, T0, max_dist, iterations, *rest):
        res = original(src, T0, max_dist, iterations, *rest)
        asked.append(iterations)
        done.append(res.iterations)
        return res

    bp.calibration.matcher.align = spy  # type: ignore[method-assign]
    scan = real_scans[SCANS[0].stem]
    assert bp.detect(scan, "mfcm").found
    assert asked and set(asked) == {3} and max(done) <= 3
    asked.clear()
    assert bp.detect(scan, "3dfm").found
    assert asked == []
    with pytest.raises(ConfigError, match="calibration_iterations = 0 is not allowed"):
        dataclasses.replace(CONFIG.icp, calibration_iterations=0)


def test_mfcms_shape_check_starts_from_the_cad_templates_registration(real_scans) -> None:
    """The shape check refines on the CAD template: MFCM's starts where the CAD's own re-cut registration
    ended, not from the calibration surface's refinement after it (``shape_iterations`` 7, told apart from
    the re-cut's ``fine_iterations``)."""
    icp = dataclasses.replace(CONFIG.icp, shape_iterations=7)
    bp = BollardPerception.from_config(dataclasses.replace(CONFIG, icp=icp), calibration=CALIBRATION)
    calls: list[tuple[int, np.ndarray, np.ndarray]] = []  # (iterations, start, result) of CAD alignments
    cad = bp.cad.matcher
    original = cad.align

    def spy(src, T0, max_dist, iterations, *rest):
        res = original(src, T0, max_dist, iterations, *rest)
        calls.append((iterations, np.array(T0), res.T.copy()))
        return res

    cad.align = spy  # type: ignore[method-assign]
    det = bp.detect(real_scans[SCANS[0].stem], "mfcm")
    assert det.found
    shape = [k for k, c in enumerate(calls) if c[0] == 7]
    assert shape and shape[0] > 0
    k = shape[0]
    assert calls[k - 1][0] == CONFIG.icp.fine_iterations  # the re-cut registration just before it
    np.testing.assert_array_equal(calls[k][1], calls[k - 1][2])
    assert det.T_lidar_template is not None
    assert not np.allclose(np.linalg.inv(det.T_lidar_template), calls[k][1])  # the refinement moved it


@pytest.mark.parametrize("method", ["mfcm", "3dfm"])
def test_returns_left_out_across_the_head_do_not_split_it_into_a_candidate_found_off(
    perception: BollardPerception, real_scans, method: str
) -> None:
    """What a detection again after rope was found leaves out (``exclude``: the eye's space, a ring about
    its loop) can cross the head. Left out before the candidates were cut, a 4 cm band through the axis of
    the calibration view split the head in two and one half was accepted 3.7-4.0 cm off; the candidates
    are cut with those returns in and leave them out afterwards."""
    from perception.detect import detect

    scan = real_scans["point_cloud_99"]
    prepared = perception.calibration if method == "mfcm" else perception.cad
    free = detect(scan, prepared, perception.config, method)
    assert free.found and free.T_lidar_template is not None
    T_bollard_lidar = np.linalg.inv(free.T_lidar_template)

    def band(points: np.ndarray) -> np.ndarray:  # |z| < 2 cm in the bollard's frame: across the head
        return np.abs(points @ T_bollard_lidar[2, :3] + T_bollard_lidar[2, 3]) < 0.02

    det = detect(scan, prepared, perception.config, method, exclude=band)
    assert det.found, det.reason
    assert np.linalg.norm(det.p_lidar - free.p_lidar) < 0.01
    assert not band(det.points_lidar).any()  # and none of the left-out returns is in its top


@pytest.mark.parametrize("name", [p.stem for p in SCANS])
def test_bundled_scans_with_the_bollard_cut_out_are_not_found(
    perception: BollardPerception, model: BollardModel, real_scans, name: str
) -> None:
    scan = real_scans[name]
    det = perception.detect(scan, "3dfm")
    assert det.found
    cut = without_bollard(scan, det, model)
    assert scan.valid.sum() - cut.valid.sum() > 500  # the bollard's ~1000 returns are gone
    for method in ("3dfm", "mfcm"):
        gone = perception.detect(cut, method)
        assert not gone.found and gone.reason


# ---------------------------------------------------------------- layered support


@pytest.mark.parametrize("block_m", [0.08, 0.15, 0.25])
@pytest.mark.parametrize("tilt_deg", [0.0, 36.0])
def test_bollard_on_a_block_above_a_larger_surface_is_found(
    perception: BollardPerception, model: BollardModel, block_m: float, tilt_deg: float
) -> None:
    """The bollard stands on a 0.6 m block ``block_m`` high on a wide floor: the floor is the largest plane
    in the search ball, the block's top the support (the lab's foam block on its table, a raised kerb)."""
    T_world_bollard = T_world_bollard_upright(np.array([0.0, 0.0, block_m]), 0.4)
    R, t = T_world_bollard[:3, :3], T_world_bollard[:3, 3]
    block = box(np.array([0.0, 0.0, 0.5 * block_m]), np.array([0.6, 0.6, block_m]), name="block")
    scene = SimScene((ground_plane(0.0, 8.0), bollard_mesh(model, T_world_bollard), block))
    top = R @ np.array([0.0, model.height_m, 0.0]) + t
    T_world_lidar = T_world_lidar_looking_at(top, 1.15, np.radians(tilt_deg), np.radians(30.0), spin_rad=0.4)
    scan = simulate(scene, T_world_lidar, SimConfig(), np.random.default_rng(3))
    T_lidar_world = np.linalg.inv(T_world_lidar)
    p_true = T_lidar_world[:3, :3] @ (R @ model.top_centroid + t) + T_lidar_world[:3, 3]
    for method, tol in (("3dfm", TOL_3DFM_M), ("mfcm", TOL_MFCM_M)):
        det = perception.detect(scan, method)
        assert det.found, f"{method}: {det.reason}"
        assert np.linalg.norm(det.p_lidar - p_true) < tol, method


@pytest.mark.parametrize("tilt_deg", [0.0, 36.0])
def test_bollard_on_a_block_on_sloping_cluttered_ground_is_found(
    perception: BollardPerception, model: BollardModel, tilt_deg: float
) -> None:
    """Ground sloping 15 deg (the largest plane, tilted from the bollard's axis), boxes beside the block."""
    a = np.radians(15.0)
    R_slope = np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])
    ground = ground_plane(0.0, 8.0)
    T_world_bollard = T_world_bollard_upright(np.array([0.0, 0.0, 0.06]), 0.4)
    R, t = T_world_bollard[:3, :3], T_world_bollard[:3, 3]
    scene = SimScene((
        Mesh(ground.vertices @ R_slope.T, ground.faces, "ground"),
        bollard_mesh(model, T_world_bollard),
        box(np.array([0.0, 0.0, 0.0]), np.array([0.6, 0.6, 0.12]), name="block"),
        box(np.array([0.55, 0.3, 0.1]), np.array([0.3, 0.2, 0.2]), name="clutter"),
        box(np.array([-0.5, -0.45, 0.05]), np.array([0.25, 0.4, 0.3]), name="clutter2"),
    ))  # fmt: skip
    top = R @ np.array([0.0, model.height_m, 0.0]) + t
    T_world_lidar = T_world_lidar_looking_at(top, 1.15, np.radians(tilt_deg), np.radians(130.0), spin_rad=0.4)
    scan = simulate(scene, T_world_lidar, SimConfig(), np.random.default_rng(1))
    T_lidar_world = np.linalg.inv(T_world_lidar)
    p_true = T_lidar_world[:3, :3] @ (R @ model.top_centroid + t) + T_lidar_world[:3, 3]
    for method, tol in (("3dfm", TOL_3DFM_M), ("mfcm", TOL_MFCM_M)):
        det = perception.detect(scan, method)
        assert det.found, f"{method}: {det.reason}"
        assert np.linalg.norm(det.p_lidar - p_true) < tol, method


# ---------------------------------------------------------------- seeds


@pytest.fixture(scope="module")
def seeded() -> dict[int, BollardPerception]:
    return {s: BollardPerception.from_config(CONFIG.with_seed(s), calibration=CALIBRATION) for s in range(5)}


def test_a_seed_is_deterministic_and_the_answer_does_not_depend_on_it(
    seeded: dict[int, BollardPerception], real_scans
) -> None:
    """The same seed twice gives the same pose to the bit; seeds 0-4 agree within 1 cm on every bundled
    scan (measured worst 6 mm with the bundled template; the previous detector: up to 26 mm) and all find
    the bollard within the labels' tolerance."""
    labels = reference_labels()
    again = BollardPerception.from_config(CONFIG.with_seed(3), calibration=CALIBRATION)
    for name, scan in real_scans.items():
        for method in ("mfcm", "3dfm"):
            dets = {s: bp.detect(scan, method) for s, bp in seeded.items()}
            assert all(d.found for d in dets.values()), [d.reason for d in dets.values()]
            np.testing.assert_array_equal(again.detect(scan, method).T_lidar_template, dets[3].T_lidar_template)
            P = np.array([d.p_lidar for d in dets.values()])
            assert np.linalg.norm(P - P.mean(axis=0), axis=1).max() < 0.01, (name, method)
            assert np.linalg.norm(P - labels[name.split("_")[-1]], axis=1).max() < TOL_LABELS_M, (name, method)


def test_a_bad_seed_is_refused() -> None:
    for bad in (-1, 2**32, 1.5, True):
        with pytest.raises(ValueError, match="seed"):
            CONFIG.with_seed(bad)  # type: ignore[arg-type]
