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
