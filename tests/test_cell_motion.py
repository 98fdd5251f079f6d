"""The online placement against known bollard motion (no perception): placed without contact within the
limits, and every abort path: too uncertain, blind, lost during the descent."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
import pinocchio as pin
import pytest

import robots
from mooring.cell.checks import CollisionMonitor, LimitMonitor
from mooring.cell.config import LoopConfig, sea_state
from mooring.cell.evaluate import judge
from mooring.cell.motion import OnlinePlacement, Sample, bollard_pose
from mooring.cell.ship import Ship, WaveMotion
from mooring.cell.tracker import Prediction
from planning.collision import build_scene, check_path
from planning.config import load_config
from planning.errors import CollisionDetected, LimitViolation
from planning.obstacles import cell_obstacles
from planning.task import nominal_bollard, nominal_task
from planning.types import Trajectory
from planning.verify import check_limits
from robots.cell import load_cell

UP = np.array([0.0, 0.0, 1.0])


@pytest.fixture(scope="module")
def setting():
    robot = robots.load("abb_irb4600")
    cell = load_cell()
    planning = load_config()
    return robot, cell, planning, nominal_bollard(cell)


def known(ship: Ship, p_top: np.ndarray, sigma_m: float, age_s: float = 0.05):
    def predict(t: float) -> Prediction:
        p, up = ship.bollard_in_base(np.array([t, t + 1e-3]), p_top, UP)
        return Prediction(t, p[0], (p[1] - p[0]) / 1e-3, up[0], sigma_m**2 * np.eye(3), age_s)

    return predict


def attempt(setting, predict, loop: LoopConfig, t_max_s: float = 25.0) -> tuple[OnlinePlacement, list[Sample]]:
    robot, cell, planning, bollard = setting
    op = OnlinePlacement(robot, cell, bollard, planning, loop, robot.q_observe)
    samples = []
    while op.phase != "done" and op.t_s < t_max_s:
        samples.append(op.step(predict(op.t_s + loop.dt_s)))
    return op, samples


def trajectory(robot, op: OnlinePlacement, samples: list[Sample]) -> Trajectory:
    q = np.vstack([robot.q_observe] + [s.q for s in samples])
    t = np.arange(len(q)) * op.dt
    return Trajectory(t, q, np.zeros_like(q), np.zeros_like(q), op.dt, robot.joint_names)


def test_moderate_sea_known_motion_is_placed_within_limits_without_contact(setting) -> None:
    robot, cell, planning, bollard = setting
    ship = Ship(WaveMotion.from_sea_state(sea_state("moderate"), seed=5))
    op, samples = attempt(setting, known(ship, cell.p_base_head_top, 0.003), LoopConfig())
    assert op.result.outcome == "placed" and op.result.reason is None
    traj = trajectory(robot, op, samples)
    check_limits(traj, robot, planning.checks.limit_rtol)  # planning's own whole-trajectory check agrees
    assert np.abs(traj.q[-1] - robot.q_observe).max() < 1e-6  # back at the observation pose
    phases = [s.phase for s in samples]
    for a, b in [("approach", "hover"), ("hover", "descend"), ("descend", "release"), ("release", "retreat")]:
        assert phases.index(a) < phases.index(b)

    def truth(t):
        return ship.bollard_in_base(t, cell.p_base_head_top, UP)

    j = judge(robot, traj.t, traj.q, op.result.release_index, truth, planning.eye_radius_m, bollard.head_radius_m,
              bollard.head_depth_m)  # fmt: skip
    assert j.placed and not j.contact
    assert j.miss_m is not None and j.miss_m < 0.01  # known motion: centred on the moving head
    # the eye went down the moving axis: while level with the head it stayed centred
    assert j.min_clearance_m > planning.eye_radius_m - bollard.head_radius_m - 0.015
    # and it was released at the planned depth below the moving head top
    rel = samples[op.result.release_index - 1]
    assert rel.h_m == pytest.approx(-(bollard.head_depth_m + planning.release_depth_m), abs=0.01)


def test_too_uncertain_holds_above_then_aborts_with_the_reason(setting) -> None:
    robot, cell, _, _ = setting
    ship = Ship(WaveMotion.from_sea_state(sea_state("calm"), seed=1))
    op, samples = attempt(setting, known(ship, cell.p_base_head_top, 0.04), LoopConfig(max_hold_s=1.0))
    assert op.result.outcome == "aborted" and op.result.release_index is None
    assert "exceed the eye's margin" in op.result.reason and "held above" in op.result.reason
    assert "descend" not in {s.phase for s in samples}
    assert samples[-1].phase == "done"
    # parked: the eye straight up, safe_height_m above the nominal head top, out of the heave's reach
    from robots.kinematics import fk

    at_abort = next(s for s in samples if s.phase == "return")
    T_start, T_end = fk(robot, at_abort.q, robot.tcp_frame), fk(robot, samples[-1].q, robot.tcp_frame)
    assert T_end[2, 3] == pytest.approx(cell.p_base_head_top[2] + LoopConfig().safe_height_m, abs=1e-6)
    assert np.linalg.norm(T_end[:2, 3] - T_start[:2, 3]) < 0.05


def test_blind_tracker_aborts(setting) -> None:
    _, cell, _, _ = setting
    ship = Ship(WaveMotion.from_sea_state(sea_state("calm"), seed=1))
    op, _ = attempt(setting, known(ship, cell.p_base_head_top, 0.003, age_s=1.0), LoopConfig(max_blind_s=0.6))
    assert op.result.outcome == "aborted" and "no accepted measurement" in op.result.reason


def _changed_in_the_descent(
    setting, loop: LoopConfig, below_m: float, change: Callable[[Prediction, float], Prediction]
) -> tuple[OnlinePlacement, list[Sample], float]:
    """Known calm motion (seed 2) whose prediction is ``change(p, t - t0)`` from the moment ``t0`` the
    descending eye is below ``below_m`` above the head top; returns the attempt, its samples and ``t0``."""
    _, cell, _, _ = setting
    ship = Ship(WaveMotion.from_sea_state(sea_state("calm"), seed=2))
    base = known(ship, cell.p_base_head_top, 0.003)
    state: dict[str, float | None] = {"t0": None}

    def predict(t: float) -> Prediction:
        p = base(t)
        t0 = state["t0"]
        return p if t0 is None else change(p, t - t0)

    robot, _, planning, bollard = setting
    op = OnlinePlacement(robot, cell, bollard, planning, loop, robot.q_observe)
    samples: list[Sample] = []
    while op.phase != "done" and op.t_s < 25.0:
        if op.phase == "descend" and samples and samples[-1].h_m < below_m and state["t0"] is None:
            state["t0"] = op.t_s
        samples.append(op.step(predict(op.t_s + op.dt)))
    t0 = state["t0"]
    assert t0 is not None
    return op, samples, t0


def _lost_in_the_descent(setting, lost_below_m: float, growth_mps: float) -> tuple[OnlinePlacement, list, float]:
    """An attempt whose bollard is lost once the descending eye is ``lost_below_m`` above the head top:
    the covariance then grows (``growth_mps`` of 1 sigma) and the gate closes (0.2 s later at 0.2 m/s)."""

    def grown(p: Prediction, dt_s: float) -> Prediction:
        sigma = 0.003 + growth_mps * dt_s  # the growth of 1 sigma while blind
        return Prediction(p.t_s, p.p_top_base, p.v_base, p.up_base, sigma**2 * np.eye(3), p.age_s)

    return _changed_in_the_descent(setting, LoopConfig(max_hold_s=0.5), lost_below_m, grown)


def test_uncertainty_growing_in_the_descent_lifts_the_eye_out_first(setting) -> None:
    """The bollard is lost as the descent starts: the covariance grows fast, the gate closes while the eye
    can still stop above the head top, it goes back up the axis to hover, holds, and after max_hold_s the
    attempt is aborted: never a release, and never below the head top on the way back."""
    op, samples, t_lost = _lost_in_the_descent(setting, 0.098, 0.5)
    assert op.result.outcome == "aborted" and op.result.release_index is None
    h_after = [s.h_m for s in samples if s.t_s > t_lost and np.isfinite(s.h_m)]
    assert min(h_after) > 0.0  # it never went below the head top
    assert max(h_after) > 0.09  # back up above the head before giving up
    assert any(e.startswith("gate failed in the descent") for _, e in op.result.events)


def test_gate_closing_once_committed_goes_on_down_to_the_release(setting) -> None:
    """The bollard is lost just above the head top: the gate closes once the eye has passed the top
    (committed), and the eye goes on down and is let go around the neck, never lifted back past the head."""
    robot, cell, planning, bollard = setting
    op, samples, t_lost = _lost_in_the_descent(setting, 0.02, 0.2)
    assert op.result.outcome == "placed" and op.result.release_index is not None
    events = [e for _, e in op.result.events]
    assert any(e.startswith("committed below the head top") and "(gate:" in e for e in events)
    assert not any(e.startswith("gate failed in the descent") for e in events)
    held = samples[: op.result.release_index]
    h = np.array([s.h_m for s in held if s.t_s > t_lost])
    assert np.all(np.diff(h[h < 0.0]) < 1e-3)  # below the top the eye only ever went down (the heave aside)
    assert held[-1].h_m < -bollard.head_depth_m


def test_collision_monitor_agrees_with_planning_on_a_colliding_path(setting) -> None:
    robot, cell, planning, bollard = setting
    task = nominal_task(cell, 0.01)
    scene = build_scene(robot, cell_obstacles(task, cell), planning.collision_padding_m, 0.005)
    q_down = robot.q_observe + np.array([0.0, 0.0, 0.8, 0.0, 0.0, 0.0])  # the elbow folds the gripper into the arm
    path = robot.q_observe + np.linspace(0.0, 1.0, 200)[:, None] * (q_down - robot.q_observe)
    with pytest.raises(CollisionDetected) as planned:
        check_path(scene, path, 0.004)
    monitor = CollisionMonitor(build_scene(robot, cell_obstacles(task, cell), planning.collision_padding_m, 0.005),
                               {"bollard": 0.3, "quay": 4.3})  # fmt: skip
    poses = {}
    with pytest.raises(CollisionDetected) as online:
        for k, q in enumerate(path):
            monitor.check(q, poses, k * 0.004)
    assert online.value.t_s == pytest.approx(planned.value.t_s, abs=0.004 * 3)
    assert monitor.n_queries < 200 * len(scene.pair_names) / 4  # the motion bound skipped most queries


def test_limit_monitor_names_the_joint(setting) -> None:
    robot = setting[0]
    mon = LimitMonitor(robot, 0.004, 1e-6, robot.q_observe)
    step = robot.q_observe.copy()
    step[2] += 0.01  # 2.5 rad/s on joint 3, beyond 1.5 rad/s
    with pytest.raises(LimitViolation, match="joint_3"):
        mon.check(step, 0.004)
    mon.accept(robot.q_observe)  # the refused step is not history: the next sample is differenced from rest
    small = robot.q_observe.copy()
    small[2] += 1e-6
    mon.check(small, 0.008)


@pytest.mark.parametrize("sea, seed", [("rough", 3), ("moderate", 8)])
def test_tracked_noisy_measurements_place_without_contact(setting, sea: str, seed: int) -> None:
    """The real tracker fed 10 Hz measurements with 6 mm noise of the known motion, as the loop runs it:
    placed (or, in a rough sea, aborted) and never touching the head while held."""
    from mooring.cell.config import TrackerConfig
    from mooring.cell.tracker import BollardTracker, Measurement

    robot, cell, planning, bollard = setting
    ship = Ship(WaveMotion.from_sea_state(sea_state(sea), seed))
    rng = np.random.default_rng(seed)
    tracker = BollardTracker(TrackerConfig())
    loop = LoopConfig()
    op = OnlinePlacement(robot, cell, bollard, planning, loop, robot.q_observe)
    samples, next_frame = [], 0.0
    while op.phase != "done" and op.t_s < 30.0:
        if op.t_s >= next_frame + loop.perception_latency_s:
            p, up = ship.bollard_in_base(np.array([next_frame]), cell.p_base_head_top, UP)
            tracker.update(Measurement(next_frame, p[0] + rng.normal(0.0, 0.006, 3), up[0], 0.006))
            next_frame += 0.1
        samples.append(op.step(tracker.predict(op.t_s + loop.dt_s) if tracker.initialized else None))
    traj = trajectory(robot, op, samples)

    def truth(t):
        return ship.bollard_in_base(t, cell.p_base_head_top, UP)

    j = judge(robot, traj.t, traj.q, op.result.release_index, truth, planning.eye_radius_m, bollard.head_radius_m,
              bollard.head_depth_m)  # fmt: skip
    assert not j.contact
    assert j.placed if sea != "rough" else (j.placed or op.result.outcome == "aborted")
    check_limits(traj, robot, planning.checks.limit_rtol)


def test_fast_eye_rotation_is_planning_s() -> None:
    from mooring.cell.motion import eye_rotation_fast
    from planning.task import eye_rotation

    rng = np.random.default_rng(0)
    for _ in range(20):
        up = np.array([*rng.normal(0.0, 0.1, 2), 1.0])
        up /= np.linalg.norm(up)
        R0 = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        R0 *= np.sign(np.linalg.det(R0))
        assert np.allclose(eye_rotation_fast(up, R0), eye_rotation(up, R0), atol=1e-12)


def test_the_cycle_s_clip_is_numpy_s_bit_for_bit() -> None:
    """``motion._clip`` (the pursuit's and the target's bounds, all nonzero) is ``np.clip`` exactly,
    NaN and values on the bounds included."""
    from mooring.cell.motion import _clip

    rng = np.random.default_rng(1)
    hi = rng.uniform(0.1, 3.0, 6)
    for _ in range(200):
        x = rng.normal(0.0, 2.0, 6)
        k = int(rng.integers(6))
        x[k] = (hi[k], -hi[k], np.nan, 0.0, -0.0)[int(rng.integers(5))]  # on a bound, NaN, either zero
        np.testing.assert_array_equal(_clip(x, -hi, hi), np.clip(x, -hi, hi))


def test_the_eye_kept_from_the_last_check_is_the_fk_s(setting) -> None:
    """The eye's position the loop keeps between cycles (``_eye``: the last checked sample is the next
    cycle's state) is the TCP's at the joints asked for, whatever joints were asked in between."""
    from robots.kinematics import Kinematics

    robot, cell, planning, bollard = setting
    op = OnlinePlacement(robot, cell, bollard, planning, LoopConfig(), robot.q_observe)
    kin = Kinematics(robot)
    rng = np.random.default_rng(2)
    qs = [robot.q_observe + rng.normal(0.0, 0.05, robot.nq) for _ in range(4)]
    for q in [qs[0], qs[0], qs[1], qs[0], qs[2], qs[3], qs[3]]:
        np.testing.assert_array_equal(op._eye(q), kin.fk(q, robot.tcp_frame)[:3, 3])


def test_sigma_across_the_axis() -> None:
    P = np.diag([4e-4, 1e-4, 9e-4])  # 2 cm, 1 cm, 3 cm
    p = Prediction(0.0, np.zeros(3), np.zeros(3), UP, P, 0.0)
    assert p.sigma_across_m() == pytest.approx(0.02)  # the vertical 3 cm does not count
    tilted = Prediction(0.0, np.zeros(3), np.zeros(3), np.array([1.0, 0.0, 0.0]), P, 0.0)
    assert tilted.sigma_across_m() == pytest.approx(0.03)


def test_bollard_pose_is_planning_s_obstacle() -> None:
    from mooring.cell.motion import bollard_pose
    from planning.obstacles import bollard_obstacle
    from planning.task import BollardGeometry, PlacementTask

    geometry = BollardGeometry(0.16, 0.075, 0.25)
    for up in (np.array([0.0, 0.0, 1.0]), np.array([0.05, -0.03, 1.0]), np.array([0.95, 0.0, 0.3])):
        up = up / np.linalg.norm(up)
        p = np.array([1.1, 0.1, -0.05])
        ours = bollard_pose(p, up, geometry.height_m)
        theirs = bollard_obstacle(PlacementTask(p, up, geometry, 0.0)).T_base_obstacle
        assert np.allclose(ours.homogeneous, theirs.homogeneous, atol=1e-12)


def test_no_safe_stop_near_a_fast_heaving_head_aborts_by_leaving_not_by_stopping(setting) -> None:
    """Each sample must leave room to brake: near a head heaving at 0.9 m/s a brake could not keep the
    gripper clear (the head keeps coming while the arm stops), so the loop aborts and leaves along the axis
    (a stop there would be the hazard), and the whole path stays outside the padding of the true head."""
    robot, cell, planning, bollard = setting
    amplitude_m, omega = 0.3, 3.0  # 0.9 m/s and 2.7 m/s^3 peak, far beyond the rough sea's

    def predict(t: float) -> Prediction:
        p = cell.p_base_head_top + np.array([0.0, 0.0, amplitude_m * np.sin(omega * t)])
        v = np.array([0.0, 0.0, amplitude_m * omega * np.cos(omega * t)])
        a = np.array([0.0, 0.0, -amplitude_m * omega**2 * np.sin(omega * t)])
        return Prediction(t, p, v, UP, 0.003**2 * np.eye(3), 0.05, a_base=a)

    # a site configured for that sea: its speed and jerk bounds (the defaults are the rough sea's)
    loop = LoopConfig(head_speed_mps=1.0, head_jerk_mps3=amplitude_m * omega**3)
    op, samples = attempt(setting, predict, loop)
    assert op.result.outcome == "aborted"
    assert (op.result.reason or "").startswith("no safe stop near the moving head")
    assert "stop" not in {s.phase for s in samples}
    assert samples[-1].phase == "done"
    task = nominal_task(cell, 0.01)
    monitor = CollisionMonitor(build_scene(robot, cell_obstacles(task, cell), planning.collision_padding_m, 0.005),
                               {"bollard": 0.3, "quay": 4.3})  # fmt: skip
    T_quay = cell.quay.T_base_quay
    for s in samples:  # every commanded sample against the true head and quay at its time
        lift = np.array([0.0, 0.0, amplitude_m * np.sin(omega * s.t_s)])
        poses = {
            "bollard": bollard_pose(cell.p_base_head_top + lift, UP, bollard.height_m),
            "quay": pin.SE3(T_quay[:3, :3], T_quay[:3, 3] + lift),
        }
        monitor.check(s.q, poses, s.t_s)


def test_the_pursuit_brakes_before_a_joint_range_limit_whatever_the_target(setting) -> None:
    """A target that keeps moving past joint 3's range (hs:2.5 seed 12 drove the servo into it): the
    pursuit brakes the joint to a stop inside its range, within its velocity, acceleration and jerk limits."""
    robot, cell, planning, bollard = setting
    op = OnlinePlacement(robot, cell, bollard, planning, LoopConfig(), robot.q_observe)
    lim = robot.limits
    q = robot.q_observe.copy()
    q[2] = lim.q_max[2] - 0.15
    op.state = (q, np.zeros(robot.nq), np.zeros(robot.nq))
    qd_t = np.zeros(robot.nq)
    qd_t[2] = 0.5  # [rad/s] on and on past the limit
    seen = []
    for k in range(500):
        q_t = q + qd_t * k * op.dt
        op.state = op._pursue(q_t, qd_t, np.zeros(robot.nq))
        seen.append(op.state)
    qs = np.array([s[0] for s in seen])
    assert qs[:, 2].max() < lim.q_max[2]
    assert abs(seen[-1][1][2]) < 1e-3  # stopped there
    assert np.all(np.abs([s[1] for s in seen]) <= lim.v_max + 1e-9)
    assert np.all(np.abs([s[2] for s in seen]) <= lim.a_max + 1e-9)


def test_the_bollard_lost_in_the_approach_backs_off_to_the_start_then_places(setting) -> None:
    """Blind for a while in the approach: the arm goes back to where it started (above the head's reach)
    rather than aborting, approaches again once the bollard is seen, and places; without back-offs
    (``max_backoffs = 0``) the same attempt aborts as before."""
    robot, cell, planning, bollard = setting
    ship = Ship(WaveMotion.from_sea_state(sea_state("calm"), seed=1))
    seen = known(ship, cell.p_base_head_top, 0.003)

    def predict(t: float) -> Prediction:
        p = seen(t)
        # [s] no measurement from 0.5 s on (the approach under way), seen again by the time the arm is back
        blind = 0.5 <= t < 1.6
        return dataclasses.replace(p, age_s=t - 0.5 if blind else p.age_s)

    op, samples = attempt(setting, predict, LoopConfig(search_radius_m=0.0))
    assert op.result.outcome == "placed"
    events = [e for _, e in op.result.events]
    assert any(
        e.startswith("back off to the start and approach again (1 of 2): no accepted measurement") for e in events
    )
    back = [s for s in samples if s.phase == "backoff"]
    assert back and np.abs(back[-1].q - robot.q_observe).max() < 1e-3  # back at the start before approaching again
    op0, _ = attempt(setting, predict, LoopConfig(search_radius_m=0.0, max_backoffs=0))
    assert op0.result.outcome == "aborted" and "no accepted measurement" in op0.result.reason


def test_a_head_out_of_reach_in_the_approach_is_waited_for_not_an_abort(setting) -> None:
    """The head first seen beyond the arm's reach (hs:2.5 seed 46: heaved to its extreme): in the
    approach the arm holds where it is (it is not yet near the head) until the head comes back within
    reach, then places; an attempt whose head stays out of reach aborts after max_hold_s with the reason."""
    robot, cell, planning, bollard = setting
    ship = Ship(WaveMotion.from_sea_state(sea_state("calm"), seed=1))
    seen = known(ship, cell.p_base_head_top, 0.003)
    far = np.array([3.0, 0.0, 0.0])  # [m] beyond the arm's reach

    def predict(t: float) -> Prediction:
        p = seen(t)
        return dataclasses.replace(p, p_top_base=p.p_top_base + far) if t < 1.0 else p

    op, samples = attempt(setting, predict, LoopConfig(search_radius_m=0.0))
    assert op.result.outcome == "placed"
    assert not any(e.startswith("abort") for _, e in op.result.events)
    op_far, _ = attempt(setting, lambda t: dataclasses.replace(seen(t), p_top_base=seen(t).p_top_base + far),
                        LoopConfig(search_radius_m=0.0, max_hold_s=1.0))  # fmt: skip
    assert op_far.result.outcome == "aborted" and op_far.result.reason.startswith("no IK solution for the eye's target")
    assert any(e.startswith("abort: no IK") and 1.0 < t < 1.5 for t, e in op_far.result.events)  # after the hold


def _jump_in_the_descent(
    setting, loop: LoopConfig, jump_m: float, below_m: float = 0.095
) -> tuple[OnlinePlacement, list[Sample], float]:
    """Known calm motion whose predicted axis steps ``jump_m`` sideways once the descending eye is below
    ``below_m`` above the head top (a correction the pursuit must catch up with; 9.5 cm: 5 mm into the
    descent from the hover, still able to brake above the head top: at 9 cm it can no longer)."""
    step = np.array([jump_m, 0.0, 0.0])
    return _changed_in_the_descent(
        setting, loop, below_m, lambda p, _dt: dataclasses.replace(p, p_top_base=p.p_top_base + step)
    )


def test_the_descent_waits_while_the_eye_is_off_the_axis_then_goes_on(setting) -> None:
    """The predicted axis steps 50 mm sideways early in the descent: the eye, now off the axis it is given, makes
    the descent wait at its height until the pursuit has brought it back within descent_resume_m, then it
    goes on down and places; without the pacing the same step is followed while descending."""
    loop = LoopConfig(descent_pause_m=0.008, descent_resume_m=0.004)
    op, samples, t_jump = _jump_in_the_descent(setting, loop, 0.05)
    assert op.result.outcome == "placed"
    events = [(t, e) for t, e in op.result.events]
    waits = [t for t, e in events if e.startswith("descent waits")]
    goes = [t for t, e in events if e.startswith("descent goes on") and "back on the axis" in e]
    assert waits and goes and t_jump <= waits[0] < goes[0]
    paused = [s for s in samples if waits[0] + 0.5 < s.t_s < goes[0]]  # after the brake (0.4 s from mid-ramp)
    assert paused, "the wait lasted less than the profile's brake"
    h = np.array([s.h_m for s in paused])
    assert np.ptp(h) < 0.01  # it held its height above the (moving) head top while waiting
    assert paused[-1].offset_m <= loop.descent_resume_m + 1e-3
    off, samples_off, _ = _jump_in_the_descent(setting, LoopConfig(descent_pause_m=0.0, descent_resume_m=0.0), 0.03)
    assert off.result.outcome == "placed"
    assert not any(e.startswith("descent waits") for _, e in off.result.events)
    assert off.result.release_index is not None and op.result.release_index is not None
    assert off.result.release_index < op.result.release_index  # it did not wait


def test_a_committed_descent_does_not_wait_at_the_head_s_level(setting) -> None:
    """hs:2.5 seed 181: the descent waited 1.5 s in all with the eye already around the head (committed:
    it could no longer brake above the head top), while the head heaved out of the arm's range; the
    eye's rim caught it. A committed eye goes on down to the release, however far off the axis it is
    (the gates and checks of the descent still apply); before, the same step made it wait there."""
    loop = LoopConfig(descent_pause_m=0.008, descent_resume_m=0.004)
    op, samples, t_jump = _jump_in_the_descent(setting, loop, 0.03, below_m=-0.02)
    assert op.result.outcome == "placed"
    assert op.committed or any(s.phase == "release" for s in samples)
    assert not any(e.startswith("descent waits") for _, e in op.result.events)
    jumped = [s for s in samples if s.t_s > t_jump and s.phase == "descend"]
    assert jumped and max(s.offset_m for s in jumped) > loop.descent_pause_m  # it was off the axis, and went on


def test_descent_pacing_settings_are_validated() -> None:
    from configkit import ConfigError

    with pytest.raises(ConfigError, match="descent_resume_m"):
        LoopConfig(descent_pause_m=0.005, descent_resume_m=0.01)
    with pytest.raises(ConfigError, match="descent_pause_m"):
        LoopConfig(descent_pause_m=-0.01)


def test_the_descent_starts_only_with_the_eye_s_target_inside_the_arm_s_range(setting) -> None:
    """hs:2.5 seed 181: the head heaved out of the elbow's range while the eye was around it, the arm
    stood at the limit and the eye's rim caught the head. The descent starts (and goes on until
    committed) only while the eye's joint target is reach_margin_rad inside every joint's range: asked
    for more room than the hover target has, the eye holds above and aborts with the reason, never
    descending; with the default margin the same attempt places."""
    robot, cell, planning, bollard = setting
    ship = Ship(WaveMotion.from_sea_state(sea_state("calm"), seed=1))
    predict = known(ship, cell.p_base_head_top, 0.003)
    loop = LoopConfig(search_radius_m=0.0, max_hold_s=1.0)
    op = OnlinePlacement(robot, cell, bollard, planning, loop, robot.q_observe)
    rooms = []
    while op.phase != "done" and op.t_s < 25.0:
        sample = op.step(predict(op.t_s + loop.dt_s))
        if sample.phase == "hover":
            rooms.append(op.reach_room_rad)
    assert op.result.outcome == "placed" and rooms and min(rooms) > loop.reach_margin_rad
    tight = LoopConfig(search_radius_m=0.0, max_hold_s=1.0, reach_margin_rad=max(rooms) + 0.05)
    op_tight, samples = attempt(setting, predict, tight)
    assert op_tight.result.outcome == "aborted"
    assert "of joint" in op_tight.result.reason and "held above" in op_tight.result.reason
    assert not any(s.phase == "descend" for s in samples)


def test_the_reach_margin_is_validated() -> None:
    from configkit import ConfigError

    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(ConfigError, match="reach_margin_rad"):
            LoopConfig(reach_margin_rad=bad)
    for bad in (-0.5, 6.0, float("inf")):
        with pytest.raises(ConfigError, match="reach_horizon_s"):
            LoopConfig(reach_horizon_s=bad)
    assert LoopConfig(reach_margin_rad=0.0).reach_margin_rad == 0.0  # no reach gate
