"""The study: the closed loop vs today's static plan on the moving ship, over sea states and seeds.

    python -m mooring.cell.study --sea-states hs:0.5 hs:1.5 hs:2.5 --seeds 200 --out out/cell_study
    python -m mooring.cell.study --seeds 200 --out out/cell_study --scheduler tcp://127.0.0.1:8786   # Dask

Each (sea state, seed) is one attempt: the closed loop, and the static plan (one scan at rest at t = 0,
one plan, run open loop) on the same simulated ship and sensor, both judged where the arm was against the
truth (``mooring.cell.evaluate``): placed (released around the head, no contact while held), contact, the
eye-to-axis miss at release, the eye's tracking RMS over the descent, the time to release.

``study.csv`` gets one row per attempt as soon as it is done (a whole line appended and flushed to disk:
an interrupted study keeps what it wrote). Run the same command again and it resumes: the attempts already
in ``study.csv`` are not run again (a torn last line is dropped; a file of other columns is refused). At the
end: ``summary.json``, ``report.md`` (success rates with their 95 % Wilson intervals, tracking, misses, the
static plan's rates beside them) and ``study.png``. Runs in one process, in ``--workers`` processes, or on a
Dask scheduler (``--scheduler``).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import re
import sys
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from clikit.outputs import OutputError, OutputFile, Outputs
from mooring.cell.config import SEA_STATES, replace
from mooring.cell.errors import CellConfigError
from mooring.cell.sea import resolve_sea_state
from mooring.config import ConfigFileError
from perception.parallel import ClusterError, map_tasks, per_process

Z_95 = 1.959964  # the normal quantile of a two-sided 95 % interval
PATH_SEED = 0  # the attempt whose eye path the figure shows: the first sea state's seed 0


@dataclass(frozen=True)
class Attempt:
    """One row of ``study.csv``: the loop's attempt and the static plan's on the same sea and seed.

    ``outcome``: "placed" | "aborted" | "missed" | "contact" | "error" (an exception in the attempt: a
    defect, its type and message the reason); ``miss_mm`` the eye's distance from the true axis
    at release; ``tracking_rms_mm`` over the descent; ``time_to_release_s``; ``static_*`` the same of the
    static plan (no tracking: it does not track)."""

    sea_state: str
    seed: int
    outcome: str
    reason: str
    contact: bool
    miss_mm: float | None
    tracking_rms_mm: float | None
    time_to_release_s: float | None
    static_outcome: str
    static_reason: str
    static_contact: bool
    static_miss_mm: float | None
    static_time_to_release_s: float | None

    def row(self) -> dict[str, str]:
        """The CSV row: numbers as written, None as an empty field."""
        return {
            k: "" if v is None else (f"{v:.3f}" if isinstance(v, float) else str(v)) for k, v in asdict(self).items()
        }

    @staticmethod
    def from_row(row: dict[str, str]) -> Attempt:
        """The attempt of a ``study.csv`` row (``ValueError`` if a field is not of its type)."""
        out: dict[str, Any] = {}
        for f in fields(Attempt):
            text = row[f.name]
            if f.type in ("str",):
                out[f.name] = text
            elif f.type in ("int",):
                out[f.name] = int(text)
            elif f.type in ("bool",):
                if text not in ("True", "False"):
                    raise ValueError(f"{f.name} = {text!r} is not True or False")
                out[f.name] = text == "True"
            else:
                out[f.name] = None if text == "" else float(text)
        return Attempt(**out)


COLUMNS = [f.name for f in fields(Attempt)]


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


def _mm(v: float | None) -> float | None:
    return None if v is None else 1e3 * v


def run_one(
    sea: str, seed: int, method: str, keep_path: bool = False, config: str | None = None
) -> tuple[Attempt, dict[str, Any]]:
    """Loop and static plan for one sea state and seed; the eye's paths relative to the head if ``keep_path``."""
    from mooring.cell.attempts import (
        judge_loop,
        judge_static,
        loop_attempt,
        motion_for,
        sim_world,
        start_pose,
        static_attempt,
    )
    from mooring.cell.log import samples_q_actual, samples_t_q
    from robots.following import follow

    app = _app(config)
    sea_motion = resolve_sea_state(sea, app.config.cell.vessel)
    loop = replace(app.config.cell.loop, frame_rate_hz=sea_motion.sensor_rate_hz)
    world = sim_world(app, motion_for(sea_motion, seed), loop, seed)
    tracker = app.config.cell.tracker
    res = loop_attempt(app, world, loop, tracker, method, q_start=start_pose(app, sea_motion), sea=sea_motion)
    j = judge_loop(app, res)
    aborted = res.outcome.outcome == "aborted"
    outcome = "contact" if j.contact else ("placed" if j.placed else "aborted" if aborted else "missed")
    world_static = sim_world(app, motion_for(sea_motion, seed), loop, seed)
    st = static_attempt(app, world_static, loop, method)
    js = judge_static(app, world_static, st)
    s_out = "contact" if js.contact else ("placed" if js.placed else "missed" if st.reason is None else "aborted")
    attempt = Attempt(
        sea,
        seed,
        outcome,
        res.outcome.reason or "",
        j.contact,
        _mm(j.miss_m),
        _mm(j.tracking_rms_m),
        j.time_to_place_s,
        s_out,
        st.reason or "",
        js.contact,
        _mm(js.miss_m),
        js.time_to_place_s,
    )
    paths: dict[str, Any] = {}
    if keep_path:
        t, _ = samples_t_q(res)
        q_static = follow(app.config.controller.following, app.config.planning.dt_s, st.q)
        paths = {
            "sea_state": sea,
            "loop": _path_relative(app, t, samples_q_actual(res), world.truth, res.outcome.release_index),
            "static": _path_relative(app, st.t, q_static, world_static.truth, st.release_index),
        }
    return attempt, paths


