"""Today's perception and one-shot set-up against another commit's, side by side in one run.

    python -m perception.bench --against efa49ea [--rounds 5] [--block 20] [--plan-runs 5]
    python -m perception.bench --against cffe1cd --answers [--seeds 0-4]

The other commit is extracted with ``git archive`` (once per commit, into
``$XDG_CACHE_HOME/mooring/bench/<sha>``: no worktree, no checkout, nothing of this tree touched) and run
with this interpreter. Both detectors run at the same time as two worker processes
(:mod:`perception.bench_worker`), and the benchmark alternates blocks of ``--block`` frames between them,
old first in odd rounds and new first in even ones, so a burst of other users' load falls on both: the
answer is a ratio of medians. Per-frame times exclude reading the scan; CPU time is the worker's own
``process_time``. The one-shot set-up is ``timing_ms.setup`` of ``python -m mooring.plan SCAN --json``
(configuration, models, templates, robot), old and new in turn, after one untimed run of each (the numba
kernels compiled, the new tree's artefact cache filled); a run of the new tree with an empty artefact cache
(its numba cache kept) is measured beside it. Beside the set-up: the work (read + perceive + plan, where
whatever a tree loads on first use lands), the whole command less the work (``not work``: interpreter start,
imports, set-up, output, exit, however a tree's own timers divide them), the command's wall clock and its
CPU time (the child's user + system). The machine's load average is printed at the start, between rounds
and at the end.

``--answers`` compares the answers instead: every scan, method and seed on both trees, the largest
distance between their head-top points [mm], any scan found by one and not the other, and look-alike scenes
(a ball, a drum, a post and a box ray-cast where the bollard stood in each scan, the bollard removed; the
scene built by this tree's :mod:`perception.implant`, as ``tests/test_lookalikes.py`` does) that both must
refuse.
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from perception.cache import cache_root
from perception.host import cpu_times, describe_since

ROOT = Path(__file__).resolve().parents[1]
WORKER = Path(__file__).with_name("bench_worker.py")
CALIBRATION = Path("data") / "templates" / "calibration_99.npz"
PLAN_SCAN = Path("data") / "scans" / "point_cloud_54.pcd"


class BenchError(RuntimeError):
    """The comparison cannot run (not a git checkout, an unknown commit, a worker that failed)."""


def git(*args: str) -> str:
    try:
        proc = subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True, check=False)
    except OSError as exc:
        raise BenchError(f"cannot run git: {exc}") from None
    if proc.returncode != 0:
        raise BenchError(f"git {' '.join(args)} failed: {proc.stderr.strip()[:200]}")
    return proc.stdout.strip()


def extract(ref: str) -> tuple[str, Path]:
    """``(sha, folder)`` of commit ``ref`` extracted by ``git archive`` (kept in the cache, keyed by sha)."""
    sha = git("rev-parse", "--verify", f"{ref}^{{commit}}")
    folder = cache_root() / "bench" / sha
    marker = folder / ".extracted"
    if marker.is_file() and marker.read_text() == sha:
        return sha, folder
    shutil.rmtree(folder, ignore_errors=True)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{sha[:12]}.", dir=folder.parent))  # beside it: the rename is atomic
    archive = tmp / "tree.tar"
    with archive.open("wb") as fh:
        proc = subprocess.run(["git", "-C", str(ROOT), "archive", sha], stdout=fh, stderr=subprocess.PIPE, check=False)
    if proc.returncode != 0:
        raise BenchError(f"git archive {sha} failed: {proc.stderr.decode(errors='replace').strip()[:200]}")
    tree = tmp / "tree"
    with tarfile.open(archive) as tar:
        tar.extractall(tree, filter="data")
    archive.unlink()
    (tree / ".extracted").write_text(sha)
    os.replace(tree, folder)
    shutil.rmtree(tmp, ignore_errors=True)
    return sha, folder


def this_tree() -> str:
    """This tree's commit, ``+changes`` when its work tree differs from it."""
    sha = git("rev-parse", "--short", "HEAD")
    return sha + ("+changes" if git("status", "--porcelain", "--untracked-files=no") else "")


