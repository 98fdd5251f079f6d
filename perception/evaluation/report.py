"""``report.md``: the study's tables beside the paper's numbers, its figures, and what they mean."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from perception.evaluation.analysis import MethodAnalysis, headline_repeatability, paper_true_correlation
from perception.evaluation.config import EvaluationConfig

M_TO_CM = 100.0

WHAT_THE_ERROR_IS = (
    "**What the paper's \"error\" measures.** The paper's error (Algorithm 1, step 11) is a *registration "
    "residual*: the distance between the template's top-surface centroid and the centroid of the scan's "
    "top-surface points after they have been aligned to the template. It says how well the extracted "
    "points fit the template, not how far the reported position is from the bollard: a detector that "
    "locks onto the wrong object, or onto the right one with a biased pose, can score a small residual. "
    "The *true* error here is the distance between the detection and the reference label of the same "
    "scan (the centroid of the CAD head top under a robust ICP registration of the 0.62-scaled model; "
    "±1 cm in height, ±2 cm horizontally plus up to ≈3 cm common bias from the scale question). Both are "
    "shown; only the true error, the repeatability and the viewpoint consistency say whether the arm "
    "would find the bollard."
)


def _cm(v: float | None, digits: int = 1) -> str:
    return "–" if v is None else f"{v * M_TO_CM:.{digits}f}"


def _num(v: float | None, fmt: str = ".3g") -> str:
    return "–" if v is None else format(v, fmt)


def _list_cm(vs: list[float] | None) -> str:
    return "–" if not vs else " / ".join(f"{v * M_TO_CM:.1f}" for v in vs)


def _list(vs: list[float] | None, fmt: str = ".2f") -> str:
    return "–" if not vs else " / ".join(format(v, fmt) for v in vs)


def _passed(flag: bool | None, why: str = "") -> str:
    """``yes`` / ``**no**`` (with the failed bound or the missing scans) / ``n/a``."""
    if flag is None:
        return "n/a"
    return "yes" if flag else "**no**" + (f" ({why})" if why else "")


def _bound(name: str, value: float | None, target: float, unit: float = M_TO_CM, digits: int = 2) -> str:
    """``name 1.04 > 1.00`` when ``value`` exceeds ``target``, else ''."""
    if value is None or value <= target:
        return ""
    return f"{name} {value * unit:.{digits}f} > {target * unit:.{digits}f}"


def _why(missing: list[int], *bounds: str) -> str:
    parts = [b for b in bounds if b]
    if missing:
        parts.append(f"not found in {', '.join(map(str, missing))}")
    return "; ".join(parts)


def _with_ci(v: float | None, ci: list[float] | None) -> str:
    return _cm(v) if ci is None else f"{_cm(v)} ({_cm(ci[0])}–{_cm(ci[1])})"


def _error_row(label: str, s: dict[str, Any]) -> str:
    gmm = s.get("gmm") or {}
    t = s.get("t_test") or {}
    stds = _list_cm(gmm.get("stds")) + (" (floored)" if any(gmm.get("floored", [])) else "")
    return (
        f"| {label} | {s['n']} | {_with_ci(s['mean'], s.get('mean_ci'))} | {_cm(s['std'])} | "
        f"{_with_ci(s['median'], s.get('median_ci'))} | {_cm(s['p95'])} | "
        f"{_cm(s['max'])} | {_num(s['k_best'], 'd')} | {_list(gmm.get('weights'))} | {_list_cm(gmm.get('means'))} | "
        f"{stds} | {_num(t.get('t'), '.2f')} | {_num(t.get('p'), '.3g')} |"
    )


def _paper_row(method: str, config: EvaluationConfig) -> str:
    w, mu, sd = config.paper.mixture(method)
    p = "≈1" if method == "mfcm" else "–"  # the paper tests only MFCM's errors
    return (
        f"| paper ({method.upper()}) | {config.paper.n_scenes} | – | – | – | – | – | {len(w)} | {_list(list(w))} | "
        f"{_list_cm(list(mu))} | {_list_cm(list(sd))} | – | {p} |"
    )


def _errors_table(analyses: list[MethodAnalysis], config: EvaluationConfig) -> list[str]:
    mu0 = config.paper.t_test_mu0_m
    lines = [
        f"Errors in cm; mean and median with their {config.stats.ci_level:.0%} bootstrap interval. `std` is the "
        'sample std (ddof=1); "floored" marks a component held at the variance floor '
        f"(std ≥ {_cm(config.stats.min_std)} cm) instead of collapsing; K is the number of mixture components "
        f"with the lowest BIC among {list(config.stats.ks)}; weights/means/stds are that mixture's (Algorithm 4, "
        f"components by increasing mean). The t-test is two-sided, H0: mean = {mu0 * M_TO_CM:.0f} cm (the "
        f"paper's H0, tested for both methods); p < {config.paper.t_test_alpha} rejects it.",
        "",
        "| sample | n | mean | std | median | p95 | max | K | weights | means | stds | t | p |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for a in analyses:
        lines.append(_paper_row(a.method, config))
        lines.append(_error_row(f"{a.method.upper()} paper error", a.paper.summary))
        if a.true is not None:
            lines.append(_error_row(f"{a.method.upper()} true error", a.true.summary))
    return lines


def _correlation_lines(analyses: list[MethodAnalysis]) -> list[str]:
    lines = []
    for a in analyses:
        c = paper_true_correlation(a)
        if c is None or c["spearman_rho"] is None:
            continue
        lines.append(
            f"- {a.method.upper()}: Spearman rank correlation of paper error with true error over {c['n']} scans: "
            f"rho = {c['spearman_rho']:.2f} (p = {c['p']:.2g})."
        )
    return lines


def _bic_table(analyses: list[MethodAnalysis], config: EvaluationConfig) -> list[str]:
    ks = list(config.stats.ks)
    lines = ["| sample | " + " | ".join(f"BIC K={k}" for k in ks) + " |", "|---" * (len(ks) + 1) + "|"]
    for a in analyses:
        for kind, sample in (("paper", a.paper), ("true", a.true)):
            if sample is None:
                continue
            b = sample.summary["bic_by_k"]
            lines.append(f"| {a.method.upper()} {kind} | " + " | ".join(_num(b.get(str(k)), ".1f") for k in ks) + " |")
    return lines


def _scores_lines(analyses: list[MethodAnalysis], config: EvaluationConfig) -> list[str]:
    lines = []
    for a in analyses:
        if 3 not in a.scores:
            continue
        cs = a.scores[3]
        frac = ", ".join(
            f"C{j + 1} {f:.0%} / {d:.0%}"
            for j, (f, d) in enumerate(zip(cs.negligible_fraction, cs.dominant_fraction, strict=True))
        )
        verdict = "degenerates to K=2" if cs.degenerate else "does not degenerate"
        lines.append(
            f"- {a.method.upper()}: with K=3, the share of scans whose score is below "
            f"{config.stats.negligible_score} / for which the component is the most probable: {frac}. A component "
            f"negligible for ≥ {config.stats.almost_all:.0%} of scans or most probable for none carries no scan: "
            f"K=3 {verdict}."
        )
    return lines


def _rep_cell(r: dict[str, Any] | None) -> str:
    if r is None or not r["scans"]:
        return "–"
    std = "n/a (one scan)" if r["std_mm"] is None else _list(r["std_mm"], ".1f")
    return f"{std} ({', '.join(map(str, r['scans']))})"


def _view_cell(v: dict[str, Any] | None) -> str:
    if v is None or v["rms_m"] is None:
        return "–" if v is None or not v["scans"] else f"n/a ({', '.join(map(str, v['scans']))})"
    return f"{_cm(v['rms_m'], 2)} / {_cm(v['worst_m'], 2)} ({', '.join(map(str, v['scans']))})"


def _consistency_table(
    analyses: list[MethodAnalysis], baseline: dict[str, Any] | None, config: EvaluationConfig
) -> list[str]:
    s0, s1 = config.repeatability_session
    lines = [
        f"| detector | agreement median / worst [cm] | passed | repeatability std x/y/z [mm], session {s0}–{s1} "
        "(scans) | passed | viewpoint RMS / worst [cm] (scans) | passed |",
        "|---|---|---|---|---|---|---|",
    ]
    for a in analyses:
        ag = a.agreement
        agree = (
            "–"
            if ag is None
            else f"{_cm(ag.median_m, 2)} / {_cm(ag.worst_m, 2)}"
            + (f" ({len(ag.missing)} missing)" if ag.missing else "")
        )
        rep = headline_repeatability(a.repeatability, config.repeatability_session)
        vp = a.viewpoint
        t = config.targets
        ag_ok = None if ag is None else ag.passed
        ag_why = (
            ""
            if ag is None
            else _why(
                ag.missing,
                _bound("median", ag.median_m, t.agreement_median_m),
                _bound("worst", ag.worst_m, t.agreement_worst_m),
            )
        )
        rep_ok = None if rep is None else rep.passed
        rep_why = ""
        if rep is not None and rep.std_mm is not None:
            rep_why = _why(rep.missing, _bound("std", max(rep.std_mm), rep.target_std_mm, unit=1.0, digits=1))
        vp_ok = None if vp is None else vp.passed
        vp_why = (
            ""
            if vp is None
            else _why(
                vp.missing, _bound("RMS", vp.rms_m, vp.target_rms_m), _bound("worst", vp.worst_m, vp.target_worst_m)
            )
        )
        lines.append(
            f"| {a.method.upper()} | {agree} | {_passed(ag_ok, ag_why)} | "
            f"{_rep_cell(None if rep is None else rep.as_dict())} | {_passed(rep_ok, rep_why)} | "
            f"{_view_cell(None if vp is None else vp.as_dict())} | {_passed(vp_ok, vp_why)} |"
        )
    if baseline is not None:
        lines.append(
            f"| reference labels | 0 (by definition) | – | {_rep_cell(baseline['repeatability'])} | – | "
            f"{_view_cell(baseline['viewpoint'])} | – |"
        )
    return lines


def _sessions_table(analyses: list[MethodAnalysis], baseline: dict[str, Any] | None) -> list[str]:
    """Repeatability of every session, the labels' own spread beside the detectors'."""
    rows = [(a.method.upper(), [r.as_dict() for r in a.repeatability]) for a in analyses]
    if baseline is not None:
        rows.append(("reference labels", baseline["repeatability"]["by_session"]))
    sessions = [tuple(r["session"]) for r in rows[0][1]] if rows else []
    lines = [
        "| detector | " + " | ".join(f"session {a}–{b}: std x/y/z [mm] (scans)" for a, b in sessions) + " |",
        "|---" * (len(sessions) + 1) + "|",
    ]
    for name, reps in rows:
        lines.append(f"| {name} | " + " | ".join(_rep_cell(r) for r in reps) + " |")
    return lines


def _per_scan_table(analyses: list[MethodAnalysis], baseline: dict[str, Any] | None) -> list[str]:
    """Each scan's paper and true error [cm] per method ("–": not found or no label)."""
    by = {a.method: {r.scan: r for r in a.results} for a in analyses}
    scans = sorted({s for rows in by.values() for s in rows})
    doubtful = set(baseline["doubtful"]) if baseline is not None else set()
    head = "| scan | " + " | ".join(f"{m.upper()} paper | {m.upper()} true" for m in by) + " | note |"
    lines = [head, "|---" * (2 * len(by) + 2) + "|"]
    for s in scans:
        cells = []
        for rows in by.values():
            r = rows.get(s)
            if r is not None and r.found:
                cells += [_cm(r.paper_error_m), _cm(r.true_error_m) if r.true_error_m == r.true_error_m else "–"]
            else:
                cells += ["–", "–"]
        calib = any(rows[s].calibration for rows in by.values() if s in rows)
        note = ", ".join(n for n, on in (("calibration scan", calib), ("label doubtful", s in doubtful)) if on)
        lines.append(f"| {s} | " + " | ".join(cells) + f" | {note} |")
    return lines


