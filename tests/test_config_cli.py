"""On real runs: every kind of bad value in every section of the site file is refused with exit 2 and one
sentence naming file, key and value, before any work, so no invalid configuration reaches the planner;
``--dump-config`` prints TOML that loads back equal; perception's own CLIs read the same section the same way."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

import mooring.pipeline
from mooring.config import load_config
from mooring.plan import main

ROOT = Path(__file__).resolve().parents[1]
SITE = ROOT / "config" / "mooring.toml"
SCAN = ROOT / "data" / "scans" / "point_cloud_54.pcd"


def _site(tmp_path: Path, edit: str, section: str) -> Path:
    """The bundled site file with the lines ``edit`` put into table ``[section]`` (which it may lack)."""
    text = SITE.read_text()
    for line in edit.splitlines():  # the bundled file may set the key already: drop its own line
        if "=" in line:
            text = re.sub(rf"(?m)^{re.escape(line.split('=')[0].strip())}\s*=.*\n", "", text)
    header = f"[{section}]\n"
    text = text.replace(header, header + edit + "\n", 1) if header in text else text + "\n" + header + edit + "\n"
    path = tmp_path / "site.toml"
    path.write_text(text)
    return path


BAD = [  # (section, line, dotted key, value as the message shows it)
    ("planning", "collision_padding_m = -10.0", "planning.collision_padding_m", "-10.0"),
    ("planning", "sigma_factor = -1000", "planning.sigma_factor", "-1000"),
    ("planning", "dt_s = 1e-7", "planning.dt_s", "1e-07"),
    ("planning", "dt_s = nan", "planning.dt_s", "nan"),
    ("planning", 'release_depth_m = "0.05"', "planning.release_depth_m", "'0.05'"),
    ("planning", 'synchronization = "fast"', "planning.synchronization", "'fast'"),
    ("planning.line", "ik_stride = 0", "planning.line.ik_stride", "0"),
    ("planning.line", "ik_max_iterations = 1e8", "planning.line.ik_max_iterations", "100000000.0"),
    ("planning.bollard", "head_depth_m = -0.075", "planning.bollard", None),  # geometry comes from the model
    ("perception.accept", "min_fitness = -1", "perception.accept.min_fitness", "-1"),
    ("perception.accept", "min_top_coverage = -1.0", "perception.accept.min_top_coverage", "-1.0"),
    ("perception.accept", "max_clear_violations = 2", "perception.accept.max_clear_violations", "2"),
    ("perception.support", "ransac_iterations = 100000000", "perception.support.ransac_iterations", "100000000"),
    ("perception.support", "ransac_iterations = 1e8", "perception.support.ransac_iterations", "100000000.0"),
    ("perception.icp", "max_source_points = 0", "perception.icp.max_source_points", "0"),
    ("perception.bollard", "scale = -1", "perception.bollard.scale", "-1"),
    ("perception.bollard", "sample_spacing_m = 1e-6", "perception.bollard.sample_spacing_m", "1e-06"),
    ("perception.bollard", 'mesh = "data/none.obj"', "perception.bollard.mesh", "'data/none.obj'"),
    ("ik", "max_iterations = 0", "ik.max_iterations", "0"),
    ("ik", "n_random_seeds = -3", "ik.n_random_seeds", "-3"),
    ("ik", "tol_pos_m = inf", "ik.tol_pos_m", "inf"),
    ("preview.animation", "fps = 0", "preview.animation.fps", "0"),
    ("preview.server", "web_port = 70000", "preview.server.web_port", "70000"),
    ("controller", "gain = 1", "controller", None),  # not a section (yet): unknown
    (None, "app = 5", "app", "5"),
]


@pytest.mark.parametrize(("section", "line", "key", "value"), BAD, ids=[b[2] + ":" + b[1] for b in BAD])
def test_bad_site_values_exit_2_naming_file_key_value_and_never_plan(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, section, line, key, value
) -> None:
    planned = []
    monkeypatch.setattr(mooring.pipeline, "plan_placement", lambda *a, **k: planned.append(a))
    if section is None:  # a top-level key replaces a section: write the file without its [app] table
        path = tmp_path / "site.toml"
        path.write_text(line + "\n" + re.sub(r"(?ms)^\[app\].*?(?=^\[)", "", SITE.read_text()))
    else:
        path = _site(tmp_path, line, section)
    code = main([str(SCAN), "--config", str(path), "-q"])
    err = capsys.readouterr().err
    assert code == 2 and planned == []
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith(f"error: {path}: {key}"), err
    if value is not None:
        assert f"{key} = {value} is not allowed: must be" in err, err


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ('robot = "abb_irb4600"', 'robot = "abb_irb9999"', "app.robot"),
        ('cell = "default"', 'cell = "harbour"', "app.cell"),
        ('method = "mfcm"', 'method = "icp"', "app.method"),
        (
            'calibration_template = "data/templates/calibration_99.npz"',
            'calibration_template = "none.npz"',
            "app.calibration_template",
        ),
        ('robot = "abb_irb4600"', 'robot = "abb_irb4600"\nrobot_config = "no/such/config.toml"', "app.robot_config"),
        ('robot = "abb_irb4600"', 'robot = "abb_irb4600"\nrobto = "ur10"', "app.robto"),
    ],
)
def test_bad_app_values_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], old: str, new: str, key: str
) -> None:
    path = tmp_path / "site.toml"
    path.write_text(SITE.read_text().replace(old, new, 1))
    code = main([str(SCAN), "--config", str(path), "-q"])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith(f"error: {path}: {key}") and err.count("\n") == 1, err


def test_a_bad_robot_description_file_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    arm = (ROOT / "robots" / "abb_irb4600" / "config.toml").read_text()
    (tmp_path / "arm.toml").write_text(arm.replace("xyz_m = [0.0, 0.15, 0.06]", "xyz_m = [0.0, 0.15]", 1))
    path = tmp_path / "site.toml"
    path.write_text(
        SITE.read_text().replace(
            'robot = "abb_irb4600"', f'robot = "abb_irb4600"\nrobot_config = "{tmp_path / "arm.toml"}"'
        )
    )
    code = main([str(SCAN), "--config", str(path), "-q"])
    err = capsys.readouterr().err
    assert code == 2 and "mount.lidar.xyz_m = [0.0, 0.15] is not allowed" in err and err.count("\n") == 1, err


def test_a_valid_site_change_reaches_the_planner(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch
) -> None:
    """The spy above is real: a valid value does reach the planner (and is the value planned with)."""
    seen = []
    real = mooring.pipeline.plan_placement
    monkeypatch.setattr(mooring.pipeline, "plan_placement", lambda *a, **k: seen.append(a[4]) or real(*a, **k))
    path = _site(tmp_path, "collision_padding_m = 0.03", "planning")
    assert main([str(SCAN), "--config", str(path), "-q"]) == 0
    assert [c.collision_padding_m for c in seen] == [0.03]


def test_dump_config_prints_toml_that_loads_back_equal(tmp_path: Path) -> None:
    site = _site(tmp_path, "n_random_seeds = 8\n[planning.line]\nik_stride = 4", "ik")
    proc = subprocess.run(
        [sys.executable, "-m", "mooring.plan", "--dump-config", "--config", str(site)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    dumped = tmp_path / "dumped.toml"
    dumped.write_text(proc.stdout)
    assert load_config(dumped) == load_config(site)
    assert load_config(dumped).planning.line.ik_stride == 4 and load_config(dumped).ik.n_random_seeds == 8
    assert load_config(dumped) != load_config(SITE)


def test_dump_config_refuses_a_bad_file_with_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["--dump-config", "--config", str(_site(tmp_path, "dt_s = 0", "planning"))])
    assert code == 2 and "planning.dt_s = 0 is not allowed" in capsys.readouterr().err


@pytest.mark.parametrize("module", ["perception.calibrate", "perception.bench", "perception.evaluate"])
def test_perception_clis_read_the_site_files_perception_section_the_same_way(tmp_path: Path, module: str) -> None:
    site = _site(tmp_path, "ransac_iterations = 0", "perception.support")
    args = {"perception.evaluate": [str(ROOT / "data" / "scans"), "--out", str(tmp_path / "o")]}.get(
        module, [str(SCAN)]
    )
    proc = subprocess.run(
        [sys.executable, "-m", module, *args, "--config", str(site)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    assert (
        proc.stderr
        == f"error: {site}: perception.support.ransac_iterations = 0 is not allowed: must be an integer >= 1 and <= 2000.\n"
    )
    assert not (tmp_path / "o").exists()
