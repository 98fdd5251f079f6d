"""Where the stack keeps what it derives from its inputs: ``$XDG_CACHE_HOME/mooring`` (``~/.cache/mooring``).

Never inside the package tree. Each kind of artefact has its own folder below :func:`cache_root`.
"""

from __future__ import annotations

import os
from pathlib import Path


def cache_root() -> Path:
    """``$XDG_CACHE_HOME/mooring``, or ``~/.cache/mooring`` when ``XDG_CACHE_HOME`` is unset or empty."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "mooring"
