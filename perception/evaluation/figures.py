"""The study's PNG figures (matplotlib, Agg), numbered after the paper's Section V.

Every function draws one figure into ``path`` and returns it; inputs are plain arrays, errors in
metres (plotted in centimetres).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy import stats as sps  # noqa: E402

from perception.stats import ClusterScores, GmmFit  # noqa: E402

M_TO_CM = 100.0
_COLOURS = ("tab:green", "tab:purple", "tab:orange", "tab:blue")


def _bins(n_bins: int) -> int | str:
    return "auto" if n_bins <= 0 else n_bins


def _save(fig: plt.Figure, path: Path, dpi: int) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def _mixture_curves(x_m: np.ndarray, weights, means, stds) -> tuple[np.ndarray, np.ndarray]:
    """(K, n) weighted component densities and their (n,) sum, per metre."""
    w, mu, sd = (np.asarray(v, dtype=np.float64) for v in (weights, means, stds))
    comp = w[:, None] * sps.norm.pdf(x_m[None, :], mu[:, None], sd[:, None])
    return comp, comp.sum(axis=0)


def error_density(
    path: Path,
    e_m: np.ndarray,
    gmm: dict | None,
    paper_model: tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]] | None,
    *,
    title: str,
    n_bins: int = 0,
    dpi: int = 120,
) -> Path:
    """Figs. 6, 10, 12: error histogram as a density, the fitted mixture's components and their sum,
    and the paper's model (dashed) for comparison. ``gmm`` has ``weights, means, stds`` [m]."""
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    e_cm = np.asarray(e_m) * M_TO_CM
    if e_cm.size:
        ax.hist(e_cm, bins=_bins(n_bins), density=True, color="tab:blue", alpha=0.45, label=f"errors (n={e_cm.size})")
    hi = max([float(e_cm.max()) if e_cm.size else 0.0, 12.0])
    x_m = np.linspace(0.0, hi / M_TO_CM * 1.1, 400)
    if gmm is not None:
        comp, total = _mixture_curves(x_m, gmm["weights"], gmm["means"], gmm["stds"])
        for k, c in enumerate(comp):
            colour = _COLOURS[k % len(_COLOURS)]
            ax.fill_between(x_m * M_TO_CM, c / M_TO_CM, color=colour, alpha=0.35, lw=0, label=f"fitted C{k + 1}")
        ax.plot(x_m * M_TO_CM, total / M_TO_CM, color="k", lw=1.0, label=f"fitted mixture (K={len(comp)})")
    if paper_model is not None:
        _, total = _mixture_curves(x_m, *paper_model)
        ax.plot(x_m * M_TO_CM, total / M_TO_CM, "r--", lw=1.4, label="paper's model")
    ax.set_xlabel("error [cm]")
    ax.set_ylabel("probability density [1/cm]")
    ax.set_title(title)
    ax.legend(fontsize=8)
    return _save(fig, path, dpi)


def cluster_scores(
    path: Path, scans: np.ndarray, by_k: dict[int, ClusterScores], *, title: str, dpi: int = 120
) -> Path:
    """Fig. 7: k-means++ cluster score of each scan for each K (one panel per K)."""
    ks = sorted(by_k)
    fig, axes = plt.subplots(len(ks), 1, figsize=(6.4, 2.4 * max(1, len(ks))), squeeze=False)
    for ax, k in zip(axes[:, 0], ks, strict=True):
        cs = by_k[k]
        for j in range(k):
            ax.plot(
                scans,
                cs.scores[:, j],
                "o",
                ms=4,
                alpha=0.8,
                color=_COLOURS[j % len(_COLOURS)],
                label=f"C{j + 1} (mu={cs.means[j] * M_TO_CM:.1f} cm)",
            )
        flag = " - degenerate" if cs.degenerate else ""
        ax.set_title(f"K={k}{flag}", fontsize=9)
        ax.set_ylim(-0.05, 1.05)
        ax.set_ylabel("cluster score")
        ax.legend(fontsize=7, loc="center right")
    axes[-1, 0].set_xlabel("scan")
    fig.suptitle(title, fontsize=10)
    return _save(fig, path, dpi)


