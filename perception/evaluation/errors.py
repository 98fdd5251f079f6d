"""Errors of the evaluation study. Each message is one sentence naming the file, scan or value at fault."""

from __future__ import annotations

from pathlib import Path

from perception.errors import PerceptionError


class EvaluationError(PerceptionError):
    """Base class of the evaluation's errors."""


class LabelFileError(EvaluationError):
    """A reference or pose CSV is missing a column or holds a malformed row."""

    def __init__(self, message: str, *, path: Path, row: int | None = None) -> None:
        super().__init__(message)
        self.path = path  # the CSV at fault
        self.row = row  # 1-based data row, None for a header problem


class ScanSetError(EvaluationError):
    """The scan directory holds no usable ``point_cloud_N.pcd`` files."""

    def __init__(self, message: str, *, directory: Path) -> None:
        super().__init__(message)
        self.directory = directory
