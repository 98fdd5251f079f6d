"""Online motion: every 4 ms cycle, Ruckig from the current commanded state to a target riding on the
predicted bollard.

Design: **Ruckig in joint space with IK targets.** Each cycle the eye's target pose is built from the
prediction (the head top ``p``, the axis ``up`` and a height ``s`` of the eye above the top along the
axis: approach and hover at ``clearance``, the descent down to the release depth, the retreat up),
solved by IK (warm-started from the last cycle's solution, a few Newton steps), and its joint velocity
from the Jacobian (the bollard's predicted velocity plus ``ds/dt`` along the axis). Ruckig (community
version, one input per cycle, no waypoints; to rest poses its position interface; riding on the head a
critically damped tracking law held within the same limits instead, see ``_pursue``) then
gives the next sample within the joint velocity, acceleration and jerk limits by construction, whatever
the target does (a measurement moving
the prediction by a few millimetres makes a step in the target, never in the commanded motion). Joint
space rather than Cartesian: the approach needs a large wrist rotation (Cartesian Ruckig on the eye's
position would leave the orientation and the joint limits to IK afterwards), and Ruckig's guarantees then
hold for the quantities the controller is limited by. The descent's ``s(t)`` is its own 1-DoF online
Ruckig profile (the static plan's line limits), so the eye goes down the moving axis jerk-limited.

A descending eye that can no longer brake above the head top is committed (``_committed_override``):
nothing sends it back up past the head. A short stop reserve, the bollard lost or the head out of reach
in the approach make the arm back off or hold rather than abort (``_backoff``, ``max_backoffs``).

Gates: the descent starts once the eye has held within ``track_tolerance_m`` across the axis of the
moving hover point (three times that along it) for ``settle_s`` and ``k sigma + padding + offset <= eye radius - head radius`` (sigma: the predicted
1-sigma across the axis; offset: the eye's distance from the predicted axis); while that fails the eye
goes back up and holds above, and after ``max_hold_s`` of holding (or ``max_blind_s`` without a
measurement) the loop aborts: it lifts the eye along the axis if it is low, then returns to the
park pose (the eye straight up, ``safe_height_m`` above the nominal head top, out of the heaving head's
reach), and reports why. Every commanded sample is checked (``mooring.cell.checks``) before
it is returned, the look moves before a track too: limits, and collisions with the predicted bollard and
quay (before the first measurement, with the cell's nominal ones); a failed limit or collision check stops
the arm (Ruckig to zero velocity) and aborts.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from ruckig import ControlInterface, InputParameter, OutputParameter, Result, Ruckig, Synchronization, Trajectory

from mooring.cell.checks import (
    Brake,
    CollisionMonitor,
    LimitMonitor,
    ObstacleDrift,
    check_clearance,
    eye_clearance_m,
)
from mooring.cell.config import LoopConfig
from mooring.cell.errors import StopReserveExceeded
from mooring.cell.tracker import Prediction
from planning.collision import build_scene
from planning.config import PlanningConfig
from planning.errors import CollisionDetected, InsufficientMargin, LimitViolation
from planning.obstacles import bollard_obstacle, quay_obstacle
from planning.task import BollardGeometry, PlacementTask
from robots.cell import Cell
from robots.errors import IkError
from robots.ik import IkConfig, IkSolver
from robots.kinematics import Kinematics
from robots.robot import JointLimits, Robot

_LIMIT_SCALE = 0.98  # Ruckig gets slightly stricter limits than the checks (rounding of sampled differences)
_SPEED_MATCH_MPS = 0.03  # the eye's speed relative to the hover point to count as riding on it [m/s]
_BRAKE_SAMPLES = 24  # instants of each candidate's braking profile that bound its joint reach
_BRAKE_STEPS = np.arange(_BRAKE_SAMPLES + 1, dtype=float)
_NO_BRAKE = 1e6  # the reach [rad] and travel [m] assumed when Ruckig gives no brake (finite: 0 * inf is NaN)
_LEAVING = ("retreat", "lift", "return", "backoff")  # phases moving away from the head
_PURSUIT = ("approach", "hover", "descend", "release", "retreat", "lift")  # phases riding on the moving head
_RANGE_PAD_RAD = 0.03  # the pursuit brakes to a stop this far inside each joint's range [rad]
REST_TOL = 1e-6  # the return is over when every joint is this close [rad] and this slow [rad/s]
_IK_HOLD_S = 0.2  # how long a target may stay without an IK solution before the loop aborts [s]
_E_X, _E_Y, _E_Z = np.eye(3)  # the base axes (read only)


class _PursuitBounds(NamedTuple):
    """The pursuit's per-joint bounds, from the arm's limits and the loop's settings (made once)."""

    jerk_max: np.ndarray  # the jerk limit, scaled as Ruckig's [rad/s^3]
    a_max: np.ndarray  # the acceleration limit, scaled as Ruckig's [rad/s^2]
    v_max: np.ndarray  # the speed bound: 0.9 of the limit [rad/s]
    a_b: np.ndarray  # the braking deceleration towards a range limit: half the acceleration limit [rad/s^2]
    t_j: np.ndarray  # the jerk-limited ramp to it [s]
    t_j2: np.ndarray  # its square [s^2]
    q_top: np.ndarray  # the range's top less the pad [rad]
    e_max: np.ndarray  # the largest error the law feeds back: critically damped, its steady speed relative to
    #   the target is w e / 2 [rad]

    @classmethod
    def of(cls, lim: JointLimits, loop: LoopConfig) -> _PursuitBounds:
        """Never faster towards a joint's range limit than it can brake from at ``a_b`` (and its jerk) before
        it (a target beyond the range stays unreached: the gates see the eye fall behind)."""
        a_b = 0.5 * lim.a_max
        t_j = a_b / lim.j_max
        return cls(
            _LIMIT_SCALE * lim.j_max,
            _LIMIT_SCALE * lim.a_max,
            0.9 * lim.v_max,
            a_b,
            t_j,
            t_j**2,
            lim.q_max - _RANGE_PAD_RAD,
            2.0 * loop.pursuit_catch_up * lim.v_max / loop.pursuit_omega_radps,
        )


@dataclass(frozen=True)
class Sample:
    """One commanded sample at ``t_s`` [s]: joints ``q`` [rad], ``qd`` [rad/s], ``qdd`` [rad/s^2], the
    ``phase``, and what the loop believed: the eye's height above the predicted head top ``h_m`` [m],
    its offset from the predicted axis ``offset_m`` [m], the predicted 1-sigma across the axis ``sigma_m``."""

    t_s: float
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    phase: str
    h_m: float
    offset_m: float
    sigma_m: float


