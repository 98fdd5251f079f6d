"""Allowed values declared next to a dataclass field: ``x: float = setting(0.02, ge=0.0, le=1.0, unit="m")``."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

SPEC_KEY = "configkit"  # the field metadata key holding a field's Spec


@dataclass(frozen=True)
class Spec:
    """What a field accepts besides its type.

    Numbers (each element of a tuple): ``ge``/``gt`` lower and ``le``/``lt`` upper bounds (caps keep a
    work-setting value from making a run take minutes or eat memory); non-finite numbers are always
    refused. ``choices``: the allowed values. ``length``: exact tuple length; ``min_length``: least tuple
    or string length. ``path``: a string naming a file (``"file"``) or folder (``"dir"``) that must exist
    (resolved against the project root, :func:`configkit.resources.resolve`). ``unit`` is shown in messages.
    """

    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    choices: tuple[Any, ...] | None = None
    length: int | None = None
    min_length: int | None = None
    path: str | None = None
    unit: str = ""

    def describe(self, kind: str) -> str:
        """The allowed values as words, e.g. ``"a number >= 0 and <= 1 [m]"``."""
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        bounds = []
        for op, bound in ((">=", self.ge), (">", self.gt), ("<=", self.le), ("<", self.lt)):
            if bound is not None:
                bounds.append(f"{op} {bound:g}")
        text = kind + (" " + " and ".join(bounds) if bounds else "")
        if self.unit:
            text += f" [{self.unit}]"
        return text

    def number_ok(self, x: float) -> bool:
        """Whether the number ``x`` is finite and within the bounds."""
        if not math.isfinite(x):
            return False
        return not (
            (self.ge is not None and x < self.ge)
            or (self.gt is not None and x <= self.gt)
            or (self.le is not None and x > self.le)
            or (self.lt is not None and x >= self.lt)
        )


NO_SPEC = Spec()


def setting(default: Any = dataclasses.MISSING, **spec: Any) -> Any:
    """A dataclass field with ``default`` and the allowed values ``spec`` (keywords of :class:`Spec`).

    Without ``default`` the field is required in the file. Tuples are immutable, so they are fine as
    defaults; a nested table uses ``field(default_factory=Table)`` as usual.
    """
    return dataclasses.field(default=default, metadata={SPEC_KEY: Spec(**spec)})


def spec_of(f: dataclasses.Field[Any]) -> Spec:
    """The :class:`Spec` declared on field ``f`` (an empty one if none)."""
    spec = f.metadata.get(SPEC_KEY, NO_SPEC)
    assert isinstance(spec, Spec)
    return spec
