"""From per-scan results to each method's statistics: the paper's Section V on its registration
residual ("paper" error) and on the distance to the reference labels ("true" error), plus the
consistency measures."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy.stats import spearmanr

from perception import stats
from perception.evaluation import consistency
from perception.evaluation.config import EvaluationConfig
from perception.evaluation.jsonable import jsonable  # noqa: F401  (re-exported)
from perception.evaluation.labels import ReferenceLabel
from perception.evaluation.results import ScanResult


@dataclass(frozen=True)
class ErrorSample:
    """Errors [m] of one kind for one method, with the scan each came from."""

    scans: np.ndarray  # (N,) scan ids
    errors: np.ndarray  # (N,) [m]
    summary: dict[str, Any]  # stats.summarize of ``errors``


@dataclass(frozen=True)
class MethodAnalysis:
    method: str
    results: list[ScanResult]  # this method's rows, scan order
    paper: ErrorSample
    true: ErrorSample | None  # None without reference labels
    fit_trace: stats.GmmFit | None  # Algorithm 4 with the paper's K on the paper errors (Figs. 8, 9, 11)
    scores: dict[int, stats.ClusterScores]  # k-means++ cluster scores by K on the paper errors (Fig. 7)
    agreement: consistency.Agreement | None
    repeatability: list[consistency.Repeatability]
    viewpoint: consistency.Viewpoint | None

    @property
    def found(self) -> dict[int, np.ndarray]:
        return {r.scan: r.p_lidar for r in self.results if r.found}


def _sample(rows: list[ScanResult], attr: str, mu0: float, config: EvaluationConfig) -> ErrorSample:
    keep = [r for r in rows if r.found and math.isfinite(getattr(r, attr))]
    e = np.array([getattr(r, attr) for r in keep], dtype=np.float64)
    summary = stats.summarize(e, mu0=mu0, rng=config.stats.seed, config=config.stats)
    return ErrorSample(scans=np.array([r.scan for r in keep], dtype=int), errors=e, summary=summary)


def with_true_errors(results: list[ScanResult], reference: dict[int, ReferenceLabel]) -> list[ScanResult]:
    """Results with ``true_error_m`` set to the distance to the scan's reference point (when both exist)."""
    out = []
    for r in results:
        ref = reference.get(r.scan)
        if r.found and ref is not None:
            r = replace(r, true_error_m=float(np.linalg.norm(r.p_lidar - ref.p_lidar)))
        out.append(r)
    return out


def analyse_points(
    p_by_scan: dict[int, np.ndarray],
    scans: list[int],
    config: EvaluationConfig,
    *,
    poses: dict[int, np.ndarray] | None,
) -> tuple[list[consistency.Repeatability], consistency.Viewpoint | None]:
    """Repeatability per session and viewpoint consistency of a set of head-top points."""
    t = config.targets
    rep = [
        consistency.repeatability(
            p_by_scan,
            scans,
            session=s,
            period=config.repeat_period,
            phase=config.repeat_phase,
            target_std_mm=t.repeatability_std_mm,
        )
        for s in config.sessions
    ]
    view = None
    if poses is not None:
        view = consistency.viewpoint(
            p_by_scan,
            poses,
            scans,
            session=config.viewpoint_session,
            target_rms_m=t.viewpoint_rms_m,
            target_worst_m=t.viewpoint_worst_m,
        )
    return rep, view


