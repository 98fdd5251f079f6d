"""A Ctrl-C that cannot be lost on the way to an exit status.

Python turns SIGINT into ``KeyboardInterrupt`` wherever the main thread is. When that is inside a callback
from C (llvmlite's object-cache hook while numba compiles the kernels on a first run) the exception is
*ignored* (printed as unraisable) and the run goes on: it would end as a success. Inside
:func:`latched_sigint` the signal is also latched: :func:`check` raises ``KeyboardInterrupt`` once it has
come, and :class:`clikit.outputs.OutputFile` checks before committing, so no output is written and no
success reported after a Ctrl-C, lost or not. The latch is process state, as the signal's disposition is.
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Any

_latched = {"hit": False}  # set by the handler; the one piece of state a signal handler can leave


def _handler(signum: int, frame: FrameType | None) -> None:
    _latched["hit"] = True
    raise KeyboardInterrupt


@contextmanager
def latched_sigint() -> Iterator[None]:
    """Within: SIGINT raises ``KeyboardInterrupt`` as usual and is remembered for :func:`check` (main thread
    only; elsewhere nothing changes)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, _handler)
    hook = sys.unraisablehook
    _latched["hit"] = False

    def quiet(unraisable: Any) -> None:  # the swallowed Ctrl-C is latched: no "Exception ignored" traceback
        if not (isinstance(unraisable.exc_value, KeyboardInterrupt) and _latched["hit"]):
            hook(unraisable)

    sys.unraisablehook = quiet
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        sys.unraisablehook = hook


def check() -> None:
    """``KeyboardInterrupt`` if a SIGINT came within :func:`latched_sigint` (even one a callback swallowed)."""
    if _latched["hit"]:
        raise KeyboardInterrupt
