"""The evaluation command on a synthetic scan set with a stand-in detector, and the consistency
measures on hand-made inputs with known answers."""

from __future__ import annotations

import csv
import json
import math
import pickle
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest

from perception.errors import PerceptionError
from perception.evaluate import evaluate, main
from perception.evaluation import consistency
from perception.evaluation.config import EvaluationConfig
from perception.evaluation.labels import read_poses, read_reference, scan_id
from perception.evaluation.results import CSV_COLUMNS
from perception.scan import Scan
from perception.types import Detection

SCANS = (4, 9, 10, 25, 54, 59, 60, 64, 65, 69, 80, 82, 99)
MISSED_3DFM = 25  # the stand-in 3DFM refuses this scan
HIGH_3DFM = (10, 60, 65, 80)  # the stand-in 3DFM's "high-error component" scans


def _p_ref(i: int) -> np.ndarray:
    """A reference head-top point per scan [m], lidar frame."""
    return np.array([0.01 * math.sin(i), -1.15 + 0.001 * (i % 7), 0.02 * math.cos(i)])


def _offset(i: int, method: str) -> np.ndarray:
    """The stand-in's known detection error: 5..11 mm for MFCM, 3DFM twice that (and 6 cm on HIGH_3DFM)."""
    size = 0.005 + 0.0005 * (i % 13)
    if method == "3dfm":
        size = 0.06 if i in HIGH_3DFM else 2 * size
    return np.array([size, 0.0, 0.0])


def _paper_error(i: int, method: str) -> float:
    if method == "3dfm" and i in HIGH_3DFM:
        return 0.09 + 0.001 * (i % 3)
    return 0.03 + 0.002 * ((i * 7) % 5)


def load_stub(path: Path) -> Scan:
    """A 2x2 stand-in scan that remembers its file."""
    return Scan.from_xyz_image(np.ones((2, 2, 3)), source=str(path))


@dataclass(frozen=True)
class StandInDetector:
    """Picklable factory of a detector whose answers are known: reference + _offset (+ 1 mm x seed in y)."""

    def __call__(self, seed: int = 0):
        def detect(scan: Scan, method: str) -> Detection:
            i = scan_id(Path(scan.source))
            if method == "3dfm" and i == MISSED_3DFM:
                raise PerceptionError(f"no bollard in scan {i}.")
            return Detection(
                found=True,
                method=method,
                p_lidar=_p_ref(i) + _offset(i, method) + np.array([0.0, 0.001 * seed, 0.0]),
                paper_error_m=_paper_error(i, method),
                n_points=400 + i,
                fitness=0.9,
                rmse_m=0.004,
                sigma_m=0.003,
            )

        return detect


def _write_dataset(root: Path) -> dict[str, Path]:
    scans = root / "scans"
    scans.mkdir()
    for i in SCANS:
        (scans / f"point_cloud_{i}.pcd").write_text("stand-in\n")
    (scans / "notes.txt").write_text("not a scan\n")
    ref = root / "reference.csv"
    with open(ref, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["scene", "x", "y", "z", "up_x", "up_y", "up_z", "status"])
        for i in SCANS:
            w.writerow([i, *_p_ref(i), 0.0, 1.0, 0.0, "ok"])
    poses = root / "poses.csv"
    with open(poses, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["scene"] + [f"T{r}{c}" for r in range(4) for c in range(4)])
        for i in SCANS:
            w.writerow([i, *np.eye(4).ravel()])
    return {"scans": scans, "reference": ref, "poses": poses, "out": root / "out"}


def _run(dataset: dict[str, Path], *, workers: int = 1, figures: bool = False, out: str = "out") -> dict:
    base = EvaluationConfig()
    cfg = replace(base, workers=workers, figures=replace(base.figures, enabled=figures, dpi=40))
    return evaluate(
        sorted(dataset["scans"].glob("point_cloud_*.pcd")),
        dataset["scans"].parent / out,
        reference=dataset["reference"],
        poses=dataset["poses"],
        config=cfg,
        detector_factory=StandInDetector(),
        load=load_stub,
        progress=False,
    )


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return _write_dataset(tmp_path_factory.mktemp("study"))


@pytest.fixture(scope="module")
def study(dataset: dict[str, Path]) -> dict:
    """One full run, figures included (they are what takes time)."""
    return _run(dataset, figures=True)


