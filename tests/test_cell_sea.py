"""Seas by significant wave height: the JONSWAP spectrum, the vessel's RAOs, the realised motion and the
refusals of heights, periods and RAO tables that cannot make a sea."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from configkit import ConfigError, from_mapping
from mooring.cell.attempts import motion_for
from mooring.cell.config import CellConfig, sea_state
from mooring.cell.errors import CellConfigError
from mooring.cell.sea import (
    ENERGY_BAND,
    IrregularSea,
    Jonswap,
    equivalent_hs,
    irregular_sea,
    parse_hs,
    resolve_sea_state,
)
from mooring.cell.vessel import G_MPS2, RaoTable, VesselConfig, closed_form

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(("hs", "tp"), [(0.5, 3.0), (1.5, 6.0), (2.5, 7.9)])
def test_spectrum_carries_the_energy_of_its_height(hs: float, tp: float) -> None:
    spec = Jonswap(hs, tp)
    w = np.linspace(0.05, 12.0, 200_000)
    m0 = np.trapezoid(spec.density(w), w)
    assert m0 == pytest.approx(hs**2 / 16.0, rel=0.01)  # Hs = 4 sqrt(m0)
    assert w[np.argmax(spec.density(w))] == pytest.approx(2 * math.pi / tp, rel=0.002)


def test_realised_elevation_has_the_height_over_seeds() -> None:
    spec = Jonswap(1.5, 6.0)
    t = np.arange(0.0, 1800.0, 0.25)
    hs = []
    for seed in range(5):
        omega, a, phase = spec.components(64, np.random.default_rng(seed))
        lo, hi = spec.band()
        assert np.all((omega >= lo) & (omega <= hi))
        eta = (a[None, :] * np.cos(t[:, None] * omega[None, :] + phase[None, :])).sum(axis=1)
        hs.append(4.0 * eta.std())
    assert np.mean(hs) == pytest.approx(1.5, rel=0.05)
    assert np.ptp(hs) > 0.0  # the seeds are different seas


def test_closed_form_long_and_short_waves() -> None:
    v = VesselConfig(wave_heading_deg=150.0)
    w = np.array([0.02, 3.0])
    H = np.abs(closed_form(v, w))
    k = w**2 / G_MPS2
    assert H[2, 0] == pytest.approx(1.0, abs=1e-3)  # long waves: the ship heaves with the water
    assert H[4, 0] == pytest.approx(k[0] * abs(math.cos(math.radians(150.0))), rel=1e-2)  # pitch = the slope
    assert H[3, 0] == pytest.approx(v.effective_slope_factor * k[0] * 0.5, rel=1e-2)  # roll = r * slope across
    assert H[2, 1] < 0.05 and H[4, 1] < 0.01  # short waves average out over the hull
    beam = np.abs(closed_form(VesselConfig(wave_heading_deg=90.0), np.array([0.02, 3.0])))
    assert beam[4, 0] == pytest.approx(0.0, abs=1e-9) and beam[0, 0] == pytest.approx(0.0, abs=1e-9)
    assert beam[2, 1] < 0.05  # in beam seas too (the beam's average)


def test_realisation_is_seeded_and_within_its_envelope() -> None:
    sea = irregular_sea(2.5, None, VesselConfig())
    t = np.arange(0.0, 600.0, 0.05)
    a = motion_for(sea, 3).dofs(t)
    assert np.array_equal(a, motion_for(sea, 3).dofs(t))
    assert not np.allclose(a, motion_for(sea, 4).dofs(t))
    for seed in range(5):
        d = np.abs(motion_for(sea, seed).dofs(t)).max(axis=0)
        for i, name in enumerate(("surge", "sway", "heave", "roll", "pitch", "yaw")):
            assert d[i] <= getattr(sea, name).amplitude + 1e-12, (seed, name)


def test_heights_grow_the_motion() -> None:
    v = VesselConfig()
    heave = [irregular_sea(hs, None, v).heave.amplitude for hs in (0.5, 1.5, 2.5)]
    surge = [irregular_sea(hs, None, v).surge.amplitude for hs in (0.5, 1.5, 2.5)]
    assert heave[0] < heave[1] < heave[2] and surge[0] < surge[1] < surge[2]


def test_tabled_rao_is_used_and_must_cover_the_spectrum() -> None:
    w = np.linspace(0.2, 5.0, 400)
    cf = np.abs(closed_form(VesselConfig(), w))
    table = RaoTable(
        omega_radps=tuple(w),
        surge_m_per_m=tuple(cf[0]),
        sway_m_per_m=tuple(cf[1]),
        heave_m_per_m=tuple(2.0 * cf[2]),
        roll_deg_per_m=tuple(np.degrees(cf[3])),
        pitch_deg_per_m=tuple(np.degrees(cf[4])),
    )
    tabled = irregular_sea(1.5, None, VesselConfig(rao=table))
    closed = irregular_sea(1.5, None, VesselConfig())
    assert tabled.heave.amplitude == pytest.approx(2.0 * closed.heave.amplitude, rel=0.03)
    narrow = RaoTable(omega_radps=(0.9, 1.1), heave_m_per_m=(1.0, 1.0))
    with pytest.raises(CellConfigError, match="does not cover the spectrum"):
        irregular_sea(1.5, None, VesselConfig(rao=narrow))


@pytest.mark.parametrize(
    ("table", "match"),
    [
        ({"omega_radps": [1.0, 0.5]}, "increase strictly"),
        ({"omega_radps": [0.5, 1.0], "heave_m_per_m": [1.0]}, "one value per frequency"),
        ({"omega_radps": [0.5, 1.0], "heave_m_per_m": [1.0, -1.0]}, "heave_m_per_m"),
        ({"omega_radps": [0.5]}, "at least 2"),
    ],
)
def test_bad_rao_tables_are_refused(table: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        from_mapping(CellConfig, {"vessel": {"rao": table}}, "site.toml", "cell")


def test_vessel_settings_are_checked() -> None:
    with pytest.raises(ConfigError, match="cell.vessel.block_coefficient"):
        from_mapping(CellConfig, {"vessel": {"block_coefficient": 2.0}}, "site.toml", "cell")
    cfg = from_mapping(CellConfig, {"vessel": {"wave_heading_deg": 90.0}}, "site.toml", "cell")
    assert cfg.vessel.wave_heading_deg == 90.0


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("hs:", "hs:HS"),
        ("hs:abc", "hs:HS"),
        ("hs:1,2,3", "hs:HS"),
        ("hs:nan", "finite"),
        ("hs:-1", "0 < HS"),
        ("hs:0", "0 < HS"),
        ("hs:9", "0 < HS"),
        ("hs:1.5,2.0", "peak period outside"),
        ("hs:1.5,12", "peak period outside"),
        ("stormy", "is not one of"),
    ],
)
def test_bad_sea_states_are_refused(text: str, match: str) -> None:
    with pytest.raises(CellConfigError, match=match):
        resolve_sea_state(text, VesselConfig())


def test_named_states_stay_and_have_heights() -> None:
    assert resolve_sea_state("rough", VesselConfig()) is sea_state("rough")
    assert parse_hs("HS:1.5,6") == (1.5, 6.0)
    sea = resolve_sea_state("hs:1.5", VesselConfig())
    assert isinstance(sea, IrregularSea) and sea.name == "hs:1.5,6.12372"
    hs = [equivalent_hs(sea_state(n), VesselConfig()) for n in ("calm", "moderate", "rough")]
    assert hs[0] < hs[1] < hs[2]
    assert ENERGY_BAND[0] < 0.01 < 0.99 < ENERGY_BAND[1]


@pytest.mark.parametrize(
    "argv",
    [
        ["-m", "mooring.cell", "--sea-state", "hs:-1"],
        ["-m", "mooring.cell", "--sea-state", "hs:2.5,30"],
        ["-m", "mooring.cell.study", "--sea-states", "hs:1.5", "hs:x", "--seeds", "1", "--out", "{tmp}"],
        ["-m", "mooring.cell.sea", "hs:7"],
    ],
)
def test_commands_refuse_bad_seas_before_running(argv: list[str], tmp_path: Path) -> None:
    argv = [a.replace("{tmp}", str(tmp_path / "study")) for a in argv]
    done = subprocess.run([sys.executable, *argv], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr
    assert not (tmp_path / "study").exists() or not any((tmp_path / "study").iterdir())