def _timing_line(analyses: list[MethodAnalysis]) -> str:
    parts = []
    for a in analyses:
        ms = sorted(r.detect_ms for r in a.results if r.detect_ms == r.detect_ms)
        if ms:
            parts.append(f"{a.method.upper()} median {ms[len(ms) // 2]:.0f} ms, worst {ms[-1]:.0f} ms")
    return "Detection time per scan (wall, in the worker): " + "; ".join(parts) + "." if parts else ""


def _support_note(analyses: list[MethodAnalysis], config: EvaluationConfig) -> list[str]:
    """Warn when BIC does not support the forced K of the trace fit behind Figs. 8, 9, 11 and 13."""
    tdfm = next((a for a in analyses if a.method == "3dfm"), None)
    k_best = None if tdfm is None else tdfm.paper.summary["k_best"]
    if k_best is None or k_best >= config.figures.trace_k:
        return []
    return [
        f"BIC prefers K={k_best} for 3DFM's errors, so this K={config.figures.trace_k} split (Algorithm 4 run "
        "with the paper's K) is not supported by the data: its upper component is the tail of one mode.",
        "",
    ]


def _seeds_table(seeds: dict[str, dict[str, Any]]) -> list[str]:
    """Each seed's figures and those over all runs, per method (``seeds``: each method's ``seeds`` block)."""
    far = next(iter(seeds.values()))["far_m"] if seeds else 0.03
    lines = [
        f"| method | seed | found | miss rate | > {far * M_TO_CM:.0f} cm | true error median / worst [cm] | "
        "viewpoint RMS / worst [cm] | repeatability std x/y/z [mm] (scans; n/a below two) |",
        "|---|---|---|---|---|---|---|---|",
    ]

    def row(method: str, label: str, b: dict[str, Any], vp: str, rep: str) -> str:
        share = "–" if b["share_over_far"] is None else f"{b['share_over_far']:.1%}"
        miss = "–" if b["miss_rate"] is None else f"{b['miss_rate']:.1%}"
        return (
            f"| {method.upper()} | {label} | {b['n_found']}/{b['n_runs']} | {miss} | {share} | "
            f"{_cm(b['true_median_m'], 2)} / {_cm(b['true_worst_m'], 2)} | {vp} | {rep} |"
        )

    for method, block in seeds.items():
        for seed, b in block["by_seed"].items():
            vp = f"{_cm(b['viewpoint_rms_m'], 2)} / {_cm(b['viewpoint_worst_m'], 2)}"
            rep = _list(b["repeatability_std_mm"], ".1f")
            if b["repeatability_scans"]:
                rep += f" ({', '.join(map(str, b['repeatability_scans']))})"
            lines.append(row(method, seed, b, vp, rep))
        runs = block["all_runs"]
        vp = f"{_cm(runs['viewpoint_rms_worst_seed_m'], 2)} / {_cm(runs['viewpoint_worst_m'], 2)} (worst seed)"
        lines.append(row(method, "**all runs**", runs, vp, "–"))
    lines += ["", "Seed spread (per scan, the largest distance of a seed's point from the scan's mean over seeds):", ""]
    for method, block in seeds.items():
        sp = block["all_runs"]["seed_spread"]
        worst = "–" if sp["worst_m"] is None else f"{sp['worst_m'] * 1000:.1f} mm"
        median = "–" if sp["median_m"] is None else f"{sp['median_m'] * 1000:.1f} mm"
        lines.append(f"- {method.upper()}: median {median}, worst {worst}.")
    lines += [
        "",
        "The reported bollard axis over all runs [deg]: angle to the label's axis, and its spread across viewpoints "
        "(the session's axes rotated into the calibration scan's frame, angle to their mean), the labels' own "
        "spread beside it:",
        "",
    ]
    for method, block in seeds.items():
        ax = block["all_runs"]["axis"]

        def deg(v: float | None) -> str:
            return "–" if v is None else f"{v:.1f}"

        lines.append(
            f"- {method.upper()}: to the labels median {deg(ax['to_labels_median_deg'])}, worst "
            f"{deg(ax['to_labels_worst_deg'])}; across views RMS {deg(ax['viewpoint_rms_deg'])}, worst "
            f"{deg(ax['viewpoint_worst_deg'])} (labels: RMS {deg(ax.get('labels_viewpoint_rms_deg'))}, worst "
            f"{deg(ax.get('labels_viewpoint_worst_deg'))})."
        )
    return lines