def test_evaluate_writes_results_summary_figures_report(dataset: dict[str, Path], study: dict) -> None:
    summary = study
    out = dataset["out"]
    for name in (
        "results.csv",
        "summary.json",
        "report.md",
        "density_3dfm_paper.png",
        "density_mfcm_true.png",
        "cluster_scores_3dfm.png",
        "em_trace_3dfm.png",
        "posterior_3dfm.png",
        "fig13_3dfm_vs_mfcm.png",
        "paper_vs_true.png",
    ):
        assert (out / name).stat().st_size > 0, name

    with open(out / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == CSV_COLUMNS
    assert {
        "scan",
        "method",
        "found",
        "reason",
        "x",
        "y",
        "z",
        "paper_error_m",
        "true_error_m",
        "n_points",
        "fitness",
        "rmse_m",
    } <= set(CSV_COLUMNS)
    assert len(rows) == 2 * len(SCANS)
    missed = [r for r in rows if r["found"] == "False"]
    assert [(int(r["scan"]), r["method"]) for r in missed] == [(MISSED_3DFM, "3dfm")]
    assert "no bollard in scan 25" in missed[0]["reason"]
    row = next(r for r in rows if r["scan"] == "59" and r["method"] == "mfcm")
    np.testing.assert_allclose([float(row[k]) for k in "xyz"], _p_ref(59) + _offset(59, "mfcm"))
    assert float(row["true_error_m"]) == pytest.approx(np.linalg.norm(_offset(59, "mfcm")))

    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk == summary
    for m in ("mfcm", "3dfm"):
        s = summary[m]
        assert set(s["errors"]) == {"paper", "true"}
        for kind in ("paper", "true"):
            e = s["errors"][kind]
            for key in ("n", "mean", "std", "median", "p95", "max", "bic_by_k", "k_best", "gmm", "t_test"):
                assert key in e, (m, kind, key)
            assert isinstance(e["mean"], float) and isinstance(e["k_best"], int)
            assert set(e["gmm"]) >= {"weights", "means", "stds"}
            assert set(e["t_test"]) >= {"t", "p"}
        assert isinstance(s["agreement"]["median_m"], float) and isinstance(s["agreement"]["per_scan_m"], dict)
        assert isinstance(s["repeatability"]["std_mm"], list) and isinstance(s["repeatability"]["scans"], list)
        assert isinstance(s["viewpoint"]["rms_m"], float) and isinstance(s["viewpoint"]["scans"], list)


def test_evaluate_numbers_follow_the_stand_in(dataset: dict[str, Path], study: dict) -> None:
    s = study
    evaluated = [i for i in SCANS if i != 99]  # the calibration scan is left out of the error statistics
    paper_mfcm = np.array([_paper_error(i, "mfcm") for i in evaluated])
    assert s["mfcm"]["errors"]["paper"]["n"] == len(evaluated)
    assert s["mfcm"]["errors"]["paper"]["mean"] == pytest.approx(paper_mfcm.mean())
    assert s["3dfm"]["errors"]["paper"]["n"] == len(evaluated) - 1
    true_3dfm = np.array([np.linalg.norm(_offset(i, "3dfm")) for i in evaluated if i != MISSED_3DFM])
    assert s["3dfm"]["errors"]["true"]["median"] == pytest.approx(np.median(true_3dfm))
    # The rank correlation of paper and true errors, recomputed from the stand-in's known errors.
    from scipy.stats import spearmanr

    both = [i for i in evaluated if i != MISSED_3DFM]
    true = [np.linalg.norm(_p_ref(i) + _offset(i, "3dfm") - _p_ref(i)) for i in both]  # as rounded in the pipeline
    rho = spearmanr([_paper_error(i, "3dfm") for i in both], true)
    assert s["3dfm"]["paper_vs_true"]["spearman_rho"] == pytest.approx(rho.statistic)
    # Agreement covers every labelled scan, the calibration scan included; the missed one is reported.
    ag = s["3dfm"]["agreement"]
    assert ag["missing"] == [MISSED_3DFM] and ag["passed"] is False
    assert ag["worst_m"] == pytest.approx(0.06)
    # 3DFM's high-error scans are exactly the stand-in's, and the report names them.
    assert s["meta"]["high_error_scans_3dfm"] == list(HIGH_3DFM)
    report = (dataset["out"] / "report.md").read_text()
    assert "10, 60, 65, 80" in report
    assert "Thin statistics" in report and "registration residual" in report
    # The per-scan table: MFCM's paper and true errors [cm], then 3DFM's, which missed scan 25.
    mfcm_true_cm = np.linalg.norm(_offset(25, "mfcm")) * 100
    assert f"| 25 | {_paper_error(25, 'mfcm') * 100:.1f} | {mfcm_true_cm:.1f} | – | – |  |" in report
    # Identity poses: the viewpoint spread is that of the raw detections of scans 55..99.
    used = [i for i in SCANS if 55 <= i <= 99]
    P = np.array([_p_ref(i) + _offset(i, "mfcm") for i in used])
    d = np.linalg.norm(P - P.mean(axis=0), axis=1)
    assert s["mfcm"]["viewpoint"]["scans"] == used
    assert s["mfcm"]["viewpoint"]["rms_m"] == pytest.approx(np.sqrt(np.mean(d**2)))
    # Repeatability: 59, 64, 69, 99 are the session-2 scans of the repeated pose (4, 9, 54 in session 1).
    rep = s["mfcm"]["repeatability"]
    assert rep["session"] == [55, 99] and rep["scans"] == [59, 64, 69, 99]
    P = np.array([_p_ref(i) + _offset(i, "mfcm") for i in rep["scans"]])
    np.testing.assert_allclose(rep["std_mm"], P.std(axis=0, ddof=1) * 1000)


def test_parallel_workers_give_the_same_results(dataset: dict[str, Path]) -> None:
    serial = _run(dataset, workers=1, out="serial")
    parallel = _run(dataset, workers=2, out="parallel")
    assert parallel == serial

    def rows(name: str) -> list[dict[str, str]]:
        with open(dataset["scans"].parent / name / "results.csv", newline="") as fh:
            return [{k: v for k, v in r.items() if k != "detect_ms"} for r in csv.DictReader(fh)]

    assert rows("parallel") == rows("serial")


def test_evaluate_without_reference_has_no_true_view(dataset: dict[str, Path]) -> None:
    out = dataset["scans"].parent / "no_reference"
    s = evaluate(
        sorted(dataset["scans"].glob("point_cloud_*.pcd")),
        out,
        config=replace(EvaluationConfig(), workers=1, figures=replace(EvaluationConfig().figures, enabled=False)),
        detector_factory=StandInDetector(),
        load=load_stub,
        progress=False,
    )
    assert set(s["mfcm"]["errors"]) == {"paper"}
    assert s["mfcm"]["agreement"] is None and s["mfcm"]["viewpoint"] is None
    assert "reference_labels" not in s
    assert (out / "report.md").is_file() and not list(out.glob("*.png"))
    with open(out / "results.csv", newline="") as fh:
        assert all(r["true_error_m"] == "" for r in csv.DictReader(fh))


def test_cli_refuses_an_empty_directory_and_bad_seeds(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([str(tmp_path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "point_cloud_N.pcd" in err and "Traceback" not in err and err.count("\n") == 1
    (tmp_path / "point_cloud_1.pcd").write_text("x\n")
    for bad in ("4-1", "a", "-2", "1,,2"):
        assert main([str(tmp_path), "--seeds", bad, "--out", str(tmp_path / "out")]) == 2
        assert "seed" in capsys.readouterr().err


def test_agreement_known_distances() -> None:
    ref = {1: np.zeros(3), 2: np.ones(3), 3: np.array([0.0, -1.0, 0.0]), 4: np.zeros(3)}
    det = {1: np.array([0.003, 0.004, 0.0]), 2: np.ones(3) + [0.0, 0.0, 0.01], 3: np.array([0.0, -1.0, 0.03])}
    a = consistency.agreement(det, ref, target_median_m=0.02, target_worst_m=0.04)
    assert a.per_scan_m == pytest.approx({1: 0.005, 2: 0.01, 3: 0.03})
    assert a.median_m == pytest.approx(0.01) and a.worst_m == pytest.approx(0.03)
    assert a.missing == [4] and a.passed is False
    del ref[4]
    assert consistency.agreement(det, ref, target_median_m=0.02, target_worst_m=0.04).passed is True


def test_repeatability_known_std() -> None:
    det = {
        59: np.array([0.0, -1.0, 0.0]),
        64: np.array([0.002, -1.0, 0.0]),
        69: np.array([0.004, -1.0, 0.0]),
        60: np.array([5.0, 5.0, 5.0]),
        4: np.array([9.0, 9.0, 9.0]),
    }
    r = consistency.repeatability(det, [4, 59, 60, 64, 69, 74], session=(55, 99), period=5, phase=4, target_std_mm=5.0)
    assert r.scans == [59, 64, 69] and r.missing == [74]
    np.testing.assert_allclose(r.std_mm, [2.0, 0.0, 0.0], atol=1e-9)  # x: 0, 2, 4 mm has sample std 2 mm
    assert r.passed is False  # 74 is missing
    r = consistency.repeatability(det, [59, 64, 69], session=(55, 99), period=5, phase=4, target_std_mm=1.5)
    assert r.passed is False
    r = consistency.repeatability(det, [59, 64, 69], session=(55, 99), period=5, phase=4, target_std_mm=2.5)
    assert r.passed is True
    lone = consistency.repeatability(det, [4, 60], session=(0, 54), period=5, phase=4, target_std_mm=5.0)
    assert lone.std_mm is None and lone.passed is None


def _rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_viewpoint_known_spread() -> None:
    q = np.array([0.01, -1.16, 0.03])  # the bollard in the calibration frame
    offsets = {55: [0.01, 0, 0], 60: [-0.01, 0, 0], 70: [0, 0.02, 0], 99: [0, -0.02, 0]}  # mapped errors [m]
    poses, det = {}, {}
    for j, (i, d) in enumerate(offsets.items()):
        T = np.eye(4)
        T[:3, :3] = _rot_z(0.3 * j)
        T[:3, 3] = [0.1 * j, 0.05, -0.02 * j]
        poses[i] = T
        det[i] = T[:3, :3].T @ (q + np.array(d) - T[:3, 3])  # the detection in scan i's own frame
    poses[10] = np.eye(4)
    det[10] = np.array([1.0, 1.0, 1.0])  # outside the session: ignored
    v = consistency.viewpoint(
        det, poses, [10, 55, 60, 70, 99], session=(55, 99), target_rms_m=0.012, target_worst_m=0.03
    )
    assert v.scans == [55, 60, 70, 99]
    np.testing.assert_allclose(v.p_calib_mean, q, atol=1e-12)
    assert v.rms_m == pytest.approx(math.sqrt((2 * 0.01**2 + 2 * 0.02**2) / 4))
    assert v.worst_m == pytest.approx(0.02)
    assert v.passed is False  # RMS 15.8 mm > 12 mm
    assert (
        consistency.viewpoint(det, poses, [55], session=(55, 99), target_rms_m=0.012, target_worst_m=0.03).rms_m is None
    )


def test_label_files_roundtrip(dataset: dict[str, Path]) -> None:
    ref = read_reference(dataset["reference"])
    assert sorted(ref) == list(SCANS)
    np.testing.assert_allclose(ref[82].p_lidar, _p_ref(82))
    poses = read_poses(dataset["poses"])
    np.testing.assert_allclose(poses[99], np.eye(4))


def test_evaluation_config_from_toml(tmp_path: Path) -> None:
    p = tmp_path / "evaluation.toml"
    p.write_text(
        "[evaluation]\nworkers = 1\nseeds = [0, 3]\nsessions = [[0, 49], [50, 99]]\n[evaluation.targets]\n"
        "agreement_median_m = 0.02\n"
    )
    cfg = EvaluationConfig.from_toml(p)
    assert cfg.workers == 1 and cfg.sessions == ((0, 49), (50, 99)) and cfg.seeds == (0, 3)
    assert cfg.targets.agreement_median_m == 0.02 and cfg.targets.agreement_worst_m == 0.03
    p.write_text("[evaluation]\nseeds = [-1]\n")
    with pytest.raises(ValueError, match="seeds"):
        EvaluationConfig.from_toml(p)
    p.write_text("[evaluation]\nworker = 1\n")
    with pytest.raises(ValueError, match="worker"):
        EvaluationConfig.from_toml(p)


SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"


@pytest.mark.skipif(
    not (SHARED / "scans" / "point_cloud_99.pcd").is_file(), reason="the shared dataset is not beside the repo"
)
def test_default_wiring_on_two_real_scans(tmp_path: Path) -> None:
    """The real reader and detector behind the default factory; true errors recomputed from the CSVs."""
    from perception.evaluation.runner import PipelineFactory

    scans = [SHARED / "scans" / "point_cloud_54.pcd", SHARED / "scans" / "point_cloud_99.pcd"]
    base = EvaluationConfig()
    s = evaluate(
        scans,
        tmp_path,
        reference=SHARED / "reference.csv",
        calibration=scans[1],
        config=replace(base, workers=1, figures=replace(base.figures, enabled=False)),
        progress=False,
    )
    assert s["meta"]["excluded_from_errors"] == [99]
    with open(tmp_path / "results.csv", newline="") as fh:
        rows = {(int(r["scan"]), r["method"]): r for r in csv.DictReader(fh)}
    assert set(rows) == {(54, "mfcm"), (54, "3dfm"), (99, "mfcm"), (99, "3dfm")}
    assert rows[(99, "mfcm")]["calibration"] == "True" and rows[(54, "mfcm")]["calibration"] == "False"
    with open(SHARED / "reference.csv", newline="") as fh:
        ref = {int(r["scene"]): np.array([float(r[k]) for k in "xyz"]) for r in csv.DictReader(fh)}
    for (i, _), r in rows.items():
        if r["found"] == "True":
            p = np.array([float(r[k]) for k in "xyz"])
            assert float(r["true_error_m"]) == pytest.approx(np.linalg.norm(p - ref[i]))
    factory = PipelineFactory(calibration=scans[1])
    assert pickle.loads(pickle.dumps(factory)) == factory  # what the worker processes receive


def test_seeds_give_one_row_per_scan_method_seed_and_figures_per_seed(dataset: dict[str, Path]) -> None:
    base = EvaluationConfig()
    cfg = replace(base, workers=1, seeds=(0, 2), figures=replace(base.figures, enabled=False))
    out = dataset["scans"].parent / "seeds"
    s = evaluate(
        sorted(dataset["scans"].glob("point_cloud_*.pcd")),
        out,
        reference=dataset["reference"],
        poses=dataset["poses"],
        config=cfg,
        detector_factory=StandInDetector(),
        load=load_stub,
        progress=False,
    )
    with open(out / "results.csv", newline="") as fh:
        reader = csv.DictReader(fh)
        assert tuple(reader.fieldnames or ())[:7] == ("scan", "method", "seed", "found", "x", "y", "z")
        rows = list(reader)
    assert sorted((int(r["scan"]), r["method"], int(r["seed"])) for r in rows) == sorted(
        (i, m, seed) for i in SCANS for m in ("mfcm", "3dfm") for seed in (0, 2)
    )
    r = next(r for r in rows if r["scan"] == "4" and r["method"] == "mfcm" and r["seed"] == "2")
    np.testing.assert_allclose([float(r[k]) for k in "xyz"], _p_ref(4) + _offset(4, "mfcm") + [0.0, 0.002, 0.0])
    blk = s["3dfm"]["seeds"]
    assert blk["seeds"] == [0, 2] and set(blk["by_seed"]) == {"0", "2"}
    runs = blk["all_runs"]
    assert runs["n_runs"] == 2 * len(SCANS) and runs["n_found"] == 2 * (len(SCANS) - 1)
    assert runs["miss_rate"] == pytest.approx(2 / (2 * len(SCANS)))
    # 3DFM is 6 cm off on the four HIGH_3DFM scans, under 3 cm elsewhere (with both seeds).
    assert runs["share_over_far"] == pytest.approx(len(HIGH_3DFM) / (len(SCANS) - 1))
    # The seeds move every point by 2 mm in y: each scan's two points lie 1 mm from their mean.
    assert runs["seed_spread"]["worst_m"] == pytest.approx(0.001)
    assert s["mfcm"]["seeds"]["by_seed"]["2"]["n_found"] == len(SCANS)
    report = (out / "report.md").read_text()
    assert "## Over seeds 0, 2" in report and "**all runs**" in report
    # "passed" says yes exactly when the numbers are inside the targets, and why not otherwise.
    lines = report.splitlines()
    table = lines[next(k for k, line in enumerate(lines) if line.startswith("| detector | agreement")) :]
    mfcm = next(line for line in table if line.startswith("| MFCM |"))
    assert mfcm.split("|")[2:4] == [" 0.85 / 1.10 ", " yes "]  # inside 1.0 / 3.0 cm
    tdfm = next(line for line in table if line.startswith("| 3DFM |"))
    assert tdfm.split("|")[3].strip() == "**no** (median 1.85 > 1.00; worst 6.00 > 3.00; not found in 25)"
