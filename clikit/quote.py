"""Untrusted text (a path, a header token, a value) quoted in a one-sentence message, never at full length."""

from __future__ import annotations

QUOTE_CHARS = 60  # text quoted from an input in a message is clipped to this many characters


def clip(text: str, limit: int = QUOTE_CHARS) -> str:
    """``repr(text)``, clipped to about ``limit`` characters (for quoting untrusted input in a message)."""
    if len(text) <= limit:
        return repr(text)
    return repr(text[:limit]) + f"... ({len(text)} characters)"


def os_error(exc: OSError) -> str:
    """An ``OSError`` as the end of a sentence: ``"FILE cannot be used (too many levels of symbolic links)"``."""
    reason = (exc.strerror or str(exc)).lower()
    return f"{exc.filename} cannot be used ({reason})" if exc.filename else reason
