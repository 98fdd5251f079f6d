"""``plan_placement``: a verified, jerk-limited trajectory that lays the rope's eye over the bollard.

Phases (all between rest states, sampled at the controller period):
approach  joint move (Ruckig, phase-synchronised) from the start to the eye above the head;
descend   straight line down the bollard's axis until the eye is below the head's underside;
release   standstill while the gripper lets go;
retreat   straight line up the axis, then a joint move to the robot's observation pose.
The plan is a function of (task, robot, start state, cell, config): no globals, no I/O. It returns only
verified plans and raises a ``PlanningError`` subclass otherwise.
"""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin

from planning.assemble import Piece, assemble
from planning.collision import build_scene
from planning.config import PlanningConfig
from planning.errors import StartOutOfLimits
from planning.ik import IkSolver
from planning.keepout import check_bollard_region
from planning.line import LineMotion, plan_line
from planning.line_ik import refine_pose
from planning.obstacles import cell_obstacles
from planning.segments import TimedSegment, dwell, rest_to_rest
from planning.task import PlacementTask, placement_poses
from planning.types import Plan
from planning.verify import LineSpec, VerificationReport, verify
from robots.cell import Cell
from robots.kinematics import check_q
from robots.robot import Robot


def check_start(robot: Robot, q_start: np.ndarray) -> np.ndarray:
    """``q_start`` as an (nq,) array; ``StartOutOfLimits`` naming the first joint outside its limits."""
    q = check_q(robot, q_start)
    lim = robot.limits
    outside = np.flatnonzero((q < lim.q_min) | (q > lim.q_max))
    if outside.size:
        j = int(outside[0])
        raise StartOutOfLimits(robot.joint_names[j], float(q[j]), float(lim.q_min[j]), float(lim.q_max[j]))
    return q


def _joint_move(name: str, robot: Robot, q0: np.ndarray, q1: np.ndarray, config: PlanningConfig) -> TimedSegment:
    lim = robot.limits
    return rest_to_rest(name, q0, q1, lim.v_max, lim.a_max, lim.j_max, config.dt_s, config.synchronization)


def _segment_piece(segment: TimedSegment, phase: str) -> Piece:
    return Piece(segment.name, phase, segment.pos, segment.vel, segment.acc)


def _line_piece(line: LineMotion, phase: str) -> Piece:
    return Piece(line.name, phase, line.q, line.qd, line.qdd)


def _report(
    segments: list[TimedSegment],
    lines: list[LineMotion],
    trajectory_phases: dict[str, tuple[int, int]],
    dt_s: float,
    duration_s: float,
    checks: VerificationReport,
    eye_margin_m: float,
    required_margin_m: float,
    timing_ms: dict[str, float],
) -> dict:
    moves = [*segments, *(line.path for line in lines)]
    dwells = [m for m in segments if m.synchronization == "none"]
    moving = [m for m in moves if m not in dwells]
    return {
        "phase_durations_s": {p: (stop - start - (0 if start else 1)) * dt_s for p, (start, stop) in trajectory_phases.items()},
        "segments": [
            {"name": m.name, "duration_s": m.duration_s, "ruckig_min_duration_s": m.min_duration_s, "synchronization": m.synchronization}
            for m in moves
        ],
        "line_time_stretch": {line.name: line.time_stretch for line in lines},
        "ruckig_min_duration_sum_s": float(sum(m.min_duration_s for m in moving)),
        "dwell_s": float(sum(m.duration_s for m in dwells)),
        "total_duration_s": duration_s,
        "synchronization": sorted({m.synchronization for m in segments} - {"none"}),
        "max_line_deviation_m": checks.max_line_deviation_m,
        "min_collision_distance_m": checks.collision.min_distance_m,
        "closest_pair": checks.collision.closest_pair,
        "min_self_distance_m": checks.collision.min_self_distance_m,
        "min_distance_lower_bound_m": checks.collision.min_distance_bound_m,
        "closest_self_pair": checks.collision.closest_self_pair,
        "collision_distance_queries": checks.collision.n_distance_queries,
        "collision_pairs": checks.collision.n_pairs,
        "eye_margin_m": eye_margin_m,
        "required_margin_m": required_margin_m,
        "min_eye_clearance_m": checks.min_eye_clearance_m,
        "limit_usage": {w.quantity: w.ratio for w in checks.limit_usage},
        "timing_ms": timing_ms,
    }


def plan_placement(
    task: PlacementTask, robot: Robot, q_start: np.ndarray, cell: Cell, config: PlanningConfig
) -> Plan:
    """A verified placement trajectory from rest at ``q_start`` [rad], returning to ``robot.q_observe``.

    Raises ``StartOutOfLimits``, ``BollardInKeepOut``, ``InsufficientMargin``, ``TargetOutOfReach`` /
    ``IkNoSolution`` / ``NearSingularity`` (IK of the poses), ``LineTrackingFailed``, ``LimitViolation``,
    ``LineDeviation`` or ``CollisionDetected``. ``Plan.report`` holds durations, Ruckig minima, the checks'
    figures and the time each stage took.
    """
    t0 = time.perf_counter()
    q_start = check_start(robot, q_start)
    check_bollard_region(task, cell, config)
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q_start)
    R_base_tcp_start = data.oMf[robot.frame_id(robot.tcp_frame)].rotation.copy()
    poses = placement_poses(task, R_base_tcp_start, config)

    solver = IkSolver(robot, robot.tcp_frame)
    for T in (poses.T_base_above, poses.T_base_release, poses.T_base_retreat):
        solver.check_reach(T)
    q_above = refine_pose(robot, solver.solve(poses.T_base_above, q_start).q, poses.T_base_above, config.line)
    t1 = time.perf_counter()

    approach = _joint_move("approach", robot, q_start, q_above, config)
    descend = plan_line("descend", robot, q_above, poses.T_base_above, poses.T_base_release.translation, config.line, config.dt_s)
    q_bottom = descend.q[-1]
    release = dwell("release", q_bottom, config.release_dwell_s, config.dt_s)
    lift = plan_line("lift", robot, q_bottom, poses.T_base_release, poses.T_base_retreat.translation, config.line, config.dt_s)
    back = _joint_move("return", robot, lift.q[-1], robot.q_observe, config)
    trajectory, ranges = assemble(
        [
            _segment_piece(approach, "approach"),
            _line_piece(descend, "descend"),
            _segment_piece(release, "release"),
            _line_piece(lift, "retreat"),
            _segment_piece(back, "retreat"),
        ],
        config.dt_s,
        robot.joint_names,
    )
    t2 = time.perf_counter()

    specs = [
        LineSpec(line.name, *ranges[line.name], line.p_base_from, line.p_base_to, around_head=True)
        for line in (descend, lift)
    ]
    scene = build_scene(robot, cell_obstacles(task, cell), config.collision_padding_m, config.self_collision_padding_m)
    checks = verify(trajectory, robot, scene, specs, task, config)
    t3 = time.perf_counter()

    timing_ms = {"ik": (t1 - t0) * 1e3, "trajectory": (t2 - t1) * 1e3, "checks": (t3 - t2) * 1e3, "total": (t3 - t0) * 1e3}
    report = _report(
        [approach, release, back], [descend, lift], trajectory.phases, config.dt_s, trajectory.duration_s,
        checks, poses.eye_margin_m, poses.required_margin_m, timing_ms,
    )
    return Plan(ok=True, trajectory=trajectory, report=report)