def _job(args: tuple[str, int, str, bool, str | None]) -> tuple[Attempt, dict[str, Any]]:
    """One attempt; an exception inside it (a defect, not an outcome of the sea) is its row's outcome
    "error" with the exception as the reason, so that one defect neither ends the study nor is lost (an
    exception that does not pickle would break the worker pool)."""
    try:
        return run_one(*args)
    except Exception as exc:  # noqa: BLE001 - recorded in the row, counted as not placed
        sea, seed = args[0], args[1]
        why = f"{type(exc).__name__}: {exc}"
        return Attempt(sea, seed, "error", why, False, None, None, None, "error", why, False, None, None), {}


def wilson(k: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """The Wilson score interval of a rate of ``k`` successes in ``n`` trials (two-sided, ``z``)."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    lo = 0.0 if k == 0 else max(0.0, centre - half)  # exact at the ends (where rounding would leave 1e-17)
    hi = 1.0 if k == n else min(1.0, centre + half)
    return lo, hi


def _stats(values: list[float]) -> dict[str, float | None]:
    a = np.array(values, dtype=float)
    if not len(a):
        return {"median": None, "p95": None, "max": None}
    return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)), "max": float(a.max())}


def summarise(attempts: list[Attempt]) -> dict[str, Any]:
    """Per sea state: the loop's and the static plan's counts, rates with Wilson intervals, and figures."""
    out: dict[str, Any] = {}
    for sea in dict.fromkeys(a.sea_state for a in attempts):
        rs = [a for a in attempts if a.sea_state == sea]
        n = len(rs)
        placed = sum(a.outcome == "placed" for a in rs)
        s_placed = sum(a.static_outcome == "placed" for a in rs)
        reasons: dict[str, int] = {}
        for a in rs:
            if a.outcome != "placed":
                key = re.sub(r" at t = [0-9.]+ s", "", a.reason.split(":")[0]) or a.outcome  # one key per kind
                reasons[key] = reasons.get(key, 0) + 1
        out[sea] = {
            "attempts": n,
            "loop": {
                "placed": placed,
                "rate": placed / n,
                "wilson_95": wilson(placed, n),
                "contact": sum(a.contact for a in rs),
                "aborted": sum(a.outcome == "aborted" for a in rs),
                "missed": sum(a.outcome == "missed" for a in rs),
                "error": sum(a.outcome == "error" for a in rs),
                "not_placed_reasons": reasons,
                "tracking_rms_mm": _stats([a.tracking_rms_mm for a in rs if a.tracking_rms_mm is not None]),
                "miss_mm": _stats([a.miss_mm for a in rs if a.miss_mm is not None]),
                "time_to_release_s": _stats(
                    [a.time_to_release_s for a in rs if a.outcome == "placed" and a.time_to_release_s is not None]
                ),
            },
            "static": {
                "placed": s_placed,
                "rate": s_placed / n,
                "wilson_95": wilson(s_placed, n),
                "contact": sum(a.static_contact for a in rs),
                "miss_mm": _stats([a.static_miss_mm for a in rs if a.static_miss_mm is not None]),
            },
        }
    return out


def _fmt(v: float | None, f: str = ".1f") -> str:
    return "-" if v is None else format(v, f)


def report(summary: dict[str, Any], command: str) -> str:
    """``report.md``: the table of rates and figures per sea state, and the command that made it."""
    lines = [
        "# Closed loop vs static plan on the moving ship",
        "",
        f"Made by `{command}`. Rates: placed (released around the head, no contact while held) over the",
        "attempts, with the 95 % Wilson interval; tracking: the RMS of the eye's distance from the true moving",
        "axis over the descent, where the arm was (the simulated arm follows with its lag).",
        "",
        "| sea state | attempts | loop placed | 95 % interval | contact | aborted | missed "
        "| tracking RMS median / p95 / max [mm] | miss median / max [mm] | static placed | static 95 % |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for sea, s in summary.items():
        lo, hi = s["loop"]["wilson_95"]
        slo, shi = s["static"]["wilson_95"]
        tr, mi = s["loop"]["tracking_rms_mm"], s["loop"]["miss_mm"]
        lines.append(
            f"| {sea} | {s['attempts']} | {s['loop']['placed']} ({100 * s['loop']['rate']:.1f} %) "
            f"| {100 * lo:.1f}-{100 * hi:.1f} % | {s['loop']['contact']} | {s['loop']['aborted']} "
            f"| {s['loop']['missed']} | {_fmt(tr['median'])} / {_fmt(tr['p95'])} / {_fmt(tr['max'])} "
            f"| {_fmt(mi['median'])} / {_fmt(mi['max'])} | {s['static']['placed']} ({100 * s['static']['rate']:.1f} %) "
            f"| {100 * slo:.1f}-{100 * shi:.1f} % |"
        )
    lines += ["", "Why attempts were not placed (the loop):", ""]
    for sea, s in summary.items():
        why = ", ".join(f"{k} ({v})" for k, v in sorted(s["loop"]["not_placed_reasons"].items())) or "none"
        lines.append(f"- {sea}: {why}")
    return "\n".join(lines) + "\n"


def figure(summary: dict[str, Any], paths: dict[str, Any], margin_m: float, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2))
    seas = list(summary)
    x = np.arange(len(seas))
    for i, ctl in enumerate(("loop", "static")):
        rate = np.array([summary[s][ctl]["rate"] for s in seas])
        ci = np.array([summary[s][ctl]["wilson_95"] for s in seas]).reshape(-1, 2)
        err = np.clip(np.vstack([rate - ci[:, 0], ci[:, 1] - rate]), 0.0, None)  # rounding at 0 and 1
        a.bar(x + (i - 0.5) * 0.38, rate, 0.38, yerr=err, capsize=3, label=ctl)
        for xi, s in zip(x, seas):
            c = summary[s][ctl]["contact"]
            if c:
                a.text(xi + (i - 0.5) * 0.38, 0.02, f"{c} contact", ha="center", rotation=90, fontsize=8)
    a.set_xticks(x, seas)
    a.set_ylim(0, 1.05)
    a.set_ylabel("placed (released around the head, no contact)")
    a.legend()
    a.set_title("success rate with its 95 % Wilson interval")
    for ctl, style in (("loop", "-"), ("static", "--")):
        if paths.get(ctl):
            p = np.array(paths[ctl])
            b.plot(p[:, 1] * 1e3, p[:, 0] * 1e3, style, label=ctl)
    b.axvline(margin_m * 1e3, color="r", lw=0.8, label="eye margin (contact beyond, level with the head)")
    b.axhspan(-75, 0, color="0.85", label="head (top to underside)")
    b.set_xlim(0, 400)
    b.set_ylim(-200, 700)
    b.set_xlabel("eye centre's distance from the true (moving) axis [mm]")
    b.set_ylabel("eye height above the true head top [mm]")
    b.set_title(f"the eye relative to the moving head ({paths.get('sea_state', '-')}, seed {PATH_SEED})")
    b.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")  # the path may be a temporary file without the suffix


class StudyFileError(ValueError):
    """``study.csv`` of an earlier run cannot be resumed: ``path`` and the problem."""

    def __init__(self, path: Path, problem: str) -> None:
        super().__init__(f"{path}: {problem}; move it away to start a new study")


def read_done(path: Path) -> list[Attempt]:
    """The attempts already in ``study.csv`` (none if it does not exist); a torn last line (no newline:
    the study was killed while writing it) is cut off the file. ``StudyFileError`` for other columns or
    a row that does not read."""
    if not path.exists():
        return []
    raw = path.read_bytes()
    if raw and not raw.endswith(b"\n"):
        raw = raw[: raw.rfind(b"\n") + 1]
        with path.open("r+b") as fh:
            fh.truncate(len(raw))
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise StudyFileError(path, "is not UTF-8 text") from None
    reader = csv.DictReader(io.StringIO(text))
    if not text:
        return []
    if reader.fieldnames != COLUMNS:
        raise StudyFileError(path, "has other columns than this study writes")
    try:
        return [Attempt.from_row(r) for r in reader]
    except (ValueError, KeyError, TypeError) as exc:
        raise StudyFileError(path, f"has a row that does not read ({exc})") from None


class RowWriter:
    """Appends one attempt per line to ``study.csv`` (the header first in a new file), each line written
    in one call and flushed to disk before the next attempt is counted as done."""

    def __init__(self, path: Path) -> None:
        self.fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        if os.fstat(self.fd).st_size == 0:
            self._write(",".join(COLUMNS) + "\n")

    def _write(self, line: str) -> None:
        os.write(self.fd, line.encode("utf-8"))
        os.fsync(self.fd)

    def append(self, attempt: Attempt) -> None:
        buf = io.StringIO()
        csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n").writerow(attempt.row())
        self._write(buf.getvalue())

    def close(self) -> None:
        os.close(self.fd)


def _file(outputs: Outputs, path: Path) -> OutputFile:
    out = outputs.get(f"--out's {path.name}")
    assert out is not None
    return out


def _refuse(text: str) -> int:
    print(f"error: {text}", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m mooring.cell.study", description=__doc__.split("\n")[0])
    p.add_argument("--sea-states", nargs="+", default=list(SEA_STATES), help="calm | moderate | rough | hs:HS[,TP]")
    p.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1 per sea state")
    p.add_argument("--method", default="3dfm")
    p.add_argument("--out", default="out/cell_study")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--config", default=None, help="site configuration (default config/mooring.toml)")
    p.add_argument("--scheduler", help="a Dask scheduler address (runs the jobs there)")
    args = p.parse_args(argv)
    if args.seeds < 1:
        return _refuse("--seeds must be at least 1.")
    if args.workers < 1:
        return _refuse("--workers must be at least 1.")
    if args.method not in ("mfcm", "3dfm"):
        return _refuse(f"--method {args.method!r} is not mfcm or 3dfm.")
    try:  # the site file and the sea states are read (and refused) here, before any attempt
        vessel = _app(args.config).config.cell.vessel
        for s in args.sea_states:
            resolve_sea_state(s, vessel)
    except (ConfigFileError, CellConfigError) as exc:
        return _refuse(str(exc))
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        return _refuse(f"--out {out} is a file, not a folder.")
    try:  # the output files are checked before hours of runs; the summaries written whole or not at all
        out.mkdir(parents=True, exist_ok=True)
        done = read_done(out / "study.csv")
        outputs = Outputs({f"--out's {n}": out / n for n in ("summary.json", "report.md", "study.png")})
    except (OutputError, StudyFileError) as exc:
        return _refuse(str(exc))
    except OSError as exc:
        return _refuse(f"--out {out} cannot be made ({(exc.strerror or str(exc)).lower()})")
    have = {(a.sea_state, a.seed) for a in done}
    first = args.sea_states[0]
    jobs = [
        (s, k, args.method, s == first and k == PATH_SEED, args.config)
        for s in args.sea_states
        for k in range(args.seeds)
        if (s, k) not in have
    ]
    if done:
        print(f"resuming: {len(done)} attempts already in {out / 'study.csv'}, {len(jobs)} to run", flush=True)
    paths_file = out / "paths.json"
    paths: dict[str, Any] = json.loads(paths_file.read_text()) if paths_file.exists() else {}
    with outputs:
        writer = RowWriter(out / "study.csv")
        new: list[Attempt] = []

        def keep(result: tuple[Attempt, dict[str, Any]]) -> None:
            attempt, path = result
            writer.append(attempt)
            new.append(attempt)
            if path:
                paths.update(path)
                paths_file.write_text(json.dumps(path))

        try:  # the perception study's path: local processes, or the tasks on a Dask cluster
            # the job by its importable module's name: run as ``python -m`` this module is ``__main__``,
            # which a Dask worker cannot unpickle a function of
            from mooring.cell import study as importable

            map_tasks(
                importable._job, jobs, scheduler=args.scheduler, workers=args.workers, desc="attempts", on_result=keep
            )
        except ClusterError as exc:
            return _refuse(str(exc))
        finally:
            writer.close()
        wanted = {(s, k) for s in args.sea_states for k in range(args.seeds)}
        attempts = [a for a in done + new if (a.sea_state, a.seed) in wanted]
        attempts.sort(key=lambda a: (args.sea_states.index(a.sea_state), a.seed))
        summary = summarise(attempts)
        _file(outputs, out / "summary.json").commit(json.dumps(summary, indent=1))
        command = "python -m mooring.cell.study " + " ".join(argv if argv is not None else sys.argv[1:])
        _file(outputs, out / "report.md").commit(report(summary, command))
        app = _app(args.config)
        png = _file(outputs, out / "study.png")
        figure(summary, paths, app.config.planning.eye_radius_m - app.geometry.head_radius_m, png.temporary_path)
        png.commit_written()
    print(
        f"{'sea':14s} {'n':>4s} {'loop placed':>12s} {'95 % interval':>14s} contact  tracking RMS med/p95 [mm]  static"
    )
    for sea, s in summary.items():
        lo, hi = s["loop"]["wilson_95"]
        tr = s["loop"]["tracking_rms_mm"]
        print(
            f"{sea:14s} {s['attempts']:4d} {100 * s['loop']['rate']:11.1f}% {100 * lo:6.1f}-{100 * hi:5.1f} % "
            f"{s['loop']['contact']:7d}  {_fmt(tr['median']):>10s} / {_fmt(tr['p95']):<10s}  "
            f"{100 * s['static']['rate']:.1f} %"
        )
    print(f"wrote {out}/study.csv, summary.json, report.md, study.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
