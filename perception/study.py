"""The paper's future work on simulated scans: detection against distance, lidar resolution, tilt, method and
bollard type, with the simulator's known truth.

    python -m perception.study [--distances 1,2,4] [--beams 32,64] [--columns 1024] [--tilts 0,18]
        [--methods 3dfm,mfcm] [--bollards tb50,tee] [--templates ...] [--repeats 3] [--seed 0]
        [--config SITE.toml] [--workers N | --scheduler tcp://HOST:PORT] [--no-progress] --out DIR

Every *view* (bollard type, distance, beams, columns, tilt, repeat) is one simulated OS-1 sweep of that
bollard standing on flat ground, the lidar ``distance`` [m] from the head's highest point looking at it,
tilted ``tilt`` about it, with a random yaw of the bollard, azimuth and spin of the lidar and the
sensor's range noise, all drawn from a seed of the view's own (independent of the grid's other cells, of
the execution order and of the workers). Each template type's detector (3DFM with its CAD; MFCM with a
calibration template from a simulated level scan of that type at the same distance and resolution) runs
on every view: ``bollard == template`` measures finding it, ``bollard != template`` whether a detector for
one type accepts another.

The detector is configured per cell as a site at that distance would set it up (not to fail by
construction): the expected head-top depth is the distance, the sensor layout (stagger) is the simulated
mode's and the denoising reach grows with the beam spacing at that distance. Its acceptance gates (points
on the head, fit, shape, free space) are left as configured.

Writes ``DIR/study.csv`` (one row per cell), ``DIR/runs.csv`` (one row per detection), the figures
``DIR/study_<method>.png`` and ``DIR/report.md``.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import hashlib
import shlex
import sys
import time
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from clikit.outputs import check_folder
from perception.bollards import BOLLARD_TYPES, type_config
from perception.config import PerceptionConfig, SensorConfig
from perception.errors import PerceptionError
from perception.parallel import ClusterError, map_tasks, per_process
from perception.scan import Scan

if TYPE_CHECKING:
    from perception.model import BollardModel
    from perception.pipeline import BollardPerception

METHODS = ("3dfm", "mfcm")
DEFAULT_DISTANCES_M = tuple(float(d) for d in range(1, 11))
DEFAULT_BEAMS = (16, 32, 64, 128)
DEFAULT_COLUMNS = (512, 1024, 2048)
DEFAULT_TILTS_DEG = (0.0, 18.0, 36.0)
GROUND_SIZE_M = 8.0  # the flat ground the bollard stands on, square [m]
WRONG_M = 0.05  # a detection farther than this [m] from the truth is reported as wrong in the report
DENOISE_SPACINGS = 2.5  # denoising reach: this many beam spacings at the distance (at least the default)

STUDY_COLUMNS = (
    "bollard", "template", "distance_m", "beams", "columns", "tilt_deg", "method", "n", "found_rate",
    "error_median_m", "error_p95_m", "error_max_m", "bollard_returns_median",
)  # fmt: skip
RUN_COLUMNS = (
    "bollard", "template", "distance_m", "beams", "columns", "tilt_deg", "method", "repeat", "seed", "found",
    "error_m", "bollard_returns", "reason",
)  # fmt: skip


class StudyError(PerceptionError, ValueError):
    """A study setting is unusable; ``key`` names it."""

    def __init__(self, key: str, value: object, problem: str) -> None:
        self.key = key
        self.value = value
        super().__init__(f"study setting {key} = {value!r} {problem}.")


def stable_seed(*parts: object) -> int:
    """A 63-bit seed from ``parts`` (their ``repr``), the same in every process and Python run."""
    return int.from_bytes(hashlib.sha256(repr(parts).encode()).digest()[:8], "little") >> 1


@dataclass(frozen=True)
class Grid:
    """The study's grid: every combination is simulated ``repeats`` times."""

    distances_m: tuple[float, ...] = DEFAULT_DISTANCES_M
    beams: tuple[int, ...] = DEFAULT_BEAMS
    columns: tuple[int, ...] = DEFAULT_COLUMNS
    tilts_deg: tuple[float, ...] = DEFAULT_TILTS_DEG
    methods: tuple[str, ...] = METHODS
    bollards: tuple[str, ...] = BOLLARD_TYPES
    templates: tuple[str, ...] = BOLLARD_TYPES
    repeats: int = 3
    seed: int = 0  # the study's base seed; each view's seed derives from it and the view's cell

    def __post_init__(self) -> None:
        from perception.sim import OS1_BEAMS, OS1_COLUMNS

        for key, allowed in (
            ("beams", OS1_BEAMS),
            ("columns", OS1_COLUMNS),
            ("methods", METHODS),
            ("bollards", BOLLARD_TYPES),
            ("templates", BOLLARD_TYPES),
        ):
            values = getattr(self, key)
            bad = [v for v in values if v not in allowed]
            if not values or bad:
                raise StudyError(key, values, f"must be a non-empty selection of {allowed}")
        for d in self.distances_m:
            if not 1.0 <= d <= 60.0:
                raise StudyError("distances", self.distances_m, "must lie within 1-60 m (the OS-1 sees from 0.8 m)")
        for t in self.tilts_deg:
            if not 0.0 <= t <= 45.0:
                raise StudyError("tilts", self.tilts_deg, "must lie within 0-45 deg (the detector's support tilt)")
        if self.repeats < 1:
            raise StudyError("repeats", self.repeats, "must be at least 1")

    def views(self) -> list[View]:
        """Every simulated scan of the grid, in a fixed order (the CSVs' order)."""
        return [
            View(b, d, nb, nc, t, r, stable_seed(self.seed, "view", b, d, nb, nc, t, r))
            for d in self.distances_m  # one cell's views together: workers reuse its detectors
            for nb in self.beams
            for nc in self.columns
            for b in self.bollards
            for t in self.tilts_deg
            for r in range(self.repeats)
        ]


