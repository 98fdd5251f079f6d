"""TOML out of a config dataclass: what ``--dump-config`` prints, loading back to equal values."""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Any


def dump(obj: Any, prefix: str = "") -> str:
    """The dataclass ``obj`` as TOML: its plain values under ``[prefix]``, then one table per nested
    dataclass (``[prefix.name]``). ``None`` values are left out (TOML has no null: the loader's default,
    which must then be ``None``, stands for them)."""
    lines: list[str] = []
    _table(obj, prefix, lines)
    return "\n".join(lines).lstrip("\n") + "\n"


def _table(obj: Any, prefix: str, lines: list[str]) -> None:
    scalars: list[str] = []
    tables: list[tuple[str, Any]] = []
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            tables.append((f.name, value))
        elif value is not None and f.init:
            scalars.append(f"{f.name} = {_value(value)}")
    if scalars:
        if prefix:
            lines.append("")
            lines.append(f"[{prefix}]")
        lines.extend(scalars)
    for name, value in tables:
        _table(value, f"{prefix}.{name}" if prefix else name, lines)


def _value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"TOML cannot hold the non-finite number {value!r} here")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, tuple | list):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")
