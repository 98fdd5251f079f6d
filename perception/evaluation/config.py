"""Typed configuration of the evaluation study: every number it uses, with its default, in one place.

Load with :meth:`EvaluationConfig.from_toml` from a file whose ``[evaluation]`` table (or top level)
holds keys of :class:`EvaluationConfig` and sub-tables ``[evaluation.stats]``, ``[evaluation.targets]``,
``[evaluation.paper]``, ``[evaluation.figures]``; anything left out keeps its default. Read by the
project's one loader (:mod:`configkit`): unknown keys, wrong types and out-of-range values are refused
with :class:`configkit.ConfigError`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from configkit import Checked, ConfigError, from_mapping, read_toml, setting
from perception.stats import StatsConfig

METHODS: tuple[str, ...] = ("mfcm", "3dfm")


@dataclass(frozen=True)
class Targets(Checked):
    """Acceptance targets of the consistency measures (from the dataset's README)."""

    agreement_median_m: float = setting(0.01, gt=0.0, le=1.0, unit="m")  # median distance to the reference labels [m]
    agreement_worst_m: float = setting(
        0.03, gt=0.0, le=1.0, unit="m"
    )  # worst distance to the reference labels [m] (no run more than 3 cm off)
    repeatability_std_mm: float = setting(
        2.0, gt=0.0, le=1000.0, unit="mm"
    )  # std per axis on repeated identical poses [mm]
    viewpoint_rms_m: float = setting(
        0.01, gt=0.0, le=1.0, unit="m"
    )  # RMS spread of detections mapped into one frame [m]
    viewpoint_worst_m: float = setting(0.02, gt=0.0, le=1.0, unit="m")  # worst distance from their mean [m]


@dataclass(frozen=True)
class PaperNumbers(Checked):
    """What the paper reports in Section V (errors in metres)."""

    n_scenes: int = setting(105, ge=1, le=1_000_000)  # scenes the paper's statistics are drawn from
    tdfm_weights: tuple[float, ...] = setting(
        (0.67, 0.33), ge=0.0, le=1.0, min_length=1
    )  # 3DFM bimodal mixture, Figs. 8-10
    tdfm_means_m: tuple[float, ...] = setting((0.03, 0.09), ge=0.0, le=10.0, min_length=1)
    tdfm_stds_m: tuple[float, ...] = setting((0.01, 0.01), gt=0.0, le=10.0, min_length=1)
    mfcm_mean_m: float = setting(0.03, ge=0.0, le=10.0, unit="m")  # MFCM unimodal normal, Fig. 12, eqs. 5-6
    mfcm_std_m: float = setting(0.01, gt=0.0, le=10.0, unit="m")
    t_test_mu0_m: float = setting(
        0.03, ge=0.0, le=10.0, unit="m"
    )  # the paper's H0: the error's mean is 0.03 m (tested for both methods)
    t_test_alpha: float = setting(0.05, gt=0.0, lt=1.0)  # the paper's significance level

    def mixture(self, method: str) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
        """(weights, means [m], stds [m]) of the paper's error model for ``method``."""
        if method == "3dfm":
            return self.tdfm_weights, self.tdfm_means_m, self.tdfm_stds_m
        return (1.0,), (self.mfcm_mean_m,), (self.mfcm_std_m,)


@dataclass(frozen=True)
class FigureConfig(Checked):
    enabled: bool = True  # False: no PNGs (report.md then has no figure section entries)
    dpi: int = setting(120, ge=10, le=600)
    hist_bins: int = setting(0, ge=0, le=10_000)  # 0: numpy's "auto" rule
    posterior_threshold: float = setting(
        0.5, ge=0.0, le=1.0
    )  # a scan is in the high-error component when its posterior exceeds this
    trace_k: int = setting(
        2, ge=1, le=10
    )  # components of the Algorithm 4 run drawn in the trace figures (the paper's K)


@dataclass(frozen=True)
class EvaluationConfig(Checked):
    methods: tuple[str, ...] = setting(METHODS, choices=METHODS, min_length=1)
    workers: int = setting(2, ge=1, le=64)  # detector processes; 1 runs in this process
    seeds: tuple[int, ...] = setting(
        (0,), ge=0, lt=2**32, min_length=1
    )  # the detector's random seeds: every scan runs with each (the first is the seed of the paper-style
    #   tables and figures; all of them in the per-seed and all-runs figures)
    calibration_scan: int = setting(99, ge=0)  # the paper's s_1: MFCM's template scan, and the viewpoint frame
    exclude_calibration_from_errors: bool = True  # the paper's statistics start at i = 2
    sessions: tuple[tuple[int, int], ...] = setting(((0, 54), (55, 99)), ge=0)  # inclusive scan-id ranges of one setup
    # The session whose repeated-pose scans are known to be identical in the lidar frame (the README's
    # 59, 64, ..., 99): the headline repeatability. The other sessions are reported beside it.
    repeatability_session: tuple[int, int] = setting((55, 99), ge=0)
    viewpoint_session: tuple[int, int] = setting((55, 99), ge=0)  # scans whose poses to scan 99 are trustworthy
    repeat_period: int = setting(5, ge=1, le=1000)  # scans i with i % period == phase share one pose within a session
    repeat_phase: int = setting(4, ge=0, le=1000)
    thin_sample_n: int = setting(
        30, ge=0, le=1_000_000
    )  # below this many scans the report warns that the statistics are thin
    # A mixture component narrower than 2 mm is below what the detector resolves (its repeatability
    # target is 5 mm): the floor stops BIC from rewarding components fitted to a few near-equal errors.
    stats: StatsConfig = field(default_factory=lambda: StatsConfig(min_std=0.002))
    targets: Targets = field(default_factory=Targets)
    paper: PaperNumbers = field(default_factory=PaperNumbers)
    figures: FigureConfig = field(default_factory=FigureConfig)

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_stats(self.stats)

    @staticmethod
    def from_dict(data: dict[str, Any], source: str = "", prefix: str = "evaluation") -> EvaluationConfig:
        """Build from nested tables; refuses bad keys and values with ``ConfigError``."""
        return from_mapping(EvaluationConfig, data, source, prefix)

    @staticmethod
    def from_toml(path: str | Path) -> EvaluationConfig:
        """The ``[evaluation]`` table of the file (or its top level when it has none)."""
        data = read_toml(path)
        if "evaluation" in data:
            return EvaluationConfig.from_dict(data["evaluation"], str(path), "evaluation")
        return EvaluationConfig.from_dict(data, str(path), "")


# Caps on the statistics' work settings (perception.stats.StatsConfig holds their defaults): no
# configuration may make the study run for hours.
_STATS_RANGES: dict[str, tuple[float, float]] = {
    "max_iter": (1, 10_000),
    "tol": (0.0, 1.0),
    "n_init": (1, 100),
    "min_std": (0.0, 10.0),
    "min_std_rel": (0.0, 1.0),
    "seed": (0, 2**32 - 1),
    "min_samples_per_component": (1, 1000),
    "negligible_score": (0.0, 1.0),
    "almost_all": (0.0, 1.0),
    "n_bootstrap": (1, 100_000),
    "ci_level": (0.0, 1.0),
}


def _check_stats(stats: StatsConfig) -> None:
    for key, (lo, hi) in _STATS_RANGES.items():
        value = getattr(stats, key)
        if not lo <= value <= hi:
            raise ConfigError(f"stats.{key}", value, f"must lie in [{lo:g}, {hi:g}]")
    if not stats.ks or not all(1 <= k <= 10 for k in stats.ks):
        raise ConfigError("stats.ks", stats.ks, "must be a non-empty array of integers in [1, 10]")
