"""The one configuration error: which file, which key (dotted), which value, and what is allowed."""

from __future__ import annotations

from typing import Any

MAX_VALUE_CHARS = 60  # a value is echoed at most this long (no huge token in a message)


def short_repr(value: Any) -> str:
    """``repr(value)`` cut to :data:`MAX_VALUE_CHARS` characters."""
    text = repr(value)
    return text if len(text) <= MAX_VALUE_CHARS else text[: MAX_VALUE_CHARS - 3] + "..."


class ConfigError(ValueError):
    """A configuration file, or one of its values, is not allowed.

    ``source`` is the file (or ``"<defaults>"``), ``key`` the dotted key (``"planning.line.ik_stride"``;
    empty for the file itself), ``value`` what was given, ``allowed`` what would be accepted. The message
    is one sentence naming them. A check that does not know the file or its table (a ``__post_init__``)
    raises it without them; the loader fills them in with :meth:`located`.
    """

    def __init__(self, key: str, value: Any, allowed: str, source: str = "", *, has_value: bool = True) -> None:
        self.key = key
        self.value = value
        self.allowed = allowed
        self.source = source
        self.has_value = has_value
        super().__init__(self._message())

    def _message(self) -> str:
        where = f"{self.source}: " if self.source else ""
        if not self.key:
            return f"{where}{self.allowed}."
        if not self.has_value:
            return f"{where}{self.key} {self.allowed}."
        return f"{where}{self.key} = {short_repr(self.value)} is not allowed: {self.allowed}."

    def located(self, source: str, prefix: str = "") -> ConfigError:
        """This error with the file named and the key prefixed by its table (``prefix``, dotted)."""
        located = self.__class__.__new__(self.__class__)
        located.__dict__.update(self.__dict__)
        located.key = f"{prefix}.{self.key}" if prefix and self.key else (self.key or prefix)
        located.source = self.source or source
        located.args = (located._message(),)
        return located
