"""Run the detector over a set of scans, every method per scan, optionally in worker processes.

A detector is built by a *factory* (a picklable zero-argument callable returning ``detect(scan,
method) -> Detection``), once per process: building it loads the templates, which is the expensive
part to repeat. The default factory wires the real :class:`perception.pipeline.BollardPerception`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from perception.errors import PerceptionError
from perception.evaluation.labels import scan_id
from perception.evaluation.results import ScanResult
from perception.scan import Scan
from perception.types import Detection

DetectFn = Callable[[Scan, str], Detection]
DetectorFactory = Callable[[], DetectFn]
LoadFn = Callable[[Path], Scan]


@dataclass(frozen=True)
class PipelineFactory:
    """Builds the real detector: ``BollardPerception.from_config(config, calibration=...)``."""

    config: Path | None = None  # perception TOML (None: defaults)
    calibration: Path | None = None  # MFCM's calibration scan (None: no MFCM template)

    def __call__(self) -> DetectFn:
        from perception.pipeline import BollardPerception

        bp = BollardPerception.from_config(
            None if self.config is None else str(self.config),
            calibration=None if self.calibration is None else str(self.calibration),
        )
        return lambda scan, method: bp.detect(scan, method=method)


def default_loader(path: Path) -> Scan:
    """Read a PCD with the project's reader."""
    from perception.io import read_pcd

    return read_pcd(path)


@dataclass(frozen=True)
class _Job:
    detect: DetectFn
    load: LoadFn
    methods: tuple[str, ...]
    calibration_scan: int | None

    def run(self, path: Path) -> list[ScanResult]:
        """Every method on one scan; a perception refusal becomes a not-found row with its message."""
        i = scan_id(path)
        is_calib = i == self.calibration_scan
        try:
            scan = self.load(path)
        except PerceptionError as exc:
            reason = f"scan unreadable: {type(exc).__name__}: {exc}"
            return [ScanResult.failed(i, m, reason, calibration=is_calib) for m in self.methods]
        out = []
        for method in self.methods:
            t0 = time.perf_counter()
            try:
                det = self.detect(scan, method)
            except PerceptionError as exc:
                out.append(ScanResult.failed(i, method, f"{type(exc).__name__}: {exc}", calibration=is_calib))
                continue
            ms = (time.perf_counter() - t0) * 1000.0
            out.append(ScanResult.from_detection(i, method, det, calibration=is_calib, detect_ms=ms))
        return out


# The one job of a worker process, set by its initializer (never in the parent process): it holds the
# detector built once per worker, so the templates are not rebuilt for every scan.
_worker_job: _Job | None = None


def _init_worker(
    factory: DetectorFactory, load: LoadFn, methods: tuple[str, ...], calibration_scan: int | None
) -> None:
    global _worker_job
    _worker_job = _Job(factory(), load, methods, calibration_scan)


def _run_in_worker(path: Path) -> list[ScanResult]:
    assert _worker_job is not None, "worker used before its initializer ran"
    return _worker_job.run(path)


def run_detections(
    paths: Sequence[Path],
    methods: Sequence[str],
    *,
    factory: DetectorFactory,
    load: LoadFn = default_loader,
    workers: int = 1,
    calibration_scan: int | None = None,
    progress: bool = True,
) -> list[ScanResult]:
    """Results of every method on every scan, in scan order, with a tqdm bar on stderr.

    With ``workers > 1`` and more than one scan, scans go to a pool of that many processes (``factory``
    and ``load`` must then be picklable: module-level functions or dataclass instances).
    """
    paths = [Path(p) for p in paths]
    methods = tuple(methods)
    n_workers = min(workers, len(paths))
    bar = tqdm(total=len(paths), desc="scans", unit="scan", disable=not progress)
    results: list[ScanResult] = []
    try:
        if n_workers <= 1:
            job = _Job(factory(), load, methods, calibration_scan)
            for p in paths:
                results.extend(job.run(p))
                bar.update()
        else:
            with ProcessPoolExecutor(
                max_workers=n_workers,
                initializer=_init_worker,
                initargs=(factory, load, methods, calibration_scan),
            ) as pool:
                for rows in pool.map(_run_in_worker, paths):
                    results.extend(rows)
                    bar.update()
    finally:
        bar.close()
    return results
