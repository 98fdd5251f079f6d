"""Errors raised while loading an arm or evaluating its kinematics.

Every exception carries the context that caused it (robot, file, joint, limit, frame) as attributes, and
its message is one sentence naming them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from configkit import ConfigError

NO_VALUE = object()  # RobotConfigError without a value to show


class RobotError(Exception):
    """Base class of the errors of the ``robots`` package."""


class UnknownRobot(RobotError):
    """``load(name)`` was asked for an arm that has no ``robots/<name>/config.toml``."""

    def __init__(self, name: str, known: tuple[str, ...]) -> None:
        self.name = name
        self.known = known
        super().__init__(f"unknown robot {name!r}; known robots are: {', '.join(known)}.")


class RobotConfigError(RobotError, ConfigError):
    """A robot or cell configuration file is malformed (missing or unknown key, wrong shape, type or value).

    A :class:`configkit.ConfigError` (the project's one configuration error): ``path`` the file, ``key``
    the dotted key, ``problem`` what is wrong or what is allowed, ``value`` the value when one was given.
    """

    def __init__(self, path: Path | str, key: str, problem: str, value: Any = NO_VALUE) -> None:
        self.path = Path(path)
        self.problem = problem
        ConfigError.__init__(
            self, key, None if value is NO_VALUE else value, problem, str(path), has_value=value is not NO_VALUE
        )


class LimitLooserThanUrdf(RobotConfigError):
    """A configured joint limit is looser than the URDF's (config limits may only be stricter)."""

    def __init__(self, path: Path | str, joint: str, limit: str, value: float, urdf_value: float) -> None:
        super().__init__(
            path,
            "limits",
            f"joint {joint!r}: {limit} = {value:g} is looser than the URDF's {urdf_value:g}",
        )
        self.joint = joint
        self.limit = limit
        self.value = value
        self.urdf_value = urdf_value


class ModelSourceNotFound(RobotError):
    """The URDF (or the installed package that should hold it) cannot be found."""

    def __init__(self, robot: str, where: str) -> None:
        self.robot = robot
        self.where = where
        super().__init__(f"robot {robot!r}: model file not found: {where}.")


class InvalidJointVector(RobotError):
    """A joint vector ``q`` has the wrong shape or non-finite entries for this robot."""

    def __init__(self, robot: str, shape: tuple[int, ...], nq: int, finite: bool) -> None:
        self.robot = robot
        self.shape = shape
        self.nq = nq
        self.finite = finite
        what = f"shape {shape}, expected ({nq},)" if shape != (nq,) else "non-finite entries"
        super().__init__(f"robot {robot!r}: joint vector q has {what}.")


class IkError(RobotError):
    """Inverse kinematics found no acceptable joint solution for a target pose of a frame."""

    def __init__(self, frame: str, p_target: tuple[float, float, float], message: str) -> None:
        self.frame = frame
        self.p_target = p_target
        super().__init__(message)


def _xyz(p: tuple[float, float, float]) -> str:
    return f"({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m"


class InvalidTarget(IkError):
    """The IK target is not a finite 4x4 rigid transform."""

    def __init__(self, frame: str, problem: str) -> None:
        self.problem = problem
        super().__init__(
            frame, (float("nan"),) * 3, f"IK target for frame {frame!r} is not a rigid transform: {problem}."
        )


class TargetOutOfReach(IkError):
    """The target puts the wrist centre beyond the arm's reach (checked before iterating)."""

    def __init__(self, frame: str, p_target: tuple[float, float, float], distance_m: float, reach_m: float) -> None:
        self.distance_m = distance_m
        self.reach_m = reach_m
        self.excess_m = distance_m - reach_m
        super().__init__(
            frame,
            p_target,
            f"target of frame {frame!r} at {_xyz(p_target)} puts the wrist centre {distance_m:.3f} m from the "
            f"shoulder, {self.excess_m:.3f} m beyond the {reach_m:.3f} m reach.",
        )


class IkNoSolution(IkError):
    """No seed converged to the target within the joint limits."""

    def __init__(
        self,
        frame: str,
        p_target: tuple[float, float, float],
        n_seeds: int,
        best_error_pos_m: float,
        best_error_rot_rad: float,
    ) -> None:
        self.n_seeds = n_seeds
        self.best_error_pos_m = best_error_pos_m
        self.best_error_rot_rad = best_error_rot_rad
        super().__init__(
            frame,
            p_target,
            f"no IK solution within the joint limits for frame {frame!r} at {_xyz(p_target)}: the best of "
            f"{n_seeds} seeds stopped {best_error_pos_m:.3g} m / {best_error_rot_rad:.3g} rad away.",
        )


class NearSingularity(IkError):
    """IK converged only to configurations whose Jacobian is nearly singular."""

    def __init__(self, frame: str, p_target: tuple[float, float, float], sigma_min: float, threshold: float) -> None:
        self.sigma_min = sigma_min
        self.threshold = threshold
        super().__init__(
            frame,
            p_target,
            f"IK for frame {frame!r} at {_xyz(p_target)} converged only near a singularity: smallest "
            f"Jacobian singular value {sigma_min:.3g} is below {threshold:.3g}.",
        )
