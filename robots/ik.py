"""Inverse kinematics: damped least squares on the SE(3) log error, several seeds, joint limits kept.

For a target ``T_base_target`` of frame F the error is ``log6(T_base_F(q)^-1 T_base_target)`` (a twist in
F's LOCAL frame). Each iteration solves ``J dq = -err`` by damped least squares with
``J = -Jlog6(err_pose^-1) J_local`` (Pinocchio's formulation), limits the step, and clamps ``q`` to the
joint limits. Seeds: ``q_near`` first (if it converges its solution is returned at once: the warm-started
fast path), then deterministic random seeds. Among converged, non-singular solutions the nearest to
``q_near`` wins; joints with more than one turn of range are shifted by whole turns towards ``q_near``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from configkit import Checked, setting
from robots.errors import IkNoSolution, InvalidTarget, NearSingularity, TargetOutOfReach
from robots.kinematics import Kinematics, check_q
from robots.robot import Robot
from robots.toml_io import build, read_toml, table

TWO_PI = 2.0 * np.pi
_EYE3 = np.eye(3)
_EYE6 = np.eye(6)  # (read only)


@dataclass(frozen=True)
class IkConfig(Checked):
    """IK settings (the only place their defaults live; load others with ``IkConfig.from_toml``).

    ``tol_pos_m`` [m] / ``tol_rot_rad`` [rad]: convergence thresholds. ``max_iterations`` per seed; a
    seed is abandoned after ``stall_iterations`` if its error (|position| [m] + |rotation| [rad]) is still
    above ``stall_error``.
    ``damping``: the damped-least-squares lambda^2 [-], added to ``err``-scaled damping
    ``damping_per_error`` * |err|^2 far from the target. ``max_step_rad`` [rad]: largest joint step norm.
    ``n_random_seeds`` tried after ``q_near``, drawn from ``np.random.default_rng(seed)``.
    ``sigma_min`` [-]: smallest singular value of the LOCAL Jacobian accepted at a solution.
    ``check_reach``: run the robot's wrist-reach test before iterating.
    """

    tol_pos_m: float = setting(1e-6, gt=0.0, le=1e-2, unit="m")
    tol_rot_rad: float = setting(1e-6, gt=0.0, le=1e-2, unit="rad")
    max_iterations: int = setting(40, ge=1, le=200)
    stall_iterations: int = setting(15, ge=1, le=200)
    stall_error: float = setting(1e-2, ge=0.0, le=100.0)
    damping: float = setting(1e-10, ge=0.0, le=1.0)
    damping_per_error: float = setting(1e-2, ge=0.0, le=100.0)
    max_step_rad: float = setting(1.0, gt=0.0, le=10.0, unit="rad")
    n_random_seeds: int = setting(32, ge=0, le=256)
    seed: int = setting(0, ge=0, lt=2**32)
    sigma_min: float = setting(1e-3, ge=0.0, le=1.0)
    check_reach: bool = True

    @classmethod
    def from_toml(cls, path: Path, key: str = "ik") -> IkConfig:
        """Settings from table ``[key]`` of the TOML file ``path`` (absent keys keep their defaults)."""
        return build(cls, table(read_toml(Path(path)), key, Path(path)), Path(path), key)


@dataclass(frozen=True)
class IkResult:
    """A solution: ``q`` [rad], the ``iterations`` it took, its residual ``error_pos_m`` [m] and
    ``error_rot_rad`` [rad], ``seed_index`` (0 = ``q_near``) and the Jacobian's ``sigma_min`` [-] there."""

    q: np.ndarray
    iterations: int
    error_pos_m: float
    error_rot_rad: float
    seed_index: int
    sigma_min: float


