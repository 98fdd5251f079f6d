"""Time PCD reading and writing (median of N runs) against np.loadtxt on the same ASCII file.

    .venv/bin/python scripts/bench_io.py [ascii.pcd] [--runs 10]

The default file is the dataset's ASCII scan 99 beside the clone (../shared/data/scans/point_cloud_99.pcd).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from perception.io import parse_header, read_pcd, write_pcd  # noqa: E402

DEFAULT_SCAN = REPO.parent / "shared" / "data" / "scans" / "point_cloud_99.pcd"


def median_ms(runs: int, *calls: Callable[[], object]) -> list[float]:
    """Median wall time [ms] of each call over ``runs`` rounds (calls alternate, so they share the load)."""
    times: list[list[float]] = [[] for _ in calls]
    for _ in range(runs):
        for call, spent in zip(calls, times):
            start = time.perf_counter()
            call()
            spent.append(time.perf_counter() - start)
    return [1e3 * statistics.median(spent) for spent in times]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scan", type=Path, nargs="?", default=DEFAULT_SCAN)
    parser.add_argument("--runs", type=int, default=10)
    args = parser.parse_args()
    raw = args.scan.read_bytes()
    header, offset = parse_header(raw, args.scan)
    n_header_lines = raw[:offset].count(b"\n")
    print(f"{args.scan} ({header.points} points, DATA {header.data}), median of {args.runs} runs [ms]:")
    loadtxt, loadtxt_f8, ours = median_ms(
        args.runs,
        lambda: np.loadtxt(args.scan, dtype=header.dtype, skiprows=n_header_lines),
        lambda: np.loadtxt(args.scan, skiprows=n_header_lines),
        lambda: read_pcd(args.scan),
    )
    print(f"  np.loadtxt, structured dtype      {loadtxt:8.1f}")
    print(f"  np.loadtxt, float64 (N, columns)  {loadtxt_f8:8.1f}")
    print(f"  read_pcd (parse + checks)         {ours:8.1f}")
    scan = read_pcd(args.scan)
    with tempfile.TemporaryDirectory() as tmp:
        for kind in ("ascii", "binary", "binary_compressed"):
            path = Path(tmp) / f"{kind}.pcd"
            (write_ms,) = median_ms(args.runs, lambda path=path, kind=kind: write_pcd(path, scan, data=kind))
            (read_ms,) = median_ms(args.runs, lambda path=path: read_pcd(path))
            size = path.stat().st_size
            print(f"  {kind:18s} write {write_ms:7.1f}  read {read_ms:7.1f}  size {size:9d} bytes")


if __name__ == "__main__":
    main()
