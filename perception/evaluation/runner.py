"""Run the detector over a set of scans, every method per scan, optionally in worker processes.

A detector is built by a *factory* (a picklable callable of the random seed returning ``detect(scan,
method) -> Detection``), once per process and seed: building it loads the templates, which is the
expensive part to repeat. The default factory wires the real :class:`perception.pipeline.BollardPerception`.
Every scan is read once and run with every seed and method. The parallel map over scans is one function,
:func:`map_scans`, so another executor (a cluster) plugs in there.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from perception.errors import PerceptionError
from perception.evaluation.labels import scan_id
from perception.evaluation.results import ScanResult
from perception.parallel import map_tasks, per_process
from perception.scan import Scan
from perception.types import Detection

DetectFn = Callable[[Scan, str], Detection]
DetectorFactory = Callable[[int], DetectFn]  # seed -> detector
LoadFn = Callable[[Path], Scan]


@dataclass(frozen=True)
class PipelineFactory:
    """Builds the real detector: ``BollardPerception.from_config(config with seed, calibration=...)``."""

    config: Path | None = None  # perception TOML (None: defaults)
    calibration: Path | None = None  # MFCM's calibration scan (None: no MFCM template)
    pixel_shift: tuple[int, ...] | None = None  # the scans' stagger, if not the configuration's ((0,): destaggered)

    def __call__(self, seed: int = 0) -> DetectFn:
        from perception.config import PerceptionConfig
        from perception.pipeline import BollardPerception

        base = PerceptionConfig() if self.config is None else PerceptionConfig.from_toml(self.config)
        bp = BollardPerception.from_config(
            base.with_seed(seed),
            calibration=None if self.calibration is None else str(self.calibration),
        )
        if self.pixel_shift is not None:
            bp = bp.with_pixel_shift(self.pixel_shift)
        return lambda scan, method: bp.detect(scan, method=method)


@dataclass(frozen=True)
class CaptureLoader:
    """Loads ``point_cloud_K.pcd`` as the K-th complete frame of an Ouster ``capture`` (with its ``meta``
    file), in the lidar frame, destaggered (picklable: worker processes decode the capture themselves)."""

    capture: Path
    meta: Path

    def names(self) -> list[Path]:
        """One virtual scan path per complete frame of the capture."""
        from perception.ouster.meta import load_meta
        from perception.ouster.sources import capture_scans

        n = len(capture_scans(self.capture, load_meta(self.meta)))
        return [self.capture.parent / f"point_cloud_{k}.pcd" for k in range(n)]

    def __call__(self, path: Path) -> Scan:
        from perception.evaluation.labels import scan_id
        from perception.ouster.meta import load_meta
        from perception.ouster.sources import capture_scans

        return capture_scans(self.capture, load_meta(self.meta))[scan_id(path)][1]


def default_loader(path: Path) -> Scan:
    """Read a PCD with the project's reader."""
    from perception.io import read_pcd

    return read_pcd(path)


class _Job:
    """Every seed and method on one scan, with one detector per seed (built when the job is made)."""

    def __init__(
        self,
        factory: DetectorFactory,
        load: LoadFn,
        methods: tuple[str, ...],
        calibration_scan: int | None,
        seeds: tuple[int, ...] = (0,),
    ) -> None:
        self.detectors = {seed: factory(seed) for seed in seeds}
        self.load = load
        self.methods = methods
        self.calibration_scan = calibration_scan

    def run(self, path: Path) -> list[ScanResult]:
        """Every seed and method on one scan; a perception refusal becomes a not-found row with its message."""
        i = scan_id(path)
        is_calib = i == self.calibration_scan
        try:
            scan = self.load(path)
        except PerceptionError as exc:
            reason = f"scan unreadable: {type(exc).__name__}: {exc}"
            return [
                ScanResult.failed(i, m, reason, calibration=is_calib, seed=seed)
                for seed in self.detectors
                for m in self.methods
            ]
        out = []
        for seed, detect in self.detectors.items():
            for method in self.methods:
                t0 = time.perf_counter()
                try:
                    det = detect(scan, method)
                except PerceptionError as exc:
                    reason = f"{type(exc).__name__}: {exc}"
                    out.append(ScanResult.failed(i, method, reason, calibration=is_calib, seed=seed))
                    continue
                ms = (time.perf_counter() - t0) * 1000.0
                out.append(ScanResult.from_detection(i, method, det, calibration=is_calib, detect_ms=ms, seed=seed))
        return out


JobArgs = tuple[DetectorFactory, LoadFn, tuple[str, ...], int | None, tuple[int, ...]]


@dataclass(frozen=True)
class _JobBuilder:
    """Builds a worker's :class:`_Job` (its detectors), once per worker process (:func:`per_process`)."""

    job_args: JobArgs

    def __call__(self) -> _Job:
        return _Job(*self.job_args)


@dataclass(frozen=True)
class _RunScan:
    """One scan in a worker (a local process or a Dask worker), with that worker's job."""

    build: _JobBuilder

    def __call__(self, path: Path) -> list[ScanResult]:
        return per_process(self.build).run(path)


def map_scans(
    paths: Sequence[Path], job_args: JobArgs, n_workers: int, scheduler: str | None = None
) -> Iterator[list[ScanResult]]:
    """Each scan's rows, in the order of ``paths``: in this process (``n_workers <= 1``, no scheduler), in a
    pool of ``n_workers`` processes or on the Dask cluster of ``scheduler`` (``tcp://HOST:PORT``), each
    worker holding one :class:`_Job` made from ``job_args`` (:func:`perception.parallel.map_tasks`)."""
    if n_workers <= 1 and scheduler is None:
        job = _Job(*job_args)
        for p in paths:
            yield job.run(p)
        return
    yield from map_tasks(_RunScan(_JobBuilder(job_args)), paths, scheduler=scheduler, workers=max(1, n_workers))


def run_detections(
    paths: Sequence[Path],
    methods: Sequence[str],
    *,
    factory: DetectorFactory,
    load: LoadFn = default_loader,
    workers: int = 1,
    calibration_scan: int | None = None,
    progress: bool = True,
    seeds: Sequence[int] = (0,),
    scheduler: str | None = None,
) -> list[ScanResult]:
    """Results of every seed and method on every scan, in scan order, with a tqdm bar on stderr.

    With ``workers > 1`` and more than one scan, scans go to a pool of that many processes, with
    ``scheduler`` (``tcp://HOST:PORT``) to a Dask cluster's workers (``factory`` and ``load`` must then be
    picklable: module-level functions or dataclass instances).
    """
    paths = [Path(p) for p in paths]
    job_args = (factory, load, tuple(methods), calibration_scan, tuple(int(s) for s in seeds))
    bar = tqdm(total=len(paths), desc="scans", unit="scan", disable=not progress)
    results: list[ScanResult] = []
    try:
        for rows in map_scans(paths, job_args, min(workers, len(paths)), scheduler):
            results.extend(rows)
            bar.update()
    finally:
        bar.close()
    return results
