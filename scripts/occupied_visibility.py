"""How much of an implanted eye (or line) the sensor shows, on the evaluation's own scenes.

    PYTHONPATH=. .venv/bin/python scripts/occupied_visibility.py data/scans /work/shared/data/scans \
        --scene foot-16 --scene foot-32 --lines neck-24

For each scan file (``perception.occupied``'s order and eye azimuths; 3DFM's pose, seed 0) and each
``--scene``: the eye alone implanted; its returns are the pixels whose return moved. Prints, over the
files: the beam spacing at the eye's range (ring / column), the share of its returns that pass the
rope-like test (``perception.thin.rope_masks``) and within ``model_distance_m`` of the model, and in how
many of the 16 sectors about the axis its returns lie at all and with the 3 rope-like returns off the
model a sector needs (``min_sector_points``): the eye test needs an arc of ``min_eye_sectors``.
For each ``--lines`` scene, every other file: the line's returns (within its tube plus 2 cm of its
centreline) that are rope-like in the region of interest, their spread [m], and whether a line was found.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from perception import detect, occupied, rope
from perception.config import PerceptionConfig
from perception.evaluate import list_scans
from perception.io import read_pcd
from perception.occupants import N_SECTORS, _sectors
from perception.pipeline import BollardPerception
from perception.scan import Scan
from perception.thin import rope_masks


def _ranges(scan: Scan) -> np.ndarray:
    return np.where(scan.valid, np.linalg.norm(np.nan_to_num(scan.xyz), axis=-1), np.inf)


def _rope_like(scan: Scan, config: PerceptionConfig) -> tuple[detect.Roi, np.ndarray, detect.BeamSpacing]:
    roi = detect.denoise(detect.region_of_interest(scan, config), config)
    spacing = detect.beam_spacing(roi)
    return roi, rope_masks(scan, roi, spacing.ring_rad, spacing.column_rad, config)[1], spacing


def eye_visibility(bp: BollardPerception, paths: list[Path], scene: str) -> None:
    config, occ = bp.config, bp.config.occupants
    om = bp.occupant_model
    assert om is not None
    rows = []
    for i, path in enumerate(paths):
        scan = read_pcd(path)
        ref = bp.detect(scan, "3dfm")
        assert ref.found and ref.T_lidar_template is not None, ref.reason
        kind = next(k for k in occupied.scene_kinds(bp.model, 37.0 * i) if k.name == scene)
        eye_only = occupied.OccupiedScene(kind.name, kind.eye, None)
        sc = occupied.make_scene(scan, eye_only, bp.model, ref.T_lidar_template)
        with np.errstate(invalid="ignore"):  # inf - inf where neither has a return
            hit = sc.valid & (np.abs(_ranges(sc) - _ranges(scan)) > 1e-6)
        p_l = sc.xyz[hit]
        T_b_l = np.linalg.inv(ref.T_lidar_template)
        p_b = p_l @ T_b_l[:3, :3].T + T_b_l[:3, 3]
        on_model = om.near_surface(p_b, occ.model_distance_m)
        roi, rope_like, spacing = _rope_like(sc, config)
        d_eye, _ = cKDTree(p_l).query(roi.points)
        on = d_eye < 1e-6
        q_b = roi.points[on & rope_like] @ T_b_l[:3, :3].T + T_b_l[:3, 3]
        q_b = q_b[~om.near_surface(q_b, occ.model_distance_m)]
        range_m = float(np.median(np.linalg.norm(p_l, axis=1)))
        rows.append((
            1e3 * range_m * spacing.ring_rad,
            1e3 * range_m * spacing.column_rad,
            float((on & rope_like).sum() / max(on.sum(), 1)),
            float(on_model.mean()),
            len(np.unique(_sectors(p_b[~on_model]))),
            int((np.bincount(_sectors(q_b), minlength=N_SECTORS) >= occ.min_sector_points).sum()),
        ))  # fmt: skip
    a = np.array(rows)
    need = int(np.ceil(occ.min_eye_sectors * N_SECTORS))
    print(
        f"{scene} ({len(a)} files): ring / column spacing at the eye {np.median(a[:, 0]):.1f} / "
        f"{np.median(a[:, 1]):.1f} mm; rope-like {np.mean(a[:, 2]):.0%} of its returns, within "
        f"model_distance_m of the model {np.mean(a[:, 3]):.0%}; sectors holding its returns median "
        f"{np.median(a[:, 4]):.1f}, with {occ.min_sector_points} rope-like median {np.median(a[:, 5]):.1f}, "
        f">= {need} in {int((a[:, 5] >= need).sum())} of {len(a)}"
    )


def line_visibility(bp: BollardPerception, paths: list[Path], scene: str) -> None:
    config = bp.config
    for i, path in list(enumerate(paths))[::2]:
        scan = read_pcd(path)
        ref = bp.detect(scan, "3dfm")
        assert ref.found and ref.T_lidar_template is not None, ref.reason
        kind = next(k for k in occupied.scene_kinds(bp.model, 37.0 * i) if k.name == scene)
        assert kind.eye is not None and kind.line is not None
        sc = occupied.make_scene(scan, kind, bp.model, ref.T_lidar_template)
        roi, rope_like, _ = _rope_like(sc, config)
        T_b_l = np.linalg.inv(ref.T_lidar_template)
        p_b = roi.points @ T_b_l[:3, :3].T + T_b_l[:3, 3]
        a, b = rope.line_centreline(kind.eye, kind.line, bp.model)
        u = (b - a) / np.linalg.norm(b - a)
        t = np.clip((p_b - a) @ u, 0.0, np.linalg.norm(b - a))
        d = np.linalg.norm(p_b - a - t[:, None] * u, axis=1)
        on = (d < 0.5 * kind.eye.tube_diameter_m + 0.02) & (t > 0.05) & rope_like
        spread = float(np.ptp(t[on])) if on.any() else 0.0
        det = bp.detect(sc, "3dfm")
        found = len(det.occupants.lines) if det.occupants is not None else 0
        print(
            f"{scene} {path.name} (#{i}): {int(on.sum())} rope-like line returns over {spread:.2f} m; lines found {found}"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scans_dirs", type=Path, nargs="+")
    ap.add_argument("--scene", action="append", default=[], help="an eye scene of perception.occupied")
    ap.add_argument("--lines", action="append", default=[], help="a scene whose line is counted")
    args = ap.parse_args()
    bp = BollardPerception.from_config(PerceptionConfig())
    paths = [p for d in args.scans_dirs for p in list_scans(d)]
    for scene in args.scene:
        eye_visibility(bp, paths, scene)
    for scene in args.lines:
        line_visibility(bp, paths, scene)


if __name__ == "__main__":
    main()
