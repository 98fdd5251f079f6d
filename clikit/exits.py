"""The exit codes of every command line of the stack, one per kind of outcome (README, "Exit codes").

A bad input of any kind (scan, arguments, configuration and the files it names, joints, output paths) is
``BAD_INPUT``; ``INTERNAL`` is never returned on purpose (an uncaught exception exits 1 with its traceback).
"""

from __future__ import annotations

from enum import IntEnum


class ExitCode(IntEnum):
    OK = 0  # a verified plan was made
    INTERNAL = 1  # a bug: the message says where
    BAD_INPUT = 2  # unreadable or invalid input (PCD, joints, configuration)
    NOT_FOUND = 3  # no bollard in the scan
    NO_PLAN = 4  # the bollard was found but no safe plan exists (reach, limits, collision, margin)
    LINK_FAILED = 5  # the controller link failed or refused (--egm: no controller, state, start, timeout)
    INTERRUPTED = 130  # Ctrl-C (SIGINT) before a result was made: the shell's 128 + 2
