"""perception.study on tiny grids: other OS-1 modes in the simulator, the per-cell configuration, determinism
across executors (this process, a process pool, a Dask LocalCluster on 127.0.0.1) and the CLI's refusals."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from perception import parallel
from perception.detect import destagger_index
from perception.evaluation.runner import run_detections
from perception.parallel import ClusterError, check_scheduler, map_tasks, per_process
from perception.scan import Scan
from perception.sim import SimConfig, SimConfigError, SimScene, T_world_lidar_looking_at, cast, ground_plane, simulate
from perception.study import (
    Grid,
    StudyError,
    cells,
    main,
    perception_config,
    run_study,
    stable_seed,
    write_study_csv,
)
from perception.types import Detection

REPO = Path(__file__).resolve().parents[1]

TINY = Grid(
    distances_m=(1.15,),
    beams=(32, 64),
    columns=(1024,),
    tilts_deg=(0.0,),
    methods=("3dfm", "mfcm"),
    bollards=("tb50",),
    templates=("tb50",),
    repeats=1,
)


def test_os1_modes_keep_the_field_of_view_and_scale_the_stagger() -> None:
    assert SimConfig.ouster_os1(64, 1024) == SimConfig()  # the mode checked against the real scans
    for beams, columns, shift in ((16, 512, (9, 6, 3, 0)), (128, 2048, (36, 24, 12, 0)), (32, 1024, (18, 12, 6, 0))):
        cfg = SimConfig.ouster_os1(beams, columns, range_sigma_m=0.0)
        assert (cfg.height, cfg.width, cfg.pixel_shift) == (beams, columns, shift)
        el = np.degrees(cfg.elevations_rad())
        np.testing.assert_allclose([el[0], el[-1]], [17.3, -16.1])
        np.testing.assert_allclose(np.diff(el), -33.4 / (beams - 1))
        # A level sweep over flat ground: every return where its (destaggered) beam meets the ground.
        T = T_world_lidar_looking_at(np.zeros(3), 1.4, spin_rad=0.3)
        scene = SimScene((ground_plane(0.0, 40.0),))
        scan = simulate(scene, T, cfg, np.random.default_rng(0))
        idx = destagger_index(beams, columns, shift)
        xyz = scan.xyz[np.arange(beams)[:, None], idx]
        hit = cast(scene, T, cfg).hit
        assert (scan.height, scan.width) == (beams, columns) and hit.sum() > 0.3 * beams * columns
        np.testing.assert_allclose(xyz[hit][:, 1], -1.4, atol=1e-4)
    with pytest.raises(SimConfigError, match="beam count"):
        SimConfig.ouster_os1(48, 1024)
    with pytest.raises(SimConfigError, match="column count"):
        SimConfig.ouster_os1(64, 4096)


def test_the_detector_is_set_up_for_each_cells_distance_and_mode() -> None:
    near, far = perception_config("tee", 1.0, 64, 1024), perception_config("tee", 10.0, 16, 512)
    assert near.roi.expected_depth_m == 1.0 and far.roi.expected_depth_m == 10.0
    assert near.denoise.neighbour_distance_m == 0.04  # the default where beams are dense
    assert far.denoise.neighbour_distance_m == pytest.approx(2.5 * 10.0 * np.radians(33.4 / 15), rel=1e-9)
    assert far.sensor.pixel_shift == (9, 6, 3, 0) and near.bollard.type == "tee" and near.bollard.scale == 1.0
    assert perception_config("tb50", 1.15, 64, 1024).bollard.scale == 0.62
    # Acceptance is left as configured.
    assert far.accept == near.accept


def test_grid_refuses_what_it_cannot_simulate() -> None:
    for key, change in (
        ("beams", {"beams": (48,)}),
        ("columns", {"columns": ()}),
        ("methods", {"methods": ("icp",)}),
        ("bollards", {"bollards": ("horn",)}),
        ("distances", {"distances_m": (0.5,)}),
        ("tilts", {"tilts_deg": (60.0,)}),
        ("repeats", {"repeats": 0}),
    ):
        with pytest.raises(StudyError) as err:
            dataclasses.replace(TINY, **change)
        assert err.value.key == key


def test_view_seeds_depend_on_the_view_only() -> None:
    big = dataclasses.replace(TINY, distances_m=(1.15, 2.0), bollards=("tb50", "tee"), repeats=2)
    seeds = {(v.bollard, v.distance_m, v.beams, v.repeat): v.seed for v in big.views()}
    for v in TINY.views():
        assert seeds[(v.bollard, v.distance_m, v.beams, v.repeat)] == v.seed
    assert len(set(seeds.values())) == len(seeds)
    assert stable_seed(0, "view", "tb50") == stable_seed(0, "view", "tb50") != stable_seed(1, "view", "tb50")


@pytest.fixture(scope="module")
def local_csv(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list]:
    runs = run_study(TINY, workers=1, progress=False)
    path = write_study_csv(tmp_path_factory.mktemp("study") / "study.csv", cells(runs))
    return path, runs


def test_the_tiny_study_finds_the_lab_bollard(local_csv: tuple[Path, list]) -> None:
    path, runs = local_csv
    assert len(runs) == 4 and all(r.found for r in runs), [r.reason for r in runs]
    assert max(r.error_m for r in runs) < 0.02  # [m] from the simulator's truth
    assert all(r.bollard_returns > 300 for r in runs)
    lines = path.read_text().splitlines()
    assert lines[0].startswith("bollard,template,distance_m,beams,columns,tilt_deg,method,n,found_rate,")
    assert len(lines) == 1 + 4


def test_a_process_pool_gives_the_same_csv(local_csv: tuple[Path, list], tmp_path: Path) -> None:
    parallel._cache.clear()  # the workers build their detectors afresh rather than inherit this process's
    runs = run_study(TINY, workers=2, progress=False)
    assert write_study_csv(tmp_path / "study.csv", cells(runs)).read_bytes() == local_csv[0].read_bytes()


@pytest.fixture(scope="module")
def scheduler() -> Iterator[str]:
    """A Dask cluster on 127.0.0.1 (ephemeral port): one worker process with one thread."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        yield cluster.scheduler_address


