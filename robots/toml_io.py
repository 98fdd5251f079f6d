"""Strict reading of TOML tables into typed, frozen dataclasses (unknown or missing keys are errors)."""

from __future__ import annotations

import dataclasses
import tomllib
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

from robots.errors import RobotConfigError

T = TypeVar("T")


def read_toml(path: Path) -> dict[str, Any]:
    """The parsed TOML file at ``path``; ``RobotConfigError`` if it is missing or not valid TOML."""
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise RobotConfigError(path, "", "file does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise RobotConfigError(path, "", f"is not valid TOML ({exc})") from None


def table(data: Mapping[str, Any], key: str, path: Path, required: bool = True) -> dict[str, Any]:
    """Sub-table ``key`` of ``data`` (``{}`` if absent and not ``required``)."""
    if key not in data:
        if required:
            raise RobotConfigError(path, key, "table is missing")
        return {}
    value = data[key]
    if not isinstance(value, Mapping):
        raise RobotConfigError(path, key, "must be a table")
    return dict(value)


def build(cls: type[T], values: Mapping[str, Any], path: Path, key: str) -> T:
    """Dataclass ``cls`` from the scalar/array entries of one TOML table.

    Values are checked against the field types (arrays become tuples); keys the dataclass does not
    declare, and declared fields without a default that the table omits, raise ``RobotConfigError``
    naming file and table.
    """
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise RobotConfigError(path, key, f"unknown keys {unknown}; expected some of {sorted(fields)}")
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    for name, value in values.items():
        kwargs[name] = _typed(value, hints[name], path, f"{key}.{name}")
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise RobotConfigError(path, key, f"cannot build {cls.__name__} ({exc})") from None
    except ValueError as exc:
        raise RobotConfigError(path, key, str(exc)) from None


def _typed(value: Any, hint: Any, path: Path, key: str) -> Any:
    """``value`` checked against the field's type ``hint`` (float, int, bool, str, tuples of them, or
    ``X | None``); ints are accepted for floats, arrays become tuples."""
    options = typing.get_args(hint) if isinstance(hint, types.UnionType) else (hint,)
    for option in options:
        if option is type(None):
            continue
        if typing.get_origin(option) is tuple and isinstance(value, list):
            item = typing.get_args(option)[0]
            if item is float and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
                return tuple(float(v) for v in value)
            if item is str and all(isinstance(v, str) for v in value):
                return tuple(value)
        elif option is float and isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        elif option is int and isinstance(value, int) and not isinstance(value, bool):
            return value
        elif option in (bool, str) and isinstance(value, option):
            return value
    raise RobotConfigError(path, key, f"must be of type {hint}, got {value!r}")


def vector(values: tuple[float, ...] | None, n: int, path: Path, key: str) -> tuple[float, ...] | None:
    """``values`` checked to hold exactly ``n`` finite numbers (``None`` passes through)."""
    if values is None:
        return None
    if len(values) != n or not all(isinstance(v, float) and v == v and abs(v) != float("inf") for v in values):
        raise RobotConfigError(path, key, f"must be {n} finite numbers, got {values!r}")
    return values
