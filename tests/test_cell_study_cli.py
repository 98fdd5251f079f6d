"""``python -m mooring.cell.study``: bad arguments and unusable outputs are refused before any attempt
runs (exit 2, one line); a run writes one row per attempt and its summaries; an interrupted study resumes."""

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


def test_one_calm_attempt_writes_the_files(tmp_path: Path) -> None:
    out = tmp_path / "s"
    assert study.main(["--seeds", "1", "--sea-states", "calm", "--out", str(out)]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["paths.json", "report.md", "study.csv", "study.png", "summary.json"]  # no leftovers
    rows = list(csv.DictReader((out / "study.csv").open()))
    assert len(rows) == 1 and list(rows[0]) == study.COLUMNS
    assert rows[0]["sea_state"] == "calm" and rows[0]["outcome"] == "placed" and rows[0]["static_outcome"]
    assert float(rows[0]["tracking_rms_mm"]) > 0.0
    assert json.loads((out / "summary.json").read_text())["calm"]["attempts"] == 1
    assert "| calm | 1 |" in (out / "report.md").read_text()
    assert (out / "study.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _fake(sea: str, seed: int, method: str, keep_path: bool = False, config: str | None = None) -> tuple:
    ok = seed % 3 != 2
    reason = "" if ok else "no bollard seen"
    attempt = study.Attempt(
        sea, seed, "placed" if ok else "aborted", reason, False, 4.0 if ok else None, 9.0, 3.0 if ok else None,
        "missed", "", False, 80.0, 2.0,
    )  # fmt: skip
    return attempt, {}


def test_an_interrupted_study_resumes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(study, "run_one", _fake)
    out = tmp_path / "s"
    assert study.main(["--seeds", "4", "--sea-states", "hs:1.5", "--out", str(out)]) == 0
    text = (out / "study.csv").read_text()
    assert len(text.splitlines()) == 5
    # killed while writing the fifth attempt: a torn line, then the same command with more seeds
    (out / "study.csv").write_text(text + "hs:1.5,4,pla")
    ran: list[int] = []

    def counting(*args: object, **kwargs: object) -> tuple:
        ran.append(int(args[1]))  # type: ignore[call-overload]
        return _fake(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(study, "run_one", counting)
    capsys.readouterr()
    assert study.main(["--seeds", "6", "--sea-states", "hs:1.5", "--out", str(out)]) == 0
    assert "resuming: 4 attempts" in capsys.readouterr().out
    assert ran == [4, 5]  # only the attempts not yet written; the torn one again
    rows = list(csv.DictReader((out / "study.csv").open()))
    assert [int(r["seed"]) for r in rows] == [0, 1, 2, 3, 4, 5]
    summary = json.loads((out / "summary.json").read_text())["hs:1.5"]
    assert summary["attempts"] == 6 and summary["loop"]["placed"] == 4
    assert summary["loop"]["wilson_95"] == list(study.wilson(4, 6))


def test_a_study_file_of_other_columns_is_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(study, "run_one", _fake)
    out = tmp_path / "s"
    out.mkdir()
    (out / "study.csv").write_text("sea,seed\ncalm,0\n")
    assert study.main(["--seeds", "1", "--sea-states", "calm", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "has other columns" in err and err.count("\n") == 1
    assert (out / "study.csv").read_text() == "sea,seed\ncalm,0\n"  # left as it was


def test_a_bad_site_file_is_refused_before_any_attempt(
    no_attempts: None, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "site.toml"
    bad.write_text("[cell.loop]\nreserve_sigma_factor = -1\n")
    assert study.main(["--config", str(bad), "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err
    assert "cell.loop.reserve_sigma_factor" in err and err.count("\n") == 1


def test_an_attempt_that_raises_is_a_row_of_its_own_not_the_end_of_the_study(monkeypatch: pytest.MonkeyPatch) -> None:
    from planning.errors import LimitViolation

    def raises(*args: object, **kwargs: object) -> None:
        raise LimitViolation("joint_3", "position", 4.148, 1.309, 1.308, "rad")  # does not pickle back

    monkeypatch.setattr(study, "run_one", raises)
    attempt, paths = study._job(("hs:2.5", 12, "3dfm", False, None))
    assert attempt.outcome == "error" and attempt.static_outcome == "error" and paths == {}
    assert attempt.reason.startswith("LimitViolation: joint 'joint_3' position")
    summary = study.summarise([attempt])["hs:2.5"]["loop"]
    assert summary["placed"] == 0 and summary["error"] == 1
    assert study.Attempt.from_row(attempt.row()) == attempt  # a row like any other: resumable


def test_the_jobs_go_out_by_their_importable_name(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Run as ``python -m mooring.cell.study`` the module is ``__main__``: a Dask worker cannot unpickle a
    function of it (every row was a PicklingError), so the jobs are the importable module's."""
    import runpy

    import perception.parallel

    sent: list[object] = []

    def capture(fn: object, jobs: list, **kwargs: object) -> None:
        sent.append(fn)

    monkeypatch.setattr(perception.parallel, "map_tasks", capture)
    monkeypatch.setattr(study, "figure", lambda *a, **k: None)
    monkeypatch.setattr("sys.argv", ["study", "--sea-states", "hs:0.5", "--seeds", "1", "--out", str(tmp_path / "s")])
    with pytest.raises(SystemExit) as done:
        runpy.run_module("mooring.cell.study", run_name="__main__", alter_sys=True)  # as python -m runs it
    assert done.value.code == 0
    (fn,) = sent
    assert getattr(fn, "__module__", None) == "mooring.cell.study" and getattr(fn, "__name__", None) == "_job"
