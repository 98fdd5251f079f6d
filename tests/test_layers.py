"""The stack's layering is one-way.

    perception < robots < planning < mooring, and robots < controller < mooring

perception imports none of the other layers; robots only perception; planning perception and robots;
controller (the ABB controller interface: EGM, RAPID, the loopback simulator) only robots, so any ABB user
can take it without the mooring task, and neither perception nor planning may import it; mooring (the
application) may import everything. Any other top-level package of the repo (a shared utility or resource
package: configkit, clikit) sits below all of them and imports none of them. Every import of every module
is read with ``ast`` (module level, inside functions, under ``TYPE_CHECKING``, relative ones resolved), so
a lazy import inside a function cannot hide an upward arrow.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
MAY_IMPORT: dict[str, frozenset[str]] = {  # each layer: the other layers it may import
    "perception": frozenset(),
    "robots": frozenset({"perception"}),
    "planning": frozenset({"perception", "robots"}),
    "controller": frozenset({"robots"}),
    "mooring": frozenset({"perception", "robots", "planning", "controller"}),
}
BASE = "<base>"  # the shared packages below every layer


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imported_modules(path: Path) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in the file ``path``."""
    name = _module_name(path)
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    out: list[tuple[int, str]] = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            out.extend((node.lineno, alias.name) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            out.append((node.lineno, module))  # "from pkg import sub": the top-level package decides
    return out


def base_packages() -> list[str]:
    """The repo's other top-level packages (shared utilities, bundled resources): below every layer."""
    return sorted(p.parent.name for p in REPO.glob("*/__init__.py") if p.parent.name not in {*MAY_IMPORT, "tests"})


def _layer(package: str) -> str | None:
    """The layer of a top-level package: its own name, :data:`BASE`, or None (a library)."""
    return package if package in MAY_IMPORT else BASE if package in base_packages() else None


def upward_imports(path: Path) -> list[str]:
    """Imports in ``path`` of a layer that the file's own layer may not import, as ``file:line: module``."""
    own = _layer(_module_name(path).split(".")[0])
    assert own is not None, path
    allowed = MAY_IMPORT.get(own, frozenset())
    found = []
    for line, module in imported_modules(path):
        theirs = _layer(module.split(".")[0])
        if theirs is not None and theirs != BASE and theirs != own and theirs not in allowed:
            found.append(f"{path.relative_to(REPO)}:{line}: imports {module}")
    return found


def _package_files() -> list[Path]:
    return sorted(p for package in MAY_IMPORT for p in (REPO / package).rglob("*.py"))


def test_every_layer_package_is_scanned() -> None:
    files = _package_files()
    for package in MAY_IMPORT:
        assert any(_module_name(p).split(".")[0] == package for p in files), package
    assert len(files) > 50  # the whole tree, not an empty glob
    assert {"clikit", "configkit"} <= set(base_packages())


def test_the_controller_stands_alone() -> None:
    """The ABB controller interface imports only robots and the shared packages (and libraries); the layers
    below it do not know it exists."""
    assert MAY_IMPORT["controller"] == {"robots"}
    for layer in ("perception", "robots", "planning"):
        assert "controller" not in MAY_IMPORT[layer]
    imported = {m.split(".")[0] for p in (REPO / "controller").rglob("*.py") for _, m in imported_modules(p)}
    assert imported & {*MAY_IMPORT, *base_packages()} <= {"controller", "robots", *base_packages()}
    assert "robots" in imported  # the check reads real imports (the tool frame comes from robots' kinematics)


@pytest.mark.parametrize("package", [*MAY_IMPORT, *base_packages()])
def test_no_package_imports_a_higher_layer(package: str) -> None:
    violations = [v for p in sorted((REPO / package).rglob("*.py")) for v in upward_imports(p)]
    assert violations == [], "upward imports:\n" + "\n".join(violations)


def test_the_checker_sees_upward_imports(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The scan itself: an upward import at module level, inside a function and relative is caught; a
    downward or same-layer one is not."""
    monkeypatch.setattr(f"{__name__}.REPO", tmp_path)
    robots_dir = tmp_path / "robots"
    robots_dir.mkdir()
    (robots_dir / "__init__.py").write_text("")
    bad = robots_dir / "bad.py"
    bad.write_text(
        "import numpy\nfrom perception.io import read_pcd\nfrom robots import kinematics\nfrom . import robot\n"
        "import planning.ik\n\ndef f():\n    from mooring.plan import main\n    return main\n"
    )
    assert upward_imports(bad) == ["robots/bad.py:5: imports planning.ik", "robots/bad.py:8: imports mooring.plan"]
    util = tmp_path / "kit"  # a shared package outside the layers sits below all of them
    util.mkdir()
    (util / "__init__.py").write_text("from robots.robot import Robot\n")
    assert base_packages() == ["kit"]
    assert upward_imports(util / "__init__.py") == ["kit/__init__.py:1: imports robots.robot"]
    (robots_dir / "uses_kit.py").write_text("import kit\n")
    assert upward_imports(robots_dir / "uses_kit.py") == []
    relative = tmp_path / "mooring" / "preview"
    relative.mkdir(parents=True)
    (relative / "x.py").write_text("from ..pipeline import MooringPipeline\nfrom ...planning import types\n")
    assert [m for _, m in imported_modules(relative / "x.py")] == ["mooring.pipeline", "planning"]
    controller_dir = tmp_path / "controller"  # beside planning, above robots: neither may import the other
    controller_dir.mkdir()
    (controller_dir / "x.py").write_text("from robots.kinematics import Kinematics\nfrom planning import task\n")
    assert upward_imports(controller_dir / "x.py") == ["controller/x.py:2: imports planning"]
    planning_dir = tmp_path / "planning"
    planning_dir.mkdir()
    (planning_dir / "y.py").write_text("import robots\nimport controller.rapid\n")
    assert upward_imports(planning_dir / "y.py") == ["planning/y.py:2: imports controller.rapid"]
