"""The study over several random seeds: each seed's headline figures and those over all runs.

A run is one scan x method x seed. Over all runs: the miss rate, the share of found runs more than
``far_m`` from their reference label, the true error's median and worst, and the **seed spread**: for
each scan, the largest distance of a seed's detection from the mean of that scan's detections over the
seeds (0 for a detector whose answer does not depend on the seed).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from perception.evaluation.analysis import MethodAnalysis, headline_repeatability
from perception.evaluation.labels import ReferenceLabel
from perception.evaluation.results import ScanResult

FAR_M = 0.03  # a run this far [m] from its label is a failure of the target "no run more than 3 cm off"


def parse_seeds(text: str) -> tuple[int, ...]:
    """``"0-4"``, ``"0,2,7"`` or a mix (``"0-2,9"``) as sorted distinct non-negative seeds; ``ValueError``
    naming the bad part otherwise."""
    seeds: set[int] = set()
    for part in text.split(","):
        part = part.strip()
        lo, sep, hi = part.partition("-")
        try:
            a = int(lo)
            b = int(hi) if sep else a
        except ValueError:
            raise ValueError(f"seed list {text!r}: {part!r} is not a seed or a range like 0-4") from None
        if a < 0 or b < a:
            raise ValueError(f"seed list {text!r}: {part!r} is not a non-negative, increasing range")
        seeds.update(range(a, b + 1))
    return tuple(sorted(seeds))


def _run_figures(rows: Sequence[ScanResult], far_m: float) -> dict[str, Any]:
    """Miss rate and the true error of a set of runs (calibration scans included: they are runs too)."""
    n = len(rows)
    found = [r for r in rows if r.found]
    e = np.array([r.true_error_m for r in found if np.isfinite(r.true_error_m)])
    return {
        "n_runs": n,
        "n_found": len(found),
        "miss_rate": (n - len(found)) / n if n else None,
        "n_labelled": int(e.size),
        "share_over_far": float((e > far_m).mean()) if e.size else None,
        "true_median_m": float(np.median(e)) if e.size else None,
        "true_worst_m": float(e.max()) if e.size else None,
    }


def seed_spread(rows: Sequence[ScanResult]) -> dict[str, Any]:
    """Per scan, the largest distance [m] of a found run from the mean of that scan's found runs."""
    by_scan: dict[int, list[np.ndarray]] = {}
    for r in rows:
        if r.found:
            by_scan.setdefault(r.scan, []).append(r.p_lidar)
    per_scan = {}
    for scan, ps in sorted(by_scan.items()):
        if len(ps) >= 2:
            P = np.array(ps)
            per_scan[str(scan)] = float(np.linalg.norm(P - P.mean(axis=0), axis=1).max())
    values = list(per_scan.values())
    return {
        "per_scan_m": per_scan,
        "median_m": float(np.median(values)) if values else None,
        "worst_m": max(values) if values else None,
    }


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    c = float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def axis_consistency(
    rows: Sequence[ScanResult],
    reference: dict[int, ReferenceLabel] | None,
    poses: dict[int, np.ndarray] | None,
    session: tuple[int, int],
) -> dict[str, Any]:
    """The reported bollard axis [deg]: its angle to the reference label's axis (median, worst), and its
    spread across viewpoints: each found run's axis of the ``session``'s scans rotated into the calibration
    frame, the angle to their mean (RMS, worst; one seed's runs or all seeds' together), beside the same
    spread of the labels' own axes (the floor the labels can resolve)."""
    found = [r for r in rows if r.found and np.isfinite(r.up_lidar).all()]
    out: dict[str, Any] = {"to_labels_median_deg": None, "to_labels_worst_deg": None}
    if reference is not None:
        a = [_angle_deg(r.up_lidar, reference[r.scan].up_lidar) for r in found if r.scan in reference]
        if a:
            out.update({"to_labels_median_deg": float(np.median(a)), "to_labels_worst_deg": float(max(a))})

    def spread(ups: list[np.ndarray]) -> tuple[float | None, float | None]:
        if len(ups) < 2:
            return None, None
        U = np.array([u / np.linalg.norm(u) for u in ups])
        mean = U.mean(axis=0)
        d = np.array([_angle_deg(u, mean) for u in U])
        return float(np.sqrt(np.mean(d**2))), float(d.max())

    in_session = [r for r in found if poses is not None and session[0] <= r.scan <= session[1] and r.scan in poses]
    rms, worst = spread([poses[r.scan][:3, :3] @ r.up_lidar for r in in_session]) if poses else (None, None)
    out.update({"viewpoint_rms_deg": rms, "viewpoint_worst_deg": worst})
    if reference is not None and poses is not None:
        scans = sorted({r.scan for r in in_session if r.scan in reference})
        rms, worst = spread([poses[i][:3, :3] @ reference[i].up_lidar for i in scans])
        out.update({"labels_viewpoint_rms_deg": rms, "labels_viewpoint_worst_deg": worst})
    return out


def _seed_block(a: MethodAnalysis, far_m: float, rep_session: tuple[int, int]) -> dict[str, Any]:
    rep = headline_repeatability(a.repeatability, rep_session)
    vp = a.viewpoint
    return {
        **_run_figures(a.results, far_m),
        "agreement_median_m": None if a.agreement is None else a.agreement.median_m,
        "agreement_worst_m": None if a.agreement is None else a.agreement.worst_m,
        "repeatability_std_mm": None if rep is None else rep.std_mm,
        "repeatability_scans": [] if rep is None else rep.scans,
        "viewpoint_rms_m": None if vp is None else vp.rms_m,
        "viewpoint_worst_m": None if vp is None else vp.worst_m,
    }


def seeds_summary(
    method: str,
    results: Sequence[ScanResult],
    by_seed: dict[int, MethodAnalysis],
    far_m: float = FAR_M,
    *,
    reference: dict[int, ReferenceLabel] | None = None,
    poses: dict[int, np.ndarray] | None = None,
    session: tuple[int, int] = (55, 99),
    rep_session: tuple[int, int] = (55, 99),
) -> dict[str, Any]:
    """The ``seeds`` block of one method in ``summary.json``: per seed and over all runs (with the axis's
    consistency over all runs, :func:`axis_consistency`)."""
    rows = [r for r in results if r.method == method]
    worst_vp = [b.viewpoint.worst_m for b in by_seed.values() if b.viewpoint is not None and b.viewpoint.worst_m]
    rms_vp = [b.viewpoint.rms_m for b in by_seed.values() if b.viewpoint is not None and b.viewpoint.rms_m]
    return {
        "seeds": sorted(by_seed),
        "far_m": far_m,
        "by_seed": {str(s): _seed_block(a, far_m, rep_session) for s, a in sorted(by_seed.items())},
        "all_runs": {
            **_run_figures(rows, far_m),
            "viewpoint_rms_worst_seed_m": max(rms_vp) if rms_vp else None,
            "viewpoint_worst_m": max(worst_vp) if worst_vp else None,
            "seed_spread": seed_spread(rows),
            "axis": axis_consistency(rows, reference, poses, session),
        },
    }