@dataclass(frozen=True)
class View:
    """One simulated sweep: bollard type, lidar distance [m] to the head's highest point, OS-1 mode, tilt
    [deg] of the view about the head, repeat index and its seed."""

    bollard: str
    distance_m: float
    beams: int
    columns: int
    tilt_deg: float
    repeat: int
    seed: int


def perception_config(
    template: str, distance_m: float, beams: int, columns: int, base: PerceptionConfig | None = None
) -> PerceptionConfig:
    """The detector a site would configure for bollard type ``template`` seen from ``distance_m`` [m] by
    an OS-1 with ``beams`` x ``columns``: expected head-top depth = the distance, the mode's stagger, and
    a denoising reach of :data:`DENOISE_SPACINGS` beam spacings at that distance (at least ``base``'s).
    Everything else comes from ``base`` (default: the defaults), the bollard's scale from its type."""
    from perception.sim import SimConfig

    sim = SimConfig.ouster_os1(beams, columns)
    base = base or PerceptionConfig()
    spacing_rad = max(
        np.radians(abs(sim.elevation_top_deg - sim.elevation_bottom_deg) / (beams - 1)), 2.0 * np.pi / columns
    )
    reach = max(base.denoise.neighbour_distance_m, DENOISE_SPACINGS * distance_m * float(spacing_rad))
    return base.replace(
        sensor=SensorConfig(pixel_shift=sim.pixel_shift),
        bollard=type_config(template, base.bollard),
        roi=dataclasses.replace(base.roi, expected_depth_m=distance_m),
        denoise=dataclasses.replace(base.denoise, neighbour_distance_m=reach),
    )


@dataclass(frozen=True)
class _Model:
    """Builder (for :func:`per_process`) of a bollard type's model at its natural scale."""

    kind: str

    def __call__(self) -> BollardModel:
        from perception.model import load_bollard_model

        return load_bollard_model(type_config(self.kind))


@dataclass(frozen=True)
class Simulated:
    scan: Scan
    p_true_lidar: np.ndarray  # (3,) the head top's centroid in the lidar frame [m]
    bollard_returns: int  # returns off the bollard in the sweep


