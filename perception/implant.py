"""Objects put into a real scan: remove the bollard, ray-cast meshes along the scan's own beams.

For rejection tests on real data: a ball, a drum, a box or a post standing where the bollard stood, seen
by the same sensor from the same pose. Every pixel keeps its beam: a return's beam is its own direction
(``p / |p|``); a no-return's is the ring's elevation and the column's azimuth fitted on that ring's
returns. A mesh hit nearer than the pixel's return (or on a no-return) replaces it, with Gaussian range
noise along the beam; pixels removed with the bollard and not hit by a mesh stay no-returns (the shadow
the bollard cast has no returns behind it, and the room behind the bollard was never seen). The
sensor's other fields (``t``, ``ring``, ``noise``, ...) are kept; a removed pixel's range is 0.

Frames: ``lidar`` (the scan's), metres; meshes are given in the lidar frame.

Rope on the bollard (:mod:`perception.rope`): :func:`rope_meshes` and the command line

    python -m perception.implant data/scans/point_cloud_54.pcd --eye height=0.15,tube=0.024,azimuth=30,tilt=10 \
        --line rise=25 --out out/occupied_54.pcd

(the bollard registered by 3DFM, the eye and line about it; writes the scan and ``occupied_54.json``, the
truth). A tube thinner than the scan's beam spacing at the bollard, a negative or zero size: exit 2.
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import open3d as o3d

from perception import rope
from perception.config import PerceptionConfig
from perception.errors import PerceptionError
from perception.model import BollardModel
from perception.rope import RopeEye, RopeLine
from perception.scan import Scan


class ImplantError(PerceptionError):
    """A scan cannot be edited as asked (no returns to fit the beams on, a bad mesh)."""


@dataclass(frozen=True)
class TriMesh:
    """A triangle mesh in the lidar frame: ``vertices`` [m] (V, 3), ``faces`` (F, 3)."""

    vertices: np.ndarray
    faces: np.ndarray
    name: str


def _storage_index(scan: Scan) -> np.ndarray:
    """``(height, width)`` flat index into ``scan.points`` of each pixel of ``Scan.image``'s layout."""
    r, c = np.mgrid[0 : scan.height, 0 : scan.width]
    return c * scan.height + r if scan.order == "column-major" else r * scan.width + c


def beam_directions(scan: Scan) -> np.ndarray:
    """``(height, width, 3)`` unit beam direction of every pixel (``Scan.image`` layout), lidar frame.

    Returns: their own direction. No-returns: the ring's median elevation and an azimuth linear in the
    column (``offset_ring - 2 pi c / width``, the offset the circular mean over the ring's returns).
    """
    xyz, valid = scan.xyz, scan.valid
    out = np.zeros_like(xyz)
    rng_ = np.linalg.norm(xyz, axis=-1)
    out[valid] = xyz[valid] / rng_[valid, None]
    cols = np.arange(scan.width)
    for ring in range(scan.height):
        ok = valid[ring]
        if ok.all():
            continue
        if ok.sum() < 3:
            raise ImplantError(f"{scan.source}: ring {ring} has {int(ok.sum())} returns, too few to fit its beams")
        p = xyz[ring, ok]
        el = float(np.median(np.arcsin(np.clip(p[:, 2] / rng_[ring, ok], -1.0, 1.0))))
        az = np.arctan2(p[:, 1], p[:, 0]) + 2.0 * np.pi * cols[ok] / scan.width
        offset = float(np.angle(np.mean(np.exp(1j * az))))
        a = offset - 2.0 * np.pi * cols[~ok] / scan.width
        out[ring, ~ok] = np.column_stack([np.cos(el) * np.cos(a), np.cos(el) * np.sin(a), np.full(len(a), np.sin(el))])
    return out


