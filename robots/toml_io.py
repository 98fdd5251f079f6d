"""The robots package's reading of TOML tables, through the project's one loader (:mod:`configkit`).

Same rules as every configuration of the project: unknown keys refused, types and declared ranges
checked, arrays become tuples. Errors are :class:`robots.errors.RobotConfigError`, a
:class:`configkit.ConfigError` naming the file, the dotted key and the value.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import configkit
from configkit import ConfigError
from robots.errors import NO_VALUE, RobotConfigError

T = TypeVar("T")


def as_robot_error(exc: ConfigError, path: Path | str) -> RobotConfigError:
    """``exc`` as the robots package's ``RobotConfigError`` (same file, key, value and message)."""
    if isinstance(exc, RobotConfigError):
        return exc
    return RobotConfigError(exc.source or path, exc.key, exc.allowed, exc.value if exc.has_value else NO_VALUE)


def read_toml(path: Path) -> dict[str, Any]:
    """The parsed TOML file at ``path``; ``RobotConfigError`` if it is missing, not a regular file, too
    large, not UTF-8 or not valid TOML."""
    try:
        return configkit.read_toml(path)
    except ConfigError as exc:
        raise as_robot_error(exc, path) from None


def load(cls: type[T], path: Path) -> T:
    """Dataclass ``cls`` from the whole TOML file at ``path`` (tables as nested dataclasses)."""
    return build(cls, read_toml(path), path, "")


def table(data: Mapping[str, Any], key: str, path: Path, required: bool = True) -> dict[str, Any]:
    """Sub-table ``key`` of ``data`` (``{}`` if absent and not ``required``)."""
    if key not in data:
        if required:
            raise RobotConfigError(path, key, "is missing (a required table)")
        return {}
    value = data[key]
    if not isinstance(value, Mapping):
        raise RobotConfigError(path, key, "must be a table", value)
    return dict(value)


def build(cls: type[T], values: Any, path: Path, key: str) -> T:
    """Dataclass ``cls`` from one parsed TOML table at dotted ``key`` of the file ``path``."""
    try:
        return configkit.from_mapping(cls, values, str(path), key)
    except ConfigError as exc:
        raise as_robot_error(exc, path) from None
