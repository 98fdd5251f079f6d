"""Timings of the preview, printed (medians over a few runs): ``python -m mooring.preview.bench [SCAN]``.

Server start and stop, drawing a full scene (scan, arm, a 3 s trajectory's animation) into the live
server, exporting the static page, and the page's size. The trajectory is a smooth joint move from the
observation pose, so the numbers do not depend on the planner.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

import robots
from mooring.preview.config import PreviewConfig
from mooring.preview.html import render_html
from mooring.preview.scene import PreviewScene, build_scene
from mooring.preview.server import LoopbackViewer
from perception.io import read_pcd
from planning.types import Trajectory
from robots.cell import load_cell

REPO = Path(__file__).resolve().parents[2]


def _median_ms(fn: Callable[[], object], runs: int) -> float:
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append(1e3 * (time.perf_counter() - t0))
    return statistics.median(times)


def demo_trajectory(robot: robots.Robot, duration_s: float = 3.0, dt_s: float = 0.004) -> Trajectory:
    """A rest-to-rest quintic move of every joint by 0.3 rad from the observation pose."""
    t = np.arange(0.0, duration_s + 0.5 * dt_s, dt_s)
    s = t / duration_s
    q = robot.q_observe + (10 * s**3 - 15 * s**4 + 6 * s**5)[:, None] * 0.3
    qd = np.gradient(q, dt_s, axis=0)
    return Trajectory(t=t, q=q, qd=qd, qdd=np.gradient(qd, dt_s, axis=0), dt_s=dt_s, joint_names=robot.joint_names)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scan", type=Path, nargs="?", default=REPO / "data/scans/point_cloud_99.pcd")
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args(argv)

    scan = read_pcd(args.scan)
    robot = robots.load("abb_irb4600")
    scene = PreviewScene(scan=scan, robot=robot, trajectory=demo_trajectory(robot), cell=load_cell())
    cfg = PreviewConfig()

    def start_stop() -> None:
        with LoopbackViewer(cfg.server):
            pass

    print(f"server start + stop        {_median_ms(start_stop, args.runs):8.1f} ms")
    with LoopbackViewer(cfg.server) as viewer:
        summary = build_scene(viewer.vis, scene, cfg)
        ms = _median_ms(lambda: build_scene(viewer.vis, scene, cfg), args.runs)
        print(f"build_scene (live server)  {ms:8.1f} ms  ({summary.n_scan_points} points, "
              f"{summary.n_animation_frames} animation frames)")  # fmt: skip
    page: list[str] = []
    ms = _median_ms(lambda: page.append(render_html(scene, cfg)[0]), args.runs)
    print(f"render_html (incl. server) {ms:8.1f} ms  ({len(page[-1].encode()) / 1e6:.2f} MB page)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
