"""Per-stage timing of the per-frame path on a real scan.

    python -m perception.bench data/scans/point_cloud_54.pcd [--repeat 50] [--seed 0]
    python -m perception.bench --against [efa49ea] [SCAN ...] [--rounds 5] [--block 20] [--plan-runs 5]
    python -m perception.bench --against cffe1cd --answers [--seeds 0-4] [SCAN ...]

Stages: ``read`` (PCD file to Scan), ``preprocess`` (coordinates image, ROI, denoise), ``detect``
(support plane, candidates, ICP, acceptance; the thin-return test of perception.thin included), ``occupants``
(rope on the found bollard, perception.occupants), for MFCM and 3DFM. Each repetition works on a fresh Scan
(so the coordinate image is rebuilt: the scan is "in memory" as the reader returns it). Prints the
median and the 10th-90th percentile spread [ms]; wall-clock time on one thread, and the process's CPU time
per frame (``cpu``: what the frame cost this process, less inflated than wall time when other jobs share
the machine).

``--stages``: the CPU time per stage and per kind of ICP call (:mod:`perception.stages`).

``--against REF``: this tree against commit ``REF`` side by side in one run (:mod:`perception.abbench`):
per-frame wall and CPU time of both methods on the given scans (default: the bundled ``data/scans``) in
alternating blocks, medians and ratios, the one-shot ``mooring.plan`` of both (its set-up, everything
but the work, the whole command's wall and CPU time), the machine's load;
with ``--answers``, the two trees' answers over ``--seeds`` and on look-alike scenes instead.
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
FIRST_RELEASE = "efa49ea"  # --against without a commit


def _fresh(scan: Scan) -> Scan:
    return Scan(points=scan.points, width=scan.width, height=scan.height, order=scan.order, source=scan.source)


def _row(name: str, values_ms: list[float]) -> str:
    v = np.asarray(values_ms)
    p10, p50, p90 = np.percentile(v, [10, 50, 90])
    return f"{name:<22s} {p50:8.2f} {p10:8.2f} {p90:8.2f}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m perception.bench", description=__doc__.splitlines()[0])
    ap.add_argument("scan", type=Path, nargs="*", help="the scan (several with --against)")
    ap.add_argument("--repeat", type=int, default=50)
    ap.add_argument("--calibration", type=Path, default=DEFAULT_TEMPLATE, help="MFCM template (.npz) or scan")
    ap.add_argument("--config", type=Path, help="perception TOML")
    ap.add_argument("--seed", type=int, default=None, help="the detector's random seed (default from the config)")
    ap.add_argument(
        "--stages", action="store_true", help="also the CPU time per stage and ICP call (perception.stages)"
    )
    ap.add_argument(
        "--against",
        metavar="REF",
        nargs="?",
        const=FIRST_RELEASE,
        help=f"compare with this commit (without a value: {FIRST_RELEASE}, the first release)",
    )
    ap.add_argument("--rounds", type=int, default=5, help="--against: alternating rounds")
    ap.add_argument(
        "--block",
        type=int,
        default=20,
        help="--against: frames per scan, method and tree in a round (20, as the issue measured: a tree's first "
        "frame after the other's block finds the caches cold, and short blocks measure mostly that)",
    )
    ap.add_argument("--plan-runs", type=int, default=5, help="--against: mooring.plan runs of each tree (0: none)")
    ap.add_argument("--answers", action="store_true", help="--against: compare the answers, not the times")
    ap.add_argument("--seeds", default="0-4", help="--answers: seeds, e.g. 0-4 or 0,2")
    args = ap.parse_args(argv)
    if args.against is not None:
        return _against(args)
    if len(args.scan) != 1:
        print("error: give exactly one scan (several only with --against)", file=sys.stderr)
        return 2
    args.scan = args.scan[0]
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
        pre, det, occ, total, cpu = [], [], [], [], []
        found = True
        for _ in range(args.repeat):
            s = _fresh(scan)
            t, c = time.perf_counter(), time.process_time()
            d = bp.detect(s, method)
            total.append(1e3 * (time.perf_counter() - t))
            cpu.append(1e3 * (time.process_time() - c))
            pre.append(d.timing_ms["preprocess"])
            det.append(d.timing_ms["detect"])
            occ.append(d.timing_ms.get("occupants", 0.0))
            found &= d.found
        print(_row(f"{method} preprocess", pre))
        print(_row(f"{method} detect", det))
        print(_row(f"{method} occupants", occ))
        print(_row(f"{method} total", total) + ("" if found else "   (bollard NOT found)"))
        print(_row(f"{method} total cpu", cpu))
    if args.stages:
        from perception.stages import stage_table, stage_timers

        for method in ("mfcm", "3dfm"):
            with stage_timers() as stats:
                c = time.process_time()
                for _ in range(args.repeat):
                    bp.detect(_fresh(scan), method)
                per_frame = 1e3 * (time.process_time() - c) / args.repeat
            print(f"\n{method}: {per_frame:.2f} ms CPU per frame with the timers")
            print("\n".join(stage_table(stats, args.repeat)))
    return 0


def _seeds(text: str) -> list[int]:
    """``"0-4"`` or ``"0,2,5"`` as a list of seeds; ``ValueError`` otherwise."""
    out: list[int] = []
    try:
        for part in text.split(","):
            lo, sep, hi = part.partition("-")
            out += list(range(int(lo), int(hi) + 1)) if sep else [int(lo)]
    except ValueError:
        raise ValueError(f"--seeds {text!r} is not a list of seeds like 0-4 or 0,2") from None
    if not out or min(out) < 0:
        raise ValueError(f"--seeds {text!r} names no seeds")
    return out


def _against(args: argparse.Namespace) -> int:
    from perception.abbench import ROOT, BenchError, run

    scans = [p.resolve() for p in args.scan] or sorted((ROOT / "data" / "scans").glob("point_cloud_*.pcd"))
    try:
        seeds = _seeds(args.seeds) if args.answers else None
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if min(args.rounds, args.block) < 1 or args.plan_runs < 0:
        print("error: --rounds and --block must be at least 1, --plan-runs at least 0", file=sys.stderr)
        return 2
    missing = [p for p in scans if not p.is_file()]
    if missing or not scans:
        print(f"error: no such scan {missing[0] if missing else 'data/scans/*.pcd'}", file=sys.stderr)
        return 2
    seed = 0 if args.seed is None else args.seed
    try:
        return run(args.against, scans, args.rounds, args.block, args.plan_runs, seed, seeds)
    except BenchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
