"""Error statistics of the paper's Section V: a univariate Gaussian mixture fitted by EM, BIC model choice,
k-means++ cluster scores, the normal MLE and the one-sample t-test.

Pure numpy/scipy/scikit-learn; nothing here knows about scans or detectors. ``e`` is always a 1-D array
of errors (the evaluation passes metres, but nothing depends on the unit).

Components of every fit are returned sorted by mean, so component 0 is the low-error one (the paper's
C_1) and the last the high-error one.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from scipy import stats as sps
from scipy.special import logsumexp

_LOG_2PI = float(np.log(2.0 * np.pi))


class StatsError(ValueError):
    """A statistic was asked of data that cannot support it."""

    def __init__(self, message: str, *, n: int, needed: int) -> None:
        super().__init__(message)
        self.n = n  # samples given
        self.needed = needed  # samples the statistic needs


@dataclass(frozen=True)
class StatsConfig:
    """Settings of Algorithm 4 and of the model choice (the one place their defaults live).

    The variance floor is ``max(min_std, min_std_rel * sample_std) ** 2``: a component whose variance
    would fall below it is held at the floor (it is "floored") instead of collapsing onto one sample,
    where the likelihood is unbounded.
    """

    max_iter: int = 500  # Algorithm 4, step 5: the fixed iteration cap
    tol: float = 1e-8  # converged when the mean per-sample log-likelihood changes less than this
    n_init: int = 10  # restarts from different random means; the best final likelihood is kept
    min_std: float = 0.0  # absolute floor on a component's standard deviation [unit of e]
    min_std_rel: float = 0.01  # floor on a component's std as a fraction of the sample std
    seed: int = 0  # seed used when no generator is given
    ks: tuple[int, ...] = (1, 2, 3, 4)  # candidate numbers of components for choose_k
    min_samples_per_component: int = 2  # choose_k skips a K with fewer than this many samples per component
    negligible_score: float = 0.1  # a k-means++ cluster score below this is "negligible"
    almost_all: float = 0.98  # ... and a component negligible for this fraction of samples is degenerate
    n_bootstrap: int = 2000  # resamples behind the confidence intervals of summarize
    ci_level: float = 0.95


DEFAULT_STATS = StatsConfig()


@dataclass(frozen=True)
class GmmTrace:
    """Parameters after each EM iteration (row 0 is the initialisation), for the paper's Figs. 8 and 9."""

    weights: np.ndarray  # (T + 1, K)
    means: np.ndarray  # (T + 1, K)
    stds: np.ndarray  # (T + 1, K)
    log_likelihood: np.ndarray  # (T + 1,) total log-likelihood of the data under each row's parameters


@dataclass(frozen=True)
class GmmFit:
    """A univariate K-component Gaussian mixture (components sorted by mean) and how EM got there."""

    weights: np.ndarray  # (K,) phi_k, sums to one
    means: np.ndarray  # (K,) mu_k
    stds: np.ndarray  # (K,) sigma_k
    log_likelihood: float  # total log-likelihood of the fitted data
    n_iter: int  # EM iterations of the kept restart
    converged: bool  # the log-likelihood test passed before max_iter
    floored: np.ndarray  # (K,) bool: the component's variance was held at the floor at the end
    variance_floor: float  # the floor used [unit of e squared]
    n_samples: int
    trace: GmmTrace = field(repr=False)

    @property
    def k(self) -> int:
        return int(self.means.shape[0])

    @property
    def n_parameters(self) -> int:
        """Free parameters: K means, K variances, K - 1 weights."""
        return 3 * self.k - 1

    def as_dict(self) -> dict[str, Any]:
        return {
            "k": self.k,
            "weights": self.weights.tolist(),
            "means": self.means.tolist(),
            "stds": self.stds.tolist(),
            "log_likelihood": float(self.log_likelihood),
            "n_iter": int(self.n_iter),
            "converged": bool(self.converged),
            "floored": self.floored.tolist(),
        }


