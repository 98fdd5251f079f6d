"""Simulate an Ouster scan of the bollard, write it as a PCD, and detect the bollard in it.

    .venv/bin/python examples/simulate_scan.py [--out sim_scan.pcd] [--tilt 18] [--distance 1.15]
    .venv/bin/python examples/simulate_scan.py --sweep [--seeds 6]     # the error table of tests/test_perception

The world is z up with the bollard standing on a ground plane at z = 0; the lidar sits ``--distance``
from the bollard's highest point on its axis and looks at it, tilted ``--tilt`` degrees (the dataset's
viewing sphere). The truth is the CAD head top's centroid under the placed pose, in the lidar frame.
``--sweep`` prints, per pose and noise seed, the centroid error [mm] and up-axis error [deg] of 3DFM (CAD
template) and MFCM (template from a simulated level scan), and how often a head-sized box is accepted.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from perception.io import read_pcd, write_pcd  # noqa: E402
from perception.model import BollardModel  # noqa: E402
from perception.pipeline import BollardPerception  # noqa: E402
from perception.scan import Scan  # noqa: E402
from perception.sim import (  # noqa: E402
    SimConfig,
    SimScene,
    T_world_bollard_upright,
    T_world_lidar_looking_at,
    bollard_mesh,
    box,
    ground_plane,
    simulate,
)

CALIBRATION = REPO / "data" / "templates" / "calibration_99.npz"
DISTANCES_M = (1.0, 1.15, 1.3)
TILTS_DEG = (0.0, 18.0, 36.0)
YAWS_DEG = (0.0, 50.0, 120.0)
HEAD_BOX_M = (0.31, 0.24, 0.25)  # the head's footprint and the bollard's height


def view(
    model: BollardModel,
    distance_m: float,
    tilt_deg: float,
    yaw_deg: float,
    seed: int,
    with_bollard: bool = True,
    extra: tuple = (),
) -> tuple[Scan, np.ndarray, np.ndarray]:
    """A simulated scan, and the true head-top centroid [m] and up axis in the lidar frame (as in the tests)."""
    T_world_bollard = T_world_bollard_upright(np.zeros(3), np.radians(yaw_deg))
    R, t = T_world_bollard[:3, :3], T_world_bollard[:3, 3]
    meshes = (ground_plane(0.0, 8.0),) + ((bollard_mesh(model, T_world_bollard),) if with_bollard else ()) + extra
    azimuth = np.radians((2.3 * yaw_deg + 30.0 + 7.0 * seed) % 360.0)
    T_world_lidar = T_world_lidar_looking_at(
        R @ np.array([0.0, model.height_m, 0.0]) + t, distance_m, np.radians(tilt_deg), azimuth, spin_rad=0.4
    )
    scan = simulate(SimScene(meshes), T_world_lidar, SimConfig(), np.random.default_rng(seed))
    T_lidar_world = np.linalg.inv(T_world_lidar)
    p_lidar = T_lidar_world[:3, :3] @ (R @ model.top_centroid + t) + T_lidar_world[:3, 3]
    return scan, p_lidar, T_lidar_world[:3, 2]


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1.0, 1.0))))


def single(args: argparse.Namespace) -> None:
    bp = BollardPerception.from_config(calibration=CALIBRATION)
    t0 = time.perf_counter()
    scan, p_true, _ = view(bp.model, args.distance, args.tilt, args.yaw, args.seed)
    print(
        f"simulated {scan.height}x{scan.width} scan in {1e3 * (time.perf_counter() - t0):.0f} ms, "
        f"{int(scan.valid.sum())} returns"
    )
    out = args.out or Path(tempfile.mkdtemp()) / "sim_scan.pcd"
    write_pcd(out, scan)
    back = read_pcd(out)
    print(
        f"wrote {out} ({out.stat().st_size // 1024} KiB), read back: {back.order}, fields {' '.join(back.field_names)}"
    )
    print(f"true head-top centroid (lidar frame): {np.round(p_true, 4).tolist()} m")
    for method in ("3dfm", "mfcm"):
        det = bp.detect(back, method)
        if det.found:
            err = 1e3 * np.linalg.norm(det.p_lidar - p_true)
            print(
                f"{method}: found at {np.round(det.p_lidar, 4).tolist()} m, error {err:.1f} mm, fitness "
                f"{det.fitness:.2f}, RMSE {1e3 * det.rmse_m:.1f} mm, {sum(det.timing_ms.values()):.0f} ms"
            )
        else:
            print(f"{method}: not found: {det.reason}")


def sweep(args: argparse.Namespace) -> None:
    bp = BollardPerception.from_config()
    calib, _, _ = view(bp.model, 1.15, 0.0, 0.0, seed=999)
    bpm = BollardPerception.from_config(calibration=calib)
    print("distance_m tilt_deg yaw_deg seed | 3dfm_mm 3dfm_deg | mfcm_mm mfcm_deg")
    rows = []
    case = 0
    for d in DISTANCES_M:
        for t in TILTS_DEG:
            for y in YAWS_DEG:
                for s in range(args.seeds):
                    seed = case + 1000 * s  # s = 0 is the seed tests/test_perception.py uses
                    scan, p, up = view(bp.model, d, t, y, seed)
                    row = [d, t, y, seed]
                    for b, m in ((bp, "3dfm"), (bpm, "mfcm")):
                        det = b.detect(scan, m)
                        row += (
                            [1e3 * np.linalg.norm(det.p_lidar - p), angle_deg(det.normal_lidar, up)]
                            if det.found
                            else [np.nan, np.nan]
                        )
                    rows.append(row)
                    print(
                        f"{d:10.2f} {t:8.0f} {y:7.0f} {seed:4d} | {row[4]:7.1f} {row[5]:8.2f} | "
                        f"{row[6]:7.1f} {row[7]:8.2f}"
                    )
                case += 1
    a = np.array(rows)
    for name, col in (("3dfm", 4), ("mfcm", 6)):
        e, g = a[:, col], a[:, col + 1]
        print(
            f"{name}: {np.isnan(e).sum()} of {len(e)} not found; centroid error max {np.nanmax(e):.1f} mm, "
            f"p95 {np.nanpercentile(e, 95):.1f}, median {np.nanmedian(e):.1f}; "
            f"axis error max {np.nanmax(g):.2f} deg, median {np.nanmedian(g):.2f}"
        )
        for t in TILTS_DEG:
            sel = a[:, 1] == t
            print(
                f"  tilt {t:4.0f} deg: max {np.nanmax(e[sel]):5.1f} mm, median {np.nanmedian(e[sel]):5.1f} mm, "
                f"axis max {np.nanmax(g[sel]):.2f} deg"
            )
    # The head-sized box (no bollard): how often is it taken for one?
    print(f"head-sized box {HEAD_BOX_M} m on the ground, no bollard (1.15 m):")
    bpr = BollardPerception.from_config(calibration=CALIBRATION)
    for t in TILTS_DEG:
        for b, m, label in (
            (bpr, "3dfm", "3dfm"),
            (bpr, "mfcm", "mfcm(real template)"),
            (bpm, "mfcm", "mfcm(sim template)"),
        ):
            stats = []
            for s in range(args.seeds):
                for yaw in (0.0, 0.3, 0.9):
                    c, sn = np.cos(yaw), np.sin(yaw)
                    R = np.array([[c, -sn, 0.0], [sn, c, 0.0], [0.0, 0.0, 1.0]])
                    crate = box(np.array([0.0, 0.0, 0.5 * HEAD_BOX_M[2]]), np.array(HEAD_BOX_M), R, name="box")
                    scan, _, _ = view(bp.model, 1.15, t, 0.0, 5 + 1000 * s, with_bollard=False, extra=(crate,))
                    det = b.detect(scan, m)
                    stats.append((det.found, det.fitness, det.rmse_m))
            st = np.array(stats, float)
            print(
                f"  tilt {t:4.0f} {label:20s}: accepted {int(st[:, 0].sum())}/{len(st)}, fitness "
                f"{st[:, 1].min():.2f}-{st[:, 1].max():.2f}, RMSE {1e3 * np.nanmin(st[:, 2]):.1f}-"
                f"{1e3 * np.nanmax(st[:, 2]):.1f} mm"
            )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, help="where to write the simulated PCD (default: a temporary folder)")
    ap.add_argument("--distance", type=float, default=1.15, help="lidar to the bollard's top [m]")
    ap.add_argument("--tilt", type=float, default=0.0, help="tilt of the view about the head top [deg]")
    ap.add_argument("--yaw", type=float, default=30.0, help="the bollard's yaw [deg]")
    ap.add_argument("--seed", type=int, default=0, help="noise seed")
    ap.add_argument("--sweep", action="store_true", help="print the error table over poses and seeds")
    ap.add_argument("--seeds", type=int, default=6, help="noise seeds per pose in --sweep")
    args = ap.parse_args()
    sweep(args) if args.sweep else single(args)


if __name__ == "__main__":
    main()