def analyse_method(
    method: str,
    results: list[ScanResult],
    config: EvaluationConfig,
    *,
    reference: dict[int, ReferenceLabel] | None,
    poses: dict[int, np.ndarray] | None,
) -> MethodAnalysis:
    """Statistics of one method's rows (``results`` may hold other methods' rows; they are ignored)."""
    rows = sorted((r for r in results if r.method == method), key=lambda r: r.scan)
    scans = [r.scan for r in rows]
    in_errors = [r for r in rows if not (config.exclude_calibration_from_errors and r.calibration)]
    mu0 = config.paper.t_test_mu0_m
    paper = _sample(in_errors, "paper_error_m", mu0, config)
    true = _sample(in_errors, "true_error_m", mu0, config) if reference is not None else None

    fit_trace = None
    scores: dict[int, stats.ClusterScores] = {}
    k_trace = config.figures.trace_k
    per_component = config.stats.min_samples_per_component
    if paper.errors.size >= per_component * k_trace:
        fit_trace = stats.fit_gmm_em(paper.errors, k_trace, rng=config.stats.seed, config=config.stats)
    for k in (2, 3):
        if paper.errors.size >= per_component * k:
            scores[k] = stats.cluster_scores_kmeanspp(paper.errors, k, config.stats.seed, config=config.stats)

    p_by_scan = {r.scan: r.p_lidar for r in rows if r.found}
    agree = None
    if reference is not None:
        agree = consistency.agreement(
            p_by_scan,
            {i: ref.p_lidar for i, ref in reference.items() if i in scans},
            target_median_m=config.targets.agreement_median_m,
            target_worst_m=config.targets.agreement_worst_m,
        )
    rep, view = analyse_points(p_by_scan, scans, config, poses=poses)
    return MethodAnalysis(
        method=method,
        results=rows,
        paper=paper,
        true=true,
        fit_trace=fit_trace,
        scores=scores,
        agreement=agree,
        repeatability=rep,
        viewpoint=view,
    )


def headline_repeatability(
    rep: list[consistency.Repeatability], session: tuple[int, int]
) -> consistency.Repeatability | None:
    """The repeatability of ``session`` among ``rep`` (None when it was not computed)."""
    return next((r for r in rep if r.session == tuple(session)), None)


def repeatability_dict(rep: list[consistency.Repeatability], session: tuple[int, int]) -> dict[str, Any]:
    """The headline session's numbers at the top level, every session under ``by_session``."""
    head = headline_repeatability(rep, session)
    out: dict[str, Any] = {"session": list(session), "scans": [], "std_mm": None, "passed": None}
    if head is not None:
        out.update({k: v for k, v in head.as_dict().items() if k in ("session", "scans", "std_mm", "passed")})
    out["target_std_mm"] = rep[0].target_std_mm if rep else None
    out["by_session"] = [r.as_dict() for r in rep]
    return out


def paper_true_correlation(a: MethodAnalysis) -> dict[str, Any] | None:
    """Spearman rank correlation of the paper error with the true error over scans that have both: does
    a small registration residual mean a small distance to the truth?"""
    if a.true is None:
        return None
    true_by_scan = dict(zip(a.true.scans.tolist(), a.true.errors.tolist(), strict=True))
    pairs = [
        (p, true_by_scan[s])
        for s, p in zip(a.paper.scans.tolist(), a.paper.errors.tolist(), strict=True)
        if s in true_by_scan
    ]
    if len(pairs) < 3:
        return {"n": len(pairs), "spearman_rho": None, "p": None}
    res = spearmanr(*np.array(pairs).T)
    return {"n": len(pairs), "spearman_rho": float(res.statistic), "p": float(res.pvalue)}


def method_summary(a: MethodAnalysis, config: EvaluationConfig) -> dict[str, Any]:
    """The JSON block of one method in ``summary.json``."""
    errors: dict[str, Any] = {"paper": a.paper.summary}
    if a.true is not None:
        errors["true"] = a.true.summary
    return {
        "n_scans": len(a.results),
        "n_found": sum(r.found for r in a.results),
        "not_found": {str(r.scan): r.reason for r in a.results if not r.found},
        "errors": errors,
        "paper_vs_true": paper_true_correlation(a),
        "agreement": None if a.agreement is None else a.agreement.as_dict(),
        "repeatability": repeatability_dict(a.repeatability, config.repeatability_session),
        "viewpoint": None if a.viewpoint is None else a.viewpoint.as_dict(),
    }


def reference_baseline(
    reference: dict[int, ReferenceLabel],
    scans: list[int],
    config: EvaluationConfig,
    poses: dict[int, np.ndarray] | None,
) -> dict[str, Any]:
    """The same consistency measures on the reference labels themselves: how far the labels are from a
    perfectly repeatable, viewpoint-invariant detector (a floor for any detector judged against them)."""
    p_ref = {i: ref.p_lidar for i, ref in reference.items() if i in scans}
    rep, view = analyse_points(p_ref, scans, config, poses=poses)
    return {
        "repeatability": repeatability_dict(rep, config.repeatability_session),
        "viewpoint": None if view is None else view.as_dict(),
        "doubtful": sorted(i for i, ref in reference.items() if i in scans and ref.status != "ok"),
    }
