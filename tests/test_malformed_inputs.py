"""Three classes of malformed input, refused by every command line with exit 2 and one sentence.

A path that cannot be resolved (a symlink loop as the scene, the configuration, a log, a plan), an output
under a pseudo-filesystem where no folder can be made (``/proc/...``, ``/sys/...``), and a configuration
or JSON document nested deeper than its parser's recursion. Each CLI is called in-process (its ``main``),
so the whole matrix stays cheap; ``scripts/fuzz.py --family malformed`` runs the same classes as
subprocesses, with more cases each.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from clikit.outputs import OutputError, OutputFile, check_folder
from configkit import ConfigError, read_toml

REPO = Path(__file__).resolve().parents[1]
SCAN = REPO / "data" / "scans" / "point_cloud_54.pcd"
PSEUDO_OUTPUTS = ["/proc/nope/out.json", "/sys/nope/deeper/out.json", "/proc/self/nope/x.json"]
DEPTH = 5000  # far beyond the default recursion limit (1000)


def _main(module: str) -> Callable[[list[str]], int]:
    import importlib

    return importlib.import_module(module + (".__main__" if module == "mooring.cell" else "")).main


def _refused(capsys: pytest.CaptureFixture[str], module: str, argv: list[str]) -> str:
    """Run ``module``'s main on ``argv``: exit 2 and exactly one ``error:`` line on stderr, returned."""
    code = _main(module)(argv)
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("notice:")]
    assert code == 2, (module, argv, err)
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    return lines[0]


@pytest.fixture
def loop(tmp_path: Path) -> Path:
    """A link that points at itself."""
    path = tmp_path / "loop.pcd"
    path.symlink_to(path.name)
    return path


@pytest.fixture
def deep_toml(tmp_path: Path) -> Path:
    path = tmp_path / "deep.toml"
    path.write_text("[planning]\ncollision_padding_m = " + "[" * DEPTH + "1" + "]" * DEPTH + "\n")
    return path


@pytest.fixture
def deep_json(tmp_path: Path) -> Path:
    path = tmp_path / "deep.json"
    path.write_text('{"a": ' * DEPTH + "1" + "}" * DEPTH)
    return path


def test_the_shared_loader_refuses_a_nesting_too_deep_in_one_sentence(deep_toml: Path) -> None:
    with pytest.raises(ConfigError, match="nests its values too deeply"):
        read_toml(deep_toml)
    mixed = deep_toml.with_name("mixed.toml")
    mixed.write_text("a = " + "{b = [" * 800 + "1" + "]}" * 800 + "\n")
    with pytest.raises(ConfigError, match=str(mixed)):
        read_toml(mixed)


@pytest.mark.parametrize("path", PSEUDO_OUTPUTS)
def test_an_output_where_no_folder_can_be_made_is_refused_when_checked(path: str) -> None:
    with pytest.raises(OutputError) as err:
        OutputFile("--json", Path(path))
    assert str(err.value).startswith(f"--json {path} cannot be")
    with pytest.raises(OutputError):
        check_folder("--out", Path(path).parent)


def test_a_folder_that_can_be_made_passes_and_nothing_is_left(tmp_path: Path) -> None:
    assert check_folder("--out", tmp_path / "a" / "b") == tmp_path / "a" / "b"
    out = OutputFile("--json", tmp_path / "c" / "d" / "x.json")
    out.discard()
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # the probe's folder is gone, nothing made


def test_a_looping_folder_on_the_output_path_is_refused(loop: Path) -> None:
    with pytest.raises(OutputError, match="does not resolve"):
        OutputFile("--json", loop / "x.json")
    with pytest.raises(OutputError, match="does not resolve"):
        check_folder("--out", loop)
    assert not OutputFile("--json", loop.parent / "o.json").same_as(loop)  # no RuntimeError from resolve()


LOOP_INPUTS = [
    ("mooring.plan", ["{loop}", "-q"]),
    ("mooring.plan", [str(SCAN), "--config", "{loop}", "-q"]),
    ("mooring.cell", ["--source", "sim", "--config", "{loop}"]),
    ("mooring.cell", ["--source", "sim", "--motion", "{loop}"]),
    ("mooring.cell.view", ["{loop}", "--html", "{tmp}/page.html"]),
    ("perception.bench", ["{loop}", "--repeat", "1"]),
    ("perception.calibrate", ["{loop}"]),
    ("perception.evaluate", [str(SCAN.parent), "--reference", "{loop}", "--out", "{tmp}/eval", "--no-progress"]),
    ("controller.rapid_read", ["{loop}", "--plan", "{loop}"]),
    ("controller.sim", ["--sensor", "1", "--start-json", "{loop}", "--max-s", "0.1"]),
    ("robots.export", ["--robot", "ur10", "--config", "{loop}", "--out", "{tmp}/export"]),
]


