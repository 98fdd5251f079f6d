"""The study: the closed loop vs today's static plan on the moving ship, over sea states and seeds.

    python -m mooring.cell.study --seeds 10 --out out/cell_study
    python -m mooring.cell.study --seeds 10 --out out/cell_study --scheduler tcp://127.0.0.1:8786   # Dask

Each (sea state, seed) runs the closed loop and the static plan (one scan at rest at t = 0, one plan, run
open loop) on the same simulated ship and sensor, judged against the truth (``mooring.cell.evaluate``):
placed (released around the head, no contact while held), contact, the eye-to-axis miss at release,
the time to release. Writes ``results.csv``, ``summary.json``, ``study.png`` (success per sea state; the
eye's path relative to the moving head, loop vs static, in one moderate run) and prints the summary.
Runs in one process, in ``--workers`` processes, or on a Dask scheduler (``--scheduler``).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from clikit.outputs import OutputError, OutputFile, Outputs
from mooring.cell.config import SEA_STATES, replace, sea_state
from mooring.config import ConfigFileError
from perception.parallel import ClusterError, map_tasks, per_process


@dataclass(frozen=True)
class Row:
    sea_state: str
    seed: int
    controller: str  # "loop" | "static"
    outcome: str  # "placed" | "aborted" | "missed" | "contact"
    reason: str
    placed: bool
    contact: bool
    miss_m: float | None
    release_height_m: float | None
    min_clearance_m: float
    time_to_place_s: float | None


@dataclass(frozen=True)
class _App:
    """Builds the pipeline of the site file ``config`` (None: the default), once per worker process."""

    config: str | None

    def __call__(self) -> Any:
        from mooring.pipeline import MooringPipeline

        return MooringPipeline.from_config(self.config)


def _app(config: str | None = None) -> Any:
    return per_process(_App(config))


def _path_relative(app: Any, t: np.ndarray, q: np.ndarray, truth: Any, stop: int | None) -> list[list[float]]:
    """(height above the true top, offset from the true axis) [m] of the eye at every 5th held sample."""
    from robots.batch_fk import frame_placements

    k = slice(0, len(t) if stop is None else stop, 5)
    _, p = frame_placements(app.robot, q[k], app.robot.tcp_frame)
    top, up = truth(t[k])
    rel = p - top
    h = np.einsum("ij,ij->i", rel, up)
    off = np.linalg.norm(rel - h[:, None] * up, axis=1)
    return np.column_stack([h, off]).tolist()


def run_one(
    sea: str, seed: int, method: str, keep_path: bool = False, config: str | None = None
) -> tuple[list[Row], dict[str, Any]]:
    """Loop and static plan for one sea state and seed."""
    from mooring.cell.attempts import (
        judge_loop,
        judge_static,
        loop_attempt,
        motion_for,
        sim_world,
        start_pose,
        static_attempt,
    )
    from mooring.cell.log import samples_t_q

    app = _app(config)
    loop = replace(app.config.cell.loop, frame_rate_hz=sea_state(sea).sensor_rate_hz)
    world = sim_world(app, motion_for(sea_state(sea), seed), loop, seed)
    tracker = app.config.cell.tracker
    res = loop_attempt(app, world, loop, tracker, method, q_start=start_pose(app, sea_state(sea)))
    j = judge_loop(app, res)
    outcome = (
        "contact"
        if j.contact
        else ("placed" if j.placed else "aborted" if res.outcome.outcome == "aborted" else "missed")
    )
    rows = [
        Row(
            sea,
            seed,
            "loop",
            outcome,
            res.outcome.reason or "",
            j.placed,
            j.contact,
            j.miss_m,
            j.release_height_m,
            j.min_clearance_m,
            j.time_to_place_s,
        )
    ]
    world_static = sim_world(app, motion_for(sea_state(sea), seed), loop, seed)
    st = static_attempt(app, world_static, loop, method)
    js = judge_static(app, world_static, st)
    s_out = "contact" if js.contact else ("placed" if js.placed else "missed" if st.reason is None else "aborted")
    rows.append(
        Row(
            sea,
            seed,
            "static",
            s_out,
            st.reason or "",
            js.placed,
            js.contact,
            js.miss_m,
            js.release_height_m,
            js.min_clearance_m,
            js.time_to_place_s,
        )
    )
    paths: dict[str, Any] = {}
    if keep_path:
        t, q = samples_t_q(res)
        paths = {
            "loop": _path_relative(app, t, q, world.truth, res.outcome.release_index),
            "static": _path_relative(app, st.t, st.q, world_static.truth, st.release_index),
        }
    return rows, paths


def _job(args: tuple[str, int, str, bool, str | None]) -> tuple[list[Row], dict[str, Any]]:
    return run_one(*args)


def summarise(rows: list[Row]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for sea in dict.fromkeys(r.sea_state for r in rows):
        out[sea] = {}
        for ctl in ("loop", "static"):
            rs = [r for r in rows if r.sea_state == sea and r.controller == ctl]
            miss = [r.miss_m for r in rs if r.miss_m is not None]
            ttp = [r.time_to_place_s for r in rs if r.placed and r.time_to_place_s is not None]
            out[sea][ctl] = {
                "runs": len(rs),
                "placed": sum(r.placed for r in rs),
                "contact": sum(r.contact for r in rs),
                "aborted": sum(r.outcome == "aborted" for r in rs),
                "missed": sum(r.outcome == "missed" for r in rs),
                "miss_median_mm": 1e3 * float(np.median(miss)) if miss else None,
                "miss_max_mm": 1e3 * float(np.max(miss)) if miss else None,
                "time_to_place_median_s": float(np.median(ttp)) if ttp else None,
            }
    return out


def figure(summary: dict[str, Any], paths: dict[str, Any], margin_m: float, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2))
    seas = list(summary)
    x = np.arange(len(seas))
    for i, ctl in enumerate(("loop", "static")):
        rate = [summary[s][ctl]["placed"] / max(1, summary[s][ctl]["runs"]) for s in seas]
        a.bar(x + (i - 0.5) * 0.38, rate, 0.38, label=f"{ctl}")
        for xi, s in zip(x, seas):
            c = summary[s][ctl]["contact"]
            if c:
                a.text(xi + (i - 0.5) * 0.38, 0.02, f"{c} contact", ha="center", rotation=90, fontsize=8)
    a.set_xticks(x, seas)
    a.set_ylim(0, 1.05)
    a.set_ylabel("placed (released around the head, no contact)")
    a.legend()
    a.set_title("success rate over seeds")
    for ctl, style in (("loop", "-"), ("static", "--")):
        if ctl in paths and paths[ctl]:
            p = np.array(paths[ctl])
            b.plot(p[:, 1] * 1e3, p[:, 0] * 1e3, style, label=ctl)
    b.axvline(margin_m * 1e3, color="r", lw=0.8, label="eye margin (contact beyond, level with the head)")
    b.axhspan(-75, 0, color="0.85", label="head (top to underside)")
    b.set_xlim(0, 400)
    b.set_ylim(-200, 700)
    b.set_xlabel("eye centre's distance from the true (moving) axis [mm]")
    b.set_ylabel("eye height above the true head top [mm]")
    b.set_title("the eye relative to the moving head (moderate, seed 0)")
    b.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")  # the path may be a temporary file without the suffix


def _file(outputs: Outputs, path: Path) -> OutputFile:
    out = outputs.get(f"--out's {path.name}")
    assert out is not None
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m mooring.cell.study", description=__doc__.split("\n")[0])
    p.add_argument("--sea-states", nargs="+", default=list(SEA_STATES))
    p.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1 per sea state")
    p.add_argument("--method", default="3dfm")
    p.add_argument("--out", default="out/cell_study")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--config", default=None, help="site configuration (default config/mooring.toml)")
    p.add_argument("--scheduler", help="a Dask scheduler address (runs the jobs there)")
    args = p.parse_args(argv)
    for s in args.sea_states:
        if s not in SEA_STATES:
            print(f"error: sea state {s!r} is not one of {', '.join(SEA_STATES)}.", file=sys.stderr)
            return 2
    if args.seeds < 1:
        print("error: --seeds must be at least 1.", file=sys.stderr)
        return 2
    if args.workers < 1:
        print("error: --workers must be at least 1.", file=sys.stderr)
        return 2
    if args.method not in ("mfcm", "3dfm"):
        print(f"error: --method {args.method!r} is not mfcm or 3dfm.", file=sys.stderr)
        return 2
    try:  # the site file is read (and refused) here, before any attempt
        _app(args.config)
    except ConfigFileError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        print(f"error: --out {out} is a file, not a folder.", file=sys.stderr)
        return 2
    try:  # the output files are checked before hours of runs, and written whole or not at all
        out.mkdir(parents=True, exist_ok=True)  # made now: the temporary files are then opened in it now
        outputs = Outputs({f"--out's {n}": out / n for n in ("results.csv", "summary.json", "study.png")})
    except OutputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: --out {out} cannot be made ({(exc.strerror or str(exc)).lower()})", file=sys.stderr)
        return 2
    jobs = [
        (s, k, args.method, s == "moderate" and k == 0, args.config) for s in args.sea_states for k in range(args.seeds)
    ]
    with outputs:
        try:  # the perception study's path: local processes, or the tasks on a Dask cluster
            results = map_tasks(_job, jobs, scheduler=args.scheduler, workers=args.workers, desc="attempts")
        except ClusterError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        rows = [r for rs, _ in results for r in rs]
        paths: dict[str, Any] = next((pth for _, pth in results if pth), {})
        table = io.StringIO()
        w = csv.DictWriter(table, fieldnames=list(asdict(rows[0])), lineterminator="\n")
        w.writeheader()
        w.writerows(asdict(r) for r in rows)
        _file(outputs, out / "results.csv").commit(table.getvalue())
        summary = summarise(rows)
        _file(outputs, out / "summary.json").commit(json.dumps(summary, indent=1))
        app = _app(args.config)
        png = _file(outputs, out / "study.png")
        figure(summary, paths, app.config.planning.eye_radius_m - app.geometry.head_radius_m, png.temporary_path)
        png.commit_written()
    print(f"{'sea':9s} {'ctl':6s} placed contact aborted missed  miss med/max [mm]  time to place [s]")
    for sea, by in summary.items():
        for ctl, s in by.items():
            mm = "-" if s["miss_median_mm"] is None else f"{s['miss_median_mm']:.1f} / {s['miss_max_mm']:.1f}"
            tt = "-" if s["time_to_place_median_s"] is None else f"{s['time_to_place_median_s']:.2f}"
            print(
                f"{sea:9s} {ctl:6s} {s['placed']:3d}/{s['runs']:<3d} {s['contact']:5d} {s['aborted']:7d} {s['missed']:6d}  {mm:>17s}  {tt:>8s}"
            )
    print(f"wrote {out}/results.csv, summary.json, study.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
