"""``plan_placement``: a verified, jerk-limited trajectory that lays the rope's eye over the bollard.

Phases (all between rest states, sampled at the controller period):
approach  joint move (Ruckig, phase-synchronised) from the start to the eye above the head;
descend   straight line down the bollard's axis until the eye is below the head's underside (never lower
          than an existing eye's top plus its clearance);
release   standstill while the gripper lets go;
retreat   straight line up the axis, then a joint move to the robot's observation pose.
The plan is a function of (task, robot, start state, cell, config): no globals, no I/O. It returns only
verified plans and raises a ``PlanningError`` subclass otherwise.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from planning.assemble import Piece, assemble
from planning.collision import build_scene
from planning.config import PlanningConfig
from planning.errors import CollisionDetected, OccupantTooClose, OccupiedBollard, StartOutOfLimits
from planning.keepout import check_bollard_region
from planning.line import LineMotion, plan_line
from planning.line_ik import refine_pose
from planning.obstacles import cell_obstacles
from planning.occupancy import check_occupants
from planning.segments import TimedSegment, dwell, rest_to_rest
from planning.task import PlacementPoses, PlacementTask, placement_poses
from planning.types import LimitUsage, Plan, PlanReport, SegmentFigures, StageTimes, Trajectory
from planning.verify import LineSpec, VerificationReport, verify
from robots.cell import Cell
from robots.ik import IkConfig, IkSolver
from robots.kinematics import Kinematics, check_q, outside_limits
from robots.robot import Robot


def check_start(robot: Robot, q_start: np.ndarray) -> np.ndarray:
    """``q_start`` as an (nq,) array; ``StartOutOfLimits`` naming the first joint outside its limits."""
    q = check_q(robot, q_start)
    outside = outside_limits(robot.limits, q)
    if outside is not None:
        j = outside.joint
        raise StartOutOfLimits(robot.joint_names[j], outside.q_rad, outside.q_min_rad, outside.q_max_rad)
    return q


def _joint_move(name: str, robot: Robot, q0: np.ndarray, q1: np.ndarray, config: PlanningConfig) -> TimedSegment:
    lim = robot.limits
    return rest_to_rest(name, q0, q1, lim.v_max, lim.a_max, lim.j_max, config.dt_s, config.synchronization)


@dataclass(frozen=True)
class _Motion:
    """The five pieces of a placement, in order."""

    approach: TimedSegment
    descend: LineMotion
    release: TimedSegment
    lift: LineMotion
    back: TimedSegment

    def pieces(self) -> list[Piece]:
        def seg(s: TimedSegment, phase: str) -> Piece:
            return Piece(s.name, phase, s.pos, s.vel, s.acc)

        def line(m: LineMotion, phase: str) -> Piece:
            return Piece(m.name, phase, m.q, m.qd, m.qdd)

        return [
            seg(self.approach, "approach"),
            line(self.descend, "descend"),
            seg(self.release, "release"),
            line(self.lift, "retreat"),
            seg(self.back, "retreat"),
        ]


def _motion(
    robot: Robot, q_start: np.ndarray, q_above: np.ndarray, poses: PlacementPoses, config: PlanningConfig
) -> _Motion:
    dt = config.dt_s
    approach = _joint_move("approach", robot, q_start, q_above, config)
    p_release = poses.T_base_release.translation
    descend = plan_line("descend", robot, q_above, poses.T_base_above, p_release, config.line, dt)
    q_bottom = descend.q[-1]
    release = dwell("release", q_bottom, config.release_dwell_s, dt)
    lift = plan_line("lift", robot, q_bottom, poses.T_base_release, poses.T_base_retreat.translation, config.line, dt)
    back = _joint_move("return", robot, lift.q[-1], robot.q_observe, config)
    return _Motion(approach, descend, release, lift, back)


def _report(
    motion: _Motion,
    trajectory: Trajectory,
    checks: VerificationReport,
    poses: PlacementPoses,
    timing_ms: StageTimes,
) -> PlanReport:
    joint_moves = [motion.approach, motion.back]
    moves = [*joint_moves, motion.descend.path, motion.lift.path]
    dt = trajectory.dt_s
    collision = checks.collision
    usage = {w.quantity: w.ratio for w in checks.limit_usage}
    return PlanReport(
        # A phase's samples after the first each stand for one period; the first phase also holds t = 0.
        phase_durations_s={
            phase: (stop - start - (0 if start else 1)) * dt for phase, (start, stop) in trajectory.phases.items()
        },
        segments=tuple(
            SegmentFigures(m.name, m.duration_s, m.min_duration_s, m.synchronization) for m in [*moves, motion.release]
        ),
        line_time_stretch={m.name: m.time_stretch for m in (motion.descend, motion.lift)},
        ruckig_min_duration_sum_s=float(sum(m.min_duration_s for m in moves)),
        dwell_s=motion.release.duration_s,
        total_duration_s=trajectory.duration_s,
        synchronization=tuple(sorted({m.synchronization for m in joint_moves} - {"none"})),
        max_line_deviation_m=checks.max_line_deviation_m,
        max_eye_tilt_rad=checks.max_eye_tilt_rad,
        min_collision_distance_m=collision.min_distance_m,
        closest_pair=collision.closest_pair,
        min_distance_lower_bound_m=collision.min_distance_bound_m,
        min_self_distance_m=collision.min_self_distance_m,
        closest_self_pair=collision.closest_self_pair,
        collision_distance_queries=collision.n_distance_queries,
        collision_pairs=collision.n_pairs,
        eye_margin_m=poses.eye_margin_m,
        required_margin_m=poses.required_margin_m,
        min_eye_clearance_m=checks.min_eye_clearance_m,
        limit_usage=LimitUsage(usage["velocity"], usage["acceleration"], usage["jerk"]),
        timing_ms=timing_ms,
    )


def plan_placement(
    task: PlacementTask,
    robot: Robot,
    q_start: np.ndarray,
    cell: Cell,
    config: PlanningConfig,
    ik: IkConfig | None = None,
) -> Plan:
    """A verified placement trajectory from rest at ``q_start`` [rad], returning to ``robot.q_observe``
    (IK of the placement's poses with the settings ``ik``, default ``IkConfig()``).

    Raises ``StartOutOfLimits``, ``BollardInKeepOut``, ``InsufficientMargin``, ``TargetOutOfReach`` /
    ``IkNoSolution`` / ``NearSingularity`` (IK of the poses), ``LineTrackingFailed``, ``LimitViolation``,
    ``LineDeviation``, ``CollisionDetected``, ``OccupantTooClose`` or ``OccupiedBollard`` (rope already on
    the bollard, ``task.occupants``: the release above the highest eye's top plus its clearance would not
    go over the head, or a line leading away blocks every approach side of ``occupants.approach_yaws_deg``). ``Plan.report`` (a ``PlanReport``) holds durations, Ruckig
    minima, the checks' figures and the time each stage took [ms].
    """
    t0 = time.perf_counter()
    q_start = check_start(robot, q_start)
    check_bollard_region(task, cell, config)
    if not task.occupants.lines:
        return _plan_side(task, robot, q_start, cell, config, ik, 0.0, t0)
    # Lines leading away: try the approach sides in turn; refuse, naming each side's reason, if none is clear.
    refusals = []
    for yaw_deg in config.occupants.approach_yaws_deg:
        try:
            return _plan_side(task, robot, q_start, cell, config, ik, float(np.radians(yaw_deg)), t0)
        except CollisionDetected as exc:
            if not exc.obstacle.startswith("rope line"):
                raise
            refusals.append(f"side {yaw_deg:+.0f} deg: {exc}")
        except OccupantTooClose as exc:
            refusals.append(f"side {yaw_deg:+.0f} deg: {exc}")
    raise OccupiedBollard("a line leading away is in the way of every approach side (" + "; ".join(refusals) + ")")


def _plan_side(
    task: PlacementTask,
    robot: Robot,
    q_start: np.ndarray,
    cell: Cell,
    config: PlanningConfig,
    ik: IkConfig | None,
    yaw_rad: float,
    t0: float,
) -> Plan:
    """One approach side of :func:`plan_placement` (the eye turned ``yaw_rad`` about the axis)."""
    R_base_tcp_start = Kinematics(robot).placement(q_start, robot.tcp_frame).rotation
    poses = placement_poses(task, R_base_tcp_start, config, yaw_rad)

    solver = IkSolver(robot, robot.tcp_frame, ik)
    for T in (poses.T_base_above, poses.T_base_release, poses.T_base_retreat):
        solver.check_reach(T)
    q_above = refine_pose(robot, solver.solve(poses.T_base_above, q_start).q, poses.T_base_above, config.line)
    t1 = time.perf_counter()

    motion = _motion(robot, q_start, q_above, poses, config)
    trajectory, ranges = assemble(motion.pieces(), config.dt_s, robot.joint_names)
    t2 = time.perf_counter()

    lines = [
        LineSpec(m.name, *ranges[m.name], m.p_base_from, m.p_base_to, around_head=True)
        for m in (motion.descend, motion.lift)
    ]
    obstacles = cell_obstacles(task, cell, config.occupants)
    scene = build_scene(robot, obstacles, config.collision_padding_m, config.self_collision_padding_m)
    checks = verify(trajectory, robot, scene, lines, task, config)
    check_occupants(trajectory, robot, task, config)
    t3 = time.perf_counter()

    timing_ms = StageTimes(
        ik=1e3 * (t1 - t0), trajectory=1e3 * (t2 - t1), checks=1e3 * (t3 - t2), total=1e3 * (t3 - t0)
    )
    return Plan(trajectory=trajectory, report=_report(motion, trajectory, checks, poses, timing_ms))
