"""The evaluation study: run 3DFM and MFCM over a set of scans and reproduce the paper's Section V,
with a true-error view beside it.

    python -m perception.evaluate SCANS_DIR [--calibration CALIB.pcd] [--reference reference.csv]
        [--poses scan_to_calibration.csv] [--config perception.toml] [--eval-config evaluation.toml]
        [--workers N | --scheduler tcp://HOST:PORT] [--seeds 0-4] --out DIR

writes ``DIR/results.csv`` (one row per scan, method and seed), ``DIR/summary.json`` (keyed by method,
plus ``meta`` and, with a reference, ``reference_labels``; each method's ``seeds`` block holds the
figures per seed and over all runs), the PNG figures and ``DIR/report.md``. The paper-style tables and
figures are those of the first seed.
Without ``--calibration`` the scan ``point_cloud_<calibration_scan>.pcd`` of SCANS_DIR is used when
present, else the bundled MFCM template ``data/templates/calibration_99.npz``.
"""

from __future__ import annotations

import argparse
import csv
import json
import shlex
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from clikit.outputs import check_folder
from clikit.quote import os_error
from configkit.resources import resolve
from perception.config import PerceptionConfig
from perception.errors import PerceptionError
from perception.evaluation.analysis import (
    analyse_method,
    jsonable,
    method_summary,
    reference_baseline,
    with_true_errors,
)
from perception.evaluation.config import EvaluationConfig
from perception.evaluation.errors import EvaluationError
from perception.evaluation.figure_set import draw_figures, high_error_scans
from perception.evaluation.labels import list_scans, read_poses, read_reference, scan_id
from perception.evaluation.report import write_report
from perception.evaluation.results import write_results_csv
from perception.evaluation.runner import (
    CaptureLoader,
    DetectorFactory,
    LoadFn,
    PipelineFactory,
    default_loader,
    run_detections,
)
from perception.evaluation.seeds import parse_seeds, seeds_summary
from perception.parallel import ClusterError, check_scheduler


def evaluate(
    scans: Sequence[Path],
    out_dir: Path,
    *,
    reference: Path | None = None,
    poses: Path | None = None,
    calibration: Path | None = None,
    perception_config: Path | None = None,
    config: EvaluationConfig | None = None,
    detector_factory: DetectorFactory | None = None,
    load: LoadFn = default_loader,
    progress: bool = True,
    command: str | None = None,
    scheduler: str | None = None,
) -> dict[str, Any]:
    """Run the study on ``scans`` and write its outputs into ``out_dir``; returns the summary dict.

    ``detector_factory`` (a picklable callable of the seed returning ``detect(scan, method)``) and
    ``load`` replace the real detector and PCD reader, e.g. in tests; by default they are
    :class:`PipelineFactory` ``(perception_config, calibration)`` and ``perception.io.read_pcd``.
    ``command`` (the command line that ran the study) is recorded in the summary and the report.
    ``scheduler`` (``tcp://HOST:PORT``) runs the detections on a Dask cluster instead of local processes.
    """
    cfg = config or EvaluationConfig()
    out_dir = Path(out_dir)
    labels = read_reference(reference) if reference is not None else None  # read first: refused before any work
    T_calib = read_poses(poses) if poses is not None else None
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = sorted((Path(p) for p in scans), key=scan_id)
    factory = detector_factory or PipelineFactory(config=perception_config, calibration=calibration)
    results = run_detections(
        paths,
        cfg.methods,
        factory=factory,
        load=load,
        workers=cfg.workers,
        calibration_scan=cfg.calibration_scan,
        progress=progress,
        seeds=cfg.seeds,
        scheduler=scheduler,
    )
    if labels is not None:
        results = with_true_errors(results, labels)
    write_results_csv(out_dir / "results.csv", results)

    by_seed = {
        seed: {
            m: analyse_method(m, [r for r in results if r.seed == seed], cfg, reference=labels, poses=T_calib)
            for m in cfg.methods
        }
        for seed in cfg.seeds
    }
    analyses = by_seed[cfg.seeds[0]]
    ids = [scan_id(p) for p in paths]
    baseline = reference_baseline(labels, ids, cfg, T_calib) if labels is not None else None
    high = high_error_scans(analyses["3dfm"], cfg.figures.posterior_threshold) if "3dfm" in analyses else []
    meta = {
        "scans_dir": str(paths[0].parent) if paths else "",
        "n_scans": len(paths),
        "scans": ids,
        "calibration": None if calibration is None else str(calibration),
        "reference": None if reference is None else str(reference),
        "poses": None if poses is None else str(poses),
        "perception_config": None if perception_config is None else str(perception_config),
        "excluded_from_errors": [cfg.calibration_scan]
        if cfg.exclude_calibration_from_errors and cfg.calibration_scan in ids
        else [],
        "t_test_mu0_m": cfg.paper.t_test_mu0_m,
        "seeds": list(cfg.seeds),
        "high_error_scans_3dfm": high,
        "command": command,
    }
    summary: dict[str, Any] = {m: method_summary(a, cfg) for m, a in analyses.items()}
    for m in cfg.methods:
        summary[m]["seeds"] = seeds_summary(
            m,
            results,
            {seed: by_seed[seed][m] for seed in cfg.seeds},
            reference=labels,
            poses=T_calib,
            session=cfg.viewpoint_session,
            rep_session=cfg.repeatability_session,
        )
    summary["meta"] = meta
    if baseline is not None:
        summary["reference_labels"] = baseline
    summary = jsonable(summary)
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False))

    made = draw_figures(out_dir, analyses, cfg, high) if cfg.figures.enabled else {}
    write_report(
        out_dir / "report.md",
        list(analyses.values()),
        cfg,
        figures=made,
        baseline=baseline,
        meta=meta,
        high_error_scans=high,
        seeds={m: summary[m]["seeds"] for m in cfg.methods},
    )
    return summary


