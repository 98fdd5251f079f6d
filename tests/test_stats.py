"""perception.stats against independent computations (sklearn, scipy, closed forms)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats as sps
from sklearn.mixture import GaussianMixture

from perception import stats


def _bimodal(n: int, seed: int) -> np.ndarray:
    """The paper's 3DFM error model: 0.67 N(0.03, 0.01) + 0.33 N(0.09, 0.01) [m]."""
    rng = np.random.default_rng(seed)
    n1 = int(round(0.67 * n))
    return rng.permutation(np.r_[rng.normal(0.03, 0.01, n1), rng.normal(0.09, 0.01, n - n1)])


def test_em_matches_sklearn_on_same_data() -> None:
    e = _bimodal(600, seed=3)
    fit = stats.fit_gmm_em(e, 2, tol=1e-12, max_iter=5000, rng=np.random.default_rng(0))
    gm = GaussianMixture(2, tol=1e-12, max_iter=5000, reg_covar=0.0, n_init=5, random_state=0).fit(e[:, None])
    order = np.argsort(gm.means_.ravel())
    np.testing.assert_allclose(fit.means, gm.means_.ravel()[order], atol=1e-6)
    np.testing.assert_allclose(fit.stds, np.sqrt(gm.covariances_.ravel()[order]), atol=1e-6)
    np.testing.assert_allclose(fit.weights, gm.weights_[order], atol=1e-5)
    assert fit.log_likelihood == pytest.approx(gm.score(e[:, None]) * e.size, rel=1e-9)


def test_em_recovers_known_bimodal_parameters() -> None:
    e = _bimodal(2000, seed=7)
    fit = stats.fit_gmm_em(e, 2, rng=1)
    assert fit.converged and not fit.floored.any()
    # Standard errors at n=2000 are below 1 mm for the means and 0.015 for the weights.
    np.testing.assert_allclose(fit.means, [0.03, 0.09], atol=0.002)
    np.testing.assert_allclose(fit.stds, [0.01, 0.01], atol=0.0015)
    np.testing.assert_allclose(fit.weights, [0.67, 0.33], atol=0.03)


def test_em_trace_starts_at_algorithm_4_initialisation_and_ends_at_fit() -> None:
    e = _bimodal(300, seed=11)
    fit = stats.fit_gmm_em(e, 2, n_init=1, rng=5)
    tr = fit.trace
    assert tr.means.shape == (fit.n_iter + 1, 2)
    np.testing.assert_allclose(tr.stds[0], [np.std(e)] * 2)  # step 3: the 1/N sample variance
    np.testing.assert_allclose(tr.weights[0], [0.5, 0.5])  # step 4: uniform weights
    assert set(np.round(tr.means[0], 12)) <= set(np.round(e, 12))  # step 2: means are data samples
    np.testing.assert_allclose(tr.means[-1], fit.means)
    assert np.all(np.diff(tr.log_likelihood) >= -1e-9)  # EM never decreases the likelihood


def test_variance_floor_stops_collapse_and_is_reported() -> None:
    # Three identical samples invite a component to collapse onto them.
    e = np.r_[np.full(3, 0.05), np.random.default_rng(2).normal(0.0, 0.01, 20)]
    fit = stats.fit_gmm_em(e, 2, rng=0)
    floor = (0.01 * np.std(e)) ** 2
    assert fit.variance_floor == pytest.approx(floor)
    assert np.all(fit.stds**2 >= floor * (1 - 1e-12))
    assert fit.floored.any()
    assert np.isfinite(fit.log_likelihood)


def test_posterior_rows_sum_to_one_and_follow_bayes() -> None:
    e = _bimodal(200, seed=4)
    fit = stats.fit_gmm_em(e, 2, rng=0)
    post = stats.posterior(e, fit)
    np.testing.assert_allclose(post.sum(axis=1), 1.0)
    joint = fit.weights * sps.norm.pdf(e[:, None], fit.means, fit.stds)
    np.testing.assert_allclose(post, joint / joint.sum(axis=1, keepdims=True), rtol=1e-9)
    assert stats.log_likelihood(e, fit) == pytest.approx(np.log(joint.sum(axis=1)).sum())


def test_bic_closed_form() -> None:
    e = _bimodal(150, seed=9)
    fit = stats.fit_gmm_em(e, 2, rng=0)
    expected = -2 * np.log((fit.weights * sps.norm.pdf(e[:, None], fit.means, fit.stds)).sum(axis=1)).sum()
    assert stats.bic(e, fit) == pytest.approx(expected + 5 * np.log(150))


def test_choose_k_bimodal_and_unimodal() -> None:
    k_bi, bic_bi = stats.choose_k(_bimodal(300, seed=5))
    assert k_bi == 2 and set(bic_bi) == {1, 2, 3, 4}
    k_uni, _ = stats.choose_k(np.random.default_rng(6).normal(0.03, 0.01, 300))
    assert k_uni == 1


def test_choose_k_skips_k_the_sample_cannot_support() -> None:
    _, bic_by_k = stats.choose_k(np.random.default_rng(0).normal(size=5))
    assert set(bic_by_k) == {1, 2}


