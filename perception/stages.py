"""Where a frame's time goes: CPU time per stage of :func:`perception.detect.locate` and per ICP call kind.

    python -m perception.bench data/scans/point_cloud_54.pcd --stages [--repeat 20]

Each stage function of :mod:`perception.detect` (a lazy one, the support planes, timed inside its steps; and :class:`perception.icp.TemplateMatcher`'s two
aligning methods) is wrapped for the run by a timer of the process's CPU time; the stages nest (``register``
holds the coarse yaw search and the refinement, ``_evaluate`` holds ``shape_check`` and ``view_check``), so
the rows do not add up to the total. The timers cost a few microseconds per call.
"""

from __future__ import annotations

import inspect
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

from perception import detect, icp

STAGES = (
    "region_of_interest",
    "denoise",
    "iter_support_planes",
    "beam_spacing",
    "without_thin",
    "head_candidates",
    "register",
    "recut",
    "_evaluate",
    "shape_check",
    "view_check",
)


@contextmanager
def stage_timers() -> Iterator[dict[str, list[float]]]:
    """Wrap the stages while the block runs; yields ``{name: [calls, cpu seconds, ICP iterations]}``."""
    stats: dict[str, list[float]] = defaultdict(lambda: [0, 0.0, 0])
    saved: list[tuple[Any, str, Any]] = []

    def timed(name: str, fn: Callable[..., Any], icp_kind: bool = False) -> Callable[..., Any]:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            t = time.process_time()
            out = fn(*args, **kwargs)
            key = name
            if icp_kind:  # "align_many 8 x 150 points, 8 iterations": one row per call shape
                src, starts, iterations = args[1], args[2], args[4]
                n = len(starts) if isinstance(starts, list) or getattr(starts, "ndim", 2) == 3 else 1
                key = f"  ICP {name}: {n} start(s) x {len(src)} points, <= {iterations} iterations"
                its = int(np.sum(out.iterations))  # a batch's, or one alignment's
                stats[key][2] += its
            s = stats[key]
            s[0] += 1
            s[1] += time.process_time() - t
            return out

        return wrapper

    def timed_generator(name: str, fn: Callable[..., Iterator[Any]]) -> Callable[..., Iterator[Any]]:
        """A lazy stage (the support planes): the time inside each of its steps, one call per generator."""

        def wrapper(*args: Any, **kwargs: Any) -> Iterator[Any]:
            s = stats[name]
            s[0] += 1
            t = time.process_time()
            for item in fn(*args, **kwargs):
                s[1] += time.process_time() - t
                yield item
                t = time.process_time()
            s[1] += time.process_time() - t

        return wrapper

    for name in STAGES:
        fn = getattr(detect, name)
        saved.append((detect, name, fn))
        setattr(detect, name, timed_generator(name, fn) if inspect.isgeneratorfunction(fn) else timed(name, fn))
    for name in ("align", "align_many"):
        saved.append((icp.TemplateMatcher, name, getattr(icp.TemplateMatcher, name)))
        setattr(icp.TemplateMatcher, name, timed(name, getattr(icp.TemplateMatcher, name), icp_kind=True))
    try:
        yield stats
    finally:
        for owner, name, fn in saved:
            setattr(owner, name, fn)


def stage_table(stats: dict[str, list[float]], frames: int) -> list[str]:
    """Rows ``stage  calls/frame  CPU ms/frame``, the most expensive first."""
    rows = [f"{'stage (CPU time, nested)':<66s} {'calls/frame':>11s} {'ms/frame':>9s}"]
    for name, (calls, seconds, _) in sorted(stats.items(), key=lambda kv: -kv[1][1]):
        rows.append(f"{name:<66s} {calls / frames:11.2f} {1e3 * seconds / frames:9.3f}")
    return rows