def _failures(analyses: list[MethodAnalysis]) -> list[str]:
    lines = []
    for a in analyses:
        for r in a.results:
            if not r.found:
                lines.append(f"- {a.method.upper()} scan {r.scan}: {r.reason or 'no reason given'}")
    return lines or ["- none"]


def write_report(
    path: Path,
    analyses: list[MethodAnalysis],
    config: EvaluationConfig,
    *,
    figures: dict[str, Path],
    baseline: dict[str, Any] | None,
    meta: dict[str, Any],
    high_error_scans: list[int],
    seeds: dict[str, dict[str, Any]] | None = None,
) -> Path:
    """Write ``report.md`` into ``path`` (figures are linked relative to its directory)."""
    t = config.targets
    n_scans = meta["n_scans"]
    out: list[str] = [f"# Bollard detection: the paper's Section V on {n_scans} scans", ""]
    out.append(
        f"Scans: `{meta['scans_dir']}`; calibration scan (MFCM template, paper's s_1): "
        f"`{meta['calibration'] or 'none'}`; reference labels: `{meta['reference'] or 'none'}`; poses: "
        f"`{meta['poses'] or 'none'}`. The calibration scan is "
        f"{'left out of' if config.exclude_calibration_from_errors else 'kept in'} the error statistics "
        "(the paper's i starts at 2)."
    )
    if meta.get("command"):
        out.append(f"Reproduce with `{meta['command']}`.")
    out.append("")
    if n_scans < config.thin_sample_n:
        out += [
            f"> **Thin statistics.** {n_scans} scans (the paper used {config.paper.n_scenes}). A two-component "
            "mixture has five free parameters for a dozen or so errors, so its weights and widths are uncertain "
            "by tens of percent and BIC's choice of K can turn on one or two scans; the t-test has little power; "
            "each session/pose subset below holds only a handful of scans. Read the numbers as a check of the "
            "pipeline, with the bootstrap intervals as a guide; the code runs unchanged on all 100 scans.",
            "",
        ]
    out += [WHAT_THE_ERROR_IS, ""]
    out += ["## Detections", ""]
    out += [
        f"- {a.method.upper()}: found in {sum(r.found for r in a.results)} of {len(a.results)} scans" for a in analyses
    ]
    out += ["", _timing_line(analyses), "", "Not found:", ""] + _failures(analyses) + [""]
    if seeds:
        out += [
            f"## Over seeds {', '.join(map(str, meta.get('seeds', [])))}",
            "",
            "One run is one scan with one method and one seed. The sections below this one are the first seed's.",
            "",
        ]
        out += _seeds_table(seeds) + [""]
    out += ["## Error models beside the paper's", ""] + _errors_table(analyses, config) + [""]
    corr = _correlation_lines(analyses)
    if corr:
        out += ["Does a small paper error mean a small true error?", ""] + corr + [""]
    out += ["### Number of components (BIC, lower is better)", ""] + _bic_table(analyses, config) + [""]
    scores = _scores_lines(analyses, config)
    if scores:
        out += ["### The paper's cluster-score argument (Fig. 7)", ""] + scores + [""]
    out += [
        "## Consistency (targets: agreement median ≤ "
        f"{t.agreement_median_m * M_TO_CM:.1f} cm, worst ≤ {t.agreement_worst_m * M_TO_CM:.1f} cm; repeatability "
        f"≤ {t.repeatability_std_mm:.0f} mm per axis; viewpoint RMS ≤ {t.viewpoint_rms_m * M_TO_CM:.1f} cm, worst ≤ "
        f"{t.viewpoint_worst_m * M_TO_CM:.1f} cm)",
        "",
        f"Repeatability uses the scans with i % {config.repeat_period} == {config.repeat_phase} (one pose) of "
        f"session {config.repeatability_session[0]}–{config.repeatability_session[1]}; viewpoint maps the "
        f"detections of scans {config.viewpoint_session[0]}–{config.viewpoint_session[1]} into scan "
        f"{config.calibration_scan}'s frame. "
        "The reference labels' own row is the floor a detector is judged against (n/a: fewer than two scans).",
        "",
    ]
    out += _consistency_table(analyses, baseline, config) + [""]
    out += [
        "Every session's scans of the repeated pose. Where the labels themselves spread by centimetres the "
        "scans are not one pose in the lidar frame (the lidar's heading may differ between them), so a spread "
        "there is no failure of the detector; compare each detector's row with the labels' row.",
        "",
    ]
    out += _sessions_table(analyses, baseline) + [""]
    if baseline is not None and baseline.get("doubtful"):
        out += [f"Reference labels marked doubtful: {', '.join(map(str, baseline['doubtful']))}.", ""]
    out += [
        "## 3DFM's high-error component (Fig. 13)",
        "",
        (
            f"Scans whose posterior for 3DFM's upper component (K={config.figures.trace_k}) exceeds "
            f"{config.figures.posterior_threshold}: {', '.join(map(str, high_error_scans))}."
            if high_error_scans
            else "No scan falls in a separate high-error component of 3DFM (or 3DFM has too few errors to fit one)."
        ),
        "",
        *_support_note(analyses, config),
        "## Per scan (errors in cm)",
        "",
        *_per_scan_table(analyses, baseline),
        "",
        "## Figures",
        "",
    ]
    for name, fig in figures.items():
        out += [f"### {name}", "", f"![{name}]({Path(fig).name})", ""]
    Path(path).write_text("\n".join(out))
    return Path(path)