def remove_cylinder(
    scan: Scan, p_base_lidar: np.ndarray, up_lidar: np.ndarray, radius_m: float, above_m: float = 0.02
) -> tuple[Scan, np.ndarray]:
    """``scan`` with every return within ``radius_m`` [m] of the axis through ``p_base_lidar`` along
    ``up_lidar`` and more than ``above_m`` [m] above that base made a no-return (``x y z`` and ``range`` 0,
    the other fields kept); also the ``(height, width)`` mask of the removed pixels."""
    up = np.asarray(up_lidar, float) / np.linalg.norm(up_lidar)
    rel = scan.xyz - np.asarray(p_base_lidar, float)
    along = rel @ up
    radial = np.linalg.norm(rel - along[..., None] * up, axis=-1)
    cut = scan.valid & (radial < radius_m) & (along > above_m)
    points = scan.points.copy()
    flat = _storage_index(scan)[cut]
    for name in ("x", "y", "z", "range"):
        if name in scan.field_names:
            points[name][flat] = 0
    edited = Scan(points=points, width=scan.width, height=scan.height, order=scan.order, source=scan.source + "#cut")
    return edited, cut


def sensor_beam_directions(metadata: str | Path, staggered: bool) -> np.ndarray:
    """``(beams, columns, 3)`` unit beam directions (lidar frame) from a sensor's metadata file (the SDK's
    lookup table: every beam's own altitude and azimuth), on the staggered grid as the dataset's scans are
    stored, or destaggered as :mod:`perception.ouster` frames are."""
    from perception.ouster.meta import load_meta
    from perception.sim import stagger

    meta = load_meta(metadata)
    d = meta.beam_directions_lidar()
    return stagger(d, meta.pixel_shift) if staggered else d


def implant(
    scan: Scan,
    meshes: list[TriMesh],
    rng: np.random.Generator,
    range_sigma_m: float = 0.012,
    directions: np.ndarray | None = None,
) -> Scan:
    """``scan`` with ``meshes`` (lidar frame) ray-cast along each pixel's beam, range noise ``range_sigma_m``
    [m] (1 sigma) along the beam: a hit nearer than the pixel's return, or on a no-return, replaces it.

    ``directions`` ``(height, width, 3)`` (``Scan.image`` layout): the sensor's own beams, e.g.
    :func:`sensor_beam_directions` of its metadata; None: fitted on the scan (:func:`beam_directions`)."""
    if not meshes:
        return scan
    if directions is not None and directions.shape != (scan.height, scan.width, 3):
        raise ImplantError(
            f"{scan.source}: beam directions of shape {directions.shape} for a {scan.height}x{scan.width} scan"
        )
    d, t_hit, _ = _cast(scan, meshes, directions)
    r_now = np.where(scan.valid, np.linalg.norm(scan.xyz, axis=-1), np.inf)
    hit = np.isfinite(t_hit) & (t_hit < r_now)
    r_new = t_hit[hit] + rng.normal(0.0, range_sigma_m, int(hit.sum()))
    p_new = d[hit] * r_new[:, None]
    points = scan.points.copy()
    flat = _storage_index(scan)[hit]
    for i, name in enumerate("xyz"):
        points[name][flat] = p_new[:, i]
    if "range" in scan.field_names:
        points["range"][flat] = np.rint(1e3 * r_new).astype(points["range"].dtype)
    names = "+".join(m.name for m in meshes)
    return Scan(points=points, width=scan.width, height=scan.height, order=scan.order, source=f"{scan.source}#{names}")


