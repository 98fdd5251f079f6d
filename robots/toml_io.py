"""Strict reading of TOML tables into typed, frozen dataclasses (unknown or missing keys are errors)."""

from __future__ import annotations

import dataclasses
import tomllib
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

    Arrays become tuples of floats (or of strings); keys the dataclass does not declare, and declared
    fields without a default that the table omits, raise ``RobotConfigError`` naming file and table.
    """
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise RobotConfigError(path, key, f"unknown keys {unknown}; expected some of {sorted(fields)}")
    kwargs: dict[str, Any] = {}
    for name, value in values.items():
        if isinstance(value, list):
            value = tuple(v if isinstance(v, str) else float(v) for v in value)
        kwargs[name] = value
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise RobotConfigError(path, key, f"cannot build {cls.__name__} ({exc})") from None
    except ValueError as exc:
        raise RobotConfigError(path, key, str(exc)) from None


def vector(values: tuple[float, ...] | None, n: int, path: Path, key: str) -> tuple[float, ...] | None:
    """``values`` checked to hold exactly ``n`` finite numbers (``None`` passes through)."""
    if values is None:
        return None
    if len(values) != n or not all(isinstance(v, float) and v == v and abs(v) != float("inf") for v in values):
        raise RobotConfigError(path, key, f"must be {n} finite numbers, got {values!r}")
    return values
