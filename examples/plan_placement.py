"""Plan a rope placement at the default cell's nominal bollard and print durations and checks.

Run from the repository root:  .venv/bin/python examples/plan_placement.py [--tcp-z-m 0.45]
(the default keeps the configured rope TCP, 0.65 m along tool z; ``--tcp-z-m 0.45`` holds the eye closer
to the gripper bar, which then reaches into the bollard's head at release depth: the planner refuses with
CollisionDetected.)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from planning.bench import load_robot  # noqa: E402
from planning.config import load_config  # noqa: E402
from planning.errors import PlanningError  # noqa: E402
from planning.planner import plan_placement  # noqa: E402
from planning.task import nominal_task  # noqa: E402
from robots.cell import load_cell  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tcp-z-m", type=float, default=-1.0, help="rope TCP along tool z [m]; <0: as configured")
    parser.add_argument("--sigma-m", type=float, default=0.01, help="perception's 1-sigma [m]")
    args = parser.parse_args()
    robot = load_robot("abb_irb4600", None if args.tcp_z_m < 0 else args.tcp_z_m)
    cell = load_cell()
    config = load_config()
    task = nominal_task(cell, args.sigma_m)
    print(
        f"bollard head top at {task.p_base_top.round(3).tolist()} m (base frame), head radius "
        f"{task.bollard.head_radius_m:.3f} m, eye radius {config.eye_radius_m:.3f} m"
    )
    try:
        plan = plan_placement(task, robot, robot.q_observe, cell, config)
    except PlanningError as exc:
        print(f"refused ({type(exc).__name__}): {exc}")
        return 1
    r = plan.report
    for phase, duration in r.phase_durations_s.items():
        print(f"  phase {phase:<9} {duration:6.3f} s")
    for seg in r.segments:
        print(
            f"  segment {seg.name:<9} {seg.duration_s:6.3f} s "
            f"(Ruckig minimum {seg.ruckig_min_duration_s:.4f} s, {seg.synchronization})"
        )
    rounding = r.total_duration_s - r.ruckig_min_duration_sum_s - r.dwell_s
    print(
        f"total {r.total_duration_s:.3f} s = Ruckig minima {r.ruckig_min_duration_sum_s:.3f} s "
        f"+ dwell {r.dwell_s:.3f} s + rounding to dt {rounding:.3f} s"
    )
    print(
        f"line deviation {max(r.max_line_deviation_m.values()) * 1e3:.2e} mm; "
        f"eye margin {r.eye_margin_m * 1e3:.1f} mm (required {r.required_margin_m * 1e3:.1f} mm), "
        f"min eye clearance {r.min_eye_clearance_m * 1e3:.1f} mm"
    )
    print(
        f"min distance to obstacles {r.min_collision_distance_m * 1e3:.1f} mm "
        f"({' vs '.join(r.closest_pair)}), between links {r.min_self_distance_m * 1e3:.1f} mm "
        f"({' vs '.join(r.closest_self_pair)})"
    )
    print("limit usage " + ", ".join(f"{k} {v:.3f}" for k, v in r.as_dict()["limit_usage"].items()))
    print("planning time " + ", ".join(f"{k} {v:.1f} ms" for k, v in r.as_dict()["timing_ms"].items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
