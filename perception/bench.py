"""Per-stage timing of the per-frame path on a real scan.

    python -m perception.bench data/scans/point_cloud_54.pcd [--repeat 50] [--seed 0]

Stages: ``read`` (PCD file to Scan), ``preprocess`` (coordinates image, ROI, denoise), ``detect``
(support plane, candidates, ICP, acceptance), for MFCM and 3DFM. Each repetition works on a fresh Scan
(so the coordinate image is rebuilt: the scan is "in memory" as the reader returns it). Prints the
median and the 10th-90th percentile spread [ms]; wall-clock time on one thread, and the process's CPU time
per frame (``cpu``: what the frame cost this process, less inflated than wall time when other jobs share
the machine).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from configkit.resources import resolve
from perception.config import PerceptionConfig
from perception.errors import PerceptionError
from perception.io import read_pcd
from perception.pipeline import BollardPerception
from perception.scan import Scan

DEFAULT_TEMPLATE = resolve("data/templates/calibration_99.npz")


def _fresh(scan: Scan) -> Scan:
    return Scan(points=scan.points, width=scan.width, height=scan.height, order=scan.order, source=scan.source)


def _row(name: str, values_ms: list[float]) -> str:
    v = np.asarray(values_ms)
    p10, p50, p90 = np.percentile(v, [10, 50, 90])
    return f"{name:<22s} {p50:8.2f} {p10:8.2f} {p90:8.2f}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m perception.bench", description=__doc__.splitlines()[0])
    ap.add_argument("scan", type=Path)
    ap.add_argument("--repeat", type=int, default=50)
    ap.add_argument("--calibration", type=Path, default=DEFAULT_TEMPLATE, help="MFCM template (.npz) or scan")
    ap.add_argument("--config", type=Path, help="perception TOML")
    ap.add_argument("--seed", type=int, default=None, help="the detector's random seed (default from the config)")
    args = ap.parse_args(argv)
    if args.repeat < 1:
        print(f"error: --repeat {args.repeat} must be at least 1", file=sys.stderr)
        return 2
    try:  # the site file's [perception] section through the project's one loader, checked before any work
        config = PerceptionConfig.from_toml(args.config) if args.config else PerceptionConfig()
        if args.seed is not None:
            config = config.with_seed(args.seed)
    except (OSError, ValueError) as exc:  # ConfigError is a ValueError
        print(f"error: {exc}", file=sys.stderr)
        return 2

    reads = []
    try:  # the scan and the MFCM template: a bad one is refused, exit 2, before any timing
        for _ in range(max(5, args.repeat // 5)):
            t = time.perf_counter()
            scan = read_pcd(args.scan)
            reads.append(1e3 * (time.perf_counter() - t))
        bp = BollardPerception.from_config(config, calibration=args.calibration)
    except PerceptionError as exc:  # InputFileError (the scan, the template), a bad model
        print(f"error: {str(exc).rstrip('.')}.", file=sys.stderr)
        return 2
    print(
        f"scan {args.scan} ({scan.height}x{scan.width}, {int(scan.valid.sum())} returns), "
        f"{args.repeat} repetitions, seed {config.bollard.seed}, times in ms"
    )
    print(f"{'stage':<22s} {'median':>8s} {'p10':>8s} {'p90':>8s}")
    print(_row("read", reads))
    for method in ("mfcm", "3dfm"):
        bp.detect(_fresh(scan), method)  # warm-up: numba's compiled kernels load on first use
        pre, det, total, cpu = [], [], [], []
        found = True
        for _ in range(args.repeat):
            s = _fresh(scan)
            t, c = time.perf_counter(), time.process_time()
            d = bp.detect(s, method)
            total.append(1e3 * (time.perf_counter() - t))
            cpu.append(1e3 * (time.process_time() - c))
            pre.append(d.timing_ms["preprocess"])
            det.append(d.timing_ms["detect"])
            found &= d.found
        print(_row(f"{method} preprocess", pre))
        print(_row(f"{method} detect", det))
        print(_row(f"{method} total", total) + ("" if found else "   (bollard NOT found)"))
        print(_row(f"{method} total cpu", cpu))
    return 0


if __name__ == "__main__":
    sys.exit(main())
