"""Read a bundled scan and print what it holds:  .venv/bin/python examples/read_scan.py [scan.pcd]"""

import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # the project is not pip-installed yet
from perception.io import read_pcd  # noqa: E402

path = Path(sys.argv[1]) if len(sys.argv) > 1 else REPO / "data" / "scans" / "point_cloud_99.pcd"
scan = read_pcd(path)
print(f"{path.name}: {scan.height} rings x {scan.width} columns = {scan.points.size} points ({scan.order})")
print("fields:", " ".join(f"{name}:{scan.points.dtype[name]}" for name in scan.field_names))
print(f"valid points: {scan.valid.sum()} ({scan.valid.mean():.1%}; the rest are 0 0 0 no-returns)")
range_m = np.linalg.norm(scan.xyz, axis=-1)  # range image [m], indexed [ring, column]
print(f"range image: {range_m.shape}, {range_m[scan.valid].min():.2f} to {range_m.max():.2f} m")
