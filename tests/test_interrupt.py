"""A Ctrl-C is never lost: a KeyboardInterrupt swallowed on the way (as inside a C library's callback)
is latched, no output is committed after it, and the command still ends with 130."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest

from clikit import interrupt
from clikit.outputs import OutputFile


def test_a_swallowed_ctrl_c_is_latched_and_commits_nothing(tmp_path: Path) -> None:
    out = OutputFile("--json", tmp_path / "plan.json")
    with interrupt.latched_sigint():
        try:
            os.kill(os.getpid(), signal.SIGINT)  # handled at the next bytecode: KeyboardInterrupt here
        except KeyboardInterrupt:
            pass  # what an ignoring callback does
        with pytest.raises(KeyboardInterrupt):
            interrupt.check()
        with pytest.raises(KeyboardInterrupt):
            out.commit("{}")
    out.discard()
    assert not (tmp_path / "plan.json").exists()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored


def test_without_a_ctrl_c_nothing_changes(tmp_path: Path) -> None:
    with interrupt.latched_sigint():
        interrupt.check()
        OutputFile("--json", tmp_path / "plan.json").commit("{}")
    assert (tmp_path / "plan.json").read_text() == "{}"