def tree_env(root: Path, extra: dict[str, str] | None = None) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(root)
    env.update({k: "1" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")})
    env.update(extra or {})
    return env


class Worker:
    """One tree's detector in a subprocess (:mod:`perception.bench_worker`), one request at a time."""

    def __init__(self, name: str, root: Path) -> None:
        self.name, self.root = name, root
        self.proc = subprocess.Popen(
            [sys.executable, "-c", WORKER.read_text(), str(root / CALIBRATION)],
            cwd=root,
            env=tree_env(root),
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )

    def ask(self, **request: Any) -> dict[str, Any]:
        stdin, stdout = self.proc.stdin, self.proc.stdout
        assert stdin is not None and stdout is not None
        stdin.write(json.dumps(request) + "\n")
        stdin.flush()
        line = stdout.readline()
        if not line:
            raise BenchError(f"the {self.name} tree's worker ({self.root}) stopped (exit {self.proc.wait()})")
        out: dict[str, Any] = json.loads(line)
        return out

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.ask(cmd="quit")
            except (BenchError, OSError, ValueError):
                pass
            self.proc.wait(timeout=30)


@dataclass
class Series:
    """Per-frame times [ms] of one tree, one scan and method, with the per-round block medians."""

    wall: list[float] = field(default_factory=list)
    cpu: list[float] = field(default_factory=list)
    blocks: list[float] = field(default_factory=list)
    found: bool = True


def load_text() -> str:
    one, five, fifteen = os.getloadavg()
    return f"{one:.2f} {five:.2f} {fifteen:.2f} (1/5/15 min, {os.cpu_count()} cores)"


def median(values: Sequence[float]) -> float:
    return float(statistics.median(values)) if values else float("nan")


def frames(
    old: Worker, new: Worker, scans: list[Path], rounds: int, block: int, seed: int, out: IO[str]
) -> dict[str, dict[str, dict[str, Series]]]:
    """Alternating blocks of frames: ``result[tree][method][scan]``."""
    result: dict[str, dict[str, dict[str, Series]]] = {"old": {}, "new": {}}
    for w in (old, new):  # warm-up: the kernels load, the templates are built, the scans read
        for method in ("mfcm", "3dfm"):
            for scan in scans:
                w.ask(cmd="frames", scan=str(scan), method=method, n=1, seed=seed)
    for r in range(rounds):
        order = (old, new) if r % 2 == 0 else (new, old)
        for method in ("mfcm", "3dfm"):
            for scan in scans:
                for w in order:
                    res = w.ask(cmd="frames", scan=str(scan), method=method, n=block, seed=seed)
                    s = result[w.name].setdefault(method, {}).setdefault(scan.stem, Series())
                    s.wall += res["wall_ms"]
                    s.cpu += res["cpu_ms"]
                    s.blocks.append(median(res["wall_ms"]))
                    s.found &= all(res["found"])
        print(f"round {r + 1}/{rounds} done, load {load_text()}", file=out, flush=True)
    return result


def frames_table(result: dict[str, dict[str, dict[str, Series]]], scans: list[Path], out: IO[str]) -> None:
    print("\nper-frame perception (read excluded), median over the frames [ms]; ratio = new / old", file=out)
    head = f"{'method':<6s} {'scan':<16s} {'old wall':>9s} {'new wall':>9s} {'ratio':>6s}"
    print(head + f" {'old cpu':>8s} {'new cpu':>8s} {'ratio':>6s}  rounds' ratios (min-max)", file=out)
    for method in ("mfcm", "3dfm"):
        sums = {k: 0.0 for k in ("ow", "nw", "oc", "nc")}
        round_ratios: list[float] = []
        for scan in scans:
            o, n = result["old"][method][scan.stem], result["new"][method][scan.stem]
            ow, nw, oc, nc = median(o.wall), median(n.wall), median(o.cpu), median(n.cpu)
            sums["ow"] += ow
            sums["nw"] += nw
            sums["oc"] += oc
            sums["nc"] += nc
            rr = [b / a for a, b in zip(o.blocks, n.blocks)]
            round_ratios.append(median(rr))
            flag = "" if o.found and n.found else f"  (found: old {o.found}, new {n.found})"
            print(
                f"{method:<6s} {scan.stem:<16s} {ow:9.2f} {nw:9.2f} {nw / ow:6.2f} {oc:8.2f} {nc:8.2f} {nc / oc:6.2f}"
                f"  {min(rr):.2f}-{max(rr):.2f}{flag}",
                file=out,
            )
        print(
            f"{method:<6s} {'ALL (sum)':<16s} {sums['ow']:9.2f} {sums['nw']:9.2f} {sums['nw'] / sums['ow']:6.2f} "
            f"{sums['oc']:8.2f} {sums['nc']:8.2f} {sums['nc'] / sums['oc']:6.2f}  "
            f"median of the scans' paired ratios {median(round_ratios):.2f}",
            file=out,
        )


@dataclass(frozen=True)
class PlanRun:
    """One ``mooring.plan`` run: its own ``timing_ms`` and what the benchmark measured around it [ms]."""

    setup_ms: float  # timing_ms.setup: from the scan read to the pipeline built (models, kernels, robot)
    work_ms: float  # timing_ms read + perceive + plan: the work on the scan
    command_ms: float  # the whole command, wall clock (interpreter start to exit)
    cpu_ms: float  # the whole command's CPU time (user + system, the child process's own)

    @property
    def outside_work_ms(self) -> float:
        """Everything but the work: interpreter start, every import, the set-up, writing the JSON, exit.
        The same quantity in any two trees whatever their own timers count as set-up."""
        return self.command_ms - self.work_ms


def plan_once(root: Path, scan: Path, extra_env: dict[str, str] | None = None) -> PlanRun:
    """One ``mooring.plan SCAN --json`` run of the tree at ``root`` (:class:`PlanRun`)."""
    with tempfile.TemporaryDirectory(prefix="mooring-bench-") as tmp:
        out = Path(tmp) / "plan.json"
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-m", "mooring.plan", str(scan), "--json", str(out), "-q"],
            cwd=root,
            env=tree_env(root, extra_env),
            capture_output=True,
            text=True,
            check=False,
        )
        wall = 1e3 * (time.perf_counter() - t)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        if not out.is_file():
            raise BenchError(f"mooring.plan of {root} wrote no result: {proc.stderr.strip()[-200:]}")
        timing = json.loads(out.read_text())["timing_ms"]
        cpu = 1e3 * (after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
        work = sum(float(timing.get(k, 0.0)) for k in ("read", "perceive", "plan"))
        return PlanRun(setup_ms=float(timing["setup"]), work_ms=work, command_ms=wall, cpu_ms=cpu)


PLAN_COLUMNS = (  # (heading, the PlanRun figure)
    ("set-up", lambda r: r.setup_ms),
    ("work", lambda r: r.work_ms),
    ("not work", lambda r: r.outside_work_ms),
    ("command", lambda r: r.command_ms),
    ("cpu", lambda r: r.cpu_ms),
)


def plan_setup(old_root: Path, new_root: Path, scan: Path, runs: int, out: IO[str]) -> None:
    """The one-shot CLI's set-up, old and new in turn (each tree's own copy of ``scan``, a relative path).

    Columns (medians [ms] and new / old): ``set-up`` is ``timing_ms.setup``; ``work`` its ``read`` +
    ``perceive`` + ``plan`` (a tree that loads something on first use pays it here); ``not work`` the
    whole command less the work (interpreter start, imports, set-up, output, exit: the same quantity in
    both trees wherever their timers start); ``command`` its wall clock; ``cpu`` its CPU time."""
    from perception._kernels import kernel_cache_dir

    print(f"\none-shot python -m mooring.plan {scan} --json: {runs} runs of each, alternating", file=out, flush=True)
    plan_once(old_root, old_root / scan)
    plan_once(new_root, new_root / scan)
    times: dict[str, list[PlanRun]] = {"old": [], "new": [], "cold": []}
    with tempfile.TemporaryDirectory(prefix="mooring-cold-cache-") as cold:
        for r in range(runs):
            pairs = [("old", old_root), ("new", new_root)]
            for name, root in pairs if r % 2 == 0 else pairs[::-1]:
                times[name].append(plan_once(root, root / scan))
            empty = Path(cold) / str(r)  # an empty artefact cache, the compiled kernels kept
            times["cold"].append(
                plan_once(
                    new_root,
                    new_root / scan,
                    {"XDG_CACHE_HOME": str(empty), "NUMBA_CACHE_DIR": str(kernel_cache_dir())},
                )
            )
    print(
        f"{'median [ms], ratio new/old':<28s}" + "".join(f" {h:>9s} {'ratio':>5s}" for h, _ in PLAN_COLUMNS), file=out
    )
    base = [median([column(v) for v in times["old"]]) for _, column in PLAN_COLUMNS]
    labels = {"old": "old", "new": "new (cache warm)", "cold": "new (artefact cache empty)"}
    for name in ("old", "new", "cold"):
        values = [median([column(v) for v in times[name]]) for _, column in PLAN_COLUMNS]
        print(f"{labels[name]:<28s}" + "".join(f" {v:9.0f} {v / b:5.2f}" for v, b in zip(values, base)), file=out)
    setups = [f"{v.setup_ms:.0f}/{w.setup_ms:.0f}" for v, w in zip(times["old"], times["new"])]
    print(f"set-up per round, old/new [ms]: {', '.join(setups)}", file=out)


def lookalike_scans(scans: list[Path], folder: Path) -> list[Path]:
    """Each scan with its bollard removed and a look-alike ray-cast where it stood (this tree's
    :mod:`perception.implant`, the objects of ``tests/test_lookalikes.py``), written as PCD files."""
    from perception import implant
    from perception.config import PerceptionConfig
    from perception.io import read_pcd, write_pcd
    from perception.pipeline import BollardPerception

    makers = {
        "ball24": lambda b, u: implant.ball(b, u, 0.24),
        "ball30": lambda b, u: implant.ball(b, u, 0.30),
        "drum30": lambda b, u: implant.cylinder(b, u, 0.30, 0.25, "drum"),
        "post12": lambda b, u: implant.cylinder(b, u, 0.12, 0.25, "post"),
        "box": lambda b, u: implant.cuboid(b, u, (0.31, 0.24, 0.25), 0.3),
    }
    bp = BollardPerception.from_config(PerceptionConfig())
    paths = []
    for k, path in enumerate(scans):
        scan = read_pcd(path)
        det = bp.detect(scan, "3dfm")
        if not det.found or det.T_lidar_template is None:
            continue
        T = det.T_lidar_template
        base, up = T[:3, 3].copy(), T[:3, 1].copy()
        cut, _ = implant.remove_cylinder(scan, base, up, 0.35)
        for name, make in makers.items():
            edited = implant.implant(cut, [make(base, up)], np.random.default_rng(k))
            paths.append(write_pcd(folder / f"{path.stem}_{name}.pcd", edited, data="binary"))
        paths.append(write_pcd(folder / f"{path.stem}_removed.pcd", cut, data="binary"))
    return paths


def answers(old: Worker, new: Worker, scans: list[Path], seeds: list[int], out: IO[str]) -> int:
    """Both trees' answers on every scan, method and seed, and on look-alikes; returns 1 if they differ."""
    worst = {"mfcm": 0.0, "3dfm": 0.0}
    same = {"mfcm": 0, "3dfm": 0}
    differ = 0
    for method in ("mfcm", "3dfm"):
        for scan in scans:
            for seed in seeds:
                a = old.ask(cmd="answer", scan=str(scan), method=method, seed=seed)
                b = new.ask(cmd="answer", scan=str(scan), method=method, seed=seed)
                if a["found"] != b["found"]:
                    differ += 1
                    print(
                        f"DIFFERENT {method} {scan.stem} seed {seed}: found old {a['found']}, new {b['found']}",
                        file=out,
                    )
                elif a["found"]:
                    d = 1e3 * float(np.linalg.norm(np.subtract(a["p_lidar"], b["p_lidar"])))
                    worst[method] = max(worst[method], d)
                    same[method] += a["p_lidar"] == b["p_lidar"]
                else:
                    same[method] += a["reason"] == b["reason"]
        print(
            f"{method}: {len(scans)} scans x {len(seeds)} seeds, largest head-top difference old-new "
            f"{worst[method]:.3g} mm; {same[method]} of {len(scans) * len(seeds)} answers identical to the last bit",
            file=out,
            flush=True,
        )
    with tempfile.TemporaryDirectory(prefix="mooring-lookalikes-") as tmp:
        fakes = lookalike_scans(scans, Path(tmp))
        accepted = {"old": 0, "new": 0}
        for method in ("mfcm", "3dfm"):
            for fake in fakes:
                for seed in seeds:
                    for w in (old, new):
                        if w.ask(cmd="answer", scan=str(fake), method=method, seed=seed)["found"]:
                            accepted[w.name] += 1
                            print(f"ACCEPTED by {w.name}: {fake.stem} {method} seed {seed}", file=out)
        n = 2 * len(fakes) * len(seeds)
        print(
            f"look-alikes and removed bollards: {len(fakes)} scenes x 2 methods x {len(seeds)} seeds = {n} runs; "
            f"accepted by old {accepted['old']}, by new {accepted['new']}",
            file=out,
        )
    return int(differ > 0 or accepted["new"] > 0 or worst["mfcm"] > 0.5 or worst["3dfm"] > 0.5)


def run(
    ref: str,
    scans: list[Path],
    rounds: int,
    block: int,
    plan_runs: int,
    seed: int,
    seeds: list[int] | None,
    out: IO[str] = sys.stdout,
) -> int:
    sha, old_root = extract(ref)
    print(f"old: {ref} = {sha[:12]} (git archive in {old_root}); new: this tree {this_tree()} ({ROOT})", file=out)
    print(f"python {sys.executable}; load at the start {load_text()}", file=out, flush=True)
    host_start = cpu_times()
    old, new = Worker("old", old_root), Worker("new", ROOT)
    try:
        if seeds is not None:
            return answers(old, new, scans, seeds, out)
        print(f"{len(scans)} scans x 2 methods, {rounds} rounds x {block} frames each, seed {seed}", file=out)
        result = frames(old, new, scans, rounds, block, seed, out)
    finally:
        old.close()
        new.close()
    frames_table(result, scans, out)
    if plan_runs > 0:
        plan_setup(old_root, ROOT, PLAN_SCAN, plan_runs, out)
    print(f"\nload at the end {load_text()}", file=out)
    host = describe_since(host_start)
    if host is not None:
        print(host, file=out)
    return 0
