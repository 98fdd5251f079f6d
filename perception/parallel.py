"""Where independent tasks run: this process, a local process pool, or a Dask distributed cluster.

    results = map_tasks(fn, tasks)                                   # local pool, one process per core
    results = map_tasks(fn, tasks, workers=1)                        # in this process
    results = map_tasks(fn, tasks, scheduler="tcp://10.0.0.5:8786")  # a Dask cluster

``fn`` and the tasks must be picklable (module-level functions, frozen dataclasses). Results come back
in the tasks' order whatever ran where, so a deterministic ``fn`` gives the same list on every executor.
Expensive per-process set-up (templates, lookup tables) goes through :func:`per_process`, built once in
each worker process (or Dask worker) and reused by its later tasks.

A cluster: ``dask scheduler --host 127.0.0.1`` (prints ``tcp://127.0.0.1:8786``) and, on every machine
with this repository and its environment, ``dask worker tcp://HOST:8786 --nthreads 1`` (one thread per
process: the detector is single-threaded; use ``--nworkers N`` for N processes).
"""

from __future__ import annotations

import os
import pickle
import threading
from collections import OrderedDict
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any, TypeVar

from tqdm import tqdm

from perception.errors import PerceptionError

T = TypeVar("T")
R = TypeVar("R")

SCHEMES = ("tcp://", "tls://", "inproc://", "ucx://")


class ClusterError(PerceptionError):
    """The Dask scheduler named ``address`` cannot be used (bad address, unreachable, not installed)."""

    def __init__(self, address: str, problem: str) -> None:
        self.address = address
        super().__init__(f"Dask scheduler {address!r}: {problem}.")


def check_scheduler(address: str) -> str:
    """``address`` if it looks like a Dask scheduler address (``tcp://HOST:PORT``); ``ClusterError`` if not."""
    if not isinstance(address, str) or not address.startswith(SCHEMES) or address.startswith("tcp://:"):
        raise ClusterError(
            str(address),
            f"is not a scheduler address (expected e.g. tcp://127.0.0.1:8786; schemes {', '.join(SCHEMES)})",
        )
    if address.startswith(("tcp://", "tls://")):
        host_port = address.split("://", 1)[1]
        port = host_port.rsplit(":", 1)[-1] if ":" in host_port else ""
        if not port.isdigit() or not 0 < int(port) < 65536:
            raise ClusterError(address, "has no valid port (expected tcp://HOST:PORT)")
    return address


def map_tasks(
    fn: Callable[[T], R],
    tasks: Sequence[T],
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = False,
    desc: str = "tasks",
    on_result: Callable[[R], None] | None = None,
) -> list[R]:
    """``[fn(t) for t in tasks]``, computed in parallel, in the tasks' order.

    ``scheduler``: a Dask scheduler address (``tcp://HOST:PORT``): the tasks run on its workers.
    Otherwise ``workers`` local processes (default: the machine's cores); ``workers=1`` or a single task
    runs here. ``progress`` shows a tqdm bar on stderr. ``on_result`` is called with each result as soon
    as it and those of the tasks before it are in (a caller can keep each one before the next arrives).
    """
    tasks = list(tasks)
    keep = on_result or (lambda r: None)
    if scheduler is not None:
        return _map_dask(fn, tasks, check_scheduler(scheduler), progress, desc, keep)
    n = (os.cpu_count() or 1) if workers is None else int(workers)
    if n < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    bar = tqdm(total=len(tasks), desc=desc, unit="task", disable=not progress)
    out: list[R] = []
    try:
        if n == 1 or len(tasks) <= 1:
            for t in tasks:
                out.append(fn(t))
                keep(out[-1])
                bar.update()
        else:
            with ProcessPoolExecutor(max_workers=min(n, len(tasks))) as pool:
                for r in pool.map(fn, tasks):
                    out.append(r)
                    keep(r)
                    bar.update()
    finally:
        bar.close()
    return out


def _map_dask(
    fn: Callable[[T], R], tasks: list[T], address: str, progress: bool, desc: str, keep: Callable[[R], None]
) -> list[R]:
    try:
        from distributed import Client
    except ImportError as exc:  # pragma: no cover - a dependency of the project
        raise ClusterError(address, "needs dask[distributed] (pip install 'dask[distributed]')") from exc
    try:
        client = Client(address, timeout=10, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        raise ClusterError(address, f"cannot be reached ({type(exc).__name__}: {exc})") from exc
    try:
        futures = client.map(fn, tasks, pure=False)
        bar = tqdm(total=len(tasks), desc=desc, unit="task", disable=not progress)
        out: list[R] = []
        try:
            for future in futures:  # in the tasks' order; the cluster runs them in any order
                try:
                    out.append(future.result())
                except PerceptionError:
                    raise  # the task's own refusal, as it would be raised locally
                except Exception as exc:  # the cluster's: e.g. workers that cannot import this project
                    first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                    raise ClusterError(
                        address,
                        f"a task failed on the cluster ({first}); the scheduler and "
                        "workers must run this repository's code in its environment",
                    ) from exc
                keep(out[-1])
                bar.update()
        finally:
            bar.close()
        return out
    finally:
        client.close()


CACHE_SIZE = 8  # builders' products kept per process (least recently used dropped first)
_cache: OrderedDict[bytes, Any] = OrderedDict()  # per process: keyed by the builder's pickle
_cache_lock = threading.Lock()


def per_process(build: Callable[[], T]) -> T:
    """``build()``, computed once per process (and per Dask worker process) and then reused.

    ``build`` is a picklable zero-argument callable (e.g. a frozen dataclass with ``__call__``); equal
    builders share one result; the :data:`CACHE_SIZE` most recently used results are kept. Use it for
    read-only set-up such as detectors and templates (threads of one Dask worker share them).
    """
    key = pickle.dumps(build)
    with _cache_lock:
        if key in _cache:
            _cache.move_to_end(key)
            return _cache[key]
    value = build()
    with _cache_lock:
        value = _cache.setdefault(key, value)
        _cache.move_to_end(key)
        while len(_cache) > CACHE_SIZE:
            _cache.popitem(last=False)
        return value