def simulate_view(view: View, tilt_deg: float | None = None) -> Simulated:
    """The sweep of ``view`` (``tilt_deg`` overrides its tilt, e.g. 0 for a calibration scan)."""
    from perception.sim import (
        SimConfig,
        SimScene,
        T_world_bollard_upright,
        T_world_lidar_looking_at,
        bollard_mesh,
        cast,
        ground_plane,
        scan_from_hits,
    )

    model = per_process(_Model(view.bollard))
    rng = np.random.default_rng(view.seed)
    yaw, azimuth, spin = rng.uniform(0.0, 2.0 * np.pi, 3)
    T_world_bollard = T_world_bollard_upright(np.zeros(3), yaw)
    R, t = T_world_bollard[:3, :3], T_world_bollard[:3, 3]
    tilt = np.radians(view.tilt_deg if tilt_deg is None else tilt_deg)
    top_world = R @ np.array([0.0, model.height_m, 0.0]) + t
    T_world_lidar = T_world_lidar_looking_at(top_world, view.distance_m, tilt, azimuth, spin)
    scene = SimScene((ground_plane(0.0, GROUND_SIZE_M), bollard_mesh(model, T_world_bollard)))
    cfg = SimConfig.ouster_os1(view.beams, view.columns)
    hits = cast(scene, T_world_lidar, cfg)
    scan = scan_from_hits(hits, scene, cfg, rng, source=f"sim:{view}")
    T_lidar_world = np.linalg.inv(T_world_lidar)
    p_true = T_lidar_world[:3, :3] @ (R @ model.top_centroid + t) + T_lidar_world[:3, 3]
    n_bollard = int(((hits.mesh_index == 1) & np.isfinite(hits.range_m)).sum())
    return Simulated(scan, p_true, n_bollard)


@dataclass(frozen=True)
class _Detectors:
    """Builder (for :func:`per_process`) of the detectors of one template type in one cell: 3DFM and, if
    its calibration scan yields a template, MFCM (else the reason it does not)."""

    template: str
    distance_m: float
    beams: int
    columns: int
    seed: int
    base: PerceptionConfig | None = None

    def __call__(self) -> tuple[BollardPerception, BollardPerception | None, str | None]:
        from perception.pipeline import BollardPerception

        config = perception_config(self.template, self.distance_m, self.beams, self.columns, self.base)
        bp = BollardPerception.from_config(config)
        calib_view = View(self.template, self.distance_m, self.beams, self.columns, 0.0, -1, self.seed)
        try:
            bpm = BollardPerception.from_config(config, calibration=simulate_view(calib_view).scan)
        except PerceptionError as exc:
            return bp, None, f"no MFCM template: {exc}"
        return bp, bpm, None


@dataclass(frozen=True)
class Run:
    """One detection: ``found`` and, if found, its distance [m] to the true head-top centroid."""

    bollard: str
    template: str
    distance_m: float
    beams: int
    columns: int
    tilt_deg: float
    method: str
    repeat: int
    seed: int
    found: bool
    error_m: float
    bollard_returns: int
    reason: str


@dataclass(frozen=True)
class ViewTask:
    """Every template and method on one view (a picklable task for :func:`perception.parallel.map_tasks`)."""

    view: View
    templates: tuple[str, ...]
    methods: tuple[str, ...]
    base_seed: int
    base: PerceptionConfig | None = None  # the detector's settings other than the per-cell ones

    def __call__(self) -> list[Run]:
        v = self.view
        sim = simulate_view(v)
        runs = []
        for tpl in self.templates:
            seed = stable_seed(self.base_seed, "calibration", tpl, v.distance_m, v.beams, v.columns)
            bp, bpm, why_not = per_process(_Detectors(tpl, v.distance_m, v.beams, v.columns, seed, self.base))
            for method in self.methods:
                found, err, reason = False, float("nan"), ""
                detector = bp if method == "3dfm" else bpm
                if detector is None:
                    reason = why_not or "no detector"
                else:
                    try:
                        det = detector.detect(sim.scan, method)
                    except PerceptionError as exc:
                        det, reason = None, f"{type(exc).__name__}: {exc}"
                    if det is not None:
                        found, reason = det.found, det.reason or ""
                        if det.found and det.p_lidar is not None:
                            err = float(np.linalg.norm(det.p_lidar - sim.p_true_lidar))
                row = (v.bollard, tpl, v.distance_m, v.beams, v.columns, v.tilt_deg, method, v.repeat, v.seed)
                runs.append(Run(*row, found, err, sim.bollard_returns, reason))
        return runs


def run_task(task: ViewTask) -> list[Run]:
    """Module-level entry point for the executors."""
    return task()


@dataclass(frozen=True)
class Cell:
    """The statistics of one grid cell over its repeats."""

    key: tuple
    n: int
    found_rate: float
    error_median_m: float
    error_p95_m: float
    error_max_m: float
    bollard_returns_median: float


