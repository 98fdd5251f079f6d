"""One attempt on the simulated moving ship, by the closed loop or by today's static plan (the baseline).

The static plan is ``MooringPipeline``'s: one frame at the observation pose at t = 0, perception, a plan
from rest, executed open loop from the moment the frame's measurement is available, while the ship moves.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mooring.cell.config import LoopConfig, SeaState, TrackerConfig, replace
from mooring.cell.evaluate import Judgement, judge
from mooring.cell.measure import process_frame
from mooring.cell.run import RunResult, SimSource, run_loop, truth_for
from mooring.cell.sensor import SimLidar, column_time_s, window_columns
from mooring.cell.ship import Ship, ShipMotion, WaveMotion
from mooring.cell.sinks import SetpointSink
from mooring.pipeline import MooringPipeline
from perception.sim import SimConfig
from planning.errors import PlanningError
from robots.following import follow

Truth = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class SimWorld:
    """The simulated ship and lidar of one ``seed``, and the truth they imply."""

    ship: Ship
    lidar: SimLidar
    truth: Truth
    seed: int = 0


def sim_world(
    app: MooringPipeline, motion: ShipMotion, loop: LoopConfig, seed: int, sim: SimConfig | None = None
) -> SimWorld:
    """The simulated ship and lidar; ``sim``: another sensor than the dataset's OS-1-64 (e.g.
    ``SimConfig.from_metadata``: a real sensor's beams, size and stagger)."""
    ship = Ship(motion, tuple(float(v) for v in app.cell.quay.edge_direction))  # type: ignore[arg-type]
    config = sim or SimConfig(frame_rate_hz=loop.frame_rate_hz)
    lidar = SimLidar(app.robot, app.cell, app.perception.model, ship, config, seed)
    return SimWorld(ship, lidar, truth_for(app, ship, lidar), seed)


def motion_for(sea: SeaState, seed: int) -> ShipMotion:
    """The ship's motion in ``sea`` for ``seed``: an irregular sea's realisation (JONSWAP through the
    vessel's RAOs, :mod:`mooring.cell.sea`), or a tabled state's narrow bands."""
    from mooring.cell.sea import IrregularSea

    if isinstance(sea, IrregularSea):
        return sea.realise(seed)
    return WaveMotion.from_sea_state(sea, seed)


def search_radius_m(sea: SeaState, p_top_base: np.ndarray) -> float:
    """How far from its nominal place the head top can be horizontally [m] in ``sea``: surge and sway at
    their peaks together, plus yaw at the head's lever arm (capped at the setting's largest value, 5 m)."""
    lever = float(np.linalg.norm(p_top_base[:2]))
    return min(5.0, float(np.hypot(sea.surge.amplitude, sea.sway.amplitude) + lever * np.sin(sea.yaw.amplitude)))


def wave_period_s(sea: SeaState) -> float:
    """The sea's peak period [s]: a wave-height sea's ``TP``, a named state's heave period."""
    from mooring.cell.sea import IrregularSea

    return float(sea.spectrum.tp_s) if isinstance(sea, IrregularSea) else float(sea.heave.period_s)


def tracker_for(tracker: TrackerConfig, sea: SeaState | None) -> TrackerConfig:
    """The tracker of a simulated attempt in ``sea``: the site's, with the sea's peak period
    (:func:`wave_period_s`) when the site gives none (``wave_period_s = 0``; a site's own value is kept,
    to try a wrong one). Without a sea (a motion file) the site's as it is."""
    if sea is None or tracker.wave_period_s > 0.0 or tracker.model != "ca":
        return tracker
    return replace(tracker, wave_period_s=wave_period_s(sea))


def head_envelope_m(sea: SeaState, p_top_base: np.ndarray) -> float:
    """How high the head top can rise in the base frame [m]: heave plus roll and pitch at its lever arm."""
    lever = float(np.linalg.norm(p_top_base[:2]))
    return sea.heave.amplitude + lever * (np.sin(sea.roll.amplitude) + np.sin(sea.pitch.amplitude))


def start_pose(app: MooringPipeline, sea: SeaState | None, clearance_m: float = 0.1) -> np.ndarray:
    """The observation pose, raised straight up until the eye is ``clearance_m`` above the highest the
    heaving head top can reach (in a rough sea the documented pose, eye 0.56 m above the nominal head
    top, is within the head's reach)."""
    from robots.ik import IkSolver
    from robots.kinematics import Kinematics

    q0 = app.robot.q_observe
    if sea is None:
        return q0
    T = Kinematics(app.robot).placement(q0, app.robot.tcp_frame)
    need = app.cell.p_base_head_top[2] + head_envelope_m(sea, app.cell.p_base_head_top) + clearance_m
    if T.translation[2] >= need:
        return q0
    target = T.copy()
    target.translation = np.array([T.translation[0], T.translation[1], need])
    return IkSolver(app.robot, app.robot.tcp_frame).solve(target, q0).q