def test_a_dask_cluster_gives_the_same_csv(local_csv: tuple[Path, list], scheduler: str, tmp_path: Path) -> None:
    runs = run_study(TINY, scheduler=scheduler, progress=False)
    assert write_study_csv(tmp_path / "study.csv", cells(runs)).read_bytes() == local_csv[0].read_bytes()


@dataclasses.dataclass(frozen=True)
class CentroidDetector:
    """A picklable stand-in factory: "finds" the centroid of the returns below the lidar."""

    def __call__(self, seed: int = 0) -> Callable[[Scan, str], Detection]:
        def detect(scan: Scan, method: str) -> Detection:
            p = scan.xyz[scan.valid]
            p = p[p[:, 1] < 0.0]
            return Detection(found=True, method=method, p_lidar=p.mean(axis=0), n_points=len(p), fitness=1.0)

        return detect


def test_evaluation_runs_on_the_cluster_with_the_same_results(scheduler: str) -> None:
    scans = sorted((REPO / "data" / "scans").glob("point_cloud_*.pcd"))[:3]
    kwargs = {"factory": CentroidDetector(), "progress": False}
    kwargs["seeds"] = (0, 1)
    here = run_detections(scans, ("3dfm", "mfcm"), workers=1, **kwargs)
    there = run_detections(scans, ("3dfm", "mfcm"), scheduler=scheduler, **kwargs)
    key = [(r.scan, r.method, r.seed) for r in here]
    assert len(here) == 12 and key == [(r.scan, r.method, r.seed) for r in there]
    for a, b in zip(here, there):
        assert a.found and b.found and (a.x, a.y, a.z) == (b.x, b.y, b.z)


def test_evaluate_refuses_a_bad_scheduler(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from perception.evaluate import main as evaluate_main

    argv = [str(REPO / "data" / "scans"), "--scheduler", "tcp://127.0.0.1", "--no-progress", "--out", str(tmp_path)]
    assert evaluate_main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "scheduler" in err and "Traceback" not in err and "\n" not in err


def _square(x: int) -> int:
    return x * x


BUILT: list[int] = []


@dataclasses.dataclass(frozen=True)
class _Build:
    n: int

    def __call__(self) -> list[int]:
        BUILT.append(self.n)
        return [self.n]


def test_map_tasks_keeps_the_order_and_per_process_builds_once() -> None:
    assert map_tasks(_square, range(7), workers=2) == [x * x for x in range(7)]
    assert map_tasks(_square, [], workers=2) == []
    assert per_process(_Build(3)) is per_process(_Build(3)) and BUILT == [3]
    assert per_process(_Build(4)) == [4] and BUILT == [3, 4]
    with pytest.raises(ValueError, match="workers"):
        map_tasks(_square, [1], workers=0)


def test_scheduler_addresses_are_checked() -> None:
    assert check_scheduler("tcp://127.0.0.1:8786") == "tcp://127.0.0.1:8786"
    for bad in ("127.0.0.1:8786", "tcp://127.0.0.1", "tcp://host:99999", "http://x:1"):
        with pytest.raises(ClusterError):
            check_scheduler(bad)


def test_cli_refusals_exit_2_with_one_sentence(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--beams", "48", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "beams" in err and "\n" not in err and "Traceback" not in err
    assert main(["--distances", "1.15", "--scheduler", "localhost:8786", "--out", str(tmp_path)]) == 2
    assert "scheduler" in capsys.readouterr().err
    assert main(["--distances", "x", "--out", str(tmp_path)]) == 2
    bad = tmp_path / "site.toml"
    bad.write_text("[perception.accept]\nmin_fitness = 2.0\n")
    assert main(["--distances", "1.15", "--config", str(bad), "--out", str(tmp_path)]) == 2
    assert "min_fitness" in capsys.readouterr().err
    assert not (tmp_path / "study.csv").exists()


def test_cli_writes_the_csv_figures_and_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = ["--distances", "1.15", "--beams", "64", "--columns", "1024", "--tilts", "18", "--methods", "3dfm"]
    args += ["--bollards", "tb50", "--templates", "tb50", "--repeats", "1", "--workers", "1", "--no-progress"]
    assert main(args + ["--out", str(tmp_path)]) == 0
    assert "own type found 100%" in capsys.readouterr().out
    for name in ("study.csv", "runs.csv", "study_3dfm.png", "report.md"):
        assert (tmp_path / name).stat().st_size > 100
    report = (tmp_path / "report.md").read_text()
    assert "expected head-top depth = the" in report and "Cross matrix" in report
