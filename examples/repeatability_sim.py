"""Repeatability under sensor noise: the same simulated pose scanned again and again.

    python examples/repeatability_sim.py [--n 10]

The dataset's repeated poses (i % 5 == 4) differ only by the sensor's noise; this sweeps that on
simulated scans (12 mm range noise) at a level and a 36 deg view, and prints the std per axis [mm] of the
detected head-top centroid for both methods (the perception issue's target: within 5 mm).
"""

import argparse
from pathlib import Path

import numpy as np

from perception.pipeline import BollardPerception
from perception.sim import (
    SimConfig,
    SimScene,
    T_world_bollard_upright,
    T_world_lidar_looking_at,
    bollard_mesh,
    ground_plane,
    simulate,
)

ROOT = Path(__file__).resolve().parents[1]

ap = argparse.ArgumentParser()
ap.add_argument("--n", type=int, default=10, help="scans per pose")
args = ap.parse_args()
bp = BollardPerception.from_config(
    ROOT / "config" / "mooring.toml", calibration=ROOT / "data" / "templates" / "calibration_99.npz"
)
T_world_bollard = T_world_bollard_upright(np.zeros(3), np.radians(20.0))
scene = SimScene((ground_plane(0.0, 8.0), bollard_mesh(bp.model, T_world_bollard)))
axis_top = T_world_bollard[:3, :3] @ np.array([0.0, bp.model.height_m, 0.0]) + T_world_bollard[:3, 3]
for tilt_deg in (0.0, 36.0):
    T_world_lidar = T_world_lidar_looking_at(axis_top, 1.15, np.radians(tilt_deg), np.radians(40.0), spin_rad=0.4)
    scans = [simulate(scene, T_world_lidar, SimConfig(), np.random.default_rng(seed)) for seed in range(args.n)]
    for method in ("mfcm", "3dfm"):
        dets = [bp.detect(s, method) for s in scans]
        p = np.array([d.p_lidar for d in dets if d.found])
        std = 1e3 * p.std(axis=0, ddof=1)
        print(
            f"tilt {tilt_deg:4.0f} deg  {method}: found {len(p)}/{len(scans)}, std x/y/z = "
            f"{std[0]:.1f} / {std[1]:.1f} / {std[2]:.1f} mm"
        )
