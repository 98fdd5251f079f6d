"""What the preview's colours mean, and one status line: what was found and what became of the plan."""

from __future__ import annotations

from typing import TYPE_CHECKING

from mooring.preview.config import PreviewConfig

if TYPE_CHECKING:
    from mooring.preview.scene import PreviewScene


def legend_entries(cfg: PreviewConfig) -> list[tuple[str, tuple[float, float, float]]]:
    """(label, RGB in [0, 1]) of every object the preview draws, in the configured colours."""
    scan = f"scan, coloured by {cfg.scan.colour_by} ({cfg.scan.colormap})"
    return [
        (scan, (0.13, 0.57, 0.55)),  # viridis' middle
        ("detector's head-top points", cfg.detection.points_colour),
        ("head-top centroid (reported point)", cfg.detection.centroid_colour),
        ("bollard model at the registered pose", cfg.detection.bollard_colour),
        ("rope's eye at the TCP, and its path", cfg.eye.colour),
        ("quay", cfg.cell.quay_colour),
        ("frames: x red, y green, z blue (base, lidar)", (0.0, 0.0, 0.0)),
    ]


def status_line(scene: PreviewScene) -> str:
    """One line: the arm, the detection's outcome, the plan's outcome (with its phases' durations)."""
    parts = []
    if scene.robot is not None:
        parts.append(f"{scene.robot.name}" + (f" in cell {scene.cell.name}" if scene.cell is not None else ""))
    det = scene.detection
    if det is None:
        parts.append("no detection run")
    elif not det.found or det.p_lidar is None:
        parts.append(f"bollard NOT found ({det.reason or 'no reason given'})")
    else:
        p = det.p_lidar
        parts.append(
            f"bollard found at p_lidar = ({p[0]:+.3f}, {p[1]:+.3f}, {p[2]:+.3f}) m, fit {det.fitness:.0%}, "
            f"{det.n_points} top points"
        )
    traj = scene.trajectory
    if traj is not None:
        phases = sorted(traj.phases.items(), key=lambda item: item[1][0])
        # a phase's samples each stand for the period before them (the first phase's first one is t = 0)
        spans = ", ".join(
            f"{name} {traj.t[stop - 1] - traj.t[max(start - 1, 0)]:.2f} s"
            for name, (start, stop) in phases
            if stop > start
        )
        parts.append(f"plan OK: {traj.duration_s:.2f} s ({spans})")
    elif det is not None and det.found:
        parts.append(f"plan REFUSED: {scene.message}" if scene.message else "no plan")
    return " · ".join(parts)
