"""Ship motion: the tabled sea states' bounds and speeds, frames, seeds, motion files and their refusals."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from configkit import ConfigError
from mooring.cell.config import LoopConfig, TrackerConfig, sea_state
from mooring.cell.errors import CellConfigError, MotionFileError
from mooring.cell.ship import Ship, TabulatedMotion, WaveMotion

P_TOP = np.array([1.1, 0.0, -0.05])
UP = np.array([0.0, 0.0, 1.0])


def test_moderate_heave_matches_the_facts_and_stays_within_its_amplitude() -> None:
    ship = Ship(WaveMotion.from_sea_state(sea_state("moderate"), seed=0))
    t = np.arange(0.0, 200.0, 0.01)
    d = ship.motion.dofs(t)
    assert np.abs(d[:, 2]).max() <= 0.2 + 1e-12 and np.abs(d[:, 2]).max() > 0.12
    assert np.abs(d[:, 0]).max() <= 0.6 + 1e-12 and np.abs(np.degrees(d[:, 3])).max() <= 2.0 + 1e-9
    heave_speed = np.abs(np.gradient(d[:, 2], t)).max()
    assert 0.10 < heave_speed < 0.2  # the facts: about 0.16 m/s


def test_base_and_quay_poses_are_inverse_and_the_bollard_moves_opposite_to_the_ship() -> None:
    ship = Ship(WaveMotion.from_sea_state(sea_state("rough"), seed=4))
    t = np.linspace(0.0, 20.0, 7)
    assert np.allclose(ship.T_quay_base(t) @ ship.T_base_quay(t), np.eye(4), atol=1e-12)
    p, up = ship.bollard_in_base(t, P_TOP, UP)
    d = ship.motion.dofs(t)
    # roll and pitch tilt the axis, but the heave moves the head top down when the ship goes up
    assert np.allclose(np.linalg.norm(up, axis=1), 1.0)
    z_err = p[:, 2] - (P_TOP[2] - d[:, 2])
    assert np.abs(z_err).max() < 1.1 * np.sin(np.radians(4.0)) + 0.02


def test_seeds_change_the_phases_only() -> None:
    a = WaveMotion.from_sea_state(sea_state("calm"), seed=1)
    b = WaveMotion.from_sea_state(sea_state("calm"), seed=2)
    assert np.array_equal(a.amplitude, b.amplitude) and not np.array_equal(a.phase, b.phase)
    assert np.array_equal(a.phase, WaveMotion.from_sea_state(sea_state("calm"), seed=1).phase)


def test_motion_file_is_interpolated(tmp_path: Path) -> None:
    f = tmp_path / "m.csv"
    f.write_text("t_s,surge_m,sway_m,heave_m,roll_rad,pitch_rad,yaw_rad\n0,0,0,0,0,0,0\n2,0,0,0.2,0,0,0\n")
    ship = Ship(TabulatedMotion.from_csv(f))
    p, _ = ship.bollard_in_base(np.array([1.0]), P_TOP, UP)
    assert p[0] == pytest.approx(P_TOP - np.array([0.0, 0.0, 0.1]))


@pytest.mark.parametrize(
    "text, match",
    [
        ("t,a\n", "header"),
        ("t_s,surge_m,sway_m,heave_m,roll_rad,pitch_rad,yaw_rad\n0,0,0,0,0,0,0\n", "two rows"),
        ("t_s,surge_m,sway_m,heave_m,roll_rad,pitch_rad,yaw_rad\n0,0,0,x,0,0,0\n1,0,0,0,0,0,0\n", "not a number"),
        ("t_s,surge_m,sway_m,heave_m,roll_rad,pitch_rad,yaw_rad\n1,0,0,0,0,0,0\n1,0,0,0,0,0,0\n", "increase"),
        ("t_s,surge_m,sway_m,heave_m,roll_rad,pitch_rad,yaw_rad\n0,0,0,nan,0,0,0\n1,0,0,0,0,0,0\n", "NaN"),
    ],
)
def test_bad_motion_files_are_refused(tmp_path: Path, text: str, match: str) -> None:
    f = tmp_path / "m.csv"
    f.write_text(text)
    with pytest.raises(MotionFileError, match=match):
        TabulatedMotion.from_csv(f)


def test_settings_are_validated() -> None:
    with pytest.raises(CellConfigError, match="sea_state"):
        sea_state("storm")
    with pytest.raises(ConfigError, match="dt_s"):
        LoopConfig(dt_s=-0.004)
    with pytest.raises(ConfigError, match="dt_s"):
        LoopConfig(dt_s=0.05, frame_rate_hz=25.0)  # a setpoint period longer than a frame
    with pytest.raises(ConfigError, match="gate_chi2"):
        TrackerConfig(gate_chi2=float("nan"))
    with pytest.raises(ConfigError, match="reset_after_rejects"):
        TrackerConfig(reset_after_rejects=0)
    with pytest.raises(ConfigError, match="model"):
        TrackerConfig(model="kalman")  # type: ignore[arg-type]
    for period in (-6.0, 1.5, 31.0, float("nan"), float("inf")):
        with pytest.raises(ConfigError, match="wave_period_s"):
            TrackerConfig(wave_period_s=period)
    with pytest.raises(ConfigError, match="model = 'ca'"):
        TrackerConfig(model="cv", wave_period_s=6.0)
    assert TrackerConfig(wave_period_s=2.0).wave_period_s == 2.0  # the shortest accepted


def test_a_simulated_attempt_s_tracker_is_told_the_sea_s_peak_period_unless_the_site_gives_one() -> None:
    from mooring.cell.attempts import tracker_for
    from mooring.cell.sea import resolve_sea_state
    from mooring.cell.vessel import VesselConfig

    hs = resolve_sea_state("hs:1.5,5.5", VesselConfig())
    assert tracker_for(TrackerConfig(), hs).wave_period_s == 5.5
    assert tracker_for(TrackerConfig(), sea_state("rough")).wave_period_s == sea_state("rough").heave.period_s
    assert tracker_for(TrackerConfig(wave_period_s=9.0), hs).wave_period_s == 9.0  # the site's own kept
    assert tracker_for(TrackerConfig(), None).wave_period_s == 0.0  # a motion file: nothing known
    assert tracker_for(TrackerConfig(model="cv"), hs).wave_period_s == 0.0


def test_site_file_cell_section_is_read_and_refused_strictly(tmp_path: Path) -> None:
    from mooring.config import load_config

    good = tmp_path / "site.toml"
    good.write_text('[cell.loop]\nmax_hold_s = 3.0\nwindow_processing = false\n[cell.tracker]\nmodel = "cv"\n')
    cfg = load_config(good)
    assert cfg.cell.loop.max_hold_s == 3.0 and not cfg.cell.loop.window_processing and cfg.cell.tracker.model == "cv"
    for text, key in [
        ("[cell.loop]\nmax_hold_s = -1.0\n", "max_hold_s"),
        ("[cell.tracker]\ngate = 3\n", "gate"),
        ("[cell.tracker]\nwave_period_s = 1.0\n", "wave_period_s"),
    ]:
        bad = tmp_path / "bad.toml"
        bad.write_text(text)
        with pytest.raises(ConfigError, match=key):
            load_config(bad)
