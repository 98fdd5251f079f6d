"""The moored vessel's response to waves: its RAOs (response amplitude operators) per unit wave amplitude.

A vessel is stated in the site file's ``[cell.vessel]`` by its main particulars; its first-order RAOs
come from closed-form expressions for a box-shaped, homogeneously loaded hull at zero speed, unless the
file gives a table of its own (``[cell.vessel.rao]``, e.g. from a panel code or model tests).

Closed form (the stated assumptions; source: J. Juncher Jensen, A. E. Mansour, A. S. Olsen, *Estimation
of ship motions using closed-form expressions*, Ocean Engineering 31 (2004) 61-85, at zero forward
speed, deep water):

- heave and pitch: the box of the ship's length ``L`` and draught ``T`` whose breadth is ``Cb * B`` (the
  same displacement), with the wave numbers ``k = w^2/g`` and ``k_e = |k cos(beta)|``:
  heave ``= eta * F``, pitch ``= eta * G`` [rad/m], where ``eta = 1/sqrt((1 - 2kT)^2 + (A^2/(kB))^2)``,
  ``A = 2 sin(kB/2) exp(-kT)``, ``f = sqrt((1 - kT)^2 + (A^2/(kB))^2)``, ``kappa = exp(-k_e T)``,
  ``sigma = k_e L/2``, ``F = kappa f sin(sigma)/sigma``, ``G = kappa f (6/L)(1/sigma)(sin(sigma)/sigma -
  cos(sigma))``. Long waves: heave 1, pitch the wave slope along the ship ``k_e``. Our addition: both
  times the wave averaged across the beam, ``|sinc(k B sin(beta)/2)|`` (the paper's expressions average
  along the length only, so in beam seas their heave would not fall off in short waves).
- roll: a damped oscillator of natural period ``T4`` and damping ratio ``zeta4`` excited by the effective
  wave slope ``r * k * |sin(beta)|`` (``r``: the effective-slope coefficient of the intact-stability
  weather criterion, about 0.7-1.0); long waves: the ship follows the slope.
- surge and sway: the hull follows the water particles' horizontal orbit, averaged over its length
  (surge, ``|cos(beta)|``) or breadth (sway, ``|sin(beta)|``) and attenuated by ``exp(-kT/2)`` (half the
  draught); the lines do not restrain first-order motion. First-order yaw is neglected.

Phases relative to the wave elevation at midship: heave and surge/sway as the oscillator's (the water
pushes in phase), pitch and roll a quarter period ahead (they follow the slope). ``beta`` is the waves'
heading relative to the ship: 180 deg head seas, 90 deg beam seas (waves across the ship, towards the
quay: the worst case for roll and sway).

The slow motion on the lines (surge, sway, yaw at the mooring's natural periods, driven by the waves'
second-order drift, so growing with ``Hs^2``) is stated separately (``surge_drift_m_per_m2`` ...).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from configkit import Checked, ConfigError, setting

G_MPS2 = 9.81  # gravity [m/s^2]
DOFS = ("surge", "sway", "heave", "roll", "pitch", "yaw")


@dataclass(frozen=True)
class RaoTable(Checked):
    """RAO amplitudes tabled against wave frequency; site file ``[cell.vessel.rao]``.

    ``omega_radps`` (strictly increasing) [rad/s]; ``surge_m_per_m``, ``sway_m_per_m``, ``heave_m_per_m``
    [m per m of wave amplitude]; ``roll_deg_per_m``, ``pitch_deg_per_m``, ``yaw_deg_per_m`` [deg per m];
    each of the same length (a DoF left empty is taken as 0). Phases follow the closed form's convention
    (module docstring). Between table points amplitudes are linear; outside the table there is no
    answer: a spectrum whose energy lies outside it is refused.
    """

    omega_radps: tuple[float, ...] = setting(min_length=2, gt=0.0, le=20.0, unit="rad/s")
    surge_m_per_m: tuple[float, ...] = setting((), ge=0.0, le=10.0, unit="m/m")
    sway_m_per_m: tuple[float, ...] = setting((), ge=0.0, le=10.0, unit="m/m")
    heave_m_per_m: tuple[float, ...] = setting((), ge=0.0, le=10.0, unit="m/m")
    roll_deg_per_m: tuple[float, ...] = setting((), ge=0.0, le=90.0, unit="deg/m")
    pitch_deg_per_m: tuple[float, ...] = setting((), ge=0.0, le=90.0, unit="deg/m")
    yaw_deg_per_m: tuple[float, ...] = setting((), ge=0.0, le=90.0, unit="deg/m")

    def __post_init__(self) -> None:
        super().__post_init__()
        if any(b <= a for a, b in zip(self.omega_radps, self.omega_radps[1:])):
            raise ConfigError("omega_radps", self.omega_radps, "must increase strictly")
        for dof in DOFS:
            key = self._key(dof)
            values = getattr(self, key)
            if values and len(values) != len(self.omega_radps):
                raise ConfigError(key, values, f"must have one value per frequency ({len(self.omega_radps)})")

    @staticmethod
    def _key(dof: str) -> str:
        return f"{dof}_m_per_m" if dof in ("surge", "sway", "heave") else f"{dof}_deg_per_m"

    def amplitudes(self, omega_radps: np.ndarray) -> np.ndarray:
        """(6, n) amplitudes at ``omega_radps`` (n,) [m/m | rad/m]; the frequencies must lie in the table."""
        w = np.asarray(omega_radps, dtype=float)
        grid = np.asarray(self.omega_radps)
        out = np.zeros((len(DOFS), len(w)))
        for i, dof in enumerate(DOFS):
            values = getattr(self, self._key(dof))
            if values:
                amp = np.interp(w, grid, np.asarray(values, dtype=float))
                out[i] = amp if i < 3 else np.radians(amp)
        return out


@dataclass(frozen=True)
class VesselConfig(Checked):
    """The moored vessel; site file ``[cell.vessel]``. Lengths [m], periods [s], angles [deg].

    ``name`` and ``source`` say what vessel this is and where its figures come from. Main particulars:
    ``length_m`` between perpendiculars, ``beam_m``, ``draft_m``, ``block_coefficient``; roll:
    ``roll_period_s`` (natural), ``roll_damping_ratio``, ``effective_slope_factor`` (module docstring);
    ``wave_heading_deg``: the waves' direction relative to the ship (180 head seas, 90 beam seas).
    Slow motion on the lines (peak amplitude per Hs^2 at the mooring's natural periods):
    ``surge_drift_m_per_m2`` [m/m^2], ``sway_drift_m_per_m2`` [m/m^2], ``yaw_drift_deg_per_m2``
    [deg/m^2], with ``surge_period_s``, ``sway_period_s``, ``yaw_period_s``. ``rao``: a table that
    replaces the closed form (absent: closed form).
    """

    name: str = "generic 120 m general-cargo ship"
    source: str = (
        "stated assumptions: main particulars of a 120 m general-cargo ship (L 120, B 20, T 7 m, Cb 0.70, "
        "roll period 12 s, 5 % damping); RAOs by the closed-form expressions of Jensen, Mansour and Olsen "
        "(Ocean Eng. 31, 2004); slow drift scaled so that Hs 2.5 m gives the 1 m surge measured at a "
        "swell-exposed terminal (de Bont et al. 2010) at 90 s"
    )
    length_m: float = setting(120.0, ge=10.0, le=500.0, unit="m")
    beam_m: float = setting(20.0, ge=2.0, le=80.0, unit="m")
    draft_m: float = setting(7.0, ge=0.5, le=30.0, unit="m")
    block_coefficient: float = setting(0.70, ge=0.3, le=1.0)
    roll_period_s: float = setting(12.0, ge=2.0, le=60.0, unit="s")
    roll_damping_ratio: float = setting(0.05, gt=0.0, le=1.0)
    effective_slope_factor: float = setting(0.8, gt=0.0, le=1.5)
    wave_heading_deg: float = setting(150.0, ge=0.0, le=180.0, unit="deg")
    surge_drift_m_per_m2: float = setting(0.16, ge=0.0, le=2.0, unit="m/m^2")
    sway_drift_m_per_m2: float = setting(0.06, ge=0.0, le=2.0, unit="m/m^2")
    yaw_drift_deg_per_m2: float = setting(0.08, ge=0.0, le=5.0, unit="deg/m^2")
    surge_period_s: float = setting(90.0, ge=10.0, le=600.0, unit="s")
    sway_period_s: float = setting(60.0, ge=10.0, le=600.0, unit="s")
    yaw_period_s: float = setting(60.0, ge=10.0, le=600.0, unit="s")
    rao: RaoTable | None = None

    def response(self, omega_radps: np.ndarray) -> np.ndarray:
        """Complex RAOs (6, n) at the wave frequencies ``omega_radps`` (n,) [rad/s]: per unit wave amplitude,
        [m/m] for surge, sway, heave and [rad/m] for roll, pitch, yaw; the argument is the phase against
        the wave elevation at midship. From the table if the vessel has one, else the closed form."""
        w = np.asarray(omega_radps, dtype=float)
        if self.rao is not None:
            phase = closed_form_phases(self, w)
            return self.rao.amplitudes(w) * np.exp(1j * phase)
        return closed_form(self, w)

    def covers(self, omega_lo: float, omega_hi: float) -> tuple[float, float] | None:
        """None if the RAOs answer for every frequency in [omega_lo, omega_hi] [rad/s], else the table's span."""
        if self.rao is None:
            return None
        lo, hi = self.rao.omega_radps[0], self.rao.omega_radps[-1]
        return None if (lo <= omega_lo and omega_hi <= hi) else (lo, hi)


def _oscillator(ratio: np.ndarray, zeta: float | np.ndarray) -> np.ndarray:
    """The damped oscillator's complex gain 1 / (1 - r^2 + 2 i zeta r) at frequency ratios ``ratio``."""
    return 1.0 / (1.0 - ratio**2 + 2j * zeta * ratio)


def _sinc(x: np.ndarray) -> np.ndarray:
    return np.sinc(x / np.pi)  # sin(x)/x, 1 at 0


def closed_form(vessel: VesselConfig, omega_radps: np.ndarray) -> np.ndarray:
    """The closed-form complex RAOs (6, n) of ``vessel`` (module docstring) at ``omega_radps`` (n,) [rad/s]."""
    w = np.asarray(omega_radps, dtype=float)
    beta = math.radians(vessel.wave_heading_deg)
    L, T = vessel.length_m, vessel.draft_m
    B = vessel.block_coefficient * vessel.beam_m
    k = w**2 / G_MPS2
    k_e = np.abs(k * math.cos(beta))
    A = 2.0 * np.sin(k * B / 2.0) * np.exp(-k * T)
    damp = A**2 / (k * B)
    f = np.sqrt((1.0 - k * T) ** 2 + damp**2)
    kappa = np.exp(-k_e * T)
    sigma = k_e * L / 2.0
    # (sin s/s - cos s)/s -> s/3 for small s: written so that it stays exact near 0
    sig_safe = np.where(sigma > 1e-6, sigma, 1.0)
    pitch_shape = np.where(sigma > 1e-6, (_sinc(sigma) - np.cos(sigma)) / sig_safe, sigma / 3.0)
    across = np.abs(_sinc(k * abs(math.sin(beta)) * vessel.beam_m / 2.0))  # the wave averaged over the beam
    F = kappa * f * _sinc(sigma) * across
    Gp = kappa * f * (6.0 / L) * pitch_shape * across
    # heave/pitch: resonant where 1 - 2kT = 0 (w = sqrt(g/2T)), damped by the radiated waves (|osc| = eta)
    osc = 1.0 / (1.0 - 2.0 * k * T + 1j * damp)
    heave = F * osc
    pitch = Gp * osc * 1j
    w4 = 2.0 * math.pi / vessel.roll_period_s
    roll_gain = _oscillator(w / w4, vessel.roll_damping_ratio)
    roll = vessel.effective_slope_factor * k * abs(math.sin(beta)) * roll_gain * 1j
    att = np.exp(-k * T / 2.0)
    surge = abs(math.cos(beta)) * att * np.abs(_sinc(k_e * L / 2.0)) + 0j
    sway = abs(math.sin(beta)) * att * across + 0j
    yaw = np.zeros_like(w) + 0j
    return np.stack([surge, sway, heave, roll, pitch, yaw])


def closed_form_phases(vessel: VesselConfig, omega_radps: np.ndarray) -> np.ndarray:
    """The closed form's phases (6, n) [rad], used with a tabled vessel's amplitudes."""
    return np.angle(closed_form(vessel, omega_radps))