BUNDLED_TEMPLATE = resolve("data/templates/calibration_99.npz")


def default_calibration(scans_dir: Path, config: EvaluationConfig) -> Path | None:
    """``point_cloud_<calibration_scan>.pcd`` in ``scans_dir`` when it exists, else the bundled MFCM
    template (made from the dataset's calibration scan 99), else None (no MFCM)."""
    p = Path(scans_dir) / f"point_cloud_{config.calibration_scan}.pcd"
    if p.is_file():
        return p
    return BUNDLED_TEMPLATE if BUNDLED_TEMPLATE.is_file() else None


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m perception.evaluate", description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "scans_dir", type=Path, help="directory of point_cloud_N.pcd scans, or an Ouster capture (.pcap, with --meta)"
    )
    ap.add_argument("--meta", type=Path, help="the sensor metadata (JSON) of a .pcap capture")
    ap.add_argument(
        "--calibration",
        type=Path,
        help="MFCM's calibration scan or template (default: scan 99 of SCANS_DIR if present, else the bundled "
        "data/templates/calibration_99.npz)",
    )
    ap.add_argument("--reference", type=Path, help="reference.csv: labels for the true error and agreement")
    ap.add_argument("--poses", type=Path, help="scan_to_calibration.csv: 4x4 poses for the viewpoint measure")
    ap.add_argument("--config", type=Path, help="perception TOML for the detector")
    ap.add_argument("--eval-config", type=Path, help="evaluation TOML ([evaluation] table)")
    ap.add_argument("--workers", type=int, help="detector processes (default from the evaluation config)")
    ap.add_argument(
        "--seeds",
        help="the detector's random seeds: a range or a list, e.g. 0-4 or 0,3,7 (default from the evaluation config: 0)",
    )
    ap.add_argument("--seed", type=int, help="one seed (the same as --seeds N)")
    ap.add_argument("--scheduler", help="Dask scheduler tcp://HOST:PORT: run on its workers, not local processes")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument("--out", type=Path, required=True, help="output directory")
    return ap


def _refuse(message: str) -> int:
    print(f"error: {message.rstrip('.')}.", file=sys.stderr)
    return 2


