"""The host's CPU accounting the benchmarks print beside their figures (``perception.host``)."""

from __future__ import annotations

from pathlib import Path

import pytest

from perception.host import FIELDS, CpuTimes, cpu_times, describe_since, parse_cpu_line


def test_parse_reads_the_aggregate_line_in_order() -> None:
    t = parse_cpu_line("cpu  4618432 2490876 673755 2627295 14369 0 20132 222816 0 0\n")
    assert t.ticks == (4618432, 2490876, 673755, 2627295, 14369, 0, 20132, 222816)
    assert len(t.ticks) == len(FIELDS)


def test_parse_pads_an_old_kernels_shorter_line_and_refuses_another_line() -> None:
    assert parse_cpu_line("cpu 1 2 3 4").ticks == (1, 2, 3, 4, 0, 0, 0, 0)
    with pytest.raises(ValueError, match="aggregate cpu line"):
        parse_cpu_line("cpu0 1 2 3 4 5 6 7 8")
    with pytest.raises(ValueError):
        parse_cpu_line("")


def test_shares_over_an_interval() -> None:
    a = CpuTimes((100, 0, 10, 1000, 0, 0, 0, 50))
    b = CpuTimes((160, 0, 30, 1080, 0, 0, 10, 70))  # 60 user, 20 system, 80 idle, 10 softirq, 20 steal
    s = b.since(a)
    assert s.ticks == (60, 0, 20, 80, 0, 0, 10, 20)
    assert s.share("steal") == pytest.approx(20 / 190)
    assert s.share("idle") == pytest.approx(80 / 190)
    line = s.describe()
    assert "busy 47 %" in line and "idle 42 %" in line and "stolen by the hypervisor 10.5 %" in line


def test_an_empty_interval_has_no_share() -> None:
    t = CpuTimes((1,) * len(FIELDS))
    assert t.since(t).share("steal") == 0.0


def test_no_proc_stat_means_nothing_to_print(tmp_path: Path) -> None:
    assert cpu_times(tmp_path / "missing") is None
    broken = tmp_path / "stat"
    broken.write_text("intr 1 2 3\n")
    assert cpu_times(broken) is None
    assert describe_since(None) is None


@pytest.mark.skipif(not Path("/proc/stat").exists(), reason="Linux only")
def test_this_hosts_counters_only_grow() -> None:
    start = cpu_times()
    assert start is not None
    sum(i * i for i in range(200_000))  # some CPU time in between
    now = cpu_times()
    assert now is not None
    assert all(b >= a for a, b in zip(start.ticks, now.ticks, strict=True))
    line = describe_since(start)
    assert line is not None and line.startswith("host CPU time over the run")