def cells(runs: Sequence[Run]) -> list[Cell]:
    """Group runs by (bollard, template, distance, beams, columns, tilt, method), in first-seen order."""
    groups: dict[tuple, list[Run]] = defaultdict(list)
    for r in runs:
        groups[(r.bollard, r.template, r.distance_m, r.beams, r.columns, r.tilt_deg, r.method)].append(r)
    out = []
    for key, rs in groups.items():
        e = np.array([r.error_m for r in rs if r.found])
        out.append(
            Cell(
                key=key,
                n=len(rs),
                found_rate=float(np.mean([r.found for r in rs])),
                error_median_m=float(np.median(e)) if len(e) else float("nan"),
                error_p95_m=float(np.percentile(e, 95)) if len(e) else float("nan"),
                error_max_m=float(e.max()) if len(e) else float("nan"),
                bollard_returns_median=float(np.median([r.bollard_returns for r in rs])),
            )
        )
    return out


def _fmt(x: float, digits: int) -> str:
    return "" if not np.isfinite(x) else f"{x:.{digits}f}"


def write_study_csv(path: Path, table: Sequence[Cell]) -> Path:
    """``study.csv``: one row per cell; errors [m] to 0.1 mm, empty where nothing was found."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(STUDY_COLUMNS)
        for c in table:
            b, tpl, d, nb, nc, t, m = c.key
            w.writerow(
                [b, tpl, f"{d:g}", nb, nc, f"{t:g}", m, c.n, f"{c.found_rate:.4f}", _fmt(c.error_median_m, 4)]
                + [_fmt(c.error_p95_m, 4), _fmt(c.error_max_m, 4), f"{c.bollard_returns_median:g}"]
            )
    return path


def write_runs_csv(path: Path, runs: Sequence[Run]) -> Path:
    """``runs.csv``: one row per detection (the reason when not found)."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(RUN_COLUMNS)
        for r in runs:
            w.writerow(
                [r.bollard, r.template, f"{r.distance_m:g}", r.beams, r.columns, f"{r.tilt_deg:g}", r.method]
                + [r.repeat, r.seed, int(r.found), _fmt(r.error_m, 4), r.bollard_returns, r.reason]
            )
    return path


def run_study(
    grid: Grid,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    base: PerceptionConfig | None = None,
) -> list[Run]:
    """Every view of ``grid`` with every template and method, in the grid's order (``base``: the
    detector's settings other than the per-cell ones, default the defaults)."""
    tasks = [ViewTask(v, grid.templates, grid.methods, grid.seed, base) for v in grid.views()]
    per_view = map_tasks(run_task, tasks, scheduler=scheduler, workers=workers, progress=progress, desc="views")
    return [r for rs in per_view for r in rs]


def pooled(runs: Sequence[Run], **match: object) -> tuple[int, float, float]:
    """``(n, found rate, median error [m])`` of the runs whose fields equal ``match``."""
    sel = [r for r in runs if all(getattr(r, k) == v for k, v in match.items())]
    if not sel:
        return 0, float("nan"), float("nan")
    e = [r.error_m for r in sel if r.found]
    return len(sel), float(np.mean([r.found for r in sel])), float(np.median(e)) if e else float("nan")