def _cli_config(args: argparse.Namespace) -> EvaluationConfig:
    """The evaluation config with the command line's overrides; ``ValueError`` (``ConfigError`` is one)
    naming a bad value. Both files go through the project's one loader: refused before any work."""
    cfg = EvaluationConfig.from_toml(args.eval_config) if args.eval_config else EvaluationConfig()
    if args.config:
        PerceptionConfig.from_toml(args.config)
    if args.workers is not None:
        if args.workers < 1:
            raise ValueError(f"--workers {args.workers} must be at least 1")
        cfg = replace(cfg, workers=args.workers)
    if args.scheduler is not None:
        check_scheduler(args.scheduler)
    if args.seeds is not None and args.seed is not None:
        raise ValueError("give --seeds or --seed, not both")
    if args.seeds is not None:
        cfg = replace(cfg, seeds=parse_seeds(args.seeds))
    elif args.seed is not None:
        cfg = replace(cfg, seeds=parse_seeds(str(args.seed)))
    return cfg


def main(argv: Sequence[str] | None = None) -> int:
    """The command line; bad input is exit 2 with one sentence on stderr."""
    args = _parser().parse_args(argv)
    loader: CaptureLoader | None = None
    try:
        cfg = _cli_config(args)
        if args.scans_dir.suffix == ".pcap" or args.meta is not None:
            if args.meta is None:
                raise ValueError(f"{args.scans_dir} is an Ouster capture: give its metadata with --meta META.json")
            loader = CaptureLoader(args.scans_dir, args.meta)
            scans = loader.names()  # the capture's complete frames as point_cloud_K (K from 0)
            if not scans:
                raise ValueError(f"capture {args.scans_dir} holds no complete frame")
        else:
            scans = list_scans(args.scans_dir)
        check_folder("--out", args.out)  # before the detections: a folder that can be made
    except OSError as exc:
        return _refuse(os_error(exc))
    except (ValueError, EvaluationError, ClusterError, PerceptionError) as exc:  # OutputError is a ValueError
        return _refuse(str(exc))
    calibration = args.calibration or default_calibration(args.scans_dir, cfg)
    if loader is not None and calibration is not None and calibration.suffix == ".pcd":
        return _refuse("a capture's MFCM calibration must be a template (.npz), not a scan")
    factory = None if loader is None else PipelineFactory(args.config, calibration, pixel_shift=(0,))
    try:
        summary = evaluate(
            scans,
            args.out,
            detector_factory=factory,
            load=loader or default_loader,
            reference=args.reference,
            poses=args.poses,
            calibration=calibration,
            perception_config=args.config,
            config=cfg,
            progress=not args.no_progress,
            scheduler=args.scheduler,
            command="python -m perception.evaluate "
            + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:])),
        )
    except OSError as exc:  # a --reference or --poses file that cannot be read
        return _refuse(os_error(exc))
    except (EvaluationError, ClusterError) as exc:  # ClusterError: an unreachable --scheduler
        return _refuse(str(exc))
    for m in cfg.methods:
        runs = summary[m]["seeds"]["all_runs"]
        line = f"{m}: {len(cfg.seeds)} seed(s), found {runs['n_found']}/{runs['n_runs']} runs"
        if runs["true_median_m"] is not None:
            line += (
                f", true error median {100 * runs['true_median_m']:.2f} cm, worst {100 * runs['true_worst_m']:.2f} cm"
                f", {runs['share_over_far']:.1%} > {100 * summary[m]['seeds']['far_m']:.0f} cm"
            )
        spread = runs["seed_spread"]["worst_m"]
        if spread is not None:
            line += f", seed spread worst {1000 * spread:.1f} mm"
        axis = runs["axis"]
        if axis["viewpoint_rms_deg"] is not None:
            line += f", axis across views RMS {axis['viewpoint_rms_deg']:.1f} deg"
        ms = [r["detect_ms"] for r in _rows(args.out / "results.csv") if r["method"] == m and r["detect_ms"]]
        if ms:
            line += f", detect median {float(np.median([float(v) for v in ms])):.0f} ms"
        print(line)
    print(f"wrote {args.out / 'report.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
