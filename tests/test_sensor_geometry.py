"""The simulator and ``perception.implant`` with a real sensor's metadata: its own beams (the SDK's lookup
table), its size and stagger; a bollard simulated with them is found, one implanted into a real Ouster
frame along its own beams lies on those beams."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from perception.config import PerceptionConfig
from perception.implant import ball, implant, sensor_beam_directions
from perception.ouster.meta import load_meta
from perception.ouster.sources import capture_scans
from perception.pipeline import BollardPerception
from perception.sim import (
    SimConfig,
    SimError,
    SimScene,
    T_world_bollard_upright,
    T_world_lidar_looking_at,
    beam_directions,
    bollard_mesh,
    ground_plane,
    simulate,
)

DATA = Path(__file__).resolve().parents[1] / "data" / "ouster"
META64, META128 = DATA / "OS-1-64_sensor_config_reduced.json", DATA / "OS-1-128_v2.3.0_1024x10.json"
CAP128 = DATA / "OS-1-128_v2.3.0_1024x10_lb_n3.pcap"


@pytest.mark.parametrize("meta_path", [META64, META128])
def test_the_simulator_takes_the_metadatas_beams(meta_path: Path) -> None:
    meta = load_meta(meta_path)
    cfg = SimConfig.from_metadata(meta_path)
    assert (cfg.height, cfg.width, cfg.pixel_shift) == (meta.beams, meta.columns, meta.pixel_shift)
    d = beam_directions(cfg)
    np.testing.assert_allclose(d, meta.beam_directions_lidar(), atol=1e-12)
    # each beam's elevation is the metadata's altitude angle (to the beam origin's offset: < 0.01 deg at 1 km)
    el = np.degrees(np.arcsin(d[..., 2]))
    np.testing.assert_allclose(np.median(el, axis=1), meta.beam_altitude_deg, atol=0.01)
    with pytest.raises(SimError, match="of a"):
        beam_directions(SimConfig(metadata=str(meta_path), height=16))


@pytest.mark.parametrize("meta_path", [META64, META128])
def test_a_bollard_simulated_with_a_real_sensors_beams_is_found(meta_path: Path) -> None:
    cfg = SimConfig.from_metadata(meta_path)
    bp = BollardPerception.from_config(PerceptionConfig()).with_pixel_shift(cfg.pixel_shift)
    model = bp.model
    T_world_bollard = T_world_bollard_upright(np.zeros(3), 0.4)
    top = T_world_bollard[:3, :3] @ np.array([0.0, model.height_m, 0.0])
    scene = SimScene((ground_plane(0.0, 8.0), bollard_mesh(model, T_world_bollard)))
    T_world_lidar = T_world_lidar_looking_at(top, 1.15, np.radians(18.0), 0.7, spin_rad=0.4)
    scan = simulate(scene, T_world_lidar, cfg, np.random.default_rng(3))
    det = bp.detect(scan, "3dfm")
    assert det.found, det.reason
    T = np.linalg.inv(T_world_lidar)
    p_true = T[:3, :3] @ (T_world_bollard[:3, :3] @ model.top_centroid) + T[:3, 3]
    assert np.linalg.norm(det.p_lidar - p_true) < 0.02


def test_implant_along_a_real_frames_own_beams() -> None:
    meta = load_meta(META128)
    _, scan = capture_scans(CAP128, meta)[0]
    d = sensor_beam_directions(META128, staggered=False)
    # a real return's direction is its beam (the beam origin sits 16 mm off the axis: within 0.5 deg at > 2 m)
    v = scan.valid & (np.linalg.norm(scan.xyz, axis=-1) > 2.0)
    u = scan.xyz[v] / np.linalg.norm(scan.xyz[v], axis=-1, keepdims=True)
    assert np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", u, d[v]), -1, 1))).max() < 0.5
    p_base = np.array([0.0, -1.0, 0.0]) * 1.5  # a ball 1.5 m out along the lidar's -y, resting "on" z
    out = implant(scan, [ball(p_base, np.array([0.0, 0.0, 1.0]), 0.3)], np.random.default_rng(0), 0.0, d)
    hit = np.linalg.norm(out.xyz - scan.xyz, axis=-1) > 1e-6
    assert hit.sum() > 50
    u = out.xyz[hit] / np.linalg.norm(out.xyz[hit], axis=-1, keepdims=True)
    np.testing.assert_allclose(u, d[hit], atol=1e-6)  # the new returns lie exactly on the sensor's beams
    assert (np.abs(np.linalg.norm(out.xyz[hit] - p_base - [0, 0, 0.15], axis=-1) - 0.15) < 0.005).all()


def test_the_cell_simulates_a_real_sensors_beams_and_places(tmp_path: Path) -> None:
    """``mooring.cell --source sim --meta META.json``: the closed loop with the OS-1-128's own beams (its
    128 rows, stagger 24/16/8/0 and beam angles) finds the bollard in every frame and places the eye."""
    import json

    from mooring.cell.__main__ import main

    out = tmp_path / "log.json"
    argv = ["--source", "sim", "--meta", str(META128), "--sea-state", "calm", "--seed", "0", "--method", "3dfm"]
    assert main([*argv, "--json", str(out)]) == 0
    log = json.loads(out.read_text())
    assert log["outcome"] == "placed" and all(f["found"] for f in log["frames"])