def loop_attempt(
    app: MooringPipeline,
    world: SimWorld,
    loop: LoopConfig,
    tracker: TrackerConfig,
    method: str,
    sink: SetpointSink | None = None,
    q_start: np.ndarray | None = None,
    sea: SeaState | None = None,
) -> RunResult:
    """The closed loop from rest at ``q_start`` (default: the observation pose); with the ``sea``, a search
    for a bollard not in view reaches as far as the sea can carry it (:func:`search_radius_m`)."""
    if sea is not None:
        loop = replace(loop, search_radius_m=search_radius_m(sea, app.cell.p_base_head_top))
    tracker = tracker_for(tracker, sea)
    n_frames = int(np.ceil((loop.timeout_s + 15.0) * loop.frame_rate_hz))
    q0 = app.robot.q_observe if q_start is None else q_start
    result = run_loop(app, SimSource(world.lidar, loop, n_frames), loop, tracker, method, q0, sink)
    result.truth = world.truth
    return result


@dataclass(frozen=True)
class StaticAttempt:
    """The static plan's run: samples ``t`` (n,) [s] and ``q`` (n, nq), the release sample, why it failed."""

    t: np.ndarray
    q: np.ndarray
    release_index: int | None
    reason: str | None


def static_attempt(
    app: MooringPipeline, world: SimWorld, loop: LoopConfig, method: str, max_wait_s: float = 3.0
) -> StaticAttempt:
    """Today's pipeline: scan at rest from t = 0 (a sweep every frame until the bollard is found, at most
    ``max_wait_s``), plan once, play the plan back open loop.

    The planner is given the quay where it was at the scan (the cell's quay moved by the measured
    bollard's offset from its nominal place): the most favourable static baseline, right at the moment of
    its scan, so that what it misses is the motion during the plan's execution only (with the cell's fixed
    quay its keep-out checks refuse most frames on a moving ship outright).
    """
    import dataclasses

    q0 = app.robot.q_observe
    cfg = world.lidar.config
    cols = window_columns(-0.5 * np.pi, loop.window_half_deg, cfg)

    def still(t: np.ndarray) -> np.ndarray:
        return np.tile(q0, (len(np.atleast_1d(t)), 1))

    reason = "no frame"
    for k in range(int(max_wait_s * cfg.frame_rate_hz) + 1):
        t_start = k / cfg.frame_rate_hz
        frame = world.lidar.frame(t_start, cols, still)
        res = process_frame(app, frame.scan, t_start, still, method)
        if res.measurement is None or not res.detection.found:
            reason = f"no bollard in the frames of the first {max_wait_s:.0f} s: {res.detection.reason}"
            continue
        ready = t_start + float(column_time_s(cols, cfg).max()) + loop.perception_latency_s
        target = app.to_base(res.detection, q0)
        shift = target.p_base_axis_top - app.cell.p_base_head_top
        quay = app.cell.quay
        moved = dataclasses.replace(
            quay,
            edge_point_xy_m=tuple(float(v) for v in np.asarray(quay.edge_point_xy_m) + shift[:2]),
            top_z_m=quay.top_z_m + float(shift[2]),
        )
        static_app = MooringPipeline(app.config, app.perception, app.robot, dataclasses.replace(app.cell, quay=moved))
        try:
            plan = static_app.plan(res.detection, target, q0)
        except PlanningError as exc:
            return StaticAttempt(np.zeros(1), q0[None, :], None, f"no plan: {exc}")
        traj = plan.trajectory
        assert traj is not None
        n_wait = int(np.ceil(ready / traj.dt_s))
        t = np.concatenate([np.arange(n_wait) * traj.dt_s, n_wait * traj.dt_s + traj.t])
        q = np.vstack([np.tile(q0, (n_wait, 1)), traj.q])
        return StaticAttempt(t, q, n_wait + traj.phases["release"][0], None)
    return StaticAttempt(np.zeros(1), q0[None, :], None, reason)


def judge_static(app: MooringPipeline, world: SimWorld, attempt: StaticAttempt) -> Judgement:
    """The static plan judged where the arm was, following its samples with the site's lag."""
    return judge(
        app.robot,
        attempt.t,
        follow(app.config.controller.following, app.config.planning.dt_s, attempt.q),
        attempt.release_index,
        world.truth,
        app.config.planning.eye_radius_m,
        app.geometry.head_radius_m,
        app.geometry.head_depth_m,
    )


def judge_loop(app: MooringPipeline, result: RunResult) -> Judgement:
    """The loop's attempt judged where the arm was (not where it was commanded), the eye's tracking error
    taken over the descent's samples."""
    from mooring.cell.log import samples_q_actual, samples_t_q

    assert result.truth is not None
    t, _ = samples_t_q(result)
    descent = np.array([False] + [s.phase == "descend" for s in result.samples])
    return judge(
        app.robot,
        t,
        samples_q_actual(result),
        result.outcome.release_index,
        result.truth,
        app.config.planning.eye_radius_m,
        app.geometry.head_radius_m,
        app.geometry.head_depth_m,
        descent,
    )