class IkSolver:
    """IK for one robot and frame with a reusable ``Kinematics`` (not thread-safe: one per thread)."""

    def __init__(self, robot: Robot, frame: str, config: IkConfig | None = None) -> None:
        self.robot = robot
        self.frame = frame
        self.config = config or IkConfig()
        self.model = robot.model
        self.kin = Kinematics(robot)
        self.frame_id = robot.frame_id(frame)
        self.q_min = np.asarray(robot.limits.q_min, dtype=float)
        self.q_max = np.asarray(robot.limits.q_max, dtype=float)
        if self.model.nq != self.model.nv:
            raise ValueError(f"robot {robot.name!r}: IK needs one coordinate per joint (nq == nv)")
        self._revolute = np.zeros(self.model.nq, dtype=bool)
        for joint in self.model.joints[1:]:
            self._revolute[joint.idx_q] = joint.shortname().startswith("JointModelR")
        self._wrist_in_frame = self._wrist_offset()

    def _wrist_offset(self) -> np.ndarray | None:
        """The wrist centre in the target frame, if it is fixed there (checked at two configurations);
        ``None`` (no reach test) otherwise."""
        reach = self.robot.reach
        if reach is None:
            return None
        wrist_id = self.robot.frame_id(reach.wrist_frame)
        offsets = []
        for q in (self.q_min + 0.3 * (self.q_max - self.q_min), self.q_min + 0.6 * (self.q_max - self.q_min)):
            self.kin.update(q)
            p_base_wrist = self.kin.frame_placement(wrist_id).translation.copy()
            offsets.append(self.kin.frame_placement(self.frame_id).actInv(p_base_wrist))
        return offsets[0] if np.allclose(offsets[0], offsets[1], atol=1e-9) else None

    def check_reach(self, T_target: pin.SE3) -> None:
        """``TargetOutOfReach`` if the target's wrist centre is outside the robot's reach sphere."""
        reach = self.robot.reach
        if reach is None or self._wrist_in_frame is None:
            return
        p_base_wrist = T_target.act(self._wrist_in_frame)
        offset = p_base_wrist - reach.center_m
        distance = math.sqrt(offset.dot(offset))  # (np.linalg.norm's own arithmetic, without its checks)
        if distance > reach.radius_m:
            raise TargetOutOfReach(self.frame, _p(T_target), distance, reach.radius_m)

    def _descend(self, T_target: pin.SE3, q0: np.ndarray) -> tuple[np.ndarray, int, float, float, bool]:
        """Iterate from ``q0``: (q, iterations, position error [m], rotation error [rad], converged)."""
        cfg = self.config
        kin, fid = self.kin, self.frame_id
        q = np.minimum(np.maximum(q0, self.q_min), self.q_max)
        eye6 = _EYE6
        e_pos = e_rot = np.inf
        for it in range(cfg.max_iterations + 1):
            kin.update(q)
            oMf = kin.frame_placement(fid)
            iMd = oMf.actInv(T_target)
            p_err, r_err = iMd.translation, pin.log3(iMd.rotation)
            e_pos, e_rot = math.sqrt(p_err @ p_err), math.sqrt(r_err @ r_err)
            if e_pos < cfg.tol_pos_m and e_rot < cfg.tol_rot_rad:
                return q, it, e_pos, e_rot, True
            if it == cfg.max_iterations or (it >= cfg.stall_iterations and e_pos + e_rot > cfg.stall_error):
                break
            err = pin.log6(iMd).vector
            J = -pin.Jlog6(iMd.inverse()) @ kin.frame_jacobian(fid, pin.LOCAL)
            lam = cfg.damping + cfg.damping_per_error * float(err @ err)
            dq = -J.T @ np.linalg.solve(J @ J.T + lam * eye6, err)
            norm = math.sqrt(dq @ dq)
            if norm > cfg.max_step_rad:
                dq *= cfg.max_step_rad / norm
            q = np.minimum(np.maximum(q + dq, self.q_min), self.q_max)
        return q, it, e_pos, e_rot, False

    def _sigma_min(self) -> float:
        """Smallest singular value of the LOCAL Jacobian at the configuration of the last
        ``Kinematics.update`` (from the eigenvalues of J J^T: cheaper than an SVD)."""
        J = self.kin.frame_jacobian(self.frame_id, pin.LOCAL)
        eigenvalues = np.linalg.eigvalsh(J @ J.T) if J.shape[1] >= 6 else np.linalg.eigvalsh(J.T @ J)
        return float(np.sqrt(max(eigenvalues[0], 0.0)))

    def _nearest_turns(self, q: np.ndarray, q_near: np.ndarray) -> np.ndarray:
        """``q`` with each revolute joint shifted by whole turns towards ``q_near`` where the limits allow."""
        turns = np.round((q_near - q) / TWO_PI) * self._revolute
        shifted = q + turns * TWO_PI
        ok = (shifted >= self.q_min) & (shifted <= self.q_max)
        return np.where(ok, shifted, q)

    def solve(self, T_base_target: np.ndarray | pin.SE3, q_near: np.ndarray) -> IkResult:
        """Joint angles [rad] putting the frame at ``T_base_target`` (4x4 or ``pin.SE3``), near ``q_near``.

        Raises ``TargetOutOfReach``, ``IkNoSolution`` or ``NearSingularity`` (see ``robots.errors``).
        """
        cfg = self.config
        T_target = _as_se3(T_base_target, self.frame)
        q_near = check_q(self.robot, q_near)
        if cfg.check_reach:
            self.check_reach(T_target)
        found: list[IkResult] = []
        singular: list[float] = []
        best = (np.inf, np.inf)
        seeds: np.ndarray | None = None
        for index in range(1 + cfg.n_random_seeds):
            if index == 0:
                q0 = q_near
            else:
                if seeds is None:  # q_near did not do: only now draw the random seeds (they cost time)
                    rng = np.random.default_rng(cfg.seed)
                    seeds = rng.uniform(self.q_min, self.q_max, (cfg.n_random_seeds, self.model.nq))
                q0 = seeds[index - 1]
            q, it, e_pos, e_rot, converged = self._descend(T_target, q0)
            if not converged:
                if e_pos + e_rot < sum(best):
                    best = (e_pos, e_rot)
                continue
            sigma = self._sigma_min()  # the Jacobians of data are those of the converged q
            if sigma < cfg.sigma_min:
                singular.append(sigma)
                continue
            result = IkResult(self._nearest_turns(q, q_near), it, e_pos, e_rot, index, sigma)
            if index == 0:
                return result
            found.append(result)
        if found:
            return min(found, key=lambda r: float(np.linalg.norm(r.q - q_near)))
        if singular:
            raise NearSingularity(self.frame, _p(T_target), max(singular), cfg.sigma_min)
        raise IkNoSolution(self.frame, _p(T_target), 1 + cfg.n_random_seeds, best[0], best[1])


