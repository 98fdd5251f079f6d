"""Write data/scans/joints.csv for the bundled scans: ``python -m mooring.scan_joints`` on them.

The dataset records no joint angles; it gives each scan's pose relative to the calibration scan 99
(``data/scan_to_calibration.csv``, from registering the static room). Taking scan 99 as the ABB's
observation pose ``q_observe`` in the default cell, ``mooring.scan_joints`` solves each scan's joint angles
by IK of the lidar frame (see its docstring). For scans 0-54 the room had changed, so their registration
(and so these joints) is only good to a few centimetres (data/README.md).

    python scripts/scan_joints.py      # = python -m mooring.scan_joints data/scans data/scan_to_calibration.csv
                                       #     --robot abb_irb4600 --out data/scans/joints.csv
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mooring.scan_joints import main  # noqa: E402

if __name__ == "__main__":
    data = ROOT / "data"
    sys.exit(
        main(
            [
                str(data / "scans"),
                str(data / "scan_to_calibration.csv"),
                "--robot",
                "abb_irb4600",
                "--out",
                str(data / "scans" / "joints.csv"),
            ]
        )  # fmt: skip
    )
