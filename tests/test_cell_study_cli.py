"""``python -m mooring.cell.study``: bad arguments and unusable outputs are refused before any attempt
runs (exit 2, one line); a run writes its three files whole."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

import mooring.cell.study as study


@pytest.fixture()
def no_attempts(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("an attempt ran although the arguments were refused")

    monkeypatch.setattr(study, "run_one", refuse)


@pytest.mark.parametrize(
    "argv, words",
    [
        (["--seeds", "0"], "--seeds must be at least 1"),
        (["--workers", "0"], "--workers must be at least 1"),
        (["--method", "sift"], "is not mfcm or 3dfm"),
        (["--sea-states", "storm"], "is not one of"),
        (["--scheduler", "nohost:1"], "is not a scheduler address"),
    ],
)
def test_bad_arguments_are_refused_before_any_attempt(
    argv: list[str], words: str, no_attempts: None, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert study.main([*argv, "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err
    assert words in err and err.count("\n") == 1 and "Traceback" not in err


def test_an_unusable_output_folder_is_refused_before_any_attempt(
    no_attempts: None, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    a_file = tmp_path / "taken"
    a_file.write_text("x")
    assert study.main(["--seeds", "1", "--out", str(a_file)]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err
    assert study.main(["--seeds", "1", "--out", str(a_file / "below")]) == 2
    assert "cannot be made" in capsys.readouterr().err


def test_one_calm_attempt_writes_the_three_files(tmp_path: Path) -> None:
    out = tmp_path / "s"
    assert study.main(["--seeds", "1", "--sea-states", "calm", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["results.csv", "study.png", "summary.json"]  # no leftovers
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert {r["controller"] for r in rows} == {"loop", "static"}
    assert json.loads((out / "summary.json").read_text())["calm"]["loop"]["runs"] == 1
    assert (out / "study.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_bad_site_file_is_refused_before_any_attempt(
    no_attempts: None, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "site.toml"
    bad.write_text("[cell.loop]\nreserve_sigma_factor = -1\n")
    assert study.main(["--config", str(bad), "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err
    assert "cell.loop.reserve_sigma_factor" in err and err.count("\n") == 1