@dataclass
class Outcome:
    """The attempt's end: ``outcome`` "placed" | "aborted" | None while running, ``reason``, the sample
    index at which the eye is let go (``release_index``)."""

    outcome: str | None = None
    reason: str | None = None
    release_index: int | None = None
    events: list[tuple[float, str]] = field(default_factory=list)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for 3-vectors (numpy's cross costs ~40 us a call, a sixth of a cycle)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _clip(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """``np.clip(x, lo, hi)`` bit for bit for bounds ``lo < 0 < hi`` (none a zero, whose sign the two would
    treat apart), without its Python layers (five a cycle)."""
    return np.minimum(np.maximum(x, lo), hi)


def eye_rotation_fast(up_base: np.ndarray, R_base_tcp_start: np.ndarray) -> np.ndarray:
    """``planning.task.eye_rotation`` (TCP z = -up, the yaw nearest the start's), with the cheap cross
    product; the tests check the two agree."""
    z = -np.asarray(up_base, dtype=float)
    x_s, y_s = R_base_tcp_start[:, 0], R_base_tcp_start[:, 1]
    x = x_s + _cross(y_s, z)
    x = x - (x @ z) * z
    if x @ x < 1e-18:
        x = x_s - (x_s @ z) * z
    x = x / np.sqrt(x @ x)
    R = np.empty((3, 3))  # the columns x, z x x, z (np.column_stack's generality costs ~10 us a cycle)
    R[:, 0], R[:, 1], R[:, 2] = x, _cross(z, x), z
    return R


def bollard_pose(p_top: np.ndarray, up: np.ndarray, height_m: float) -> pin.SE3:
    """The placement of ``planning.obstacles.bollard_obstacle``'s cylinder (its centre, z along the axis),
    without building a task and a coal shape every cycle; the tests check the two agree."""
    x = _cross(_E_X if abs(up[0]) < 0.9 else _E_Y, up)
    x = x / np.sqrt(x @ x)
    R = np.empty((3, 3))
    R[:, 0], R[:, 1], R[:, 2] = x, _cross(up, x), up
    return pin.SE3(R, p_top - 0.5 * height_m * up)


def _quay_pose_from_bollard(T_base_quay: np.ndarray, pred: Prediction, p_nominal_top: np.ndarray) -> pin.SE3:
    """The quay box's pose implied by the predicted bollard (the bollard stands rigidly on the quay, at
    ``T_base_quay`` (4, 4) in the nominal cell): the smallest rotation taking +z to the predicted axis,
    about the nominal head top."""
    up = pred.up_base
    axis = _cross(_E_Z, up)
    s = math.sqrt(axis.dot(axis))  # np.linalg.norm's own arithmetic, without its checks
    R = pin.exp3(axis / s * np.arcsin(min(s, 1.0))) if s > 1e-12 else np.eye(3)
    T = T_base_quay
    centre = R @ (T[:3, 3] - p_nominal_top) + pred.p_top_base
    return pin.SE3(R @ T[:3, :3], centre)


def search_shifts(kin: Kinematics, robot: Robot, q0: np.ndarray, loop: LoopConfig) -> list[np.ndarray]:
    """The search's looks: horizontal shifts (base frame) [m] of the lidar from its pose at ``q0``, along
    the horizontal of its spin axis (the direction its +-16.6 deg field of view is narrow in; the sweep
    itself sees the other way), ``search_step_m`` apart on alternate sides, out to ``search_radius_m``."""
    if loop.search_radius_m <= 0.0:
        return []
    z = kin.fk(q0, robot.lidar_frame)[:3, 2].copy()
    z[2] = 0.0
    if np.linalg.norm(z) < 0.5:  # the spin axis is not horizontal: the sweep sees around it already
        return []
    z /= np.linalg.norm(z)
    n = int(np.floor(loop.search_radius_m / loop.search_step_m + 1e-9))
    return [sign * k * loop.search_step_m * z for k in range(1, n + 1) for sign in (1.0, -1.0)]


class OnlinePlacement:
    """The placement as a state machine stepped once per cycle (see the module doc)."""

    def __init__(
        self,
        robot: Robot,
        cell: Cell,
        bollard: BollardGeometry,
        planning: PlanningConfig,
        loop: LoopConfig,
        q_start: np.ndarray,
        t0_s: float = 0.0,
    ) -> None:
        self.robot, self.cell, self.bollard, self.planning, self.loop = robot, cell, bollard, planning, loop
        self.dt = loop.dt_s
        self.kin = Kinematics(robot)
        self.tcp = robot.frame_id(robot.tcp_frame)
        self.ik = IkSolver(robot, robot.tcp_frame, IkConfig(n_random_seeds=0, check_reach=True))
        self.ik_full = IkSolver(robot, robot.tcp_frame)
        q0 = np.array(q_start, dtype=float)
        self.R_start = self._tcp(q0).rotation.copy()
        self.state = (q0.copy(), np.zeros(robot.nq), np.zeros(robot.nq))
        self.t_s = float(t0_s)
        self.phase = "wait"
        self.result = Outcome()
        self.index = 0  # index of the current sample (0 = the start state)
        self.stage_s: dict[str, float] = {"ik": 0.0, "ruckig": 0.0, "checks": 0.0}  # the last cycle's [s]
        self.q_target: np.ndarray | None = None
        self.q_home: np.ndarray = robot.q_observe  # where "return" goes: the observation pose, or the park
        self.q_look: np.ndarray | None = None  # while waiting: joints that put the lidar over a candidate
        self.p_look: np.ndarray | None = None  # the TCP position [m] (base) of ``q_look``
        self.q_wait = q0.copy()  # where the wait began: the search's looks are shifts from here
        self.search_left = search_shifts(self.kin, robot, q0, loop)  # the looks not yet made (base, [m])
        self.searched = 0
        self.ik_failed_since: float | None = None
        self.reserve_noted = False  # a short stop reserve while leaving was logged
        self.hold_since: float | None = None
        self.backoffs = 0  # how often the approach backed off to its start for a short stop reserve
        self.committed = False  # the descending eye has reached the head top: it goes on down, never back up
        self.committed_notes: set[str] = set()  # what was overridden by the commitment (each logged once)
        self.settled_since: float | None = None
        self.reach_room_rad = np.inf  # how far the eye's joint target is inside the nearest joint limit [rad]
        self.reach_joint = 0  # that joint's index
        self.descent_paused = False  # the descent waits at its height for the eye to catch up (_pace_descent)
        self.paused_s = 0.0  # how long this descent has waited so far [s]
        self.phase_since = float(t0_s)
        self.s = np.array([planning.clearance_m, 0.0, 0.0])  # eye height above the top, its rate and accel.
        self.eye_prev: np.ndarray | None = None
        self._eye_last: tuple[bytes, np.ndarray] | None = None  # (joints' bytes, the eye there) (_eye)
        self.p_nominal_top = cell.p_base_head_top
        # Ruckig, joint space
        lim = robot.limits
        self.otg = Ruckig(robot.nq, self.dt)
        self.inp = InputParameter(robot.nq)
        self.out = OutputParameter(robot.nq)
        self.inp.max_velocity = (_LIMIT_SCALE * lim.v_max).tolist()
        self.inp.max_acceleration = (_LIMIT_SCALE * lim.a_max).tolist()
        self.inp.max_jerk = (_LIMIT_SCALE * lim.j_max).tolist()
        self.inp.synchronization = Synchronization.Time
        # Ruckig, the brake from each candidate sample (its joint travel bounds the stop's reach)
        self.otg_brake = Ruckig(robot.nq)
        self.inp_brake = InputParameter(robot.nq)
        self.inp_brake.max_velocity, self.inp_brake.max_acceleration = self.inp.max_velocity, self.inp.max_acceleration
        self.inp_brake.max_jerk = self.inp.max_jerk
        self.inp_brake.control_interface = ControlInterface.Velocity
        self.inp_brake.target_velocity = [0.0] * robot.nq
        self.inp_brake.target_acceleration = [0.0] * robot.nq
        self.brake = Trajectory(robot.nq)
        # Ruckig, the eye's height along the axis
        self.otg_s = Ruckig(1, self.dt)
        self.inp_s = InputParameter(1)
        self.out_s = OutputParameter(1)
        self.inp_s.max_velocity = [loop.descent_v_mps]
        self.inp_s.max_acceleration = [loop.descent_a_mps2]
        self.inp_s.max_jerk = [loop.descent_j_mps3]
        self.inp_s_stop = InputParameter(1)  # the height profile's brake: where the eye could stop
        self.inp_s_stop.max_velocity, self.inp_s_stop.max_acceleration = (
            self.inp_s.max_velocity,
            self.inp_s.max_acceleration,
        )
        self.inp_s_stop.max_jerk = self.inp_s.max_jerk
        self.inp_s_stop.control_interface = ControlInterface.Velocity
        self.inp_s_stop.target_velocity, self.inp_s_stop.target_acceleration = [0.0], [0.0]
        self.otg_s_stop = Ruckig(1)
        self.s_stop = Trajectory(1)
        # checks
        nominal = PlacementTask(self.p_nominal_top, np.array([0.0, 0.0, 1.0]), bollard, 0.0)
        obstacles = [bollard_obstacle(nominal), quay_obstacle(cell)]
        self.scene = build_scene(robot, obstacles, planning.collision_padding_m, planning.self_collision_padding_m)
        extents = {
            "bollard": float(np.hypot(0.5 * bollard.height_m, bollard.head_radius_m)),
            "quay": 0.5 * float(np.linalg.norm(cell.quay.size_m)),
        }
        self.collisions = CollisionMonitor(self.scene, extents)
        # the nominal quay's pose, made once (a property of the cell: ~60 us a cycle when asked every cycle)
        self.T_base_quay = T_base_quay = np.asarray(cell.quay.T_base_quay, dtype=float)
        self.nominal_poses = {  # before a track (the look moves): the bollard and quay where the cell has them
            "bollard": bollard_pose(self.p_nominal_top, np.array([0.0, 0.0, 1.0]), bollard.height_m),
            "quay": pin.SE3(T_base_quay[:3, :3], T_base_quay[:3, 3]),
        }
        self.limits = LimitMonitor(robot, self.dt, planning.checks.limit_rtol, q0)
        self._bounds = _PursuitBounds.of(lim, loop)  # the pursuit's (_target, _pursue), made once
        self.eye_radius = planning.eye_radius_m
        self.margin = planning.eye_radius_m - bollard.head_radius_m
        self.s_bottom = -(bollard.head_depth_m + planning.release_depth_m)

    # -- helpers ---------------------------------------------------------------------------------------
    def _tcp(self, q: np.ndarray) -> pin.SE3:
        """``T_base_tcp`` at ``q`` [rad] (a copy)."""
        self.kin.update_placements(q)
        return self.kin.frame_placement(self.tcp).copy()

    def _eye(self, q: np.ndarray) -> np.ndarray:
        """The eye's centre [m] (the TCP) in the base frame at ``q`` [rad] (read only: the last one is kept,
        as a cycle's checked sample is the next cycle's commanded state)."""
        key = q.tobytes()
        if self._eye_last is None or self._eye_last[0] != key:
            eye = np.array(self._tcp(q).translation)
            eye.flags.writeable = False  # shared by the cycles that ask for it: nobody may change it
            self._eye_last = (key, eye)
        return self._eye_last[1]

    def _event(self, text: str) -> None:
        self.result.events.append((self.t_s, text))

    def _set_phase(self, phase: str) -> None:
        self._event(f"{self.phase} -> {phase}")
        if phase != "descend":
            self.committed = False
        self.descent_paused, self.paused_s = False, 0.0
        self.phase = phase
        self.phase_since = self.t_s
        self.settled_since = None

    def _park(self) -> np.ndarray:
        """Joints with the eye straight above where it is, ``safe_height_m`` above the nominal head top."""
        q = self.state[0]
        T = self._tcp(q)
        p = T.translation.copy()
        p[2] = max(p[2], self.p_nominal_top[2] + self.loop.safe_height_m)
        try:
            return self.ik_full.solve(pin.SE3(T.rotation.copy(), p), q).q
        except IkError as exc:
            self._event(f"no IK for the park pose ({exc}); returning to the observation pose")
            return self.robot.q_observe

    def set_clock(self, t_s: float) -> None:
        """The loop's clock is the controller's: ``t_s`` [s], the time stamp of its newest feedback. A
        clock ahead of this one by more than half a cycle (cycles lost or not answered) moves it on (and
        is logged); it never moves back. The next sample is then for ``t_s + dt``."""
        if t_s > self.t_s + 0.5 * self.dt:
            self._event(f"the controller's clock is {1e3 * (t_s - self.t_s):.1f} ms ahead: the loop's time moved on")
            self.t_s = float(t_s)

    def _backoff_pose(self) -> np.ndarray:
        """Where a backing-off approach goes: the last look's joints, else where the wait began (above
        the head's reach, the bollard in view) [rad]."""
        return self.q_wait if self.q_look is None else self.q_look

    def _backoff(self, reason: str) -> None:
        """A short stop reserve in the approach (the arm, still above the head, heading down into a head
        heaving up) or the bollard lost in it: back off to :meth:`_backoff_pose` and approach again once
        there and seeing it (blind there: it waits up to ``max_hold_s``, then aborts), at most
        ``max_backoffs`` times (then the attempt aborts as before)."""
        self.backoffs += 1
        self.hold_since = None
        self._event(f"back off to the start and approach again ({self.backoffs} of {self.loop.max_backoffs}): {reason}")
        self._set_phase("backoff")

    def abort(self, reason: str) -> None:
        """Abort from outside the motion (e.g. the loop's perception failed): as any abort, lift along the
        axis if low, then return; an attempt already ended (placed or aborted) keeps its outcome."""
        if self.result.outcome is not None:
            self._event(f"after the outcome: {reason}")
            return
        if self._committed_override("abort", reason):
            return
        self._abort(reason)

    def _committed_override(self, kind: str, reason: str) -> bool:
        """Whether the eye is committed to its descent (it reached the head top going down), so that a
        gate, a check or an abort that would send it back up past the head lets it go on down to its
        release around the neck instead: lifting it back through the head's height takes as long as going
        on, and a head that heaves into a rising eye is what touched it (``hs:2.5``). Logged once per kind."""
        if not (self.committed and self.phase == "descend"):
            return False
        if kind not in self.committed_notes:
            self.committed_notes.add(kind)
            self._event(f"committed below the head top: on down to the release rather than back up ({kind}: {reason})")
        return True

    def _abort(self, reason: str) -> None:
        if self.result.outcome is None:
            self.result.outcome, self.result.reason = "aborted", reason
            self._event(f"abort: {reason}")
            self.q_home = self._park()
        low = self.phase in ("descend", "release", "retreat") or self.s[0] < self.planning.clearance_m - 0.01
        self._set_phase("lift" if low else "return")

    def _s_lowest(self) -> float:
        """The lowest height above the head top [m] the eye's height profile reaches if it brakes now
        (jerk-limited, the descent's limits): below the top, going back up means first going further down."""
        self.inp_s_stop.current_position = [float(self.s[0])]
        self.inp_s_stop.current_velocity = [float(self.s[1])]
        self.inp_s_stop.current_acceleration = [float(self.s[2])]
        if self.otg_s_stop.calculate(self.inp_s_stop, self.s_stop) not in (Result.Working, Result.Finished):
            return -np.inf  # no brake: as if it could not stop above anything
        # the brake's end (Ruckig's position_extrema reports 0.0 for velocity-interface profiles, see _brake)
        return float(min(self.s[0], self.s_stop.at_time(float(self.s_stop.duration))[0][0]))

    def _s_step(self, s_goal: float) -> None:
        self.inp_s.current_position = [float(self.s[0])]
        self.inp_s.current_velocity = [float(self.s[1])]
        self.inp_s.current_acceleration = [float(self.s[2])]
        self.inp_s.target_position = [s_goal]
        self.inp_s.target_velocity = [0.0]
        self.inp_s.target_acceleration = [0.0]
        self.otg_s.update(self.inp_s, self.out_s)
        self.s = np.array([self.out_s.new_position[0], self.out_s.new_velocity[0], self.out_s.new_acceleration[0]])

    def _target(self, pred: Prediction) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Joint target, its velocity and acceleration for the eye at height ``s`` above the predicted
        head top (the acceleration fed forward: without it Ruckig's pursuit of a heaving target lags by
        centimetres in a rough sea)."""
        up = pred.up_base
        R = eye_rotation_fast(up, self.R_start)
        p = pred.p_top_base + self.s[0] * up
        v = pred.v_base + self.s[1] * up + self.s[0] * pred.up_rate_base
        omega = _cross(up, pred.up_rate_base)  # the eye's z (= -up) turns with the axis
        q_near = self.state[0] if self.q_target is None else self.q_target
        try:
            solver = self.ik if self.q_target is not None else self.ik_full
            q_t = solver.solve(pin.SE3(R, p), q_near).q
        except IkError as exc:
            if self.ik_failed_since is None:
                self.ik_failed_since = self.t_s
            # in the approach the arm is not yet near the head: it holds where it is (braking, the stop
            # reserve checked) for the head to come back within reach, as a hold above would
            if self.t_s - self.ik_failed_since > (self.loop.max_hold_s if self.phase == "approach" else _IK_HOLD_S):
                reason = f"no IK solution for the eye's target: {exc}"
                if self.phase in ("retreat", "lift"):  # already leaving: straight on to the park (joints, no IK)
                    self._event(f"{reason}; on to the park pose")
                    self.q_home = self._park() if self.result.outcome is None else self.q_home
                    self._set_phase("return")
                else:
                    self._abort(reason)
            return None
        self.ik_failed_since = None
        self.q_target = q_t
        self.kin.update(q_t)
        J = self.kin.frame_jacobian(self.tcp)
        lim = self.robot.limits
        # least squares: the exact solution for 6 joints, the minimum-norm one for a redundant arm (Panda)
        v_max, a_b = self._bounds.v_max, self._bounds.a_b
        qd_t = _clip(np.linalg.lstsq(J, np.concatenate([v, omega]), rcond=None)[0], -v_max, v_max)
        a = pred.a_base + self.s[2] * up + 2.0 * self.s[1] * pred.up_rate_base
        bias = self.kin.frame_bias_acceleration(q_t, qd_t, self.tcp)
        qdd_t = np.linalg.lstsq(J, np.concatenate([a - bias[:3], -bias[3:]]), rcond=None)[0]
        # the room the target keeps to each joint's limits over the reach horizon, at its rate towards them
        horizon = self.loop.reach_horizon_s
        room = np.minimum(
            lim.q_max - q_t - np.maximum(qd_t, 0.0) * horizon, q_t - lim.q_min + np.minimum(qd_t, 0.0) * horizon
        )
        self.reach_joint = int(np.argmin(room))
        self.reach_room_rad = float(room[self.reach_joint])
        return q_t, qd_t, _clip(qdd_t, -a_b, a_b)

    def _pursue(
        self, q_t: np.ndarray, qd_t: np.ndarray, qdd_t: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The pursuit's next sample towards the moving target ``q_t`` [rad], ``qd_t`` [rad/s], ``qdd_t``
        [rad/s^2]: a critically damped tracking law per joint, the target's acceleration fed forward,
        ``a = qdd_t + 2 w (qd_t - qd) + w^2 (q_t - q)`` (``w = pursuit_omega_radps``), the joint error taken
        at most so large that the speed it asks relative to the target is ``pursuit_catch_up`` of the
        joint's limit (a far target is approached at a speed the arm can still stop from near the head),
        then held within the limits: the acceleration only so large that the jerk can take it back to zero
        before the speed bound (0.9 of the limit, less towards a joint's range limit: at half its
        acceleration after its jerk ramp it can stop 0.03 rad inside it), within the acceleration limit,
        and reached at most at the jerk limit within the cycle (the sample integrates that constant jerk).

        A linear law, not Ruckig's velocity interface: Ruckig reaches each cycle's goal velocity in the
        least time, at full jerk, however small the change, so that every frame's correction of the
        prediction (a few mm and tens of mm/s) drove the joints to their acceleration limit and back; the
        eye swung 20-50 mm off the axis with the target's own acceleration below half the limit
        (``python -m mooring.cell.tracking``). The linear law answers a step of the target in proportion,
        with its time constant ``1 / w``, and has no steady error on a target moving at constant
        acceleration. Ruckig's position interface plans as if the target stood still (it arrives where the
        target was, 4-9 cm behind it in a HS 2.5 m sea)."""
        q, qd, qdd = self.state
        lim = self.robot.limits
        dt = self.dt
        w = self.loop.pursuit_omega_radps
        jerk_max, a_max, v_max, a_b, t_j, t_j2, q_top, e_max = self._bounds
        room_hi = np.maximum(q_top - q, 0.0)
        room_lo = np.maximum(q - lim.q_min - _RANGE_PAD_RAD, 0.0)
        # the speed v whose stop v^2 / (2 a_b) + v t_j (the ramp's travel) fits in the room left
        v_hi = np.minimum(v_max, a_b * (np.sqrt(t_j2 + 2.0 * room_hi / a_b) - t_j))
        v_lo = np.minimum(v_max, a_b * (np.sqrt(t_j2 + 2.0 * room_lo / a_b) - t_j))
        a_goal = qdd_t + 2.0 * w * (qd_t - qd) + w * w * _clip(q_t - q, -e_max, e_max)
        # an acceleration a the jerk limit can take back to zero within the speed left: qd + a|a| / 2j in bounds
        left_hi, left_lo = v_hi - qd, -v_lo - qd
        a_hi = np.sign(left_hi) * np.sqrt(2.0 * jerk_max * np.abs(left_hi))
        a_lo = np.sign(left_lo) * np.sqrt(2.0 * jerk_max * np.abs(left_lo))
        a_goal = _clip(np.clip(a_goal, np.minimum(a_lo, a_hi), a_hi), -a_max, a_max)  # (a_hi may be a zero)
        jerk = _clip((a_goal - qdd) / dt, -jerk_max, jerk_max)
        q_new = q + qd * dt + qdd * dt**2 / 2.0 + jerk * dt**3 / 6.0
        qd_new = qd + qdd * dt + jerk * dt**2 / 2.0
        return q_new, qd_new, qdd + jerk * dt

    def _ruckig(
        self, q_t: np.ndarray | None, qd_t: np.ndarray | None, qdd_t: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Ruckig's next sample from the commanded state: to the state ``q_t``, ``qd_t``, ``qdd_t``; with
        ``q_t`` None, to the velocity ``qd_t`` (None: zero, a brake) and acceleration ``qdd_t``."""
        q, qd, qdd = self.state
        self.inp.current_position, self.inp.current_velocity, self.inp.current_acceleration = (
            q.tolist(),
            qd.tolist(),
            qdd.tolist(),
        )
        if q_t is None:  # to a velocity (zero: brake to a standstill wherever that is)
            self.inp.control_interface = ControlInterface.Velocity
            self.inp.target_velocity = [0.0] * self.robot.nq if qd_t is None else qd_t.tolist()
        else:
            assert qd_t is not None
            self.inp.control_interface = ControlInterface.Position
            self.inp.target_position = q_t.tolist()
            self.inp.target_velocity = qd_t.tolist()
        self.inp.target_acceleration = [0.0] * self.robot.nq if qdd_t is None else qdd_t.tolist()
        result = self.otg.update(self.inp, self.out)
        if result not in (Result.Working, Result.Finished):
            self.inp.synchronization = Synchronization.No
            result = self.otg.update(self.inp, self.out)
            self.inp.synchronization = Synchronization.Time
            if result not in (Result.Working, Result.Finished):
                raise RuntimeError(f"Ruckig refused the cycle's input ({result.name})")
        return np.array(self.out.new_position), np.array(self.out.new_velocity), np.array(self.out.new_acceleration)

    def _brake(self, new: tuple[np.ndarray, np.ndarray, np.ndarray], pred: Prediction | None) -> Brake:
        """The brake a stop from state ``new`` (q [rad], qd [rad/s], qdd [rad/s^2]) would command (Ruckig to
        zero velocity, as ``_stop``), and the obstacles' drift meanwhile (``_drift``). Its joint reach is
        bounded from ``_BRAKE_SAMPLES`` instants of the profile plus, between two of them, the step and
        ``a_max dt^2 / 8`` off the chord (Ruckig's own ``position_extrema`` is not used: for a
        velocity-interface profile it reports 0.0 as an extremum of joints that never go there); its
        4 ms samples are made only if a pair needs them."""
        q, qd, qdd = new
        self.inp_brake.current_position = q.tolist()
        self.inp_brake.current_velocity = qd.tolist()
        self.inp_brake.current_acceleration = qdd.tolist()
        nq = self.robot.nq
        if self.otg_brake.calculate(self.inp_brake, self.brake) not in (Result.Working, Result.Finished):
            no = ObstacleDrift(np.zeros((1, 3)), np.full(1, _NO_BRAKE), np.full(1, _NO_BRAKE))
            return Brake(np.full(nq, _NO_BRAKE), _NO_BRAKE, lambda: (q[None, :], no))  # nothing can be promised
        duration = float(self.brake.duration)
        if duration <= 0.0:
            return Brake(np.zeros(nq), 0.0, lambda: (q[None, :], self._drift(pred, np.zeros(1))))
        times = _BRAKE_STEPS * (duration / _BRAKE_SAMPLES)  # np.linspace(0, duration, n + 1), bit for bit,
        times[-1] = duration  # without its generality (a sixth of this method's time)
        path = np.array([q] + [self.brake.at_time(t)[0] for t in times[1:].tolist()])
        gap = duration / _BRAKE_SAMPLES
        reach = np.abs(path - q).max(axis=0) + np.abs(path[1:] - path[:-1]).max(axis=0)  # (np.diff's arithmetic)
        reach += 0.125 * self.robot.limits.a_max * gap**2
        drift_m = float(self._drift(pred, times).towards(None).max())
        profile = self.brake

        def samples() -> tuple[np.ndarray, ObstacleDrift]:
            t = np.arange(0.0, duration + self.dt, self.dt)
            q_s = np.array([q] + [profile.at_time(float(min(ti, duration)))[0] for ti in t[1:]])
            return q_s, self._drift(pred, t)

        return Brake(reach, drift_m, samples)

    def _drift(self, pred: Prediction | None, t_s: np.ndarray) -> ObstacleDrift:
        """Where the bollard (and the quay with it) goes at the times ``t_s`` (m,) [s] from now: its
        predicted translation ``v t + a t^2 / 2`` and, in any direction, the jerk bound's ``j t^3 / 6``
        (how far a sea with that jerk can leave the constant-acceleration prediction), the axis' tilt at
        the bollard's height and ``reserve_sigma_factor`` times the filter's rate uncertainty carried over
        t (default 0: see ``LoopConfig``); at most ``head_speed_mps`` t. Before a track: standing (the
        nominal cell)."""
        if pred is None:
            return ObstacleDrift.standing(len(t_s))
        shift = t_s[:, None] * pred.v_base + 0.5 * t_s[:, None] ** 2 * pred.a_base
        up_rate = pred.up_rate_base
        tilt = math.sqrt(up_rate.dot(up_rate)) * self.bollard.height_m  # (np.linalg.norm's arithmetic)
        margin = self.loop.head_jerk_mps3 * t_s**3 / 6.0 + tilt * t_s
        k = self.loop.reserve_sigma_factor
        if k > 0.0:
            sigma_v = float(np.sqrt(max(float(np.linalg.eigvalsh(pred.P_vel).max()), 0.0)))
            sigma_a = float(np.sqrt(max(float(np.linalg.eigvalsh(pred.P_acc).max()), 0.0)))
            margin = margin + k * (sigma_v * t_s + 0.5 * sigma_a * t_s**2)
        return ObstacleDrift(shift, margin, self.loop.head_speed_mps * t_s)

    def look(self, q_frame: np.ndarray, shift_base: np.ndarray, why: str = "over a candidate") -> bool:
        """Before any track: shift the lidar horizontally by ``shift_base`` [m] (base frame, z ignored) from
        where it was at a frame's joints ``q_frame`` [rad], at the same height and orientation, to look again
        at a candidate the detector saw near the edge of its field of view. Ignored once the loop has left
        "wait", for shifts below ``look_min_shift_m`` or within that of the current look, or without IK.
        Returns whether a new look target was set."""
        shift = np.array([float(shift_base[0]), float(shift_base[1]), 0.0])
        if self.phase != "wait" or self.result.outcome is not None or not np.all(np.isfinite(shift)):
            return False
        T = self._tcp(np.asarray(q_frame, float))
        p = T.translation + shift
        if np.linalg.norm(shift) < self.loop.look_min_shift_m and self.p_look is None:
            return False
        if self.p_look is not None and np.linalg.norm(p - self.p_look) < self.loop.look_min_shift_m:
            return False
        try:
            q = self.ik_full.solve(pin.SE3(T.rotation.copy(), p), self.state[0]).q
        except IkError as exc:
            self._event(f"no IK to look at the candidate {np.round(p, 3).tolist()} m ({exc})")
            return False
        self.q_look, self.p_look = q, p
        self.phase_since = self.t_s  # the wait for a bollard starts again from this look
        self._event(f"look: lidar shifted {np.round(1e3 * shift[:2]).tolist()} mm {why}")
        return True

    def _search(self) -> None:
        """Nothing seen yet: on reaching a look, watch it for ``search_dwell_s``, then make the next look
        of the search; once every look is made (or none is to be made), abort after the blind wait."""
        q, qd, _ = self.state
        if self.q_look is not None and (np.abs(q - self.q_look).max() > 1e-3 or np.abs(qd).max() > 1e-3):
            self.phase_since = self.t_s  # still on the way: the watch starts on arrival
            return
        waited = self.t_s - self.phase_since
        while self.search_left and waited > self.loop.search_dwell_s:
            shift = self.search_left.pop(0)
            self.searched += 1
            if self.look(self.q_wait, shift, f"to search ({self.searched} of {self.searched + len(self.search_left)})"):
                return
        if not self.search_left and waited > self.loop.max_blind_s * 5:
            where = (
                f" in {self.searched + 1} looks out to {self.loop.search_radius_m:.2f} m along the lidar's narrow field"
                if self.searched
                else ""
            )
            self._abort(f"no bollard seen{where}")

    # -- the cycle ----------------------------------------------------------------------------------------
    def _gates(self, pred: Prediction, eye: np.ndarray) -> tuple[float, float, float, bool]:
        h, clearance = eye_clearance_m(eye, pred.p_top_base, pred.up_base, self.eye_radius, self.bollard.head_radius_m)
        offset = self.margin - clearance
        sigma = pred.sigma_across_m()
        ok = self.loop.sigma_factor * sigma + self.loop.padding_m + offset <= self.margin
        return h, offset, sigma, ok

    def _in_reach(self) -> bool:
        """Whether the eye's joint target, moving on at its rate for ``reach_horizon_s``, stays at least
        ``reach_margin_rad`` inside every joint's range: the descent starts, and goes on until committed,
        only then (a head heaving or drifting out of the arm's
        range drags the eye's rim into it while the arm stands at the limit, ``hs:2.5`` seed 181)."""
        return self.reach_room_rad >= self.loop.reach_margin_rad

    def _reach_reason(self) -> str:
        return (
            f"the eye's target comes within {self.reach_room_rad:.3f} rad of joint {self.reach_joint + 1}'s limit "
            f"in {self.loop.reach_horizon_s:g} s (less than {self.loop.reach_margin_rad:g} rad)"
        )

    def _pace_descent(self, offset: float) -> None:
        """Gate the descent on how far the eye is off the axis it is given (``offset`` [m]: the commanded
        eye from the predicted axis, what the loop knows, never the truth): beyond ``descent_pause_m`` the
        descent brakes and waits at its height, riding on the head, until the eye is back within
        ``descent_resume_m``, for at most ``descent_pause_max_s`` in all per descent (then it goes on, as
        before). The eye falls behind its target when the descent's own motion along the axis and the
        head's together ask the joints for more than their acceleration: waiting takes the descent's
        share away while the pursuit closes the error (``python -m mooring.cell.tracking``)."""
        loop = self.loop
        if loop.descent_pause_m <= 0.0:
            return
        if self.committed:  # around the head already: on down to the release, not waiting at its level
            if self.descent_paused:
                self.descent_paused = False
                self._event(f"descent goes on: the eye {1e3 * offset:.1f} mm off the axis (committed)")
            return
        if self.descent_paused:
            self.paused_s += self.dt
            if offset <= loop.descent_resume_m or self.paused_s >= loop.descent_pause_max_s:
                self.descent_paused = False
                why = "back on the axis" if offset <= loop.descent_resume_m else "waited its longest"
                self._event(f"descent goes on: the eye {1e3 * offset:.1f} mm off the axis ({why})")
        elif offset > loop.descent_pause_m and self.paused_s < loop.descent_pause_max_s:
            self.descent_paused = True
            self._event(f"descent waits: the eye {1e3 * offset:.1f} mm off the axis")

    def _s_pause_goal(self) -> float:
        """Where a waiting descent holds [m above the head top]: where its height profile can brake to."""
        s_stop = self._s_lowest()
        return float(self.s[0]) if not np.isfinite(s_stop) else max(s_stop, self.s_bottom)

    def _hold(self, reason: str) -> None:
        if self.hold_since is None:
            self.hold_since = self.t_s
            self._event(f"hold: {reason}")
        if self.t_s - self.hold_since > self.loop.max_hold_s:
            self._abort(f"held above for {self.loop.max_hold_s:.1f} s: {reason}")

    def _advance_phase(
        self, pred: Prediction, eye: np.ndarray, h: float, offset: float, sigma: float, ok: bool
    ) -> None:
        loop, planning = self.loop, self.planning
        if self.phase == "descend" and not self.committed:
            # committed once a brake of the descent could no longer stop the eye above the commit height
            self.committed = h + (self._s_lowest() - self.s[0]) <= loop.commit_height_m
        if pred.age_s > loop.max_blind_s and self.phase in ("approach", "hover", "descend"):
            reason = f"no accepted measurement of the bollard for {pred.age_s:.2f} s"
            if self.phase == "approach" and self.backoffs < loop.max_backoffs:
                self._backoff(reason)
                return
            if not self._committed_override("blind", reason):
                self._abort(reason)
                return
        if self.phase == "wait":
            self._set_phase("approach")
        elif self.phase == "backoff":
            q, qd, _ = self.state
            if np.abs(q - self._backoff_pose()).max() < 1e-3 and np.abs(qd).max() < 1e-3:
                if pred.age_s <= loop.max_blind_s:
                    self.hold_since = None
                    self._set_phase("approach")
                else:  # back where it saw the bollard: wait there for it, as a hold above would
                    if self.hold_since is None:
                        self.hold_since = self.t_s
                        self._event("backed off: waiting for the bollard to be seen again")
                    if self.t_s - self.hold_since > loop.max_hold_s:
                        self._abort(
                            f"no accepted measurement of the bollard for {pred.age_s:.2f} s "
                            f"(backed off and waited {loop.max_hold_s:.1f} s)"
                        )
        elif self.phase == "approach":
            target = pred.p_top_base + planning.clearance_m * pred.up_base
            v_eye = np.zeros(3) if self.eye_prev is None else (eye - self.eye_prev) / self.dt
            if (
                np.linalg.norm(eye - target) < loop.track_tolerance_m
                and np.linalg.norm(v_eye - pred.v_base) < _SPEED_MATCH_MPS
            ):
                self._set_phase("hover")
        elif self.phase == "hover":
            riding = offset < loop.track_tolerance_m and abs(h - self.s[0]) < 3.0 * loop.track_tolerance_m
            if riding and ok and self._in_reach():
                self.hold_since = None
                if self.settled_since is None:
                    self.settled_since = self.t_s
                if self.t_s - self.settled_since >= loop.settle_s and abs(self.s[0] - planning.clearance_m) < 1e-4:
                    self._set_phase("descend")
            else:
                self.settled_since = None
                self._hold(
                    f"predicted {loop.sigma_factor:g} sigma {1e3 * loop.sigma_factor * sigma:.1f} mm + padding "
                    f"{1e3 * loop.padding_m:.0f} mm + eye offset {1e3 * offset:.1f} mm exceed the eye's margin "
                    f"{1e3 * self.margin:.0f} mm"
                    if not ok
                    else "the eye is not yet riding on the hover point"
                    if not riding
                    else self._reach_reason()
                )
        elif self.phase == "descend":
            # the eye below the head's underside (its centre at least half the release depth below it) and
            # around the axis with the padding to spare: let go there, even when the gate closes (rising back
            # past the head is the hazard then, not the release)
            below = h < -(self.bollard.head_depth_m + 0.5 * planning.release_depth_m)
            around = offset + loop.padding_m <= self.margin
            at_bottom = abs(self.s[0] - self.s_bottom) < 1e-5 and abs(self.s[1]) < 1e-6
            if below and around and (at_bottom or not ok):
                if not ok:
                    self._event("gate failed below the head: released around the neck rather than lifted past it")
                self._set_phase("release")
                self.result.release_index = self.index + 1
            elif self.committed and at_bottom and not around:
                self._hold("at the release depth the eye is not around the axis with the padding to spare")
            elif not ok and not self._committed_override("gate", "the clearance gate closed"):
                self._event("gate failed in the descent: back up to hover")
                self._set_phase("hover")
            elif not self._in_reach() and not self._committed_override("reach", self._reach_reason()):
                self._event(f"{self._reach_reason()} in the descent: back up to hover")
                self._set_phase("hover")
            else:
                self._pace_descent(offset)
        elif self.phase == "release":
            if self.t_s - self.phase_since >= planning.release_dwell_s:
                self._set_phase("retreat")
        elif self.phase in ("retreat", "lift"):
            if abs(self.s[0] - planning.retreat_height_m) < 1e-5 and abs(self.s[1]) < 1e-6:
                self._set_phase("return")

    def step(self, pred: Prediction | None) -> Sample:
        """The sample for the next cycle, ``t_s + dt``, from the prediction for that time (None before
        any measurement). Raises nothing: refusals end the attempt as "aborted" with the reason."""
        t_next = self.t_s + self.dt
        self.stage_s["ik"] = 0.0
        q, _, _ = self.state
        eye = self._eye(q)
        h = offset = sigma = float("nan")
        if pred is not None and self.phase not in ("return", "done", "stop"):
            h, offset, sigma, ok = self._gates(pred, eye)
            self._advance_phase(pred, eye, h, offset, sigma, ok)
        elif pred is None and self.phase == "wait":
            self._search()
        if self.t_s > self.loop.timeout_s and self.result.outcome is None and self.result.release_index is None:
            self._abort(f"the attempt took longer than {self.loop.timeout_s:.0f} s")
        s_goal = {
            "descend": self._s_pause_goal() if self.descent_paused else self.s_bottom,
            "release": self.s_bottom,
            "retreat": self.planning.retreat_height_m,
            "lift": self.planning.retreat_height_m,
        }.get(self.phase, self.planning.clearance_m)
        if self.phase in ("hover", "descend", "release", "retreat", "lift"):
            self._s_step(s_goal)
        zero = np.zeros(self.robot.nq)
        target: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        if self.phase == "return":
            target = (self.q_home, zero, zero)
        elif self.phase == "backoff":
            target = (self._backoff_pose(), zero, zero)
        elif self.phase in ("approach", "hover", "descend", "release", "retreat", "lift") and pred is not None:
            c0 = time.perf_counter()
            target = self._target(pred)
            self.stage_s["ik"] = time.perf_counter() - c0
            if self.phase == "return":  # the IK failure aborted
                target = (self.q_home, zero, zero)
        if target is None and self.phase not in ("wait", "done"):
            target = (self.state[0], zero, zero) if self.phase != "stop" else None
        if self.phase == "wait":
            target = (self.state[0] if self.q_look is None else self.q_look, zero, zero)
        elif self.phase == "done":
            target = (self.state[0], zero, zero)
        c1 = time.perf_counter()
        if target is not None and self.phase in _PURSUIT and pred is not None:
            new = self._pursue(*target)
        else:
            new = self._ruckig(*(target if target is not None else (None, None, None)))
        c2 = time.perf_counter()
        new = self._checked(new, pred, t_next, sigma)
        self.stage_s["ruckig"], self.stage_s["checks"] = c2 - c1, time.perf_counter() - c2
        if self.phase == "return" and np.abs(new[0] - self.q_home).max() < REST_TOL and np.abs(new[1]).max() < REST_TOL:
            self._set_phase("done")
            if self.result.outcome is None:
                self.result.outcome = "placed"
        if self.phase == "stop" and np.abs(new[1]).max() < 1e-9:
            self._set_phase("done")
        self.eye_prev = eye
        self.state = new
        self.t_s = t_next
        self.index += 1
        return Sample(t_next, new[0], new[1], new[2], self.phase, h, offset, sigma)

    def _checked(
        self,
        new: tuple[np.ndarray, np.ndarray, np.ndarray],
        pred: Prediction | None,
        t_s: float,
        sigma_m: float = float("nan"),
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``new`` checked (see the module doc), or what replaces it; ``sigma_m``: ``pred``'s 1-sigma across
        the axis [m] when this cycle's gates computed it already (NaN: computed here if needed)."""
        q = new[0]
        try:
            self.limits.check(q, t_s)
            if pred is None:
                self.collisions.check(q, self.nominal_poses, t_s)
            else:
                poses = {
                    "bollard": bollard_pose(pred.p_top_base, pred.up_base, self.bollard.height_m),
                    "quay": _quay_pose_from_bollard(self.T_base_quay, pred, self.p_nominal_top),
                }
                self.collisions.check(q, poses, t_s)
                if self.phase in ("hover", "descend"):
                    h, clearance = eye_clearance_m(
                        self._eye(q), pred.p_top_base, pred.up_base, self.eye_radius, self.bollard.head_radius_m
                    )
                    sigma = sigma_m if math.isfinite(sigma_m) else pred.sigma_across_m()
                    check_clearance(h, clearance, self.loop.sigma_factor * sigma, self.bollard.head_depth_m, t_s)
            if self.phase not in ("stop", "done"):
                self.collisions.check_stop(self._brake(new, pred), t_s)
        except InsufficientMargin as exc:
            if not self._committed_override("clearance", str(exc)):
                self._abort(str(exc))  # lift out along the axis; the sample itself is kinematically fine
        except StopReserveExceeded as exc:
            if pred is None:  # before a track the cell stands still: brake now (from a verified state)
                new = self._stop(exc, t_s)
            elif self._committed_override("stop reserve", str(exc)):
                pass
            elif self.phase == "approach" and self.backoffs < self.loop.max_backoffs:
                self._backoff(f"no safe stop near the moving head: {exc}")
            elif self.result.outcome is None and self.phase not in _LEAVING:  # a stop is the hazard: leave
                self._abort(f"no safe stop near the moving head: {exc}")
            elif not self.reserve_noted:  # leaving already: leaving on is safer than stopping in the head's way
                self.reserve_noted = True
                self._event(f"leaving with a short stop reserve: {exc}")
        except (LimitViolation, CollisionDetected) as exc:
            new = self._stop(exc, t_s)
        self.limits.accept(new[0])
        return new

    def _stop(self, exc: Exception, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A refused sample: abort with ``exc`` as the reason and brake from the last commanded state."""
        if self.result.outcome is None:
            self.result.outcome, self.result.reason = "aborted", str(exc)
        if self.phase != "stop":
            self._event(f"stop: {exc}")
        self.phase = "stop"
        new = self._ruckig(None, None)  # brake from the last commanded state, not the refused sample
        try:
            self.limits.check(new[0], t_s)
        except LimitViolation as beyond:  # the brake itself: nothing safer to command than braking on
            self._event(f"the brake leaves the limits: {beyond}")
        return new
