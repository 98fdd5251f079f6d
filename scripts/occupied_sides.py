"""Lines leading away from the default cell's nominal bollard, and what the planner makes of them.

    PYTHONPATH=. .venv/bin/python scripts/occupied_sides.py

Two sweeps (docs/occupied.md, Planning with occupants): lines leaving an eye's far point 0.4 m from the
axis at the foot, within +-90 deg of the direction towards the robot (15 deg steps), rising 20/35/50/65
deg, 0.6 or 1.0 m long; and lines leaving the neck 0.21 m from the axis at 0.15 m, all round (20 deg
steps), rising 10-60 deg. Prints how many are planned on the first approach side, on another one, and
refused (a line on every side; the rope too high where the eye comes down; another reason).
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import replace

import numpy as np

from planning.bench import load_robot
from planning.config import load_config
from planning.errors import CollisionDetected, OccupiedBollard, PlanningError
from planning.planner import _plan_side, plan_placement
from planning.task import PlacementTask, RopeLineObstacle, TaskOccupants, nominal_task
from robots.cell import load_cell


def line(task: PlacementTask, azimuth_deg: float, rise_deg: float, r0_m: float, h0_m: float, length_m: float):
    a_rad, r_rad = np.radians(azimuth_deg), np.radians(rise_deg)
    h = np.array([np.cos(a_rad), np.sin(a_rad), 0.0])
    d = np.cos(r_rad) * h + np.array([0.0, 0.0, np.sin(r_rad)])
    foot = task.p_base_top - task.bollard.height_m * task.up_base
    a = foot + h0_m * task.up_base + r0_m * h
    return RopeLineObstacle(p_base_from=a, p_base_to=a + length_m * d, rise_rad=r_rad)


def outcome(task: PlacementTask, robot, cell, config) -> str:
    try:
        _plan_side(task, robot, robot.q_observe, cell, config, None, 0.0, time.perf_counter())
        return "planned on the first side"
    except CollisionDetected as exc:
        if not exc.obstacle.startswith("rope line"):
            return f"refused: {type(exc).__name__}"
    except PlanningError as exc:
        return "refused: rope too high where the eye comes down" if isinstance(exc, OccupiedBollard) else (
            f"refused: {type(exc).__name__}")  # fmt: skip
    try:
        plan_placement(task, robot, robot.q_observe, cell, config)
        return "planned on another side"
    except OccupiedBollard:
        return "refused: a line on every side"
    except PlanningError as exc:
        return f"refused: {type(exc).__name__}"


def main() -> None:
    robot, cell, config = load_robot("abb_irb4600", None), load_cell(), load_config()
    free = nominal_task(cell, 0.01)
    foot = free.p_base_top - free.bollard.height_m * free.up_base
    towards = float(np.degrees(np.arctan2(-foot[1], -foot[0])))
    sweeps = {
        "from the foot, 0.4 m out, towards the robot": [
            (towards + daz, rise, 0.4, 0.05, length, 0.07)
            for daz in range(-90, 91, 15) for rise in (20, 35, 50, 65) for length in (0.6, 1.0)
        ],
        "from the neck, 0.21 m out, all round": [
            (az, rise, free.bollard.head_radius_m + 0.05, 0.15, length, 0.17)
            for az in range(0, 360, 20) for rise in (10, 20, 30, 45, 60) for length in (0.5, 1.0)
        ],
    }  # fmt: skip
    for name, cases in sweeps.items():
        counts: Counter[str] = Counter()
        for az, rise, r0, h0, length, eye_top in cases:
            occ = TaskOccupants(eye_top_m=eye_top, lines=(line(free, az, rise, r0, h0, length),))
            counts[outcome(replace(free, occupants=occ), robot, cell, config)] += 1
        print(f"{name}: {len(cases)} lines: " + ", ".join(f"{v} {k}" for k, v in sorted(counts.items())))


if __name__ == "__main__":
    main()