@dataclass(frozen=True)
class ClusterScores:
    """The paper's cluster-score argument (Fig. 7): k-means++-initialised mixture memberships."""

    scores: np.ndarray  # (N, K) membership probability of each sample in each component (rows sum to one)
    weights: np.ndarray  # (K,)
    means: np.ndarray  # (K,)
    stds: np.ndarray  # (K,)
    negligible_fraction: np.ndarray  # (K,) fraction of samples whose score for the component is negligible
    dominant_fraction: np.ndarray  # (K,) fraction of samples for which the component is the most probable
    degenerate: bool  # some component carries no sample (see is_degenerate): K collapses to K - 1


def _as_samples(e: np.ndarray, needed: int, what: str) -> np.ndarray:
    x = np.asarray(e, dtype=np.float64).reshape(-1)
    x = x[np.isfinite(x)]
    if x.shape[0] < needed:
        raise StatsError(
            f"{what} needs at least {needed} finite samples but got {x.shape[0]}.", n=x.shape[0], needed=needed
        )
    return x


def _as_rng(rng: np.random.Generator | int | None, config: StatsConfig) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    return np.random.default_rng(config.seed if rng is None else rng)


def _log_joint(x: np.ndarray, weights: np.ndarray, means: np.ndarray, variances: np.ndarray) -> np.ndarray:
    """(N, K) log(phi_k N(x_i | mu_k, sigma_k)), eqs. 1-2."""
    with np.errstate(divide="ignore"):
        log_w = np.log(weights)
    d2 = (x[:, None] - means[None, :]) ** 2
    return log_w[None, :] - 0.5 * (_LOG_2PI + np.log(variances)[None, :] + d2 / variances[None, :])


def _logsumexp_rows(a: np.ndarray) -> np.ndarray:
    """Row-wise log(sum(exp(a))) for finite rows (cheaper than scipy's general version in the EM loop)."""
    m = a.max(axis=1)
    return m + np.log(np.exp(a - m[:, None]).sum(axis=1))


def _em_once(x: np.ndarray, k: int, rng: np.random.Generator, config: StatsConfig, var_floor: float) -> GmmFit:
    """One run of Algorithm 4 from one random initialisation (components in initialisation order)."""
    n = x.shape[0]
    # Algorithm 4, steps 1-4: means at K distinct random samples, every variance the sample variance
    # (1/N), uniform weights.
    means = x[rng.choice(n, size=k, replace=False)].copy()
    variances = np.full(k, max(float(np.mean((x - x.mean()) ** 2)), var_floor))
    weights = np.full(k, 1.0 / k)
    floored = np.zeros(k, dtype=bool)

    log_joint = _log_joint(x, weights, means, variances)
    log_norm = _logsumexp_rows(log_joint)
    ll = float(log_norm.sum())
    trace_w, trace_m, trace_s, trace_ll = [weights.copy()], [means.copy()], [np.sqrt(variances)], [ll]
    converged = False
    tiny = np.finfo(np.float64).tiny
    for _ in range(config.max_iter):
        # E-step (step 6, eq. 4): responsibilities gamma_ik.
        gamma = np.exp(log_joint - log_norm[:, None])
        # M-step (steps 7-9).
        nk = np.maximum(gamma.sum(axis=0), tiny)
        weights = nk / n
        means = (gamma.T @ x) / nk
        raw_var = np.einsum("ik,ik->k", gamma, (x[:, None] - means[None, :]) ** 2) / nk
        floored = raw_var < var_floor
        variances = np.where(floored, var_floor, raw_var)

        log_joint = _log_joint(x, weights, means, variances)
        log_norm = _logsumexp_rows(log_joint)
        ll_new = float(log_norm.sum())
        trace_w.append(weights)
        trace_m.append(means)
        trace_s.append(np.sqrt(variances))
        trace_ll.append(ll_new)
        done = abs(ll_new - ll) / n < config.tol
        ll = ll_new
        if done:
            converged = True
            break
    return GmmFit(
        weights=weights,
        means=means,
        stds=np.sqrt(variances),
        log_likelihood=ll,
        n_iter=len(trace_ll) - 1,
        converged=converged,
        floored=floored,
        variance_floor=var_floor,
        n_samples=n,
        trace=GmmTrace(
            weights=np.array(trace_w),
            means=np.array(trace_m),
            stds=np.array(trace_s),
            log_likelihood=np.array(trace_ll),
        ),
    )


