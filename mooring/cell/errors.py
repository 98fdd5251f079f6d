"""The cell's refusals: every exception names what was wrong (the setting, the file, the value)."""

from __future__ import annotations

from typing import Any


class CellError(Exception):
    """Base class of every refusal of the mooring cell."""


class CellConfigError(CellError, ValueError):
    """A cell/loop setting is out of range: ``key`` names it, ``value`` is what was given."""

    def __init__(self, key: str, value: Any, problem: str) -> None:
        self.key = key
        self.value = value
        super().__init__(f"cell setting {key} = {value!r} {problem}.")


class MotionFileError(CellError, ValueError):
    """A ship-motion file cannot be read: ``path`` and what is wrong with it."""

    def __init__(self, path: str, problem: str) -> None:
        self.path = path
        super().__init__(f"ship-motion file {path}: {problem}.")


class SourceError(CellError, ValueError):
    """A frame source (PCD folder/glob, ROS 2 bag) cannot be read: ``source`` and the problem."""

    def __init__(self, source: str, problem: str) -> None:
        self.source = source
        super().__init__(f"frame source {source}: {problem}.")


class StopReserveExceeded(CellError):
    """A candidate sample would leave the arm unable to stop without contact: braking from it may bring
    ``link`` within ``padding_m`` of ``other`` (its known slack ``slack_m`` [m] is less than the bound
    ``travel_m`` [m] on how far the brake, and the obstacle meanwhile, can close the gap) at ``t_s`` [s]."""

    def __init__(self, link: str, other: str, t_s: float, slack_m: float, travel_m: float) -> None:
        self.link, self.other, self.t_s, self.slack_m, self.travel_m = link, other, t_s, slack_m, travel_m
        super().__init__(
            f"stopping from the sample at t = {t_s:.3f} s could bring link {link!r} to {other!r}: "
            f"{1e3 * slack_m:.1f} mm beyond the padding, a brake may close {1e3 * travel_m:.1f} mm"
        )
