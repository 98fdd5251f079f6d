"""Look-alikes are refused: a ball, a drum, a box and a post of about the bollard's size standing where it
stood, in the bundled real scans (ray-cast along each pixel's own beam with the sensor's noise, the bollard
removed) and in simulated scans; and real scans with the bollard removed are never found. Every method,
every view, seeds 0-4. A control checks the editing itself: the CAD bollard ray-cast back where 3DFM
registered it is found again, so a refusal is the object's, not the editing's.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from perception import implant
from perception.config import PerceptionConfig
from perception.io import read_pcd
from perception.pipeline import BollardPerception
from perception.scan import Scan
from perception.sim import (
    Mesh,
    SimConfig,
    SimScene,
    T_world_lidar_looking_at,
    ground_plane,
    simulate,
)

REPO = Path(__file__).resolve().parents[1]
SCANS = sorted((REPO / "data" / "scans").glob("point_cloud_*.pcd"))
CALIBRATION = REPO / "data" / "templates" / "calibration_99.npz"
SEEDS = (0, 1, 2, 3, 4)
METHODS = ("mfcm", "3dfm")
RANGE_SIGMA_M = 0.012  # the OS-1's range noise here (perception.sim's default, measured on the scans)
REMOVE_RADIUS_M = 0.35  # about the bollard's axis: its base plate's half diagonal (0.4 x 0.25 m)

Maker = Callable[[np.ndarray, np.ndarray], implant.TriMesh]
LOOKALIKES: dict[str, Maker] = {
    "ball 0.24 m": lambda b, u: implant.ball(b, u, 0.24),
    "ball 0.30 m": lambda b, u: implant.ball(b, u, 0.30),
    "drum 0.30 m": lambda b, u: implant.cylinder(b, u, 0.30, 0.25, "drum"),
    "post 0.12 m": lambda b, u: implant.cylinder(b, u, 0.12, 0.25, "post"),
    "box 0.31 x 0.24 x 0.25 m": lambda b, u: implant.cuboid(b, u, (0.31, 0.24, 0.25), 0.3),
}


@pytest.fixture(scope="module")
def detectors() -> dict[int, BollardPerception]:
    """The bundled configuration with each seed (the seed also draws the CAD template's samples)."""
    return {s: BollardPerception.from_config(PerceptionConfig().with_seed(s), calibration=CALIBRATION) for s in SEEDS}


@pytest.fixture(scope="module")
def views(detectors: dict[int, BollardPerception]) -> dict[str, tuple[Scan, np.ndarray, np.ndarray, np.ndarray]]:
    """Each bundled scan, the bollard's base point and up axis in its lidar frame (from 3DFM's registration)
    and ``T_lidar_bollard``; the registration is checked against the reference labels in test_perception."""
    out = {}
    bp = detectors[0]
    for path in SCANS:
        scan = read_pcd(path)
        det = bp.detect(scan, "3dfm")
        assert det.found, det.reason
        T = det.T_lidar_template
        out[path.stem] = (scan, T[:3, 3].copy(), T[:3, 1].copy(), T)
    return out


def _without_bollard(view: tuple[Scan, np.ndarray, np.ndarray, np.ndarray]) -> Scan:
    scan, base, up, _ = view
    cut, mask = implant.remove_cylinder(scan, base, up, REMOVE_RADIUS_M)
    assert mask.sum() > 500  # the bollard's ~1000-1700 returns are gone
    return cut


def test_beams_of_no_returns_are_where_the_sensor_points() -> None:
    """Hide a block of real returns: the beams fitted for the hidden pixels point where they were."""
    scan = read_pcd(SCANS[0])
    valid = scan.valid
    hide = np.zeros_like(valid)
    hide[10:50, 300:700:7] = True
    hide &= valid
    points = scan.points.copy()
    r, c = np.nonzero(hide)
    flat = c * scan.height + r
    for name in "xyz":
        points[name][flat] = 0.0
    hidden = Scan(points=points, width=scan.width, height=scan.height, order=scan.order, source="hidden")
    d = implant.beam_directions(hidden)[hide]
    truth = scan.xyz[hide] / np.linalg.norm(scan.xyz[hide], axis=1)[:, None]
    angle = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", d, truth), -1.0, 1.0)))
    assert hide.sum() > 1000 and np.percentile(angle, 95) < 0.2 and angle.max() < 0.5


def test_the_cad_bollard_cast_back_where_it_stood_is_found(detectors, views) -> None:
    """The control: the editing (removal, beams, ray cast, noise) leaves a real bollard findable."""
    model = detectors[0].model
    for name, view in views.items():
        T = view[3]
        mesh = implant.TriMesh(model.vertices @ T[:3, :3].T + T[:3, 3], model.faces, "bollard")
        scan = implant.implant(_without_bollard(view), [mesh], np.random.default_rng(7), RANGE_SIGMA_M)
        det = detectors[0].detect(scan, "3dfm")
        p_true = T[:3, :3] @ model.top_centroid + T[:3, 3]
        assert det.found, f"{name}: {det.reason}"
        assert np.linalg.norm(det.p_lidar - p_true) < 0.015, name


@pytest.mark.parametrize("kind", list(LOOKALIKES))
def test_lookalikes_in_real_scans_are_refused_from_every_view_with_every_seed(detectors, views, kind: str) -> None:
    found = []
    for i, (name, view) in enumerate(views.items()):
        _, base, up, _ = view
        scan = implant.implant(
            _without_bollard(view), [LOOKALIKES[kind](base, up)], np.random.default_rng(100 + i), RANGE_SIGMA_M
        )
        assert scan.valid.sum() > _without_bollard(view).valid.sum() + 100  # the object is in the scan
        for seed, bp in detectors.items():
            for method in METHODS:
                det = bp.detect(scan, method)
                if det.found:
                    found.append(f"{name} {method} seed {seed}")
                else:
                    assert det.reason, f"{name} {method} seed {seed}: refused without a reason"
    assert not found, f"{kind} accepted as the bollard in: {found}"


def test_real_scans_with_the_bollard_removed_are_never_found(detectors, views) -> None:
    found = []
    for name, view in views.items():
        scan = _without_bollard(view)
        for seed, bp in detectors.items():
            for method in METHODS:
                det = bp.detect(scan, method)
                if det.found:
                    found.append(f"{name} {method} seed {seed}")
                else:
                    assert det.reason
    assert not found, found


def _on_ground(m: implant.TriMesh) -> Mesh:
    """A look-alike built for a lidar frame whose base is the origin and up is +y, stood on the world's
    ground (world z up, as perception.sim)."""
    R = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # +y -> +z
    return Mesh(m.vertices @ R.T, m.faces, m.name)


@pytest.mark.parametrize("kind", list(LOOKALIKES))
def test_lookalikes_in_simulated_scans_are_refused(detectors, kind: str) -> None:
    """On a ground plane, seen from 1.15 m above its top at tilts 0/18/36 deg (azimuths 20/140/260 deg)."""
    obj = _on_ground(LOOKALIKES[kind](np.zeros(3), np.array([0.0, 1.0, 0.0])))
    top = np.array([0.0, 0.0, obj.vertices[:, 2].max()])
    found = []
    for k, (tilt, azimuth) in enumerate(((0.0, 20.0), (18.0, 140.0), (36.0, 260.0))):
        T_world_lidar = T_world_lidar_looking_at(top, 1.15, np.radians(tilt), np.radians(azimuth), spin_rad=0.4)
        scene = SimScene((ground_plane(0.0, 8.0), obj))
        scan = simulate(scene, T_world_lidar, SimConfig(), np.random.default_rng(k))
        for seed, bp in detectors.items():
            for method in METHODS:
                det = bp.detect(scan, method)
                if det.found:
                    found.append(f"tilt {tilt} azimuth {azimuth} {method} seed {seed}")
                else:
                    assert det.reason
    assert not found, f"{kind} accepted as the bollard in: {found}"
