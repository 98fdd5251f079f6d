"""Detect the bollard in one real scan with both of the paper's methods.

python examples/detect_bollard.py [data/scans/point_cloud_35.pcd]
"""

import sys
from pathlib import Path

from perception.io import read_pcd
from perception.pipeline import BollardPerception

ROOT = Path(__file__).resolve().parents[1]

scan = read_pcd(sys.argv[1] if len(sys.argv) > 1 else ROOT / "data" / "scans" / "point_cloud_35.pcd")
perception = BollardPerception.from_config(
    ROOT / "config" / "mooring.toml", calibration=ROOT / "data" / "templates" / "calibration_99.npz"
)
for method in ("mfcm", "3dfm"):
    det = perception.detect(scan, method)
    if det.found:
        x, y, z = det.p_lidar
        print(
            f"{method}: head top centroid ({x:+.3f}, {y:+.3f}, {z:+.3f}) m in the lidar frame, "
            f"fit {det.fitness:.0%}, RMSE {1e3 * det.rmse_m:.1f} mm, sigma {1e3 * det.sigma_m:.0f} mm, "
            f"{sum(det.timing_ms.values()):.1f} ms"
        )
    else:
        print(f"{method}: not found: {det.reason}")
