"""Fit the paper's Algorithm 4 to a bimodal error sample like its 3DFM errors and print what it finds.

    python examples/em_demo.py [--n 105] [--seed 0]

The sample is drawn from the paper's reported model, 0.67 N(0.03, 0.01) + 0.33 N(0.09, 0.01) [m], so the
printed estimates can be read against the truth (with the evaluation's EM settings); BIC picks the
number of components, the k-means++ cluster scores give the paper's Fig. 7 argument, and the t-test
is against the paper's H0 of 0.03 m.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from perception import stats  # noqa: E402
from perception.evaluation.config import EvaluationConfig, PaperNumbers  # noqa: E402


def sample_paper_model(n: int, rng: np.random.Generator, paper: PaperNumbers) -> np.ndarray:
    """``n`` errors [m] from the paper's 3DFM mixture (component counts drawn from its weights)."""
    weights = np.asarray(paper.tdfm_weights)
    component = rng.choice(weights.size, size=n, p=weights / weights.sum())
    return rng.normal(np.asarray(paper.tdfm_means_m)[component], np.asarray(paper.tdfm_stds_m)[component])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=PaperNumbers().n_scenes, help="sample size (the paper's 105 scenes)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    paper = PaperNumbers()
    st = EvaluationConfig().stats  # the evaluation's settings (its 2 mm variance floor included)
    rng = np.random.default_rng(args.seed)
    e = sample_paper_model(args.n, rng, paper)

    fit = stats.fit_gmm_em(e, 2, rng=rng, config=st)
    print(f"n = {e.size} errors from {paper.tdfm_weights} x N({paper.tdfm_means_m}, {paper.tdfm_stds_m}) [m]")
    print(f"Algorithm 4, K=2: {'converged' if fit.converged else 'hit the cap'} after {fit.n_iter} iterations")
    for k in range(fit.k):
        print(f"  C{k + 1}: phi = {fit.weights[k]:.3f}  mu = {fit.means[k]:.4f} m  sigma = {fit.stds[k]:.4f} m")
    k_best, bic_by_k = stats.choose_k(e, st.ks, rng=rng, config=st)
    print("BIC: " + ", ".join(f"K={k}: {v:.1f}" for k, v in bic_by_k.items()) + f"  -> K = {k_best}")
    for k in (2, 3):
        cs = stats.cluster_scores_kmeanspp(e, k, rng, config=st)
        share = ", ".join(f"{f:.0%}/{d:.0%}" for f, d in zip(cs.negligible_fraction, cs.dominant_fraction, strict=True))
        print(f"k-means++ K={k}: negligible/most-probable share per component {share}; degenerate: {cs.degenerate}")
    post = stats.posterior(e, fit)
    print(f"scans in the high-error component (posterior > 0.5): {int((post[:, -1] > 0.5).sum())} of {e.size}")
    t, p = stats.t_test(e, paper.t_test_mu0_m)
    print(f"t-test H0 mean = {paper.t_test_mu0_m} m: t = {t:.2f}, p = {p:.3g} (the mixture's mean is not 0.03 m)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