def _as_se3(T_base_target: np.ndarray | pin.SE3, frame: str) -> pin.SE3:
    """The target as ``pin.SE3``; ``InvalidTarget`` unless it is a finite 4x4 rigid transform."""
    if isinstance(T_base_target, pin.SE3):
        return T_base_target
    T = np.asarray(T_base_target, dtype=float)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise InvalidTarget(frame, f"shape {T.shape}" if T.shape != (4, 4) else "non-finite entries")
    R = T[:3, :3]
    (a, b, c), (d, e, f), (g, h, i) = R.tolist()
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    if np.abs(R.T @ R - _EYE3).max() > 1e-9 or det < 0.0 or T[3].tolist() != [0.0, 0.0, 0.0, 1.0]:
        raise InvalidTarget(frame, "a rotation part that is not a proper rotation, or a bottom row not (0, 0, 0, 1)")
    return pin.SE3(T)


def _p(T: pin.SE3) -> tuple[float, float, float]:
    x, y, z = (float(v) for v in T.translation)
    return (x, y, z)


def solve_ik(
    robot: Robot,
    T_base_target: np.ndarray | pin.SE3,
    frame: str,
    q_near: np.ndarray,
    config: IkConfig | None = None,
) -> IkResult:
    """Joint angles [rad] putting ``frame`` at ``T_base_target`` (4x4, base frame), nearest ``q_near``.

    One-shot form of ``IkSolver(robot, frame, config).solve(T_base_target, q_near)``; a caller solving
    many targets (e.g. along a line) keeps an ``IkSolver``.
    """
    return IkSolver(robot, frame, config).solve(T_base_target, q_near)