def _cast(
    scan: Scan, meshes: list[TriMesh], directions: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every pixel's beam cast on ``meshes``: the beams ``(height, width, 3)``, the nearest hit's range [m]
    (inf where none) and the index of the mesh hit (-1 where none), both ``(height, width)``."""
    rc = o3d.t.geometry.RaycastingScene()
    for m in meshes:
        if len(m.faces) == 0:
            raise ImplantError(f"mesh {m.name} has no triangles")
        rc.add_triangles(
            o3d.core.Tensor.from_numpy(np.asarray(m.vertices, np.float32)),
            o3d.core.Tensor.from_numpy(np.ascontiguousarray(m.faces, np.uint32)),
        )
    d = beam_directions(scan) if directions is None else np.asarray(directions, float)
    rays = np.hstack([np.zeros((d.size // 3, 3)), d.reshape(-1, 3)]).astype(np.float32)
    ans = rc.cast_rays(o3d.core.Tensor.from_numpy(rays))
    t_hit = ans["t_hit"].numpy().astype(np.float64).reshape(d.shape[:2])
    ids = ans["geometry_ids"].numpy().astype(np.int64).reshape(d.shape[:2])
    ids[~np.isfinite(t_hit)] = -1
    return d, t_hit, ids


def visible_returns(scan: Scan, meshes: list[TriMesh], directions: np.ndarray | None = None) -> np.ndarray:
    """``(len(meshes),)`` how many of ``scan``'s pixels each mesh would replace in :func:`implant`: its
    returns in the edited scan (the beams that hit it first, nearer than the pixel's own return)."""
    if not meshes:
        return np.zeros(0, np.int64)
    _, t_hit, ids = _cast(scan, meshes, directions)
    r_now = np.where(scan.valid, np.linalg.norm(scan.xyz, axis=-1), np.inf)
    hit = np.isfinite(t_hit) & (t_hit < r_now)
    return np.bincount(ids[hit], minlength=len(meshes))


def _transformed(v: np.ndarray, f: np.ndarray, R: np.ndarray, t: np.ndarray, name: str) -> TriMesh:
    return TriMesh(np.asarray(v) @ R.T + t, np.asarray(f, np.int64), name)


def _frame(up: np.ndarray) -> np.ndarray:
    """A rotation whose z column is ``up`` (open3d's primitives stand along +z)."""
    z = np.asarray(up, float) / np.linalg.norm(up)
    x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def ball(p_base_lidar: np.ndarray, up_lidar: np.ndarray, diameter_m: float) -> TriMesh:
    """A ball of ``diameter_m`` [m] resting on the base point (its lowest point there)."""
    m = o3d.geometry.TriangleMesh.create_sphere(radius=0.5 * diameter_m, resolution=40)
    R = _frame(up_lidar)
    return _transformed(
        np.asarray(m.vertices), np.asarray(m.triangles), R, p_base_lidar + R[:, 2] * 0.5 * diameter_m, "ball"
    )


def cylinder(p_base_lidar: np.ndarray, up_lidar: np.ndarray, diameter_m: float, height_m: float, name: str) -> TriMesh:
    """An upright closed cylinder (a drum, a post) of ``diameter_m`` x ``height_m`` [m] on the base point."""
    m = o3d.geometry.TriangleMesh.create_cylinder(radius=0.5 * diameter_m, height=height_m, resolution=60, split=4)
    R = _frame(up_lidar)
    return _transformed(
        np.asarray(m.vertices), np.asarray(m.triangles), R, p_base_lidar + R[:, 2] * 0.5 * height_m, name
    )


def cuboid(
    p_base_lidar: np.ndarray, up_lidar: np.ndarray, size_m: tuple[float, float, float], yaw_rad: float
) -> TriMesh:
    """An upright box ``size_m`` (x, y, height) [m] on the base point, turned ``yaw_rad`` about the up axis."""
    m = o3d.geometry.TriangleMesh.create_box(*size_m)
    v = np.asarray(m.vertices) - np.array([0.5 * size_m[0], 0.5 * size_m[1], 0.0])
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    R = _frame(up_lidar) @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return _transformed(v, np.asarray(m.triangles), R, np.asarray(p_base_lidar, float), "box")


def rope_meshes(eye: RopeEye, line: RopeLine | None, model: BollardModel, T_lidar_bollard: np.ndarray) -> list[TriMesh]:
    """An eye (and its line, if any) around the bollard ``model`` posed at ``T_lidar_bollard`` (4x4,
    :mod:`perception.rope`'s geometry), as meshes in the lidar frame for :func:`implant`."""
    R, t = np.asarray(T_lidar_bollard)[:3, :3], np.asarray(T_lidar_bollard)[:3, 3]
    v, f = rope.eye_mesh(eye, model)
    out = [_transformed(v, f, R, t, "eye")]
    if line is not None:
        v, f = rope.line_mesh(eye, line, model)
        out.append(_transformed(v, f, R, t, "line"))
    return out


def resolution_at_m(scan: Scan, p_lidar: np.ndarray, config: PerceptionConfig) -> float:
    """The sensor's resolution [m] at ``p_lidar``: the larger beam spacing (rings or columns, measured on
    the scan's region of interest) times the range."""
    from perception.detect import beam_spacing, denoise, region_of_interest

    spacing = beam_spacing(denoise(region_of_interest(scan, config), config))
    return max(spacing.ring_rad, spacing.column_rad) * float(np.linalg.norm(p_lidar))


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m perception.implant",
        description="Put a rope eye (and the line leading from it) on the bollard of a real scan, ray-cast "
        "along the scan's own beams; writes the scan and a truth JSON.",
        epilog="Exit codes: 0 written, 2 bad input, 3 no bollard in the scan.",
    )
    ap.add_argument("scan", type=Path, help="a PCD scan with a bollard in it")
    ap.add_argument(
        "--eye",
        action="append",
        required=True,
        help="an eye: height=H,inner=D,tube=T,azimuth=A,tilt=B (m, deg; defaults "
        "height=0.15,inner=0.4,tube=0.024,azimuth=0,tilt=0); repeat for more eyes",
    )
    ap.add_argument(
        "--line",
        action="append",
        default=[],
        help="the line of the eye given in the same position: rise=R,length=L (deg, m); 'none' for no line",
    )
    ap.add_argument("--config", type=Path, help="site or perception TOML (the bollard model, the detector)")
    ap.add_argument("--seed", type=int, default=0, help="range-noise seed")
    ap.add_argument("--noise", type=float, default=0.012, help="range noise of the rope's returns, 1 sigma [m]")
    ap.add_argument("--out", type=Path, required=True, help="the scan to write (.pcd); the truth beside it (.json)")
    return ap


def main(argv: list[str] | None = None) -> int:
    """The command line: the bollard is registered by 3DFM, the rope placed about it."""
    import json
    import os
    import sys

    from perception.io import read_pcd, write_pcd
    from perception.pipeline import BollardPerception

    args = _parser().parse_args(argv)

    def fail(code: int, message: str) -> int:
        print(f"error: {message.rstrip('.')}.", file=sys.stderr)
        return code

    try:
        eyes = [rope.eye_from_spec(text) for text in args.eye]
        lines = [None if t.strip() == "none" else rope.line_from_spec(t) for t in args.line]
        if len(lines) > len(eyes):
            raise rope.RopeSpecError(f"{len(lines)} --line for {len(eyes)} --eye: one line per eye at most")
        if not (np.isfinite(args.noise) and args.noise >= 0.0):
            raise rope.RopeSpecError(f"--noise {args.noise} must be finite and not negative")
        if args.out.suffix != ".pcd":
            raise rope.RopeSpecError(f"--out {args.out} must end in .pcd")
        config = PerceptionConfig() if args.config is None else PerceptionConfig.from_toml(args.config)
        scan = read_pcd(args.scan)
    except (ValueError, OSError, PerceptionError) as exc:
        return fail(2, str(exc))
    bp = BollardPerception.from_config(config)
    det = bp.detect(scan, "3dfm")
    if not det.found or det.T_lidar_template is None or det.p_lidar is None:
        return fail(3, f"no bollard found in {args.scan} to put the rope on: {det.reason}")
    try:
        resolution = resolution_at_m(scan, det.p_lidar, config)
        for k, eye in enumerate(eyes):
            rope.check_resolution(eye.tube_diameter_m, resolution, f"--eye #{k + 1}")
    except ValueError as exc:
        return fail(2, str(exc))
    T = det.T_lidar_template
    meshes = []
    truth = []
    for k, eye in enumerate(eyes):
        line = lines[k] if k < len(lines) else None
        meshes += rope_meshes(eye, line, bp.model, T)
        t = rope.eye_truth(eye, line, bp.model)
        truth.append({
            "eye": dataclasses.asdict(eye),
            "line": None if line is None else dataclasses.asdict(line),
            "low_m": t.low_m,
            "high_m": t.high_m,
            "tilt_deg": t.tilt_deg,
            "line_direction_bollard": None if t.line_direction_b is None else t.line_direction_b.tolist(),
        })  # fmt: skip
    edited = implant(scan, meshes, np.random.default_rng(args.seed), args.noise)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_name(f".{args.out.name}.part")
    write_pcd(tmp, edited)
    doc = {"scan": str(args.scan), "T_lidar_bollard": T.tolist(), "occupants": truth}
    tmp_json = args.out.with_name(f".{args.out.stem}.json.part")
    tmp_json.write_text(json.dumps(doc, indent=1))
    os.replace(tmp, args.out)
    os.replace(tmp_json, args.out.with_suffix(".json"))
    print(f"wrote {args.out} ({len(eyes)} eye(s), {sum(x is not None for x in lines)} line(s)) and its truth")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
