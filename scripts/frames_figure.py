"""Draw docs/frames.png: the arm's frames at its observation pose, from the real forward kinematics.

    python scripts/frames_figure.py [--robot abb_irb4600] [--out docs/frames.png]

The arm's joint origins as a polyline, and the axes (x red, y green, z blue) of ``base_link`` (the base
frame), ``tool0`` (the flange, z out of it), ``lidar`` (the scan's own frame: +y up in the observation
pose, -y looking down, z the spin axis) and ``rope_tcp`` (the centre of the rope's eye); the quay's top
and the bollard's nominal head top of the arm's cell.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import robots  # noqa: E402
from robots.cell import load_cell  # noqa: E402

COLOURS = ("tab:red", "tab:green", "tab:blue")


def draw_frame(
    ax,
    T: np.ndarray,
    name: str,
    length: float,
    axis_names: tuple[str, str, str] = ("x", "y", "z"),
    label_offset: tuple[float, float, float] = (0.03, 0.03, -0.09),
) -> None:
    """Three arrows of ``length`` [m] along the columns of ``T``'s rotation, labelled; the frame's name
    ``label_offset`` [m] from its origin."""
    o = T[:3, 3]
    for k in range(3):
        d = T[:3, k] * length
        ax.quiver(*o, *d, color=COLOURS[k], linewidth=1.8, arrow_length_ratio=0.18)
        ax.text(*(o + 1.12 * d), axis_names[k], color=COLOURS[k], fontsize=8)
    ax.text(*(o + np.array(label_offset)), name, fontsize=9, weight="bold")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robot", default="abb_irb4600")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "frames.png")
    args = ap.parse_args(argv)
    robot = robots.load(args.robot)
    cell = load_cell(robot.observe_cell)
    model, data = robot.model, robot.model.createData()
    q = robot.q_observe
    pin.framesForwardKinematics(model, data, q)
    T = {f: data.oMf[robot.frame_id(f)].homogeneous for f in ("tool0", robot.lidar_frame, robot.tcp_frame)}
    chain = np.array([np.zeros(3)] + [data.oMi[j].translation for j in range(1, model.njoints)] + [T["tool0"][:3, 3]])

    fig = plt.figure(figsize=(8.0, 6.4))
    ax = fig.add_subplot(projection="3d")
    ax.plot(*chain.T, "-o", color="tab:orange", linewidth=5, markersize=5, alpha=0.8, label="arm (joint origins)")
    tcp = T[robot.tcp_frame][:3, 3]
    ax.plot(*np.array([T["tool0"][:3, 3], tcp]).T, color="0.3", linewidth=3, label="rope gripper (tool0 to TCP)")
    draw_frame(ax, np.eye(4), "base_link", 0.35)
    draw_frame(ax, T["tool0"], "tool0", 0.2, label_offset=(-0.05, -0.45, 0.02))
    scan_axes = ("x_scan", "y_scan (up)", "z_scan (spin)")
    draw_frame(ax, T[robot.lidar_frame], "lidar = scan frame", 0.3, scan_axes, label_offset=(0.05, 0.1, 0.16))
    draw_frame(ax, T[robot.tcp_frame], "rope_tcp", 0.2)
    head = cell.p_base_head_top
    ax.scatter(*head, color="k", s=30, label=f"bollard head top (nominal, {cell.name} cell)")
    ax.plot(*np.array([T[robot.lidar_frame][:3, 3], head]).T, "k:", linewidth=1, label="lidar -y, looking down")
    qx = np.array([cell.quay.edge_point_xy_m[0], cell.quay.edge_point_xy_m[0] + 0.8])
    qy = np.array([-0.6, 0.6])
    X, Y = np.meshgrid(qx, qy)
    ax.plot_surface(X, Y, np.full_like(X, cell.quay.top_z_m), color="0.6", alpha=0.25)
    ax.text(qx[1], qy[0], cell.quay.top_z_m, "quay top", fontsize=8)
    ax.set_xlabel("x_base [m]")
    ax.set_ylabel("y_base [m]")
    ax.set_zlabel("z_base [m]")
    lo = np.minimum(chain.min(0), [qx[0], qy[0], cell.quay.top_z_m]) - 0.1
    hi = np.maximum(chain.max(0), [qx[1], qy[1], chain[:, 2].max()]) + 0.1
    span = float((hi - lo).max())
    mid = 0.5 * (lo + hi)
    ax.set_xlim(mid[0] - span / 2, mid[0] + span / 2)
    ax.set_ylim(mid[1] - span / 2, mid[1] + span / 2)
    ax.set_zlim(mid[2] - span / 2, mid[2] + span / 2)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=18, azim=-62)
    ax.set_title(
        f"{robot.name} at its observation pose q_observe: frames from FK (x red, y green, z blue)", fontsize=10
    )
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
