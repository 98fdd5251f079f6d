"""Regenerate the bundled data in ``data/`` from the dataset copy beside the clone (``../shared/data``).

Each selected scan is re-encoded as a binary_compressed PCD (same points, fields and types) and read back
to check it decodes to exactly the original values; the mesh, labels and license are copied unchanged.

    .venv/bin/python scripts/bundle_data.py [--source ../shared/data] [--dest data]
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from perception.io import read_pcd, write_pcd  # noqa: E402

SCANS = (99, 54, 4, 0, 35, 65, 80)  # calibration; level poses 54, 4; tilted 36 deg at four azimuths
COPIES = {  # source path (relative to --source) -> destination (relative to --dest)
    "TMS-SGI-TB50_Bollard.obj": "bollard/TMS-SGI-TB50_Bollard.obj",
    "reference.csv": "reference.csv",
    "scan_to_calibration.csv": "scan_to_calibration.csv",
    "LICENSE-dataset.txt": "LICENSE-dataset.txt",
}
MAX_SCAN_BYTES = 1_400_000  # keep the repository small


def bundle(source: Path, dest: Path) -> None:
    """Write the bundled scans and copies from ``source`` into ``dest``, printing each file's size."""
    (dest / "scans").mkdir(parents=True, exist_ok=True)
    for i in SCANS:
        name = f"scans/point_cloud_{i}.pcd"
        original = read_pcd(source / name)
        written = write_pcd(dest / name, original, data="binary_compressed")
        again = read_pcd(written)
        if again.points.tobytes() != original.points.tobytes() or again.points.dtype != original.points.dtype:
            raise SystemExit(f"bundle: {written} does not decode to the values of {source / name}")
        size = written.stat().st_size
        if size > MAX_SCAN_BYTES:
            raise SystemExit(f"bundle: {written} is {size} bytes, over the {MAX_SCAN_BYTES}-byte budget")
        print(f"{written.relative_to(dest)}: {size} bytes ({(source / name).stat().st_size} as ASCII)")
    for src, dst in COPIES.items():
        (dest / dst).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(source / src, dest / dst)
        print(f"{dst}: {(dest / dst).stat().st_size} bytes (copied)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--source", type=Path, default=REPO.parent / "shared" / "data")
    parser.add_argument("--dest", type=Path, default=REPO / "data")
    args = parser.parse_args()
    bundle(args.source, args.dest)


if __name__ == "__main__":
    main()
