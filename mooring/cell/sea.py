"""Irregular seas by significant wave height: a JONSWAP spectrum through the moored vessel's RAOs.

``--sea-state hs:HS[,TP]`` names a sea by its significant wave height ``HS`` [m] and peak period ``TP``
[s] (default ``5 sqrt(HS)``, the longest period for which a JONSWAP sea with gamma = 3.3 is the DNV
model). The wave elevation is a sum of ``N`` components at equal-energy frequencies of the spectrum
(each frequency jittered within its band and given a random phase from the seed, so a realisation never
repeats within an attempt); each of the ship's six degrees of freedom responds to each component by the
vessel's complex RAO (:mod:`mooring.cell.vessel`). The slow surge, sway and yaw of a ship on its lines
are added as narrow bands at the mooring's natural periods, their peaks growing with ``HS^2``.

Spectrum (DNV-RP-C205, sec. 3.5.5): ``S(w) = A_g S_PM(w) g^exp(-(w - wp)^2 / (2 s^2 wp^2))`` with the
Pierson-Moskowitz ``S_PM(w) = 5/16 HS^2 wp^4 w^-5 exp(-5/4 (w/wp)^-4)``, ``A_g = 1 - 0.287 ln(g)``,
``s = 0.07`` below the peak and ``0.09`` above, ``wp = 2 pi / TP``; supported for
``3.6 <= TP / sqrt(HS) <= 5`` (below: steeper than seas that exist; above: a swell, not this spectrum).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mooring.cell.config import DofMotion, SeaState, sea_state
from mooring.cell.errors import CellConfigError
from mooring.cell.ship import DOFS, WaveMotion
from mooring.cell.vessel import VesselConfig

GAMMA = 3.3  # the JONSWAP peak enhancement of the seas (DNV's mean for the North Sea)
HS_MAX_M = 6.0  # beyond any operation at a quay
TP_PER_SQRT_HS = (3.6, 5.0)  # DNV-RP-C205's range of TP / sqrt(HS) for a JONSWAP sea [s/sqrt(m)]
N_COMPONENTS = 64  # wave components of one realisation
ENERGY_BAND = (0.005, 0.995)  # the share of the spectrum's energy realised (and that the RAOs must cover)
ENVELOPE_SIGMAS = 4.0  # a DoF's stated "peak" in an irregular sea: 4 standard deviations (exceeded by
# a Rayleigh-distributed wave crest with probability exp(-8) = 3e-4)


@dataclass(frozen=True)
class Jonswap:
    """The JONSWAP wave spectrum of significant height ``hs_m`` [m], peak period ``tp_s`` [s], ``gamma``."""

    hs_m: float
    tp_s: float
    gamma: float = GAMMA

    def __post_init__(self) -> None:
        if not (math.isfinite(self.hs_m) and 0.0 < self.hs_m <= HS_MAX_M):
            raise CellConfigError("sea_state", f"hs:{self.hs_m:g}", f"needs 0 < HS <= {HS_MAX_M:g} m")
        lo, hi = (f * math.sqrt(self.hs_m) for f in TP_PER_SQRT_HS)
        if not (math.isfinite(self.tp_s) and lo - 1e-9 <= self.tp_s <= hi + 1e-9):
            raise CellConfigError(
                "sea_state",
                f"hs:{self.hs_m:g},{self.tp_s:g}",
                f"has a peak period outside what the JONSWAP spectrum supports for HS = {self.hs_m:g} m "
                f"({lo:.2f} to {hi:.2f} s, 3.6 to 5 times sqrt(HS))",
            )

    @property
    def omega_peak(self) -> float:
        """The peak frequency [rad/s]."""
        return 2.0 * math.pi / self.tp_s

    def density(self, omega_radps: np.ndarray) -> np.ndarray:
        """The spectral density S(w) [m^2 s/rad] at ``omega_radps`` (> 0) [rad/s]."""
        w = np.asarray(omega_radps, dtype=float)
        wp = self.omega_peak
        pm = 5.0 / 16.0 * self.hs_m**2 * wp**4 * w**-5.0 * np.exp(-1.25 * (w / wp) ** -4.0)
        s = np.where(w <= wp, 0.07, 0.09)
        return (1.0 - 0.287 * math.log(self.gamma)) * pm * self.gamma ** np.exp(-((w - wp) ** 2) / (2 * s**2 * wp**2))

    def _cumulative(self) -> tuple[np.ndarray, np.ndarray]:
        """A fine frequency grid [rad/s] and the spectrum's energy below each point, normalised to 1."""
        wp = self.omega_peak
        w = np.linspace(0.3 * wp, 6.0 * wp, 6000)
        S = self.density(w)
        c = np.concatenate([[0.0], np.cumsum(0.5 * (S[1:] + S[:-1]) * np.diff(w))])
        return w, c / c[-1]

    def band(self) -> tuple[float, float]:
        """The frequencies [rad/s] between which lies all but ``ENERGY_BAND``'s tails of the energy."""
        w, c = self._cumulative()
        lo, hi = np.interp(ENERGY_BAND, c, w)
        return float(lo), float(hi)

    def components(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``n`` wave components: frequencies [rad/s] at equal-energy bands (jittered within each),
        amplitudes [m] (each carrying its band's energy, ``sqrt(2 m0 / n)`` with ``m0 = HS^2/16``) and
        random phases [rad]."""
        w, c = self._cumulative()
        edges = np.interp(np.linspace(*ENERGY_BAND, n + 1), c, w)
        omega = edges[:-1] + rng.uniform(0.0, 1.0, n) * np.diff(edges)
        m0 = self.hs_m**2 / 16.0
        amplitude = np.full(n, math.sqrt(2.0 * m0 / n))
        return omega, amplitude, rng.uniform(0.0, 2.0 * math.pi, n)


@dataclass(frozen=True, kw_only=True)
class IrregularSea(SeaState):
    """A sea given by its wave height: ``spectrum`` through ``vessel``. Its six ``DofMotion`` are the
    statistical envelope (``ENVELOPE_SIGMAS`` standard deviations of each DoF's response, at its mean
    period), for what needs a bound (the start pose's clearance); the motion itself is :meth:`realise`."""

    spectrum: Jonswap
    vessel: VesselConfig = field(default_factory=VesselConfig)

    def realise(self, seed: int) -> WaveMotion:
        """The ship's motion of this sea for ``seed``: the wave components through the RAOs, plus the
        slow drift (three sinusoids per DoF around its natural period, random phases)."""
        rng = np.random.default_rng(seed)
        omega, a, phase = self.spectrum.components(N_COMPONENTS, rng)
        H = self.vessel.response(omega)  # (6, n)
        amp = np.abs(H) * a[None, :]
        ph = phase[None, :] + np.angle(H)
        drift_amp, drift_w = slow_drift(self.vessel, self.spectrum.hs_m)
        drift_phase = rng.uniform(0.0, 2.0 * math.pi, drift_amp.shape)
        # sin() convention of WaveMotion: elevation a cos(wt + p) = a sin(wt + p + pi/2)
        return WaveMotion(
            np.hstack([amp, drift_amp]),
            np.hstack([np.broadcast_to(omega, amp.shape), drift_w]),
            np.hstack([ph + math.pi / 2.0, drift_phase]),
        )


_DRIFT_FACTORS = np.array([0.85, 1.0, 1.2])
_DRIFT_WEIGHTS = np.array([0.25, 0.5, 0.25])


def slow_drift(vessel: VesselConfig, hs_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The slow motion on the lines: amplitudes (6, 3) [m | rad] and frequencies (6, 3) [rad/s]; surge,
    sway and yaw only, each a narrow band of three sinusoids whose peak is the vessel's figure times Hs^2."""
    peak = np.zeros(6)
    period = np.full(6, 60.0)
    peak[0], period[0] = vessel.surge_drift_m_per_m2 * hs_m**2, vessel.surge_period_s
    peak[1], period[1] = vessel.sway_drift_m_per_m2 * hs_m**2, vessel.sway_period_s
    peak[5], period[5] = math.radians(vessel.yaw_drift_deg_per_m2) * hs_m**2, vessel.yaw_period_s
    amp = peak[:, None] * _DRIFT_WEIGHTS[None, :]
    return amp, 2.0 * math.pi / (period[:, None] * _DRIFT_FACTORS[None, :])


def response_stats(vessel: VesselConfig, spectrum: Jonswap) -> tuple[np.ndarray, np.ndarray]:
    """Each DoF's first-order standard deviation (6,) [m | rad] and mean period (6,) [s] (m0/m1)."""
    lo, hi = spectrum.band()
    w = np.linspace(lo, hi, 2000)
    S = spectrum.density(w)[None, :] * np.abs(vessel.response(w)) ** 2
    m0 = np.trapezoid(S, w, axis=1)
    m1 = np.trapezoid(S * w[None, :], w, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        period = np.where(m1 > 0.0, 2.0 * math.pi * m0 / np.where(m1 > 0.0, m1, 1.0), spectrum.tp_s)
    return np.sqrt(m0), period


def irregular_sea(hs_m: float, tp_s: float | None, vessel: VesselConfig, sensor_rate_hz: float = 10.0) -> IrregularSea:
    """The sea ``hs:HS[,TP]`` for ``vessel``; ``CellConfigError`` for a height or period out of range, or
    a vessel whose RAO table does not cover the spectrum's frequencies."""
    if tp_s is None and math.isfinite(hs_m) and hs_m > 0.0:
        tp_s = TP_PER_SQRT_HS[1] * math.sqrt(hs_m)
    spectrum = Jonswap(hs_m, float("nan") if tp_s is None else tp_s)
    lo, hi = spectrum.band()
    span = vessel.covers(lo, hi)
    if span is not None:
        raise CellConfigError(
            "vessel.rao.omega_radps",
            f"{span[0]:g}..{span[1]:g}",
            f"does not cover the spectrum of hs:{hs_m:g},{spectrum.tp_s:g} ({lo:.3f} to {hi:.3f} rad/s)",
        )
    sigma, period = response_stats(vessel, spectrum)
    drift_amp, drift_w = slow_drift(vessel, hs_m)
    peak = ENVELOPE_SIGMAS * sigma + drift_amp.sum(axis=1)
    period = np.where(drift_amp.sum(axis=1) > 0.0, 2.0 * math.pi / drift_w[:, 1], period)
    dof = {name: DofMotion(float(peak[i]), float(period[i])) for i, name in enumerate(DOFS)}
    return IrregularSea(
        name=f"hs:{hs_m:g},{spectrum.tp_s:g}",
        sensor_rate_hz=sensor_rate_hz,
        spectrum=spectrum,
        vessel=vessel,
        **dof,
    )


def resolve_sea_state(text: str, vessel: VesselConfig) -> SeaState:
    """The sea state named ``text``: a tabled one (``calm``, ``moderate``, ``rough``) or ``hs:HS[,TP]``
    through ``vessel``; ``CellConfigError`` naming what is wrong otherwise."""
    if text.lower().startswith("hs:"):
        return irregular_sea(*parse_hs(text), vessel)
    return sea_state(text)


def parse_hs(text: str) -> tuple[float, float | None]:
    """``"hs:HS[,TP]"`` as (HS [m], TP [s] or None); ``CellConfigError`` if it is not of that form."""
    body = text[3:] if text.lower().startswith("hs:") else None
    parts = body.split(",") if body is not None else []
    try:
        if not 1 <= len(parts) <= 2:
            raise ValueError(text)
        values = [float(p) for p in parts]
    except ValueError:
        raise CellConfigError(
            "sea_state", text, "must be calm, moderate, rough or hs:HS[,TP] (metres, seconds)"
        ) from None
    if not all(math.isfinite(v) for v in values):
        raise CellConfigError("sea_state", text, "needs finite numbers")
    return values[0], (values[1] if len(values) == 2 else None)


def equivalent_hs(named: SeaState, vessel: VesselConfig) -> float:
    """The significant height [m] of the irregular sea (TP at its default) whose heave envelope equals the
    tabled state's heave peak for ``vessel`` (bisection; HS_MAX_M if even that sea heaves less)."""
    lo, hi = 0.05, HS_MAX_M
    if irregular_sea(hi, None, vessel).heave.amplitude < named.heave.amplitude:
        return HS_MAX_M
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if irregular_sea(mid, None, vessel).heave.amplitude < named.heave.amplitude:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def main(argv: list[str] | None = None) -> int:
    """``python -m mooring.cell.sea [SEA ...] [--config FILE]``: each sea's envelope for the site's vessel,
    and the height each tabled state corresponds to."""
    import argparse
    import sys

    from mooring.config import ConfigFileError, load_config

    p = argparse.ArgumentParser(prog="python -m mooring.cell.sea", description=main.__doc__)
    p.add_argument(
        "seas", nargs="*", default=["hs:0.5", "hs:1.5", "hs:2.5"], help="calm | moderate | rough | hs:HS[,TP]"
    )
    p.add_argument("--config", default=None, help="site configuration (default config/mooring.toml)")
    args = p.parse_args(argv)
    try:
        vessel = load_config(args.config).cell.vessel
        seas = [resolve_sea_state(s, vessel) for s in args.seas]
    except (ConfigFileError, CellConfigError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"vessel   {vessel.name}, waves {vessel.wave_heading_deg:g} deg off the bow's heading (180 head seas)")
    print(
        f"{'sea':16s} {'surge':>7s} {'sway':>7s} {'heave':>7s} {'roll':>6s} {'pitch':>6s} {'yaw':>6s}  [m, deg; peaks]"
    )
    for sea in seas:
        d = [getattr(sea, n).amplitude for n in DOFS]
        print(
            f"{sea.name:16s} {d[0]:7.3f} {d[1]:7.3f} {d[2]:7.3f} " + " ".join(f"{math.degrees(v):6.2f}" for v in d[3:])
        )
    from mooring.cell.config import SEA_STATES

    for name, named in SEA_STATES.items():
        print(
            f"{name:9s} heave peak {named.heave.amplitude:.2f} m ~ HS {equivalent_hs(named, vessel):.2f} m for this vessel"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
