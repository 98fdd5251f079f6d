"""Fixtures shared by several test files, made once per session (per pytest-xdist worker): the arms, and
one real closed-loop run with its page."""

from __future__ import annotations

from pathlib import Path

import pytest

import robots


@pytest.fixture(scope="session")
def abb() -> robots.Robot:
    return robots.load("abb_irb4600")


@pytest.fixture(scope="session")
def ur10() -> robots.Robot:
    return robots.load("ur10")


@pytest.fixture(scope="session")
def cell_run_files(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """One calm closed-loop run (simulator, seed 0, 3DFM) through ``python -m mooring.cell --json --html``:
    its log and its page (the cell preview's tests and its browser test read them)."""
    from mooring.cell.__main__ import main as cell_main

    out = tmp_path_factory.mktemp("cell_preview")
    log, page = out / "cell.json", out / "cell.html"
    argv = ["--source", "sim", "--sea-state", "calm", "--seed", "0", "--method", "3dfm", "--json", str(log)]
    assert cell_main([*argv, "--html", str(page)]) == 0
    return log, page