def test_cluster_scores_kmeanspp_memberships() -> None:
    rng = np.random.default_rng(8)
    e = _bimodal(300, seed=8)
    k2 = stats.cluster_scores_kmeanspp(e, 2, rng)
    np.testing.assert_allclose(k2.scores.sum(axis=1), 1.0)
    np.testing.assert_allclose(k2.means, [0.03, 0.09], atol=0.003)
    # The sample's membership follows its side of the midpoint between the well-separated modes.
    low = e < 0.06
    assert (k2.scores[low, 0] > 0.5).mean() > 0.97 and (k2.scores[~low, 1] > 0.5).mean() > 0.97
    assert not k2.degenerate
    three = np.r_[e, np.random.default_rng(1).normal(0.2, 0.01, 150)]
    k3 = stats.cluster_scores_kmeanspp(three, 3, rng)
    np.testing.assert_allclose(k3.means, [0.03, 0.09, 0.2], atol=0.004)
    assert not k3.degenerate


def test_degenerate_rule_on_hand_made_scores() -> None:
    # Component 1 scores 0.05 for all 20 samples: negligible for 100 % -> degenerate.
    scores = np.tile([0.5, 0.05, 0.45], (20, 1))
    np.testing.assert_allclose(stats.negligible_fraction(scores, 0.1), [0.0, 1.0, 0.0])
    assert stats.is_degenerate(scores)
    # A duplicate: components 0 and 1 split one cluster 0.3 / 0.7, so component 0 never wins a sample.
    dup = np.tile([0.3, 0.7, 0.0], (20, 1))
    dup[:5] = [0.0, 0.0, 1.0]
    np.testing.assert_allclose(stats.dominant_fraction(dup), [0.0, 0.75, 0.25])
    assert stats.is_degenerate(dup)
    # A small real cluster: component 2 wins 2 of 20 samples (negligible for 90 % < 98 %) -> kept.
    small = np.tile([0.9, 0.0, 0.1], (20, 1))
    small[:, 1] = 0.0
    small[:10] = [0.0, 0.95, 0.05]
    small[:2] = [0.0, 0.0, 1.0]
    small[2:, 2] = 0.05
    small[10:, 0] = 0.95
    np.testing.assert_allclose(stats.negligible_fraction(small, 0.1), [0.5, 0.6, 0.9])
    assert not stats.is_degenerate(small)


def test_normal_mle_closed_form() -> None:
    e = np.array([0.01, 0.02, 0.04, 0.07])
    mu, sigma = stats.normal_mle(e)
    assert mu == pytest.approx(0.035)
    assert sigma == pytest.approx(np.sqrt(((e - 0.035) ** 2).sum() / 4))


def test_t_test_equals_scipy() -> None:
    e = np.random.default_rng(1).normal(0.032, 0.01, 40)
    t, p = stats.t_test(e, 0.03)
    ref = sps.ttest_1samp(e, 0.03)
    assert (t, p) == (pytest.approx(ref.statistic), pytest.approx(ref.pvalue))


def test_summarize_keys_and_values() -> None:
    e = _bimodal(300, seed=12)
    s = stats.summarize(e, mu0=0.03)
    assert s["n"] == 300
    assert s["mean"] == pytest.approx(e.mean())
    assert s["std"] == pytest.approx(e.std(ddof=1))
    assert s["median"] == pytest.approx(np.median(e))
    assert s["p95"] == pytest.approx(np.percentile(e, 95))
    assert s["max"] == pytest.approx(e.max())
    assert s["mean_ci"][0] < e.mean() < s["mean_ci"][1]
    assert s["median_ci"][0] < np.median(e) < s["median_ci"][1]
    assert s["k_best"] == 2 and len(s["gmm"]["means"]) == 2
    assert s["t_test"]["p"] == pytest.approx(sps.ttest_1samp(e, 0.03).pvalue)


def test_bootstrap_ci_covers_the_mean_at_its_rate() -> None:
    # Over many samples of n=30 from N(0.03, 0.01), the 95 % interval of the mean misses the true mean
    # in about 5 % of them (percentile bootstrap runs a little narrow at small n: allow 2-12 %).
    rng = np.random.default_rng(4)
    misses = 0
    for _ in range(200):
        lo, hi = stats.bootstrap_ci(rng.normal(0.03, 0.01, 30), "mean", n_boot=400, rng=rng)
        misses += not (lo <= 0.03 <= hi)
    assert 4 <= misses <= 24


def test_summarize_small_samples() -> None:
    assert stats.summarize(np.array([]))["mean"] is None
    one = stats.summarize(np.array([0.02, np.nan]))
    assert one["n"] == 1 and one["mean"] == pytest.approx(0.02) and one["gmm"] is None


def test_too_few_samples_raise_with_context() -> None:
    with pytest.raises(stats.StatsError) as info:
        stats.fit_gmm_em(np.array([0.1, 0.2]), 3)
    assert info.value.n == 2 and info.value.needed == 3