def _sorted_by_mean(fit: GmmFit) -> GmmFit:
    """The same fit with its components (and their traces) in increasing mean."""
    order = np.argsort(fit.means, kind="stable")
    tr = fit.trace
    return replace(
        fit,
        weights=fit.weights[order],
        means=fit.means[order],
        stds=fit.stds[order],
        floored=fit.floored[order],
        trace=replace(tr, weights=tr.weights[:, order], means=tr.means[:, order], stds=tr.stds[:, order]),
    )


def fit_gmm_em(
    e: np.ndarray,
    k: int,
    *,
    max_iter: int | None = None,
    tol: float | None = None,
    n_init: int | None = None,
    rng: np.random.Generator | int | None = None,
    config: StatsConfig = DEFAULT_STATS,
) -> GmmFit:
    """Fit a K-component univariate Gaussian mixture to ``e`` by EM, as the paper's Algorithm 4.

    Each of ``n_init`` restarts initialises the means at K distinct random samples, every variance at
    the sample variance and the weights uniform, then alternates E-step (eq. 4) and M-step until the
    mean per-sample log-likelihood changes by less than ``tol`` or ``max_iter`` iterations have run.
    The restart with the highest final log-likelihood is returned with its parameter trace. Variances
    are held at ``config``'s floor rather than collapsing (see :class:`StatsConfig`); ``floored`` says
    which components ended there. ``max_iter``, ``tol`` and ``n_init``, when given, override ``config``'s
    (defaults 500, 1e-8 and 10). ``rng``: a generator, a seed, or None for ``config.seed``.
    """
    if k < 1:
        raise ValueError(f"a mixture needs at least one component, not k={k}.")
    x = _as_samples(e, max(k, 2), f"a {k}-component mixture")
    cfg = replace(
        config,
        max_iter=config.max_iter if max_iter is None else max_iter,
        tol=config.tol if tol is None else tol,
        n_init=config.n_init if n_init is None else n_init,
    )
    generator = _as_rng(rng, cfg)
    var_floor = max(cfg.min_std, cfg.min_std_rel * float(np.std(x))) ** 2
    var_floor = max(var_floor, np.finfo(np.float64).tiny)

    runs = [_em_once(x, k, generator, cfg, var_floor) for _ in range(max(1, cfg.n_init))]
    return _sorted_by_mean(max(runs, key=lambda run: run.log_likelihood))


def posterior(e: np.ndarray, fit: GmmFit) -> np.ndarray:
    """(N, K) p(C_k | e_i), eq. 4: each row sums to one. Non-finite samples give rows of NaN."""
    x = np.asarray(e, dtype=np.float64).reshape(-1)
    out = np.full((x.shape[0], fit.k), np.nan)
    ok = np.isfinite(x)
    log_joint = _log_joint(x[ok], fit.weights, fit.means, fit.stds**2)
    out[ok] = np.exp(log_joint - logsumexp(log_joint, axis=1, keepdims=True))
    return out


def mixture_pdf(x: np.ndarray, fit: GmmFit) -> tuple[np.ndarray, np.ndarray]:
    """Density of each weighted component (N, K) and of the mixture (N,) at ``x``, eq. 1."""
    comp = np.exp(_log_joint(np.asarray(x, dtype=np.float64).reshape(-1), fit.weights, fit.means, fit.stds**2))
    return comp, comp.sum(axis=1)


def log_likelihood(e: np.ndarray, fit: GmmFit) -> float:
    """Total log-likelihood of the finite samples of ``e`` under the mixture."""
    x = _as_samples(e, 1, "a log-likelihood")
    return float(logsumexp(_log_joint(x, fit.weights, fit.means, fit.stds**2), axis=1).sum())


def bic(e: np.ndarray, fit: GmmFit) -> float:
    """Bayesian information criterion ``-2 ln L + (3K - 1) ln N`` (lower is better)."""
    x = _as_samples(e, 1, "a BIC")
    return -2.0 * log_likelihood(x, fit) + fit.n_parameters * float(np.log(x.shape[0]))


