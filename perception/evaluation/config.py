"""Typed configuration of the evaluation study: every number it uses, with its default, in one place.

Load with :meth:`EvaluationConfig.from_toml` from a file whose ``[evaluation]`` table (or top level)
holds keys of :class:`EvaluationConfig` and sub-tables ``[evaluation.stats]``, ``[evaluation.targets]``,
``[evaluation.paper]``, ``[evaluation.figures]``; anything left out keeps its default.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from perception.stats import StatsConfig

METHODS: tuple[str, ...] = ("mfcm", "3dfm")


@dataclass(frozen=True)
class Targets:
    """Acceptance targets of the consistency measures (from the dataset's README)."""

    agreement_median_m: float = 0.02  # median distance to the reference labels [m]
    agreement_worst_m: float = 0.04  # worst distance to the reference labels [m]
    repeatability_std_mm: float = 5.0  # std per axis on repeated identical poses [mm]
    viewpoint_rms_m: float = 0.012  # RMS spread of detections mapped into one frame [m]
    viewpoint_worst_m: float = 0.03  # worst distance from their mean [m]


@dataclass(frozen=True)
class PaperNumbers:
    """What the paper reports in Section V (errors in metres)."""

    n_scenes: int = 105  # scenes the paper's statistics are drawn from
    tdfm_weights: tuple[float, ...] = (0.67, 0.33)  # 3DFM bimodal mixture, Figs. 8-10
    tdfm_means_m: tuple[float, ...] = (0.03, 0.09)
    tdfm_stds_m: tuple[float, ...] = (0.01, 0.01)
    mfcm_mean_m: float = 0.03  # MFCM unimodal normal, Fig. 12, eqs. 5-6
    mfcm_std_m: float = 0.01
    t_test_mu0_m: float = 0.03  # the paper's H0: the error's mean is 0.03 m (tested for both methods)
    t_test_alpha: float = 0.05  # the paper's significance level

    def mixture(self, method: str) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
        """(weights, means [m], stds [m]) of the paper's error model for ``method``."""
        if method == "3dfm":
            return self.tdfm_weights, self.tdfm_means_m, self.tdfm_stds_m
        return (1.0,), (self.mfcm_mean_m,), (self.mfcm_std_m,)


@dataclass(frozen=True)
class FigureConfig:
    enabled: bool = True  # False: no PNGs (report.md then has no figure section entries)
    dpi: int = 120
    hist_bins: int = 0  # 0: numpy's "auto" rule
    posterior_threshold: float = 0.5  # a scan is in the high-error component when its posterior exceeds this
    trace_k: int = 2  # components of the Algorithm 4 run drawn in the trace figures (the paper's K)


@dataclass(frozen=True)
class EvaluationConfig:
    methods: tuple[str, ...] = METHODS
    workers: int = 2  # detector processes; 1 runs in this process
    calibration_scan: int = 99  # the paper's s_1: MFCM's template scan, and the viewpoint frame
    exclude_calibration_from_errors: bool = True  # the paper's statistics start at i = 2
    sessions: tuple[tuple[int, int], ...] = ((0, 54), (55, 99))  # inclusive scan-id ranges of one setup
    # The session whose repeated-pose scans are known to be identical in the lidar frame (the README's
    # 59, 64, ..., 99): the headline repeatability. The other sessions are reported beside it.
    repeatability_session: tuple[int, int] = (55, 99)
    viewpoint_session: tuple[int, int] = (55, 99)  # scans whose poses to scan 99 are trustworthy
    repeat_period: int = 5  # scans i with i % period == phase share one pose within a session
    repeat_phase: int = 4
    thin_sample_n: int = 30  # below this many scans the report warns that the statistics are thin
    # A mixture component narrower than 2 mm is below what the detector resolves (its repeatability
    # target is 5 mm): the floor stops BIC from rewarding components fitted to a few near-equal errors.
    stats: StatsConfig = field(default_factory=lambda: StatsConfig(min_std=0.002))
    targets: Targets = field(default_factory=Targets)
    paper: PaperNumbers = field(default_factory=PaperNumbers)
    figures: FigureConfig = field(default_factory=FigureConfig)

    @staticmethod
    def from_dict(data: dict[str, Any]) -> EvaluationConfig:
        """Build from nested tables; unknown keys raise ``ValueError`` naming them."""
        return _build(EvaluationConfig, data, "evaluation")

    @staticmethod
    def from_toml(path: str | Path) -> EvaluationConfig:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
        return EvaluationConfig.from_dict(data.get("evaluation", data))


def _tupled(value: Any) -> Any:
    return tuple(_tupled(v) for v in value) if isinstance(value, list) else value


def _build(cls: type, data: dict[str, Any], where: str) -> Any:
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(data) - set(fields)
    if unknown:
        raise ValueError(f"config [{where}] has unknown keys: {sorted(unknown)}")
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        default = getattr(cls(), name)
        if dataclasses.is_dataclass(default):
            kwargs[name] = _build(type(default), value, f"{where}.{name}")
        else:
            kwargs[name] = _tupled(value)
    return cls(**kwargs)
