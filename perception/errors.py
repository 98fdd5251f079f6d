"""Perception's errors. Each message is one sentence naming the file, frame or number at fault."""


class PerceptionError(Exception):
    """Base class of perception's errors."""


class ModelError(PerceptionError):
    """The bollard model (CAD mesh, scale, configuration) is unusable."""


class TemplateError(PerceptionError):
    """A template cannot be built or loaded (e.g. no bollard in the calibration scan)."""
