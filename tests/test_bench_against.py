"""perception.bench --against: its refusals (exit 2, one line) before any work; the seed list's syntax.
The comparison itself is a benchmark (docs/performance.md), not a test: no test asserts a time."""

from __future__ import annotations

import pytest

from perception.bench import FIRST_RELEASE, _seeds, main


def test_seeds_are_ranges_and_lists() -> None:
    assert _seeds("0-4") == [0, 1, 2, 3, 4] and _seeds("0-2,7") == [0, 1, 2, 7] and _seeds("3") == [3]
    for bad in ("", "a", "-1", "2-x"):
        with pytest.raises(ValueError):
            _seeds(bad)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--against", "no-such-commit-0123"], "no-such-commit-0123"),
        (["--against", "HEAD", "--rounds", "0"], "--rounds"),
        (["--against", "HEAD", "--answers", "--seeds", "x"], "--seeds"),
        (["--against", "HEAD", "no/such/scan.pcd"], "no such scan"),
    ],
)
def test_bad_comparisons_are_refused_in_one_line(
    args: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and message in err


def test_the_default_commit_is_the_first_release() -> None:
    assert FIRST_RELEASE == "efa49ea"


def test_a_one_shot_run_is_measured_whole() -> None:
    """``plan_once`` reads the plan's own timings and measures the command around them: the set-up and the
    work lie inside the command, and ``not work`` is the command less the work."""
    from perception.abbench import PLAN_SCAN, ROOT, plan_once

    run = plan_once(ROOT, ROOT / PLAN_SCAN)
    assert run.setup_ms > 0 and run.work_ms > 0 and run.cpu_ms > 0
    assert run.setup_ms + run.work_ms < run.command_ms
    assert run.outside_work_ms == run.command_ms - run.work_ms