def draw_figures(out_dir: Path, runs: Sequence[Run], grid: Grid) -> list[Path]:
    """Per method: found rate and median error against distance, one line per beam count (own type
    only, pooled over bollard types and tilts), one panel column per column count."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    own = [r for r in runs if r.bollard == r.template]
    paths = []
    for method in grid.methods:
        fig, axes = plt.subplots(2, len(grid.columns), figsize=(4.4 * len(grid.columns), 6.8), squeeze=False)
        for j, nc in enumerate(grid.columns):
            for nb in grid.beams:
                stats = [pooled(own, method=method, columns=nc, beams=nb, distance_m=d) for d in grid.distances_m]
                axes[0, j].plot(grid.distances_m, [s[1] for s in stats], marker="o", label=f"{nb} beams")
                axes[1, j].plot(grid.distances_m, [1e2 * s[2] for s in stats], marker="o", label=f"{nb} beams")
            axes[0, j].set_title(f"{method.upper()}, {nc} columns")
            axes[0, j].set_ylim(-0.03, 1.03)
            axes[0, j].set_ylabel("found rate")
            axes[1, j].set_ylabel("median error [cm]")
            axes[1, j].set_xlabel("distance to the head top [m]")
            for ax in axes[:, j]:
                ax.grid(alpha=0.3)
            axes[0, j].legend(fontsize=8)
        fig.suptitle(f"{method.upper()}, simulated OS-1 scans\n(own bollard type; tilts and types pooled)", fontsize=9)
        fig.tight_layout()
        p = out_dir / f"study_{method}.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        paths.append(p)
    return paths


def _pct(x: float) -> str:
    return "–" if not np.isfinite(x) else f"{100 * x:.0f} %"


def _cm(x: float) -> str:
    return "–" if not np.isfinite(x) else f"{100 * x:.2f}"


def write_report(
    path: Path, runs: Sequence[Run], grid: Grid, figures: Sequence[Path], command: str, wall_s: float, where: str
) -> Path:
    """``report.md``: the grid, how the detector was configured, found rate and error by distance and
    beams, the cross matrix of bollard types against templates."""
    own = [r for r in runs if r.bollard == r.template]
    lines = [
        "# Perception study on simulated OS-1 scans",
        "",
        f"Command: `{command}`  ",
        f"{len(runs)} detections on {len(runs) // max(1, len(grid.templates) * len(grid.methods))} simulated "
        f"scans in {wall_s:.0f} s ({where}).",
        "",
        f"Grid: distances {', '.join(f'{d:g}' for d in grid.distances_m)} m; beams "
        f"{', '.join(map(str, grid.beams))}; columns {', '.join(map(str, grid.columns))}; tilts "
        f"{', '.join(f'{t:g}' for t in grid.tilts_deg)}°; methods {', '.join(grid.methods)}; bollards "
        f"{', '.join(grid.bollards)}; templates {', '.join(grid.templates)}; {grid.repeats} repeats "
        f"(random yaw, lidar azimuth and spin, 12 mm range noise; seed {grid.seed}).",
        "",
        "**Configuration per cell.** The detector's region of interest is a prior on where the head top is, so",
        "each cell's detector is set up for its distance as a site would be: expected head-top depth = the",
        "distance, the simulated mode's stagger, and a denoising reach of "
        f"{DENOISE_SPACINGS:g} beam spacings at that distance",
        "(at least the default 4 cm). Acceptance gates (points on the head, fit, shape, free space) keep their",
        "defaults, so a miss at long range is the detector refusing too few points, not a wrong prior. MFCM's",
        "template comes from a simulated level scan of the template's type at the cell's distance and mode.",
        "",
    ]
    for method in grid.methods:
        for nc in grid.columns:
            lines += [
                f"## {method.upper()}, {nc} columns: found rate / median error [cm] (own type, pooled)",
                "",
                "| distance [m] | " + " | ".join(f"{nb} beams" for nb in grid.beams) + " |",
                "|---|" + "---|" * len(grid.beams),
            ]
            for d in grid.distances_m:
                cells_txt = []
                for nb in grid.beams:
                    n, fr, em = pooled(own, method=method, columns=nc, beams=nb, distance_m=d)
                    cells_txt.append(f"{_pct(fr)} / {_cm(em)}" if n else "")
                lines.append(f"| {d:g} | " + " | ".join(cells_txt) + " |")
            lines.append("")
    for method in grid.methods:
        lines += [
            f"## {method.upper()} by bollard type: found rate / median error [cm] (own type; beams, columns, "
            "tilts pooled)",
            "",
            "| bollard | " + " | ".join(f"{d:g} m" for d in grid.distances_m) + " | found > 5 cm off |",
            "|---|" + "---|" * (len(grid.distances_m) + 1),
        ]
        for b in grid.bollards:
            if b not in grid.templates:
                continue
            stats = [pooled(own, method=method, bollard=b, distance_m=d) for d in grid.distances_m]
            off = sum(r.found and r.error_m > WRONG_M for r in own if r.method == method and r.bollard == b)
            lines.append(f"| {b} | " + " | ".join(f"{_pct(fr)} / {_cm(em)}" for _, fr, em in stats) + f" | {off} |")
        lines.append("")
    lines += [
        "## Cross matrix: share of scans of a bollard type (rows) accepted by a type's detector (columns)",
        "",
        "Pooled over the grid; the diagonal should be high, everything else 0.",
        "",
    ]
    for method in grid.methods:
        lines += [
            f"{method.upper()}:",
            "",
            "| bollard \\ template | " + " | ".join(grid.templates) + " |",
            "|---|" + "---|" * len(grid.templates),
        ]
        for b in grid.bollards:
            row = [pooled(runs, method=method, bollard=b, template=t) for t in grid.templates]
            lines.append(f"| {b} | " + " | ".join(f"{_pct(fr)} ({n})" for n, fr, _ in row) + " |")
        lines.append("")
    worst = [r for r in own if r.found and np.isfinite(r.error_m)]
    if worst:
        e = np.array([r.error_m for r in worst])
        lines += [
            f"Own type, all found runs: error median {_cm(float(np.median(e)))} cm, p95 "
            f"{_cm(float(np.percentile(e, 95)))} cm, max {_cm(float(e.max()))} cm.",
            "",
        ]
    lines += [f"![{p.stem}]({p.name})" for p in figures]
    lines += ["", "`study.csv`: one row per cell; `runs.csv`: one row per detection with the reason of a miss.", ""]
    path.write_text("\n".join(lines))
    return path


def _floats(text: str) -> tuple[float, ...]:
    return tuple(float(v) for v in text.split(",") if v.strip())


def _ints(text: str) -> tuple[int, ...]:
    return tuple(int(v) for v in text.split(",") if v.strip())


def _names(text: str) -> tuple[str, ...]:
    return tuple(v.strip() for v in text.split(",") if v.strip())


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m perception.study", description=__doc__.split("\n\n")[0])
    g = Grid()
    ap.add_argument("--distances", default=",".join(f"{d:g}" for d in g.distances_m), help="lidar to head top [m]")
    ap.add_argument("--beams", default=",".join(map(str, g.beams)), help="OS-1 beam counts")
    ap.add_argument("--columns", default=",".join(map(str, g.columns)), help="OS-1 columns per sweep")
    ap.add_argument("--tilts", default=",".join(f"{t:g}" for t in g.tilts_deg), help="view tilts [deg]")
    ap.add_argument("--methods", default=",".join(g.methods), help="detectors (3dfm, mfcm)")
    ap.add_argument("--bollards", default=",".join(g.bollards), help="bollard types scanned")
    ap.add_argument("--templates", default=",".join(g.templates), help="bollard types detected")
    ap.add_argument("--repeats", type=int, default=g.repeats, help="scans per cell")
    ap.add_argument("--seed", type=int, default=g.seed, help="the study's base seed")
    ap.add_argument("--config", type=Path, help="perception settings (a site file's [perception]) for the detector")
    ap.add_argument("--workers", type=int, help="local processes (default: the machine's cores)")
    ap.add_argument("--scheduler", help="Dask scheduler address tcp://HOST:PORT (instead of local processes)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument("--out", type=Path, required=True, help="output directory")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        grid = Grid(
            distances_m=_floats(args.distances),
            beams=_ints(args.beams),
            columns=_ints(args.columns),
            tilts_deg=_floats(args.tilts),
            methods=_names(args.methods),
            bollards=_names(args.bollards),
            templates=_names(args.templates),
            repeats=args.repeats,
            seed=args.seed,
        )
        if args.workers is not None and args.workers < 1:
            raise StudyError("workers", args.workers, "must be at least 1")
        base = PerceptionConfig.from_toml(args.config) if args.config is not None else None
        check_folder("--out", Path(args.out))  # before hours of work: a folder that can be made
        t0 = time.perf_counter()
        runs = run_study(grid, scheduler=args.scheduler, workers=args.workers, progress=not args.no_progress, base=base)
    except ValueError as exc:  # StudyError, unparsable numbers, a bad --config (ConfigError), --out (OutputError)
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except ClusterError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    wall = time.perf_counter() - t0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_study_csv(out / "study.csv", cells(runs))
    write_runs_csv(out / "runs.csv", runs)
    figures = draw_figures(out, runs, grid)
    where = f"Dask scheduler {args.scheduler}" if args.scheduler else f"{args.workers or 'all'} local workers"
    command = "python -m perception.study " + " ".join(
        shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:])
    )
    write_report(out / "report.md", runs, grid, figures, command, wall, where)
    own = [r for r in runs if r.bollard == r.template]
    other = [r for r in runs if r.bollard != r.template]
    e = [r.error_m for r in own if r.found]
    print(
        f"{len(runs)} detections in {wall:.1f} s: own type found {np.mean([r.found for r in own]):.0%}"
        + (f", error median {1e3 * np.median(e):.1f} mm" if e else "")
        + (f"; other types accepted {np.mean([r.found for r in other]):.1%}" if other else "")
    )
    print(f"wrote {out / 'study.csv'} and {out / 'report.md'}")
    return 0


if __name__ == "__main__":
    # Run the imported module's main, so the tasks' classes pickle as perception.study.*, not __main__.*
    # (a Dask worker imports them by that name).
    from perception.study import main as _main

    sys.exit(_main())
