"""The kernels compiled ahead of time (perception._compile, ``python -m perception.aot``) give numba's
answers, spare a run numba's and scipy's imports, follow their source, and an entry that cannot be loaded
is removed, never trusted (docs/performance.md, "Kernels compiled ahead of time")."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from perception import _compile
from perception._compile import kernel_cache_dir

REPO = Path(__file__).resolve().parents[1]
SCANS = [REPO / "data" / "scans" / f"point_cloud_{k}.pcd" for k in (4, 54, 99)]
DETECT = (
    "import json, sys\n"
    "from perception.pipeline import BollardPerception\n"
    "from perception.io import read_pcd\n"
    "bp = BollardPerception.from_config(None, calibration='data/templates/calibration_99.npz')\n"
    "out = {}\n"
    "for path in sys.argv[1:]:\n"
    "    scan = read_pcd(path)\n"
    "    for m in ('mfcm', '3dfm'):\n"
    "        d = bp.detect(scan, m)\n"
    "        out[path + m] = [d.found, d.p_lidar.tolist() if d.found else None, d.occupants.occupied if d.found else None]\n"
    "from perception import _compile\n"
    "print(json.dumps({'answers': out, 'aot': _compile.aot_module() is not None,\n"
    "                  'numba': 'numba' in sys.modules, 'scipy': 'scipy' in sys.modules}))\n"
)


def _env(home: Path, **extra: str) -> dict[str, str]:
    return {**os.environ, "XDG_CACHE_HOME": str(home), "NUMBA_CACHE_DIR": str(kernel_cache_dir()), **extra}


def _run(code: str, env: dict[str, str], *args: str) -> dict:  # type: ignore[type-arg]
    proc = subprocess.run(
        [sys.executable, "-c", code, *args], cwd=REPO, env=env, capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


@pytest.fixture(scope="module")
def aot_home(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A cache home with the kernels compiled ahead of time (numba's own cache shared, so only pycc runs)."""
    home = tmp_path_factory.mktemp("xdg")
    proc = subprocess.run(
        [sys.executable, "-m", "perception.aot"], cwd=REPO, env=_env(home), capture_output=True, text=True, timeout=900
    )
    assert proc.returncode == 0, proc.stderr
    assert "kernels compiled ahead of time in" in proc.stdout
    return home


@pytest.mark.xdist_group("aot")
def test_the_compiled_module_gives_numbas_answers_without_numba_or_scipy(aot_home: Path) -> None:
    aot = _run(DETECT, _env(aot_home), *map(str, SCANS))
    jit = _run(DETECT, _env(aot_home, MOORING_KERNELS="jit"), *map(str, SCANS))
    assert aot["aot"] and not aot["numba"] and not aot["scipy"]
    assert not jit["aot"] and jit["numba"]
    assert sum(v[0] for v in jit["answers"].values()) == 6  # every scan found by both methods
    for key, (found, p, occupied) in jit["answers"].items():
        a_found, a_p, a_occupied = aot["answers"][key]
        assert a_found == found and a_occupied == occupied
        assert max(abs(x - y) for x, y in zip(a_p, p)) < 1e-9  # [m]: the same arithmetic, sums reassociated


@pytest.mark.xdist_group("aot")
def test_a_module_that_cannot_be_loaded_is_removed_and_numba_used(aot_home: Path, tmp_path: Path) -> None:
    home = tmp_path / "xdg"
    shutil.copytree(aot_home, home)
    code = "import json; from perception import _compile; print(json.dumps(str(_compile.aot_folder())))"
    folder = Path(_run(code, _env(home)))
    assert folder.is_dir()
    for so in folder.glob("mooring_kernels*"):
        so.write_bytes(b"\x7fELF not a module")
    result = _run(DETECT, _env(home), str(SCANS[1]))
    assert not result["aot"] and result["numba"] and not folder.exists()
    assert all(v[0] for v in result["answers"].values())


@pytest.mark.xdist_group("aot")
def test_the_one_shot_plan_with_the_module_imports_neither_numba_nor_scipy(aot_home: Path, tmp_path: Path) -> None:
    cmd = [sys.executable, "-X", "importtime", "-m", "mooring.plan", str(SCANS[1]), "--json", str(tmp_path / "p.json")]
    proc = subprocess.run(cmd, cwd=REPO, env=_env(aot_home), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    imported = {line.rsplit("|", 1)[-1].strip() for line in proc.stderr.splitlines() if line.startswith("import time:")}
    assert "pinocchio" in imported  # the import log is whole
    assert not {m for m in imported if m.split(".")[0] in ("numba", "scipy", "llvmlite")}
    assert json.loads((tmp_path / "p.json").read_text())["timing_ms"]["setup"] > 0


def test_the_module_is_named_by_its_source(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    for name in _compile.SOURCES:
        shutil.copy(Path(_compile.__file__).with_name(name), tmp_path / name)
    monkeypatch.setattr(_compile, "_HERE", tmp_path)
    before = _compile.aot_key()
    with (tmp_path / "_kernels.py").open("a") as fh:
        fh.write("\n# changed\n")
    assert _compile.aot_key() != before


def test_an_unknown_kernel_mode_is_one_line_and_exit_2() -> None:
    proc = subprocess.run(
        [sys.executable, "-c", "import perception._kernels"],
        cwd=REPO,
        env={**os.environ, "MOORING_KERNELS": "fast"},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip() == "error: MOORING_KERNELS must be 'auto' or 'jit', not 'fast'"


GUARDS = (
    "import json, numpy as np\n"
    "from perception import _compile, _kernels, thin\n"
    "rng = np.random.default_rng(0)\n"
    "img = 3.0 + rng.normal(0.0, 0.01, (24, 60))\n"
    "img[:, 20:23] -= 0.5\n"
    "rows, cols = np.nonzero(np.isfinite(img))  # views of one (N, 2) array: not contiguous\n"
    "a = thin._thin_returns(img, rows, cols, 4, 5, 0.05, 0.035, 2, 2, 1)[:, 0]\n"
    "b = thin._thin_returns(img.astype(np.float32), rows.copy(), cols.astype(np.int32), 4.0, 5, 0.05, 0.035, 2, 2, 1)[:, 0]\n"
    "try:\n"
    "    thin._thin_returns(img.ravel(), rows, cols, 4, 5, 0.05, 0.035, 2, 2, 1)\n"
    "    wrong = 'accepted'\n"
    "except Exception as exc:  # numba: a TypingError; ahead of time: the guard's TypeError\n"
    "    wrong = str(exc)\n"
    "print(json.dumps({'aot': _compile.aot_module() is not None, 'a': a.tolist(), 'same': bool((a == b).all()),\n"
    "                  'wrong': wrong}))\n"
)


@pytest.mark.xdist_group("aot")
def test_compiled_ahead_kernels_take_any_layout_and_type_and_refuse_a_wrong_shape(aot_home: Path) -> None:
    aot = _run(GUARDS, _env(aot_home))
    jit = _run(GUARDS, _env(aot_home, MOORING_KERNELS="jit"))
    assert aot["aot"] and not jit["aot"]
    assert aot["a"] == jit["a"] and sum(aot["a"]) > 20 and aot["same"] and jit["same"]
    assert "dimensions, not 2" in aot["wrong"]  # not garbage, not a crash
    assert jit["wrong"] != "accepted"
