"""The cell's settings: typed, frozen, validated on construction (a bad value never reaches the loop).

``SEA_STATES`` are the scenarios of ``../shared/docs/ship-and-sensor-facts.md`` (heave, surge, sway,
roll as tabled; pitch and yaw are not tabled there and are our inference: pitch a quarter of the roll at
0.8 of its period, yaw 0.1/0.3/0.5 deg with the long waves). ``TrackerConfig`` tunes the Kalman filter,
``LoopConfig`` the 4 ms loop (rates, latencies, gates, margins, timeouts).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Literal

from configkit import Checked, ConfigError, setting
from mooring.cell.errors import CellConfigError
from mooring.cell.vessel import VesselConfig


def _positive(obj: Any, *keys: str) -> None:
    for key in keys:
        value = getattr(obj, key)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
            raise CellConfigError(key, value, "must be a positive finite number")


def _non_negative(obj: Any, *keys: str) -> None:
    for key in keys:
        value = getattr(obj, key)
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
            raise CellConfigError(key, value, "must be a non-negative finite number")


@dataclass(frozen=True)
class DofMotion:
    """One degree of freedom of the ship: peak ``amplitude`` ([m] or [rad]) at ``period_s`` [s]."""

    amplitude: float
    period_s: float

    def __post_init__(self) -> None:
        _non_negative(self, "amplitude")
        _positive(self, "period_s")


@dataclass(frozen=True)
class SeaState:
    """A moored ship's motion at the quay; translations [m], rotations [rad] (peaks), periods [s].

    surge: along the ship (= along the quay edge), sway: across, heave: up; roll about the ship's long
    axis, pitch about the transverse axis, yaw about the vertical.
    """

    name: str
    surge: DofMotion
    sway: DofMotion
    heave: DofMotion
    roll: DofMotion
    pitch: DofMotion
    yaw: DofMotion
    sensor_rate_hz: float = 10.0

    def __post_init__(self) -> None:
        _positive(self, "sensor_rate_hz")


def _sea(name: str, heave: tuple, surge: tuple, sway: tuple, roll_deg: tuple, yaw_deg: float) -> SeaState:
    r = math.radians
    return SeaState(
        name,
        surge=DofMotion(*surge),
        sway=DofMotion(*sway),
        heave=DofMotion(*heave),
        roll=DofMotion(r(roll_deg[0]), roll_deg[1]),
        pitch=DofMotion(r(roll_deg[0] / 4.0), 0.8 * roll_deg[1]),
        yaw=DofMotion(r(yaw_deg), sway[1]),
    )


SEA_STATES: dict[str, SeaState] = {
    "calm": _sea("calm", (0.05, 8.0), (0.2, 90.0), (0.1, 60.0), (0.5, 10.0), 0.1),
    "moderate": _sea("moderate", (0.2, 8.0), (0.6, 90.0), (0.3, 60.0), (2.0, 10.0), 0.3),
    "rough": _sea("rough", (0.5, 7.0), (1.0, 70.0), (0.4, 40.0), (4.0, 9.0), 0.5),
}


def sea_state(name: str) -> SeaState:
    """The tabled scenario ``name``; ``CellConfigError`` listing the known ones otherwise."""
    if name not in SEA_STATES:
        raise CellConfigError("sea_state", name, f"is not one of {', '.join(SEA_STATES)}")
    return SEA_STATES[name]


WAVE_PERIOD_MIN_S = 2.0  # the shortest peak period a sea at a quay is given with [s]


@dataclass(frozen=True)
class TrackerConfig(Checked):
    """The bollard tracker (Kalman filters on the head top and on the axis tilt); site file: ``[cell.tracker]``.

    ``model``: the head top's motion model, "ca" (constant acceleration, white jerk of density
    ``jerk_sigma_mps3^2`` [m/s^3]: it estimates the swell's acceleration, which the loop feeds forward)
    or "cv" (constant velocity, white acceleration ``accel_sigma_mps2`` [m/s^2]); ``tilt_accel_sigma_radps2``
    the same for the axis tilt [rad/s^2] (the moored ship tilts the axis slowly: at HS 2.5 m at most 1.5 deg,
    0.02 rad/s^2); ``meas_sigma_floor_m``: the smallest 1-sigma accepted from perception [m];
    ``tilt_sigma_rad``: the axis measurement's 1-sigma per tilt component [rad] (3DFM's axis on the
    simulated OS-1 frames is 1.5 deg RMS off the true one, 0.019 rad per component; trusted as 0.01 rad,
    each frame turned the eye's target by 1-2 deg and the wrist's joints by up to 0.07 rad, which the
    pursuit followed with the eye off the axis by centimetres); ``gate_chi2``: the Mahalanobis
    gate on the position innovation (3 DoF; 16.27 = 99.9 %); ``reset_after_rejects``: consecutive gated-out
    measurements after which the filter restarts from the latest one; ``init_speed_sigma_mps``: the
    initial velocity's 1-sigma [m/s]. ``wave_period_s``: the sea's peak period [s] (the port's wave
    forecast or buoy; 0: not known). With it the "ca" model's acceleration turns with the sea (``da/dt =
    -(2 pi / wave_period_s)^2 v`` plus the white jerk, ``mooring.cell.tracker.KinematicKF``): the
    constant-acceleration model predicts no jerk, so that its velocity and acceleration lagged a lively
    head by up to 80 mm/s and 0.3 m/s^2 for seconds (``hs:1.5`` seed 110), and the pursuit, which feeds
    them forward, held the eye 20-30 mm off the axis. Simulated attempts take the sea state's peak period
    when the site gives none (``mooring.cell.attempts.tracker_for``).
    """

    model: Literal["cv", "ca"] = "ca"
    accel_sigma_mps2: float = setting(0.15, gt=0.0, le=20.0, unit="m/s^2")
    jerk_sigma_mps3: float = setting(0.5, gt=0.0, le=50.0, unit="m/s^3")
    tilt_accel_sigma_radps2: float = setting(0.005, gt=0.0, le=10.0, unit="rad/s^2")
    meas_sigma_floor_m: float = setting(0.004, gt=0.0, le=0.5, unit="m")
    tilt_sigma_rad: float = setting(0.02, gt=0.0, le=1.0, unit="rad")
    gate_chi2: float = setting(16.27, gt=0.0, le=1e4)
    reset_after_rejects: int = setting(4, ge=1, le=1000)
    init_speed_sigma_mps: float = setting(0.4, gt=0.0, le=10.0, unit="m/s")
    wave_period_s: float = setting(0.0, ge=0.0, le=30.0, unit="s")

    def __post_init__(self) -> None:
        super().__post_init__()
        if 0.0 < self.wave_period_s < WAVE_PERIOD_MIN_S:
            raise ConfigError(
                "wave_period_s",
                self.wave_period_s,
                f"must be 0 (not known) or at least {WAVE_PERIOD_MIN_S:g} s (a sea's peak period)",
            )
        if self.wave_period_s > 0.0 and self.model != "ca":
            raise ConfigError("wave_period_s", self.wave_period_s, "needs model = 'ca' (it turns the acceleration)")


@dataclass(frozen=True)
class LoopConfig(Checked):
    """The 4 ms loop and its gates; site file: ``[cell.loop]``.

    Rates and latencies: ``dt_s`` the setpoint period [s]; ``frame_rate_hz`` the lidar's sweeps [Hz];
    ``window_processing``: process the azimuth window of columns that see the bollard as soon as they
    are in (else wait for the whole sweep); ``window_half_deg`` its half-width [deg] (before a track, and
    the widest); live, once the bollard is tracked, the window is only as wide as the predicted head needs
    (:func:`mooring.cell.sensor_window.aimed_half_deg`): the head's radius plus ``window_margin_m`` (the
    detector's free ring about the head and the support around it) [m] plus ``window_sigma_factor`` times
    the prediction's largest 1-sigma, seen from the lidar, plus the head's drift since the window's
    centre was measured, never below ``window_min_half_deg`` [deg] (the detection's time is the live
    latency, and it grows with the window's columns);
    ``perception_latency_s``: transport + detection time from the last column used to the measurement
    being available [s] (the simulator's clock; the measured detection time is logged beside it).
    Gates and margins: ``sigma_factor`` k on the predicted 1-sigma (as the static plan's);
    ``padding_m`` added to it [m]; ``track_tolerance_m``: the eye's largest offset across the axis from
    the moving hover point before the descent starts [m] (along the axis: three times that);
    ``settle_s``: how long it must hold there [s];
    ``max_hold_s``: how long the eye may hold above waiting for the gate before the loop aborts [s];
    ``max_blind_s``: the longest time without an accepted measurement before the loop aborts [s];
    ``timeout_s``: the whole attempt [s]. Motion: ``descent_v_mps``/``descent_a_mps2``/``descent_j_mps3``:
    the descent's and retreat's profile along the axis; ``ik_tolerance``: Newton residual of the per-cycle IK;
    ``safe_height_m``: on an abort the eye is taken straight up to this height above the nominal head top
    (above anything the heaving head can reach; the observation pose is only 0.56 m above it) and parked [m].
    Search: ``look_min_shift_m``: before a track, a candidate the detector rejected whose head top lies more
    than this across the lidar's down axis makes the arm shift the lidar horizontally over it (at the same
    height and orientation) to look again: a bollard the surge moved towards the edge of the field of view
    is seen only partly (its rim cut by the top beam), and such views are rightly rejected [m].
    When nothing is seen at all: ``search_radius_m``, how far from its nominal place the bollard can be
    (the moored ship's excursion; the simulator sets it from the sea state's bounds) [m]; the arm then looks
    along the lidar's narrow field of view (its spin axis, horizontal) at ``search_step_m`` steps either
    side of the start, out to that radius, each look reached by a collision-checked move and watched for
    ``search_dwell_s`` [s]; a bollard in none of them ends the attempt (0: no search).
    Stop reserve: ``head_jerk_mps3``: a bound on the head top's jerk in the base frame [m/s^3], for how far
    the head can leave its constant-acceleration prediction during a brake (the rough sea of the facts
    table: heave 0.5 m at 7 s is 0.36 m/s^3, roll 4 deg at 9 s on the head's 1.1 m lever 0.03);
    ``head_speed_mps``: a bound on the speed of any point of the bollard and of the quay near the arm in the
    base frame [m/s], whatever the prediction says (rough: heave 0.45 m/s, roll 0.05 m/s at the head, surge
    0.09 m/s); ``reserve_sigma_factor``: k times the filter's velocity and acceleration 1-sigma carried
    over the brake added to that drift (0: not added; the filter's white-jerk noise is tuned to follow a
    rough sea, and k = 1 refuses moderate and rough runs that place cleanly without it).
    Pursuit: ``pursuit_omega_radps``: while riding on the moving head, each joint follows its target by a
    critically damped tracking law of this natural frequency, the target's velocity and acceleration fed
    forward (its inverse is the time constant an error closes with) [rad/s]; ``pursuit_catch_up``: the
    largest speed relative to the target the error asks for, a fraction of each joint's limit (the
    approach's speed from afar). ``commit_height_m``: once a brake of the descent could no longer
    stop the eye's centre above this height over the predicted head top, the eye is committed: a closing gate, a short stop reserve,
    a clearance check or a blind spell no longer sends it back up past the head; it goes on down and is
    let go around the neck (as it is anyway once below the underside) [m]. ``max_backoffs``: how often a
    short stop reserve in the approach (the arm heading down into a head heaving up) sends the arm back
    to its start to approach again before the attempt aborts.
    Pacing the descent on what the loop knows: once the commanded eye is more than ``descent_pause_m``
    across the predicted axis (never the truth, which the loop has not got), the descent brakes and waits
    at its height, riding on the head, until the eye is back within ``descent_resume_m``; it waits at most
    ``descent_pause_max_s`` in all per descent, then goes on as before [m, m, s] (``descent_pause_m = 0``:
    no pacing). Reach: the descent starts, and goes on until committed, only while the eye's joint target,
    moving on at its rate for ``reach_horizon_s``, stays at least ``reach_margin_rad`` inside every joint's
    range; otherwise the eye goes back up to hover and holds there (a head heaving out of the arm's range
    dragged the eye's rim into it while the arm stood at its elbow limit, ``hs:2.5`` seed 181) [rad, s]
    (``reach_margin_rad = 0`` and ``reach_horizon_s = 0``: no reach gate).
    """

    dt_s: float = setting(0.004, gt=0.0, le=0.05, unit="s")
    frame_rate_hz: float = setting(10.0, ge=1.0, le=50.0, unit="Hz")
    window_processing: bool = True
    window_half_deg: float = setting(45.0, gt=0.0, le=180.0, unit="deg")
    window_min_half_deg: float = setting(20.0, gt=0.0, le=180.0, unit="deg")
    window_margin_m: float = setting(0.15, ge=0.0, le=2.0, unit="m")
    window_sigma_factor: float = setting(3.0, ge=0.0, le=10.0)
    perception_latency_s: float = setting(0.015, ge=0.0, le=1.0, unit="s")
    sigma_factor: float = setting(3.0, gt=0.0, le=10.0)
    padding_m: float = setting(0.02, ge=0.0, le=0.5, unit="m")
    track_tolerance_m: float = setting(0.02, gt=0.0, le=0.5, unit="m")
    settle_s: float = setting(0.3, ge=0.0, le=10.0, unit="s")
    max_hold_s: float = setting(6.0, gt=0.0, le=120.0, unit="s")
    max_blind_s: float = setting(0.6, gt=0.0, le=10.0, unit="s")
    timeout_s: float = setting(30.0, gt=0.0, le=600.0, unit="s")
    descent_v_mps: float = setting(0.25, gt=0.0, le=2.0, unit="m/s")
    descent_a_mps2: float = setting(1.0, gt=0.0, le=10.0, unit="m/s^2")
    descent_j_mps3: float = setting(5.0, gt=0.0, le=100.0, unit="m/s^3")
    ik_tolerance: float = setting(1e-10, gt=0.0, le=1e-3)
    safe_height_m: float = setting(0.9, gt=0.0, le=3.0, unit="m")
    look_min_shift_m: float = setting(0.1, gt=0.0, le=2.0, unit="m")
    search_radius_m: float = setting(0.5, ge=0.0, le=5.0, unit="m")
    search_step_m: float = setting(0.3, ge=0.05, le=2.0, unit="m")
    search_dwell_s: float = setting(0.5, ge=0.1, le=10.0, unit="s")
    head_jerk_mps3: float = setting(0.5, ge=0.0, le=100.0, unit="m/s^3")
    head_speed_mps: float = setting(0.6, gt=0.0, le=10.0, unit="m/s")
    reserve_sigma_factor: float = setting(0.0, ge=0.0, le=10.0)
    pursuit_omega_radps: float = setting(8.0, gt=0.0, le=50.0, unit="rad/s")
    pursuit_catch_up: float = setting(0.25, gt=0.0, le=0.9)
    commit_height_m: float = setting(0.0, ge=-0.5, le=0.5, unit="m")
    max_backoffs: int = setting(2, ge=0, le=10)
    descent_pause_m: float = setting(0.008, ge=0.0, le=0.5, unit="m")
    descent_resume_m: float = setting(0.004, ge=0.0, le=0.5, unit="m")
    descent_pause_max_s: float = setting(1.5, ge=0.0, le=30.0, unit="s")
    reach_margin_rad: float = setting(0.1, ge=0.0, le=1.0, unit="rad")
    reach_horizon_s: float = setting(0.5, ge=0.0, le=5.0, unit="s")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.descent_resume_m > self.descent_pause_m:
            raise ConfigError(
                "descent_resume_m",
                self.descent_resume_m,
                f"must not exceed descent_pause_m ({self.descent_pause_m:g} m)",
            )
        if self.dt_s * self.frame_rate_hz > 1.0:
            raise ConfigError("dt_s", self.dt_s, f"must be shorter than one lidar frame (1/{self.frame_rate_hz:g} s)")
        if self.window_min_half_deg > self.window_half_deg:
            raise ConfigError(
                "window_min_half_deg",
                self.window_min_half_deg,
                f"must not exceed window_half_deg ({self.window_half_deg:g})",
            )


@dataclass(frozen=True)
class CellConfig(Checked):
    """The site file's ``[cell]`` section: the closed loop (``[cell.loop]``), its tracker (``[cell.tracker]``)
    and the moored vessel whose response turns a sea given by its wave height into motion (``[cell.vessel]``)."""

    loop: LoopConfig = field(default_factory=LoopConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    vessel: VesselConfig = field(default_factory=VesselConfig)


def replace(config: Any, **changes: Any) -> Any:
    """``dataclasses.replace`` that validates again (every config here checks itself on construction)."""
    return dataclasses.replace(config, **changes)