def em_traces(path: Path, fit: GmmFit, *, title: str, dpi: int = 120) -> Path:
    """Figs. 8 and 9 (up): means, standard deviations, weights and log-likelihood over EM iterations."""
    tr = fit.trace
    it = np.arange(tr.means.shape[0])
    fig, axes = plt.subplots(4, 1, figsize=(6.4, 8.0), sharex=True)
    panels = ((tr.means * M_TO_CM, "mean [cm]"), (tr.stds * M_TO_CM, "std [cm]"), (tr.weights, "weight"))
    for ax, (values, label) in zip(axes[:3], panels, strict=True):
        for j in range(fit.k):
            ax.plot(it, values[:, j], color=_COLOURS[j % len(_COLOURS)], label=f"C{j + 1}")
        ax.set_ylabel(label)
        ax.legend(fontsize=7)
    axes[3].plot(it, tr.log_likelihood, color="k")
    axes[3].set_ylabel("log-likelihood")
    axes[3].set_xlabel("EM iteration")
    state = "converged" if fit.converged else "hit the iteration cap"
    floored = f", floored: {np.flatnonzero(fit.floored) + 1}" if fit.floored.any() else ""
    fig.suptitle(f"{title} ({state} after {fit.n_iter}{floored})", fontsize=10)
    return _save(fig, path, dpi)


def posterior_clusters(
    path: Path, scans: np.ndarray, e_m: np.ndarray, post: np.ndarray, *, title: str, dpi: int = 120
) -> Path:
    """Fig. 11 (and Fig. 9 down): each scan's error coloured by its most probable component, and the
    posterior p(C_k | e_i) of eq. 4 per scan."""
    fig, (ax0, ax1) = plt.subplots(2, 1, figsize=(6.4, 5.2), sharex=True)
    label = np.argmax(post, axis=1)
    for j in range(post.shape[1]):
        sel = label == j
        ax0.scatter(scans[sel], e_m[sel] * M_TO_CM, color=_COLOURS[j % len(_COLOURS)], s=18, label=f"C{j + 1}")
        ax1.plot(scans, post[:, j], "o", ms=4, alpha=0.8, color=_COLOURS[j % len(_COLOURS)], label=f"p(C{j + 1} | e)")
    ax0.set_ylabel("error [cm]")
    ax0.legend(fontsize=7)
    ax1.set_ylabel("posterior")
    ax1.set_ylim(-0.05, 1.05)
    ax1.set_xlabel("scan")
    ax1.legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    return _save(fig, path, dpi)


def method_comparison(
    path: Path, scans: np.ndarray, e_3dfm_m: np.ndarray, e_mfcm_m: np.ndarray, *, title: str, dpi: int = 120
) -> Path:
    """Fig. 13: 3DFM and MFCM errors side by side on the given scans (NaN: not found)."""
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    x = np.arange(len(scans))
    ax.bar(x - 0.2, np.asarray(e_3dfm_m) * M_TO_CM, width=0.4, color="tab:purple", label="3DFM")
    ax.bar(x + 0.2, np.asarray(e_mfcm_m) * M_TO_CM, width=0.4, color="tab:green", label="MFCM")
    ax.set_xticks(x, [str(s) for s in scans], fontsize=7)
    ax.set_xlabel("scan")
    ax.set_ylabel("error [cm]")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    return _save(fig, path, dpi)


def paper_vs_true(path: Path, samples: dict[str, tuple[np.ndarray, np.ndarray]], *, dpi: int = 120) -> Path:
    """The true-error view: each scan's registration residual (the paper's error) against its distance
    to the reference label, per method (``samples[method] = (paper_m, true_m)``)."""
    fig, ax = plt.subplots(figsize=(5.2, 5.0))
    hi = 1.0
    for j, (method, (paper_m, true_m)) in enumerate(samples.items()):
        ax.scatter(
            np.asarray(paper_m) * M_TO_CM,
            np.asarray(true_m) * M_TO_CM,
            s=18,
            color=_COLOURS[j % len(_COLOURS)],
            label=method.upper(),
        )
        finite = np.r_[paper_m, true_m][np.isfinite(np.r_[paper_m, true_m])]
        hi = max(hi, float(finite.max()) * M_TO_CM if finite.size else 0.0)
    ax.plot([0, hi * 1.05], [0, hi * 1.05], "k:", lw=0.8, label="equal")
    ax.set_xlabel("paper error: registration residual [cm]")
    ax.set_ylabel("true error: distance to reference [cm]")
    ax.legend(fontsize=8)
    return _save(fig, path, dpi)
