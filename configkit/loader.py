"""Strict reading of TOML into typed, frozen dataclasses by their type hints and declared :class:`Spec`."""

from __future__ import annotations

import dataclasses
import functools
import stat
import tomllib
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal, TypeVar

from configkit.errors import ConfigError
from configkit.schema import NO_SPEC, Spec, spec_of

T = TypeVar("T")

MAX_FILE_BYTES = 1 << 20  # a configuration file is text of a few kB; anything above 1 MiB is refused


def read_toml(path: str | Path) -> dict[str, Any]:
    """The parsed TOML file at ``path``.

    Refused with :class:`ConfigError` (naming the file): missing, not a regular file (a folder, a FIFO,
    a device), a symlink loop, larger than :data:`MAX_FILE_BYTES`, not UTF-8, not valid TOML, nested too
    deeply for the parser's recursion.
    """
    path = Path(path)
    source = str(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        raise ConfigError("", None, "the configuration file does not exist", source) from None
    except OSError as exc:
        raise ConfigError("", None, f"the configuration file cannot be read ({exc.strerror})", source) from None
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError("", None, "the configuration file is not a regular file", source)
    try:
        with path.open("rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ConfigError("", None, f"the configuration file cannot be read ({exc.strerror})", source) from None
    if len(raw) > MAX_FILE_BYTES:
        raise ConfigError("", None, f"the configuration file is larger than {MAX_FILE_BYTES} bytes", source)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError("", None, f"the configuration file is not UTF-8 text (byte {exc.start})", source) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("", None, f"the configuration file is not valid TOML ({exc})", source) from None
    except RecursionError:  # arrays or inline tables nested hundreds deep: tomllib recurses once per level
        raise ConfigError("", None, "the configuration file nests its values too deeply to be read", source) from None


def load(cls: type[T], path: str | Path, table: str | None = None) -> T:
    """Dataclass ``cls`` from the TOML file ``path`` (its table ``table``, dotted, if given; absent: defaults)."""
    data: Any = read_toml(path)
    if table:
        for part in table.split("."):
            data = data.get(part, {}) if isinstance(data, Mapping) else data
    return from_mapping(cls, data, source=str(path), prefix=table or "")


def from_mapping(cls: type[T], data: Any, source: str = "", prefix: str = "") -> T:
    """Dataclass ``cls`` from the parsed table ``data``; keys left out keep their defaults.

    ``source`` names the file and ``prefix`` the table's dotted key in messages.
    """
    try:
        return typing.cast(T, _convert(data, cls, NO_SPEC, prefix))
    except ConfigError as exc:
        raise exc.located(source) from None


def check(obj: T, source: str = "") -> T:
    """``obj`` (a config dataclass built in code) checked against its fields' types and specs, nested
    tables included; returned unchanged."""
    return from_mapping(type(obj), obj, source)


class Checked:
    """Mixin for config dataclasses: every instance, from a file or built in code, is checked on
    construction (a subclass's own ``__post_init__`` calls ``super().__post_init__()`` first)."""

    def __post_init__(self) -> None:
        check(self)


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    """``typing.get_type_hints(cls)``, evaluated once per class (the annotations are strings, and every
    checked instance needs them: evaluating them each time was half of loading the site file, and most of a
    check's cost on a per-frame path, where a replaced config such as the ROI's expected depth is checked)."""
    return typing.get_type_hints(cls)


def _checked_already(value: Any, hint: Any) -> bool:
    """Whether ``value`` is a frozen :class:`Checked` instance of the config class ``hint``: it was checked
    whole when it was made and cannot have changed since, so a config replaced on a per-frame path (the ROI's
    expected depth) re-checks only what was replaced, not every nested table."""
    return (
        isinstance(hint, type)
        and isinstance(value, hint)
        and isinstance(value, Checked)
        and bool(getattr(getattr(type(value), "__dataclass_params__", None), "frozen", False))
    )


def _build(cls: type, data: Any, key: str) -> Any:
    if isinstance(data, cls):  # an instance built in code: check its values, keep it as it is
        hints = _hints(cls)
        for f in dataclasses.fields(cls):
            value, hint = getattr(data, f.name), hints[f.name]
            if _checked_already(value, hint):
                continue
            dotted_name = f"{key}.{f.name}" if key else f.name
            if dataclasses.is_dataclass(hint) and isinstance(hint, type) and not isinstance(value, hint):
                # a table (a mapping) is how a file gives it; in code it would stay a mapping in the config
                raise ConfigError(dotted_name, value, f"must be a {hint.__name__}")
            _convert(value, hint, spec_of(f), dotted_name)
        return data
    if isinstance(data, Mapping):
        values = dict(data)
    else:
        raise ConfigError(key, data, "must be a table")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    hints = _hints(cls)
    dotted = (lambda name: f"{key}.{name}") if key else (lambda name: name)
    for name in values:
        if name not in fields:
            where = f"[{key}]" if key else "the file's top level"
            raise ConfigError(
                dotted(str(name)),
                values[name],
                f"is not a known key; {where} takes {', '.join(sorted(fields))}",
                has_value=False,
            )
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        if not f.init:
            continue
        if name in values:
            kwargs[name] = _convert(values[name], hints[name], spec_of(f), dotted(name))
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(dotted(name), None, "is missing (it has no default)", has_value=False)
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        raise exc.located("", key) from None
    except (ValueError, TypeError) as exc:
        raise ConfigError(key, None, f"is not allowed: {exc}", has_value=False) from None


def _convert(value: Any, hint: Any, spec: Spec, key: str) -> Any:
    """``value`` checked against the type ``hint`` and ``spec``; TOML arrays become tuples."""
    origin = typing.get_origin(hint)
    if hint is Any:
        return value
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        return _build(hint, value, key)
    if isinstance(hint, types.UnionType) or origin is typing.Union:
        options = [a for a in typing.get_args(hint) if a is not type(None)]
        if value is None and len(options) < len(typing.get_args(hint)):
            return None
        if len(options) == 1:
            return _convert(value, options[0], spec, key)
        for option in options:
            try:
                return _convert(value, option, spec, key)
            except ConfigError:
                continue
        raise ConfigError(key, value, "must be " + " or ".join(_kind(o) for o in options))
    if origin is Literal:
        choices = typing.get_args(hint)
        if value not in choices or isinstance(value, bool) != any(isinstance(c, bool) for c in choices):
            raise ConfigError(key, value, "must be one of " + ", ".join(repr(c) for c in choices))
        return value
    if origin is tuple:
        return _tuple(value, typing.get_args(hint), spec, key)
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(key, value, "must be true or false")
        return value
    if hint is int:
        if not isinstance(value, int) or isinstance(value, bool) or not spec.number_ok(value):
            raise ConfigError(key, value, "must be " + spec.describe("an integer"))
        return _choice(value, spec, key)
    if hint is float:
        if not isinstance(value, int | float) or isinstance(value, bool) or not spec.number_ok(float(value)):
            raise ConfigError(key, value, "must be " + spec.describe("a finite number"))
        return _choice(float(value), spec, key)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(key, value, "must be " + (spec.describe("a string") if spec.choices else "a string"))
        if spec.min_length is not None and len(value) < spec.min_length:
            raise ConfigError(key, value, f"must be a string of at least {spec.min_length} characters")
        if spec.path is not None:
            _existing(value, spec.path, key)
        return _choice(value, spec, key)
    raise TypeError(f"configkit cannot read a field of type {hint!r} ({key})")


def _choice(value: Any, spec: Spec, key: str) -> Any:
    if spec.choices is not None and value not in spec.choices:
        raise ConfigError(key, value, "must be " + spec.describe(""))
    return value


def _tuple(value: Any, args: tuple[Any, ...], spec: Spec, key: str) -> tuple[Any, ...]:
    if not isinstance(value, list | tuple):
        raise ConfigError(key, value, "must be an array")
    if len(args) == 2 and args[1] is Ellipsis:
        items = (args[0],) * len(value)
        length = spec.length
    else:
        items, length = args, len(args)
    if length is not None and len(value) != length:
        raise ConfigError(key, value, f"must be an array of exactly {length} values")
    if spec.min_length is not None and len(value) < spec.min_length:
        raise ConfigError(key, value, f"must be an array of at least {spec.min_length} values")
    element = dataclasses.replace(spec, length=None, min_length=None)
    return tuple(_convert(v, h, element, f"{key}[{i}]") for i, (v, h) in enumerate(zip(value, items)))


def _existing(value: str, kind: str, key: str) -> None:
    from configkit.resources import resolve

    path = resolve(value)
    ok = path.is_file() if kind == "file" else path.is_dir()
    if not ok:
        raise ConfigError(key, value, f"must be an existing {'file' if kind == 'file' else 'folder'} ({path} is not)")


def _kind(hint: Any) -> str:
    names = {bool: "true or false", int: "an integer", float: "a finite number", str: "a string"}
    if typing.get_origin(hint) is tuple:
        return "an array"
    return names.get(hint, getattr(hint, "__name__", str(hint)))