def choose_k(
    e: np.ndarray,
    ks: tuple[int, ...] = DEFAULT_STATS.ks,
    *,
    rng: np.random.Generator | int | None = None,
    config: StatsConfig = DEFAULT_STATS,
) -> tuple[int, dict[int, float]]:
    """The number of components with the lowest BIC among ``ks``, and the BIC of each.

    A K needs at least ``config.min_samples_per_component`` samples per component to be considered.
    """
    x = _as_samples(e, 2, "choosing the number of components")
    generator = _as_rng(rng, config)
    bic_by_k: dict[int, float] = {}
    for k in ks:
        if x.shape[0] < config.min_samples_per_component * k:
            continue
        fit = fit_gmm_em(x, k, rng=generator, config=config)
        bic_by_k[int(k)] = bic(x, fit)
    if not bic_by_k:
        raise StatsError(
            f"no K in {tuple(ks)} can be fitted to {x.shape[0]} samples.",
            n=x.shape[0],
            needed=config.min_samples_per_component * min(ks),
        )
    return min(bic_by_k, key=bic_by_k.__getitem__), bic_by_k


def cluster_scores_kmeanspp(
    e: np.ndarray, k: int, rng: np.random.Generator | int | None = None, *, config: StatsConfig = DEFAULT_STATS
) -> ClusterScores:
    """Membership probabilities of each sample in a k-means++-initialised K-component mixture (Fig. 7).

    The mixture is sklearn's ``GaussianMixture(init_params="k-means++")``, with the variance floor of
    ``config`` added to every variance (sklearn's ``reg_covar``). ``degenerate`` applies the paper's
    argument (see :func:`is_degenerate`): some component carries no sample, so K is one too many.
    """
    from sklearn.mixture import GaussianMixture

    x = _as_samples(e, k, f"{k} cluster scores")
    seed = int(_as_rng(rng, config).integers(2**31 - 1))
    gm = GaussianMixture(
        n_components=k,
        init_params="k-means++",
        random_state=seed,
        max_iter=config.max_iter,
        tol=config.tol,
        reg_covar=max(config.min_std, config.min_std_rel * float(np.std(x))) ** 2 + 1e-12,
    )
    gm.fit(x[:, None])
    order = np.argsort(gm.means_.ravel(), kind="stable")
    scores = gm.predict_proba(x[:, None])[:, order]
    negligible = negligible_fraction(scores, config.negligible_score)
    return ClusterScores(
        dominant_fraction=dominant_fraction(scores),
        scores=scores,
        weights=gm.weights_[order],
        means=gm.means_.ravel()[order],
        stds=np.sqrt(gm.covariances_.ravel()[order]),
        negligible_fraction=negligible,
        degenerate=is_degenerate(scores, config=config),
    )


def negligible_fraction(scores: np.ndarray, negligible_score: float) -> np.ndarray:
    """(K,) fraction of samples (rows of ``scores``) whose score for each component is below the threshold."""
    return (np.asarray(scores) < negligible_score).mean(axis=0)


def dominant_fraction(scores: np.ndarray) -> np.ndarray:
    """(K,) fraction of samples for which each component has the highest score."""
    scores = np.asarray(scores)
    return np.bincount(np.argmax(scores, axis=1), minlength=scores.shape[1]) / scores.shape[0]


def is_degenerate(scores: np.ndarray, *, config: StatsConfig = DEFAULT_STATS) -> bool:
    """The paper's rule: K components are one too many when one of them carries no sample.

    A component carries no sample when its score is below ``config.negligible_score`` for almost all
    samples (at least ``config.almost_all``), or when it is the most probable component for none of
    them (a duplicate splitting another component's samples). A small but real cluster, most probable
    for a few samples, is kept.
    """
    scores = np.asarray(scores)
    if scores.shape[1] < 2:
        return False
    negligible = negligible_fraction(scores, config.negligible_score) >= config.almost_all
    never_dominant = dominant_fraction(scores) == 0.0
    return bool(np.any(negligible | never_dominant))