@pytest.mark.parametrize(("module", "argv"), LOOP_INPUTS, ids=[f"{m}-{i}" for i, (m, _) in enumerate(LOOP_INPUTS)])
def test_a_symlink_loop_as_an_input_is_exit_2(module, argv, loop, tmp_path, capsys) -> None:
    line = _refused(capsys, module, [a.format(loop=loop, tmp=tmp_path) for a in argv])
    assert str(loop) in line or "symbolic links" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["loop.pcd"]  # nothing written


PSEUDO_USES = [
    ("mooring.plan", [str(SCAN), "--json", "{out}", "-q"]),
    ("mooring.plan", [str(SCAN), "--rapid", "{out}", "-q"]),
    ("mooring.cell", ["--source", "sim", "--html", "{out}"]),
    ("mooring.cell.study", ["--seeds", "1", "--out", "{out}"]),
    ("mooring.scene", ["--robot", "ur10", "--out", "{out}"]),
    ("perception.evaluate", [str(SCAN.parent), "--out", "{out}", "--no-progress"]),
    ("perception.calibrate", [str(SCAN), "--out", "{out}"]),
    ("perception.study", ["--distances", "2", "--repeats", "1", "--out", "{out}", "--no-progress"]),
    ("controller.sim", ["--sensor", "1", "--start", "deg:0,0,0,0,0,0", "--record", "{out}", "--max-s", "0.1"]),
    ("robots.export", ["--robot", "ur10", "--out", "{out}"]),
]


@pytest.mark.parametrize(("module", "argv"), PSEUDO_USES, ids=[f"{m}-{i}" for i, (m, _) in enumerate(PSEUDO_USES)])
def test_an_output_under_a_pseudo_filesystem_is_exit_2_before_any_work(module, argv, capsys) -> None:
    out = PSEUDO_OUTPUTS[len(module) % 2]  # /proc or /sys
    line = _refused(capsys, module, [a.format(out=out) for a in argv])
    assert out in line and ("cannot be" in line or "not writable" in line), line


DEEP_CONFIGS = [
    ("mooring.plan", [str(SCAN), "--config", "{cfg}", "-q"]),
    ("mooring.cell", ["--source", "sim", "--config", "{cfg}"]),
    ("mooring.cell.study", ["--seeds", "1", "--config", "{cfg}", "--out", "{tmp}/study"]),
    ("mooring.scene", ["--robot", "ur10", "--config", "{cfg}", "--out", "{tmp}/scene"]),
    ("perception.bench", [str(SCAN), "--config", "{cfg}"]),
    ("perception.calibrate", [str(SCAN), "--config", "{cfg}"]),
    ("perception.evaluate", [str(SCAN.parent), "--eval-config", "{cfg}", "--out", "{tmp}/eval", "--no-progress"]),
    ("perception.study", ["--config", "{cfg}", "--out", "{tmp}/study", "--no-progress"]),
    ("robots.export", ["--robot", "ur10", "--config", "{cfg}", "--out", "{tmp}/export"]),
]


@pytest.mark.parametrize(("module", "argv"), DEEP_CONFIGS, ids=[f"{m}-{i}" for i, (m, _) in enumerate(DEEP_CONFIGS)])
def test_a_configuration_nested_too_deep_is_exit_2(module, argv, deep_toml, tmp_path, capsys) -> None:
    line = _refused(capsys, module, [a.format(cfg=deep_toml, tmp=tmp_path) for a in argv])
    assert "too deeply" in line and str(deep_toml) in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["deep.toml"]


@pytest.mark.parametrize(
    ("module", "argv"),
    [
        ("mooring.cell.view", ["{doc}", "--html", "{tmp}/page.html"]),
        ("controller.rapid_read", [str(REPO / "controller" / "robotware" / "MooringEGM.mod"), "--plan", "{doc}"]),
        ("controller.sim", ["--sensor", "1", "--start-json", "{doc}", "--max-s", "0.1"]),
    ],
)
def test_a_json_document_nested_too_deep_is_exit_2(module, argv, deep_json, tmp_path, capsys) -> None:
    line = _refused(capsys, module, [a.format(doc=deep_json, tmp=tmp_path) for a in argv])
    assert "too deeply" in line and str(deep_json) in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["deep.json"]
