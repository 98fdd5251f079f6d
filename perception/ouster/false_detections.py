"""False detections on real sensor frames without a bollard: every complete frame of the captures, both
methods, several seeds, the region of interest moved round the whole scene.

    python -m perception.ouster.false_detections [CAPTURE.pcap --meta META.json ...] [--seeds 0-4] [--turns 12]
        [--depths 1.15,2,3]

Each frame (in the lidar frame, destaggered) is detected as recorded and turned: ``--turns`` rotations
about the sensor's spin axis (so every azimuth sector in turn lies where the region of interest looks,
along the lidar's -y) in two views: *upright* (the capture's own pose: the sensors stood with their spin
axis vertical, so -y is horizontal) and *on its side* (world up made the lidar's +y, as the arm's lidar
is mounted: the ground then lies below the lidar, where the detector looks), with the region of interest
at each of ``--depths`` below the lidar [m] (the configuration's 1.15 m is the lab's; farther ones reach
more of these scenes). Prints, per capture and
method, the runs and how many reported a bollard (every one of them is a false detection: the captures
hold none) with the most common rejection reasons; exit 1 if any frame gave a detection.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections import Counter
from collections.abc import Sequence

import numpy as np

from configkit.resources import resolve
from perception.errors import PerceptionError
from perception.evaluation.seeds import parse_seeds
from perception.ouster.check import BUNDLED
from perception.ouster.meta import load_meta
from perception.ouster.sources import capture_scans
from perception.scan import Scan


def turned(scan: Scan, R: np.ndarray) -> Scan:
    """``scan`` with its points rotated by ``R`` (no-returns stay ``0 0 0``)."""
    p = np.stack([scan.points[k] for k in "xyz"], axis=1).astype(np.float64) @ R.T
    points = scan.points.copy()
    for i, k in enumerate("xyz"):
        points[k] = p[:, i]
    return Scan(points=points, width=scan.width, height=scan.height, order=scan.order, source=scan.source)


def views(turns: int) -> list[tuple[str, np.ndarray]]:
    """(name, R) of every view: upright and on its side, each turned ``turns`` times about the spin axis."""
    R_side = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # lidar z (world up) -> +y
    out = []
    for k in range(turns):
        a = 2.0 * np.pi * k / turns
        Rz = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
        out += [(f"upright {np.degrees(a):.0f} deg", Rz), (f"side {np.degrees(a):.0f} deg", R_side @ Rz)]
    return out


def main(argv: Sequence[str] | None = None) -> int:
    from perception.config import PerceptionConfig
    from perception.pipeline import BollardPerception

    ap = argparse.ArgumentParser(
        prog="python -m perception.ouster.false_detections", description=__doc__.split("\n\n")[0]
    )
    ap.add_argument("captures", nargs="*", help="captures (.pcap); default: the two bundled ones")
    ap.add_argument("--meta", action="append", default=[], help="the metadata of each capture, in order")
    ap.add_argument("--seeds", default="0-4", help="the detector's seeds (default 0-4)")
    ap.add_argument("--turns", type=int, default=12, help="rotations about the spin axis per view (default 12)")
    ap.add_argument("--depths", default="1.15,2,3", help="the region of interest's depths below the lidar [m]")
    args = ap.parse_args(argv)
    try:
        if len(args.meta) != len(args.captures):
            raise ValueError("give one --meta for every capture")
        if not 1 <= args.turns <= 360:
            raise ValueError(f"--turns {args.turns} must be within 1-360")
        seeds = parse_seeds(args.seeds)
        depths = [float(d) for d in args.depths.split(",")]
        if not all(0.3 <= d <= 50.0 for d in depths):
            raise ValueError(f"--depths {args.depths} must be depths within 0.3-50 m")
        pairs = list(zip(args.captures, args.meta)) or [(str(resolve(c)), str(resolve(m))) for c, m in BUNDLED]
        frames = {c: capture_scans(c, load_meta(m)) for c, m in pairs}
    except (PerceptionError, ValueError) as exc:
        print("error: " + " ".join(str(exc).split()), file=sys.stderr)
        return 2
    template = resolve("data/templates/calibration_99.npz")
    detectors = {}
    for s in seeds:
        base = BollardPerception.from_config(PerceptionConfig().with_seed(s), calibration=template)
        for d in depths:
            roi = dataclasses.replace(base.config.roi, expected_depth_m=d)
            detectors[s, d] = dataclasses.replace(base, config=dataclasses.replace(base.config, roi=roi))
    detectors = {key: bp.with_pixel_shift((0,)) for key, bp in detectors.items()}
    all_views = views(args.turns)
    total_found = 0
    for capture, scans in frames.items():
        for method in ("mfcm", "3dfm"):
            runs, found, reasons = 0, [], Counter[str]()
            for k, (_, scan) in enumerate(scans):
                for name, R in all_views:
                    view = turned(scan, R)
                    for (s, d), bp in detectors.items():
                        det = bp.detect(view, method)
                        runs += 1
                        if det.found:
                            found.append(f"frame {k} {name} depth {d:g} m seed {s}")
                        else:
                            reasons[(det.reason or "").split(":")[0].split(" (")[0][:60]] += 1
            total_found += len(found)
            common = "; ".join(f"{n}x {r}" for r, n in reasons.most_common(3))
            print(
                f"{capture.split('/')[-1]} {method}: {len(scans)} frame(s) x {len(all_views)} views x {len(depths)} depths x "
                f"{len(seeds)} seeds = {runs} runs, bollard reported in {len(found)}{' (' + ', '.join(found[:5]) + ')' if found else ''}"
                f"; most common refusals: {common}"
            )
    return 1 if total_found else 0


if __name__ == "__main__":
    sys.exit(main())