def normal_mle(e: np.ndarray) -> tuple[float, float]:
    """Maximum-likelihood normal parameters, eqs. 5-6: the mean and the 1/N standard deviation."""
    x = _as_samples(e, 1, "a normal fit")
    mu = float(x.mean())
    return mu, float(np.sqrt(np.mean((x - mu) ** 2)))


def t_test(e: np.ndarray, mu0: float) -> tuple[float, float]:
    """Two-sided one-sample t-test of H0: mean(e) == mu0 (scipy.stats.ttest_1samp): (t, p)."""
    x = _as_samples(e, 2, "a t-test")
    res = sps.ttest_1samp(x, mu0)
    return float(res.statistic), float(res.pvalue)


def bootstrap_ci(
    e: np.ndarray,
    statistic: str,
    *,
    n_boot: int = DEFAULT_STATS.n_bootstrap,
    level: float = DEFAULT_STATS.ci_level,
    rng: np.random.Generator | int | None = None,
) -> tuple[float, float]:
    """Percentile bootstrap interval of ``statistic`` ("mean" or "median") of ``e`` at ``level``."""
    x = _as_samples(e, 2, "a bootstrap interval")
    reducers: dict[str, Callable[..., Any]] = {"mean": np.mean, "median": np.median}
    if statistic not in reducers:
        raise ValueError(f"statistic must be one of {sorted(reducers)}, not {statistic!r}")
    generator = _as_rng(rng, DEFAULT_STATS)
    resampled = x[generator.integers(0, x.shape[0], size=(n_boot, x.shape[0]))]
    values = reducers[statistic](resampled, axis=1)
    lo, hi = np.percentile(values, [50.0 * (1.0 - level), 50.0 * (1.0 + level)])
    return float(lo), float(hi)


def summarize(
    e: np.ndarray,
    *,
    mu0: float | None = None,
    rng: np.random.Generator | int | None = None,
    config: StatsConfig = DEFAULT_STATS,
) -> dict[str, Any]:
    """Descriptive statistics, model choice and the chosen mixture of ``e`` as a JSON-ready dict.

    Keys: ``n``, ``mean``, ``std`` (sample std, ddof=1), ``sigma_mle`` (eq. 6, 1/N), ``median``,
    ``p95``, ``max``, ``mean_ci`` and ``median_ci`` (percentile bootstrap intervals at
    ``config.ci_level``), ``bic_by_k``, ``k_best``, ``gmm`` ({weights, means, stds, ...} of the K with the
    lowest BIC) and ``t_test`` ({mu0, t, p}: H0 mean(e) == ``mu0``, the paper's reported mean; testing
    against the sample mean itself would always give t = 0, p = 1). Statistics the sample is too small
    for are ``None``.
    """
    x = np.asarray(e, dtype=np.float64).reshape(-1)
    x = x[np.isfinite(x)]
    n = int(x.shape[0])
    out: dict[str, Any] = {
        "n": n,
        "mean": None,
        "std": None,
        "sigma_mle": None,
        "median": None,
        "p95": None,
        "max": None,
        "mean_ci": None,
        "median_ci": None,
        "bic_by_k": {},
        "k_best": None,
        "gmm": None,
        "t_test": None,
    }
    if n == 0:
        return out
    mu, sigma = normal_mle(x)
    out.update(
        mean=mu,
        sigma_mle=sigma,
        std=float(np.std(x, ddof=1)) if n > 1 else None,
        median=float(np.median(x)),
        p95=float(np.percentile(x, 95)),
        max=float(x.max()),
    )
    if n >= 2:
        generator = _as_rng(rng, config)
        for name in ("mean", "median"):
            out[f"{name}_ci"] = list(
                bootstrap_ci(x, name, n_boot=config.n_bootstrap, level=config.ci_level, rng=generator)
            )
        k_best, bic_by_k = choose_k(x, config.ks, rng=generator, config=config)
        fit = fit_gmm_em(x, k_best, rng=generator, config=config)
        out.update(bic_by_k={str(k): v for k, v in bic_by_k.items()}, k_best=k_best, gmm=fit.as_dict())
        if mu0 is not None:
            t, p = t_test(x, mu0)
            out["t_test"] = {"mu0": float(mu0), "t": t, "p": p}
    return out
