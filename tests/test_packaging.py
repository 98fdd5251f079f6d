"""The installable package: a non-editable install holds the code, the robots, the bundled site file and
data, and runs from any folder (importlib.resources, not the checkout's layout)."""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]


def _tracked(root: Path) -> list[str]:
    out = subprocess.run(["git", "ls-files"], cwd=root, capture_output=True, text=True, check=True).stdout
    return [line for line in out.splitlines() if line]


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``pip install --no-deps --target`` of a clean copy of the tracked files, run from a temp folder."""
    base = tmp_path_factory.mktemp("pkg")
    src = base / "src"
    for name in _tracked(ROOT):
        if (ROOT / name).is_file():
            (src / name).parent.mkdir(parents=True, exist_ok=True)
            (src / name).write_bytes((ROOT / name).read_bytes())
    target = base / "site"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "-q",
            "--no-deps",
            "--no-build-isolation",
            "--target",
            str(target),
            str(src),
        ],
        capture_output=True,
        text=True,
        cwd=base,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    return target


def _run(target: Path, *args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(target)}
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=cwd, env=env, timeout=600)


def test_every_package_of_the_tree_is_listed() -> None:
    found = {
        str(p.parent.relative_to(ROOT)).replace("/", ".")
        for p in ROOT.glob("*/**/__init__.py")
        if p.parts[len(ROOT.parts)] not in {"tests", ".venv", "config", "data", "build"}
    }
    assert found <= set(PACKAGES), sorted(found - set(PACKAGES))


def test_the_install_holds_code_robots_site_file_and_data(installed: Path) -> None:
    for rel in (
        "mooring/plan.py",
        "configkit/resources.py",
        "robots/abb_irb4600/config.toml",
        "robots/abb_irb4600/irb4600_60_205.urdf",
        "robots/cells/default.toml",
        "mooring_stack_config/mooring.toml",
        "mooring_stack_data/scans/point_cloud_54.pcd",
        "mooring_stack_data/scans/joints.csv",
        "mooring_stack_data/bollard/TMS-SGI-TB50_Bollard.obj",
        "mooring_stack_data/templates/calibration_99.npz",
        "mooring_stack_data/NOTICE",
    ):
        assert (installed / rel).is_file(), rel


def test_installed_package_finds_its_bundled_files_from_another_folder(installed: Path, tmp_path: Path) -> None:
    code = (
        "import configkit.resources as r, mooring, mooring.config as c; "
        "print(mooring.__file__); print(r.checkout_root()); print(r.default_site_config()); "
        "print(c.load_config().app.calibration_template)"
    )
    proc = _run(installed, "-c", code, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    module, root, site, template = proc.stdout.splitlines()
    assert module.startswith(str(installed)) and root == "None"
    assert site == str(installed / "mooring_stack_config" / "mooring.toml")
    assert template == "data/templates/calibration_99.npz"
    proc = _run(installed, "-m", "mooring.plan", "--dump-config", cwd=tmp_path)
    assert proc.returncode == 0 and "[planning.line]" in proc.stdout, proc.stderr


def test_installed_package_plans_a_bundled_scan_from_another_folder(installed: Path, tmp_path: Path) -> None:
    proc = _run(installed, "-m", "mooring.plan", "data/scans/point_cloud_54.pcd", "--json", "out.json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "plan     OK" in proc.stdout and (tmp_path / "out.json").is_file()
    assert str(installed / "mooring_stack_data" / "scans" / "point_cloud_54.pcd") in proc.stdout
