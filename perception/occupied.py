"""``python -m perception.occupied SCANS_DIR [SCANS_DIR ...] --seeds 0-4 --out DIR``: the detector on occupied
bollards, beside the free scans, the look-alike and the removed-bollard scenes.

Every scan is first registered by 3DFM (seed 0); about that pose the scenes are made along the scan's own
beams (:mod:`perception.implant`, :mod:`perception.rope`):

- ``free``: the scan as it is (expected: found, not occupied);
- ``neck-24``, ``neck-40``: an eye pulled against the neck just under the head (tube 24 / 40 mm, tilted
  3 / 0 deg) with a taut line rising 25 / 15 deg; ``foot-16``, ``foot-32``: an eye resting on the base
  plate (tube 16 / 32 mm, tilted 0 / 4 deg) with a slack line on it (expected: found, occupied); the eye's
  azimuth turns from scan to scan;
- ``removed``, ``ball``: the bollard removed, and a 0.24 m ball where it stood (expected: nothing found).

Every scene is detected by each method with each seed. Per run: found, the distance of the reported point
from the free scan's with the same method and seed [m] (the rope does not move the bollard), whether
``occupied`` is right, the highest eye's reported top against the truth [m], the line's rise [deg], and how
many returns the eye has in the scene (the beams that hit it first: the truth of what the sensor shows of
it). A miss is *not visible* when the eye has fewer returns than the eye test needs
(``occupants.min_eye_points``), else *visible*: the report counts the two apart.
Writes ``results.csv``, ``summary.json`` and ``report.md`` into DIR; prints one line per method.
Exit 0 when written, 2 on bad input.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shlex
import sys
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from perception import implant, rope
from perception.config import PerceptionConfig
from perception.evaluate import list_scans, parse_seeds
from perception.io import read_pcd
from perception.pipeline import METHODS, BollardPerception
from perception.scan import Scan

REMOVE_RADIUS_M = 0.35  # the bollard's cut about its axis (its base plate's half diagonal), as the look-alike tests
RANGE_SIGMA_M = 0.012  # the OS-1's range noise here
POSITION_TARGET_M = 0.02
HEIGHT_TARGET_M = 0.03


@dataclass(frozen=True)
class OccupiedScene:
    """One scene kind: its rope (eye, line) or a negative (``removed``, ``ball``)."""

    name: str
    eye: rope.RopeEye | None = None
    line: rope.RopeLine | None = None
    negative: bool = False


def scene_kinds(model: Any, azimuth_deg: float) -> list[OccupiedScene]:
    """The scenes of one scan, the eyes towards ``azimuth_deg`` (see the module)."""
    neck = model.head_underside_m - 0.01  # the tube's top just under the head
    plate = rope.plate_top_m(model)
    a = azimuth_deg

    def eye(centre_m: float, tube: float, tilt: float, turn: float) -> rope.RopeEye:
        azimuth = (a + turn + 180.0) % 360.0 - 180.0
        return rope.RopeEye(height_m=centre_m, inner_diameter_m=0.40, tube_diameter_m=tube, azimuth_deg=azimuth,
                            tilt_deg=tilt)  # fmt: skip

    def line(rise_deg: float) -> rope.RopeLine:
        return rope.RopeLine(rise_deg=rise_deg, length_m=1.2)

    return [
        OccupiedScene("free"),
        OccupiedScene("neck-24", eye(neck - 0.012, 0.024, 3.0, 0.0), line(25.0)),  # the tube's top at `neck`
        OccupiedScene("neck-40", eye(neck - 0.020, 0.040, 0.0, 90.0), line(15.0)),
        OccupiedScene("foot-16", eye(plate + 0.008, 0.016, 0.0, 180.0), line(0.0)),  # resting on the plate
        OccupiedScene("foot-32", eye(plate + 0.016, 0.032, 4.0, 270.0), line(0.0)),
        OccupiedScene("removed", negative=True),
        OccupiedScene("ball", negative=True),
    ]


def make_scene(scan: Scan, kind: OccupiedScene, model: Any, T_lidar_bollard: np.ndarray) -> Scan:
    """The scene ``kind`` made from ``scan`` whose bollard stands at ``T_lidar_bollard``."""
    # the noise drawn from the scan's file name and the scene (not its path: the same scene wherever the data is)
    rng = np.random.default_rng(zlib.crc32(f"{Path(scan.source).name}#{kind.name}".encode()))
    if kind.name == "free":
        return scan
    base, up = T_lidar_bollard[:3, 3], T_lidar_bollard[:3, 1]
    if kind.negative:
        cut, _ = implant.remove_cylinder(scan, base, up, REMOVE_RADIUS_M)
        if kind.name == "removed":
            return cut
        return implant.implant(cut, [implant.ball(base, up, 0.24)], rng, RANGE_SIGMA_M)
    assert kind.eye is not None
    return implant.implant(scan, implant.rope_meshes(kind.eye, kind.line, model, T_lidar_bollard), rng, RANGE_SIGMA_M)


FIELDS = ("scan", "scene", "method", "seed", "found", "expected_found", "position_error_m", "occupied",
          "expected_occupied", "occupied_right", "eyes", "eye_high_m", "truth_high_m", "eye_high_error_m",
          "lines", "line_rise_deg", "truth_rise_deg", "eye_returns", "reason")  # fmt: skip


def run(scan_paths: list[Path], seeds: list[int], methods: Sequence[str], config: PerceptionConfig,
        calibration: Path | None) -> list[dict[str, Any]]:  # fmt: skip
    """Every scan x scene x method x seed (see the module): one row each."""
    detectors = {s: BollardPerception.from_config(config.with_seed(s), calibration=calibration) for s in seeds}
    model = detectors[seeds[0]].model
    rows: list[dict[str, Any]] = []
    for i, path in enumerate(scan_paths):
        scan = read_pcd(path)
        ref = detectors[seeds[0]].detect(scan, "3dfm")
        if not ref.found or ref.T_lidar_template is None:
            rows.append({"scan": path.name, "scene": "free", "method": "3dfm", "seed": seeds[0], "found": False,
                         "expected_found": True, "reason": f"the free scan's bollard is not found: {ref.reason}"})  # fmt: skip
            continue
        free_points: dict[tuple[str, int], np.ndarray | None] = {}
        for kind in scene_kinds(model, azimuth_deg=37.0 * i):
            scene = make_scene(scan, kind, model, ref.T_lidar_template)
            truth = None if kind.eye is None else rope.eye_truth(kind.eye, kind.line, model)
            eye_returns = None
            if kind.eye is not None:  # the eye mesh is the first of the scene's
                meshes = implant.rope_meshes(kind.eye, kind.line, model, ref.T_lidar_template)
                eye_returns = int(implant.visible_returns(scan, meshes)[0])
            for method in methods:
                for seed in seeds:
                    det = detectors[seed].detect(scene, method)
                    if kind.name == "free":
                        free_points[(method, seed)] = det.p_lidar if det.found else None
                    row = _row(path.name, kind, method, seed, det, truth, free_points.get((method, seed)))
                    if eye_returns is not None:
                        row["eye_returns"] = eye_returns
                    rows.append(row)
    return rows


def _row(scan: str, kind: OccupiedScene, method: str, seed: int, det: Any, truth: rope.EyeTruth | None,
         p_free: np.ndarray | None) -> dict[str, Any]:  # fmt: skip
    occ = det.occupants
    expected_occupied = None if kind.negative else kind.eye is not None
    eyes = len(occ.eyes) if occ else 0
    high = occ.highest_eye_m if occ else None
    row: dict[str, Any] = {
        "scan": scan, "scene": kind.name, "method": method, "seed": seed, "found": bool(det.found),
        "expected_found": not kind.negative, "occupied": det.occupied, "expected_occupied": expected_occupied,
        "eyes": eyes, "lines": len(occ.lines) if occ else 0, "reason": det.reason or "",
    }  # fmt: skip
    row["occupied_right"] = (not det.found) if kind.negative else (det.found and det.occupied == expected_occupied)
    if det.found and p_free is not None and det.p_lidar is not None:
        row["position_error_m"] = float(np.linalg.norm(det.p_lidar - p_free))
    if truth is not None:
        row["truth_high_m"] = truth.high_m
        row["truth_rise_deg"] = truth.line_rise_deg
        if high is not None:
            row["eye_high_m"] = high
            row["eye_high_error_m"] = abs(high - truth.high_m)
        if occ and occ.lines:
            row["line_rise_deg"] = occ.lines[0].rise_deg
    return row


def summarise(rows: list[dict[str, Any]], methods: Sequence[str], min_eye_returns: int = 20) -> dict[str, Any]:
    """Per method: found / accuracy / occupied figures (see ``report.md``); a missed eye with fewer than
    ``min_eye_returns`` returns in its scene is counted *not visible*."""
    out: dict[str, Any] = {}
    for m in methods:
        rm = [r for r in rows if r["method"] == m]
        occupied = [r for r in rm if r.get("expected_occupied")]
        free = [r for r in rm if r["scene"] == "free"]
        negative = [r for r in rm if not r["expected_found"]]
        errs = [r["position_error_m"] for r in occupied if r.get("position_error_m") is not None]
        heights = [r["eye_high_error_m"] for r in occupied if r.get("eye_high_error_m") is not None]
        per_scene = {}
        for name in sorted({r["scene"] for r in occupied}):
            rs = [r for r in occupied if r["scene"] == name]
            hs = [r["eye_high_error_m"] for r in rs if r.get("eye_high_error_m") is not None]
            missed = [r for r in rs if not r["occupied_right"] and r.get("eye_returns") is not None]
            unseen = [r["eye_returns"] for r in missed if r["eye_returns"] < min_eye_returns]
            seen = [r["eye_returns"] for r in missed if r["eye_returns"] >= min_eye_returns]
            per_scene[name] = {
                "runs": len(rs),
                "found": sum(r["found"] for r in rs),
                "occupied": sum(bool(r["occupied"]) for r in rs),
                "eye_seen": sum(r["eyes"] > 0 for r in rs),
                "line_seen": sum(r["lines"] > 0 for r in rs),
                "eye_high_error_median_m": float(np.median(hs)) if hs else None,
                "eye_high_error_worst_m": float(np.max(hs)) if hs else None,
                "eye_high_within_target": sum(h <= HEIGHT_TARGET_M for h in hs),
                "missed_not_visible": len(unseen),
                "missed_not_visible_returns": sorted(set(unseen)),
                "missed_visible": len(seen),
                "missed_visible_returns": sorted(set(seen)),
            }
        out[m] = {
            "occupied_runs": len(occupied),
            "occupied_found": sum(r["found"] for r in occupied),
            "position_error_median_m": float(np.median(errs)) if errs else None,
            "position_error_worst_m": float(np.max(errs)) if errs else None,
            "position_within_target": sum(e <= POSITION_TARGET_M for e in errs),
            "occupied_right": sum(bool(r["occupied_right"]) for r in occupied),
            "missed_not_visible": sum(p["missed_not_visible"] for p in per_scene.values()),
            "missed_visible": sum(p["missed_visible"] for p in per_scene.values()),
            "free_runs": len(free),
            "free_found": sum(r["found"] for r in free),
            "free_called_occupied": sum(bool(r["occupied"]) for r in free),
            "negative_runs": len(negative),
            "negative_found": sum(r["found"] for r in negative),
            "eye_high_runs": len(heights),
            "eye_high_error_median_m": float(np.median(heights)) if heights else None,
            "eye_high_error_worst_m": float(np.max(heights)) if heights else None,
            "eye_high_within_target": sum(h <= HEIGHT_TARGET_M for h in heights),
            "scenes": per_scene,
        }
    return out


def _counts(values: list[int]) -> str:
    return ", ".join(str(v) for v in values) if values else "-"


def _cm(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.2f}"


def report(summary: dict[str, Any], command: str) -> str:
    """``report.md``: the figures against the targets."""
    lines = [
        "# Occupied bollards",
        "",
        f"`{command}`",
        "",
        "| method | occupied found | position from free, median / worst [cm] (<= 2) | occupied right | free scans called "
        "occupied | look-alike / removed found | eye top error, median / worst [cm] (<= 3), within 3 cm |",
        "|---|---|---|---|---|---|---|",
    ]
    for m, s in summary.items():
        lines.append(
            f"| {m} | {s['occupied_found']}/{s['occupied_runs']} | {_cm(s['position_error_median_m'])} / "
            f"{_cm(s['position_error_worst_m'])} ({s['position_within_target']} within) | {s['occupied_right']}/"
            f"{s['occupied_runs']} (missed: {s['missed_not_visible']} eye not visible, {s['missed_visible']} visible) | {s['free_called_occupied']}/{s['free_runs']} (free found {s['free_found']}) | "
            f"{s['negative_found']}/{s['negative_runs']} | {_cm(s['eye_high_error_median_m'])} / "
            f"{_cm(s['eye_high_error_worst_m'])}, {s['eye_high_within_target']}/{s['eye_high_runs']} |"
        )
    lines += ["", "Per scene (runs: scans x seeds):", "",
              "| method | scene | found | occupied | eye seen | line seen | eye top error median / worst [cm] | within 3 cm "
              "| missed: eye not visible (its returns) | missed: eye visible (its returns) |",
              "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for m, s in summary.items():
        for name, p in s["scenes"].items():
            lines.append(
                f"| {m} | {name} | {p['found']}/{p['runs']} | {p['occupied']}/{p['runs']} | {p['eye_seen']}/{p['runs']} | "
                f"{p['line_seen']}/{p['runs']} | {_cm(p['eye_high_error_median_m'])} / {_cm(p['eye_high_error_worst_m'])} | "
                f"{p['eye_high_within_target']}/{p['eye_seen']} | {p['missed_not_visible']} ({_counts(p['missed_not_visible_returns'])}) | "
                f"{p['missed_visible']} ({_counts(p['missed_visible_returns'])}) |"
            )
    return "\n".join(lines) + "\n"


def _write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.part")
    tmp.write_text(text)
    os.replace(tmp, path)


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m perception.occupied", description=__doc__.split("\n\n")[0])
    ap.add_argument("scans_dirs", type=Path, nargs="+", help="directories of point_cloud_N.pcd scans")
    ap.add_argument("--seeds", default="0", help="the detector's seeds: a range or a list (0-4, 0,3,7)")
    ap.add_argument("--methods", default=",".join(METHODS), help="mfcm,3dfm (default both)")
    ap.add_argument("--config", type=Path, help="site or perception TOML")
    ap.add_argument("--calibration", type=Path, default=Path("data/templates/calibration_99.npz"),
                    help="MFCM's calibration template or scan")  # fmt: skip
    ap.add_argument("--out", type=Path, required=True, help="output directory")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        seeds = parse_seeds(args.seeds)
        methods = [m.strip() for m in args.methods.split(",") if m.strip()]
        bad = [m for m in methods if m not in METHODS]
        if bad or not methods:
            raise ValueError(f"--methods {args.methods!r} must name {' and/or '.join(METHODS)}")
        config = PerceptionConfig() if args.config is None else PerceptionConfig.from_toml(args.config)
        scans = [p for d in args.scans_dirs for p in list_scans(d)]
        if not args.calibration.is_file():
            raise ValueError(f"--calibration {args.calibration} is not a file")
    except (OSError, ValueError) as exc:
        print(f"error: {str(exc).rstrip('.')}.", file=sys.stderr)
        return 2
    rows = run(scans, list(seeds), methods, config, args.calibration)
    summary = summarise(rows, methods, config.occupants.min_eye_points)
    args.out.mkdir(parents=True, exist_ok=True)
    tmp = args.out / ".results.csv.part"
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in FIELDS})
    os.replace(tmp, args.out / "results.csv")
    _write(args.out / "summary.json", json.dumps(summary, indent=1))
    command = "python -m perception.occupied " + " ".join(
        shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:])
    )
    _write(args.out / "report.md", report(summary, command))
    for m, s in summary.items():
        print(
            f"{m}: occupied found {s['occupied_found']}/{s['occupied_runs']}, position from free median "
            f"{_cm(s['position_error_median_m'])} / worst {_cm(s['position_error_worst_m'])} cm, occupied right "
            f"{s['occupied_right']}/{s['occupied_runs']} (missed: eye not visible {s['missed_not_visible']}, visible "
            f"{s['missed_visible']}), free called occupied {s['free_called_occupied']}/{s['free_runs']}, "
            f"look-alike/removed found {s['negative_found']}/{s['negative_runs']}, eye top error median "
            f"{_cm(s['eye_high_error_median_m'])} / worst {_cm(s['eye_high_error_worst_m'])} cm "
            f"({s['eye_high_within_target']}/{s['eye_high_runs']} within 3 cm)"
        )
    print(f"wrote {args.out / 'report.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
