"""How the host's CPUs spent a benchmark's run: the kernel's own accounting, read around the run.

A virtual machine shares its physical cores with other guests. The time the hypervisor ran another guest
while one of ours had work is *steal* (``/proc/stat``'s eighth column): our processes neither ran nor were
charged for it, so a wall-clock figure taken then is longer than the code's. On this project's 2-core host
the same commands ran up to twice as long in some hours as in others; the benchmarks print this share
beside their figures, so a run's host is on record with its result (`docs/performance.md`).

Linux only; elsewhere (no ``/proc/stat``) :func:`cpu_times` is None and nothing is printed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

PROC_STAT = Path("/proc/stat")
FIELDS = ("user", "nice", "system", "idle", "iowait", "irq", "softirq", "steal")


@dataclass(frozen=True)
class CpuTimes:
    """The host's CPU time counters summed over its CPUs [clock ticks], as ``/proc/stat`` has them."""

    ticks: tuple[int, ...]  # one per :data:`FIELDS`

    def since(self, earlier: CpuTimes) -> CpuShare:
        """The shares of the time between ``earlier`` and this reading."""
        return CpuShare(tuple(b - a for a, b in zip(earlier.ticks, self.ticks, strict=True)))


@dataclass(frozen=True)
class CpuShare:
    """Ticks spent in each of :data:`FIELDS` over an interval, every CPU's summed."""

    ticks: tuple[int, ...]

    def share(self, name: str) -> float:
        """The fraction [0, 1] of the interval's CPU time spent as ``name`` (one of :data:`FIELDS`)."""
        total = sum(self.ticks)
        return self.ticks[FIELDS.index(name)] / total if total > 0 else 0.0

    def describe(self) -> str:
        """One line: busy (user, nice, system, interrupts), idle and stolen, in per cent of the CPUs' time."""
        busy = sum(self.share(n) for n in ("user", "nice", "system", "irq", "softirq"))
        idle = self.share("idle") + self.share("iowait")
        return (
            f"host CPU time over the run: busy {100 * busy:.0f} %, idle {100 * idle:.0f} %, "
            f"stolen by the hypervisor {100 * self.share('steal'):.1f} %"
        )


def parse_cpu_line(line: str) -> CpuTimes:
    """The aggregate ``cpu`` line of ``/proc/stat`` (``ValueError`` for any other line). Kernels before
    2.6.11 have fewer columns: the missing ones are 0."""
    parts = line.split()
    if not parts or parts[0] != "cpu":
        raise ValueError(f"not the aggregate cpu line of /proc/stat: {line[:40]!r}")
    values = [int(v) for v in parts[1 : 1 + len(FIELDS)]]
    return CpuTimes(tuple(values + [0] * (len(FIELDS) - len(values))))


def cpu_times(path: Path = PROC_STAT) -> CpuTimes | None:
    """The host's counters now, or None where there is no readable ``/proc/stat``."""
    try:
        with path.open(encoding="ascii") as fh:
            return parse_cpu_line(fh.readline())
    except (OSError, ValueError):
        return None


def describe_since(start: CpuTimes | None) -> str | None:
    """:meth:`CpuShare.describe` from ``start`` to now, or None if either reading is missing."""
    now = cpu_times()
    if start is None or now is None:
        return None
    return now.since(start).describe()
