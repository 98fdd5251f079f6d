"""Untrusted text (a path, a header token, a value) quoted in a one-sentence message, never at full length."""

from __future__ import annotations

QUOTE_CHARS = 60  # text quoted from an input in a message is clipped to this many characters


def clip(text: str, limit: int = QUOTE_CHARS) -> str:
    """``repr(text)``, clipped to about ``limit`` characters (for quoting untrusted input in a message)."""
    if len(text) <= limit:
        return repr(text)
    return repr(text[:limit]) + f"... ({len(text)} characters)"
