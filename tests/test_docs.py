"""The front door and the documentation site say only what exists.

Every ``python -m X`` in README.md and docs/*.md names a module that can be run (the repo's own, or a
library's such as ``pip``); README.md stays a front door (at most 250 lines) whose links into docs/ land on
pages that exist and that the site's nav lists; every picture in docs/ is shown by a page. ``make docs``
(``mkdocs build --strict``, run by ``make test``) checks the links between the pages themselves.
"""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"
PAGES = [REPO / "README.md", *sorted(DOCS.glob("*.md"))]
RUN_MODULE = re.compile(r"python3?\s+-m\s+([A-Za-z_][\w.]*)")
LINK = re.compile(r"\]\(([^)\s]+)\)")


def run_modules(text: str) -> set[str]:
    """The module names of every ``python -m NAME`` (also ``.venv/bin/python -m``, ``python3 -m``) in ``text``."""
    return {m.rstrip(".") for m in RUN_MODULE.findall(text)}


def module_exists(name: str) -> bool:
    try:
        return importlib.util.find_spec(name) is not None
    except ModuleNotFoundError:  # its parent package does not exist
        return False


def test_the_pattern_finds_what_a_reader_would_run() -> None:
    text = "`.venv/bin/python -m mooring.plan X`, (`python -m controller.sim`: ...) and python3 -m pip."
    assert run_modules(text) == {"mooring.plan", "controller.sim", "pip"}
    assert module_exists("controller.sim") and not module_exists("mooring.controller.sim")


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_every_python_m_names_a_module_that_exists(page: Path) -> None:
    missing = [m for m in sorted(run_modules(page.read_text(encoding="utf-8"))) if not module_exists(m)]
    assert missing == [], f"{page.relative_to(REPO)} runs modules that do not exist: {missing}"


def test_the_pages_run_the_main_commands() -> None:
    """Not a vacuous scan: the pages name the commands the README promises."""
    named = set().union(*(run_modules(p.read_text(encoding="utf-8")) for p in PAGES))
    assert {"mooring.plan", "mooring.cell", "controller.sim", "controller.rapid_read", "perception.evaluate"} <= named


def test_the_readme_is_a_front_door_whose_links_land() -> None:
    text = (REPO / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 250
    assert "make plan" in text and "make test" in text
    nav = (REPO / "mkdocs.yml").read_text(encoding="utf-8")
    targets = [t for t in LINK.findall(text) if not t.startswith(("http://", "https://"))]
    pages = {t.split("#")[0] for t in targets if t.endswith(".md") or ".md#" in t}
    assert len(pages) >= 9  # one link per part at least
    for target in targets:
        path = REPO / target.split("#")[0]
        assert path.exists(), f"README.md links to {target}, which does not exist"
    for page in pages:
        assert page.startswith("docs/") and f" {page.removeprefix('docs/')}" in nav, f"{page} is not in the nav"


def test_every_picture_in_docs_is_shown_by_a_page() -> None:
    shown = "".join(p.read_text(encoding="utf-8") for p in DOCS.glob("*.md"))
    pictures = sorted(p.name for p in DOCS.glob("*.png"))
    assert pictures and [p for p in pictures if f"]({p})" not in shown] == []
