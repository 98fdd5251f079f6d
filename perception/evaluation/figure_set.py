"""The study's set of figures: which figure is drawn from which sample, file names and captions."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from perception import stats
from perception.evaluation import figures as fig
from perception.evaluation.analysis import MethodAnalysis
from perception.evaluation.config import EvaluationConfig

_FIG_NUMBERS = {"3dfm": "Figs. 6, 10", "mfcm": "Fig. 12"}


def high_error_scans(a: MethodAnalysis, threshold: float) -> list[int]:
    """Scans whose posterior (eq. 4) for the upper component of the trace fit exceeds ``threshold``."""
    if a.fit_trace is None:
        return []
    post = stats.posterior(a.paper.errors, a.fit_trace)
    return [int(s) for s in a.paper.scans[post[:, -1] > threshold]]


def _paper_errors_on(a: MethodAnalysis | None, scans: list[int]) -> np.ndarray:
    by_scan = {r.scan: r.paper_error_m for r in a.results if r.found} if a is not None else {}
    return np.array([by_scan.get(s, np.nan) for s in scans], dtype=np.float64)


def draw_figures(
    out_dir: Path, analyses: dict[str, MethodAnalysis], config: EvaluationConfig, high: list[int]
) -> dict[str, Path]:
    """Every figure of the study, by caption."""
    fc = config.figures
    made: dict[str, Path] = {}
    for m, a in analyses.items():
        name = m.upper()
        for kind, sample in (("paper", a.paper), ("true", a.true)):
            if sample is None:
                continue
            label = (
                f"{name} {kind} error density ({_FIG_NUMBERS.get(m, '')})"
                if kind == "paper"
                else f"{name} true error density"
            )
            made[label] = fig.error_density(
                out_dir / f"density_{m}_{kind}.png",
                sample.errors,
                sample.summary["gmm"],
                config.paper.mixture(m),
                title=label,
                n_bins=fc.hist_bins,
                dpi=fc.dpi,
            )
        if a.scores:
            label = f"{name} k-means++ cluster scores per scan (Fig. 7)"
            made[label] = fig.cluster_scores(
                out_dir / f"cluster_scores_{m}.png", a.paper.scans, a.scores, title=label, dpi=fc.dpi
            )
        if a.fit_trace is not None:
            label = f"{name} Algorithm 4 parameter traces, K={a.fit_trace.k} (Figs. 8, 9)"
            made[label] = fig.em_traces(out_dir / f"em_trace_{m}.png", a.fit_trace, title=label, dpi=fc.dpi)
            label = f"{name} posterior cluster per scan (Fig. 11)"
            post = stats.posterior(a.paper.errors, a.fit_trace)
            made[label] = fig.posterior_clusters(
                out_dir / f"posterior_{m}.png", a.paper.scans, a.paper.errors, post, title=label, dpi=fc.dpi
            )
    if high and "3dfm" in analyses:
        label = "3DFM vs MFCM on 3DFM's high-error scans (Fig. 13)"
        made[label] = fig.method_comparison(
            out_dir / "fig13_3dfm_vs_mfcm.png",
            np.array(high),
            _paper_errors_on(analyses["3dfm"], high),
            _paper_errors_on(analyses.get("mfcm"), high),
            title=label,
            dpi=fc.dpi,
        )
    pairs = {
        m: (
            np.array(
                [
                    r.paper_error_m
                    for r in a.results
                    if r.found and not (config.exclude_calibration_from_errors and r.calibration)
                ]
            ),
            np.array(
                [
                    r.true_error_m
                    for r in a.results
                    if r.found and not (config.exclude_calibration_from_errors and r.calibration)
                ]
            ),
        )
        for m, a in analyses.items()
        if a.true is not None
    }
    if pairs:
        made["Paper error against true error"] = fig.paper_vs_true(out_dir / "paper_vs_true.png", pairs, dpi=fc.dpi)
    return made
