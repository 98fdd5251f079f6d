"""The controller package's refusals; each carries its context and reads as one sentence.

``ControllerConfigError`` is bad configuration (the CLI's exit 2); ``LinkError`` ends a stream because the
controller link failed or the controller refused (exit 5); ``RapidExportError`` is a plan that cannot be
written as a RAPID module within the configured bounds (exit 4: no safe program exists).
"""

from __future__ import annotations

from configkit import ConfigError


class ControllerError(Exception):
    """Base class of the controller package's errors."""


class ControllerConfigError(ConfigError, ControllerError):
    """A controller setting is not allowed (the project's :class:`configkit.ConfigError`: key, value, what
    is allowed; the loader adds the file and the ``controller.`` prefix)."""


class RapidExportError(ControllerError):
    """The trajectory cannot be written as MoveAbsJ knots within the configured bounds."""

    def __init__(self, detail: str, sample: int | None = None) -> None:
        self.detail = detail
        self.sample = sample
        super().__init__(detail)


class LinkError(ControllerError):
    """The EGM session ended abnormally: ``reason`` is a short key, the message one sentence."""

    def __init__(self, reason: str, message: str, cycle: int | None = None) -> None:
        self.reason = reason
        self.cycle = cycle
        super().__init__(message)
