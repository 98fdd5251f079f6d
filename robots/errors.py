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
