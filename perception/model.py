"""The bollard model: the CAD mesh at the real bollard's scale, and the geometry read off it.

Frame ``bollard``: metres, +y up (the lidar's convention for "up"), origin on the base's bottom face,
at the centre of the head top's footprint. Nothing about the bollard's shape is a literal: the head's
top plane, its underside, its radius and the overall height are all measured on the mesh.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perception.config import BollardConfig
from perception.errors import ModelError


@dataclass(frozen=True)
class BollardModel:
    """A scaled bollard mesh with its measured geometry (all lengths [m], frame ``bollard``)."""

    vertices: np.ndarray  # (V, 3)
    faces: np.ndarray  # (F, 3) int
    face_normals: np.ndarray  # (F, 3) unit
    face_areas: np.ndarray  # (F,) [m^2]
    scale: float
    height_m: float  # head top's highest point above the base's bottom
    top_plane_height_m: float  # the head's top plane (RANSAC on the up-facing surface)
    head_underside_m: float  # height of the head's underside (where the rope must get below)
    head_radius_m: float  # horizontal radius enclosing the head, about the axis
    post_radius_m: float  # horizontal radius enclosing the post below the head
    top_centroid: np.ndarray  # (3,) area-weighted centroid of the head's top faces
    top_area_m2: float
    source: str

    @property
    def head_depth_m(self) -> float:
        """From the head's highest point down to its underside [m]."""
        return self.height_m - self.head_underside_m

    def top_face_mask(self, min_cos: float) -> np.ndarray:
        """Faces of the head's top surface: facing up and on or above the top plane's band."""
        centres = self.vertices[self.faces].mean(axis=1)
        up = self.face_normals[:, 1] >= min_cos
        return up & (centres[:, 1] >= self.head_underside_m + 0.5 * (self.top_plane_height_m - self.head_underside_m))

    def sample(
        self, spacing_m: float, rng: np.random.Generator, face_mask: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Area-uniform surface samples ``(points, normals)`` about ``spacing_m`` apart [m]."""
        mask = np.ones(len(self.faces), bool) if face_mask is None else face_mask
        idx = np.flatnonzero(mask)
        areas = self.face_areas[idx]
        n = max(int(np.ceil(areas.sum() / spacing_m**2)), 1)
        pick = idx[rng.choice(len(idx), size=n, p=areas / areas.sum())]
        tri = self.vertices[self.faces[pick]]
        u, v = rng.random(n), rng.random(n)
        flip = u + v > 1.0
        u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
        pts = tri[:, 0] + u[:, None] * (tri[:, 1] - tri[:, 0]) + v[:, None] * (tri[:, 2] - tri[:, 0])
        return pts, self.face_normals[pick]


MAX_MESH_BYTES = 64 * 1024 * 1024  # cap on the OBJ file [bytes] (the bundled CAD: about 2 MB)


def read_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles of a Wavefront OBJ (polygons fanned into triangles).

    The file must be a regular UTF-8 file of at most :data:`MAX_MESH_BYTES`, with finite vertices and
    faces that index them; ``ModelError`` names the file and the line otherwise.
    """
    from perception.io import InputFileError, clip, read_regular_file

    verts: list[list[float]] = []
    faces: list[list[int]] = []
    try:
        text = read_regular_file(path, MAX_MESH_BYTES, "bollard mesh").decode("utf-8")
    except InputFileError as exc:
        raise ModelError(str(exc).rstrip(".")) from None
    except UnicodeDecodeError:
        raise ModelError(f"the bollard mesh {path} is not UTF-8 text") from None
    for number, line in enumerate(text.splitlines(), start=1):
        try:
            if line.startswith("v "):
                verts.append([float(t) for t in line.split()[1:4]])
                if len(verts[-1]) != 3 or not np.isfinite(verts[-1]).all():
                    raise ValueError("a vertex needs three finite numbers")
            elif line.startswith("f "):
                ids = [int(t.split("/")[0]) for t in line.split()[1:]]
                ids = [i - 1 if i > 0 else len(verts) + i for i in ids]
                if len(ids) < 3 or not all(0 <= i < len(verts) for i in ids):
                    raise ValueError("a face needs three or more indices of vertices defined before it")
                faces.extend([ids[0], ids[k], ids[k + 1]] for k in range(1, len(ids) - 1))
        except ValueError as exc:
            reason = str(exc) if str(exc).startswith("a ") else "a value is not a number"  # no echo of the token
            raise ModelError(f"the bollard mesh {path} has a bad line {number} ({clip(line)}): {reason}") from None
    if not verts or not faces:
        raise ModelError(f"the bollard mesh {path} has no triangles")
    return np.asarray(verts, float), np.asarray(faces, np.int64)


def _ransac_top_plane(points: np.ndarray, threshold: float, rng: np.random.Generator) -> float:
    """Height of the best horizontal plane among up-facing points of the upper half (1-D RANSAC)."""
    heights = points[:, 1]
    candidates = rng.choice(heights, size=min(256, len(heights)), replace=False)
    support = np.abs(heights[None, :] - candidates[:, None]) <= threshold
    counts = support.sum(axis=1)
    best = int(np.argmax(counts))
    return float(np.mean(heights[support[best]]))


MODEL_ARRAYS = ("vertices", "faces", "face_normals", "face_areas", "top_centroid")
MODEL_SCALARS = (
    "scale",
    "height_m",
    "top_plane_height_m",
    "head_underside_m",
    "head_radius_m",
    "post_radius_m",
    "top_area_m2",
)


def load_bollard_model(config: BollardConfig) -> BollardModel:
    """Load the CAD mesh, scale it to the real bollard and measure its geometry.

    The result is kept in the artefact cache (:mod:`perception.cache`), keyed by the mesh file's content,
    the configuration values that shape the model (all of ``config`` but the per-frame ``seed`` and the
    mesh's name) and this module's source: a later run loads it instead of parsing and measuring the mesh
    again (about 0.5-0.9 s here)."""
    from perception.bollards import mesh_path
    from perception.cache import cached_arrays, file_digest, source_digest

    path = mesh_path(config)  # the configured bollard type's mesh
    if not path.exists():
        raise ModelError(f"the bollard mesh {path} does not exist")
    if not 0.05 <= config.scale <= 20.0:
        raise ModelError(f"bollard scale {config.scale} is not plausible (expected about 0.6-1.0)")
    try:
        mesh_digest = file_digest(path)
    except OSError as exc:
        raise ModelError(f"cannot read the bollard mesh {path}: {exc.strerror or exc}") from None
    settings = {k: v for k, v in dataclasses.asdict(config).items() if k not in ("seed", "mesh")}
    parts = {"mesh": mesh_digest, "config": settings, "code": source_digest([__file__])}

    def build() -> dict[str, np.ndarray]:
        model = measure_bollard_model(path, config)
        arrays = {name: getattr(model, name) for name in MODEL_ARRAYS}
        arrays.update({name: np.float64(getattr(model, name)) for name in MODEL_SCALARS})
        return arrays

    def valid(a: dict[str, np.ndarray]) -> bool:  # faces index the vertices: in range or rebuilt
        v, f = a["vertices"], a["faces"]
        n_f = len(f)
        shapes = v.ndim == 2 and v.shape[1] == 3 and f.shape == (n_f, 3) and a["face_normals"].shape == (n_f, 3)
        return bool(shapes and a["face_areas"].shape == (n_f,) and n_f > 0 and 0 <= f.min() and f.max() < len(v))

    arrays, _ = cached_arrays("bollard-model", parts, build, valid)
    return BollardModel(
        vertices=arrays["vertices"],
        faces=arrays["faces"],
        face_normals=arrays["face_normals"],
        face_areas=arrays["face_areas"],
        scale=float(arrays["scale"]),
        height_m=float(arrays["height_m"]),
        top_plane_height_m=float(arrays["top_plane_height_m"]),
        head_underside_m=float(arrays["head_underside_m"]),
        head_radius_m=float(arrays["head_radius_m"]),
        post_radius_m=float(arrays["post_radius_m"]),
        top_centroid=arrays["top_centroid"],
        top_area_m2=float(arrays["top_area_m2"]),
        source=str(path),
    )


def measure_bollard_model(path: Path, config: BollardConfig) -> BollardModel:
    """Read the mesh at ``path``, scale it to the real bollard and measure its geometry (no cache)."""
    v, f = read_obj(path)
    axis = "xyz".index(config.mesh_up_axis)
    if axis != 1:  # rotate so the mesh's up axis becomes +y
        perm = {0: [1, 0, 2], 2: [0, 2, 1]}[axis]
        v = v[:, perm]
        v[:, 0 if axis == 0 else 2] *= -1.0
    v = v * (config.mesh_unit_m * config.scale)
    v[:, 1] -= v[:, 1].min()

    tri = v[f]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(cross, axis=1)
    keep = norm > 1e-15
    f, tri, cross, norm = f[keep], tri[keep], cross[keep], norm[keep]
    normals = cross / norm[:, None]
    areas = 0.5 * norm
    centres = tri.mean(axis=1)
    height = float(v[:, 1].max())

    rng = np.random.default_rng(0)  # the model is measured the same whatever the detection seed
    # The head's top plane: RANSAC over up-facing surface samples in the upper half of the model.
    up_faces = (normals[:, 1] >= config.top_normal_min_cos) & (centres[:, 1] > 0.5 * height)
    if not up_faces.any():
        raise ModelError(f"the bollard mesh {path} has no up-facing surface in its upper half")
    model = BollardModel(v, f, normals, areas, config.scale, height, 0.0, 0.0, 0.0, 0.0, np.zeros(3), 0.0, str(path))
    up_pts, _ = model.sample(config.sample_spacing_m, rng, up_faces)
    top_plane = _ransac_top_plane(up_pts, config.plane_ransac_threshold_m, rng)

    # The head's underside: going down from the top plane, where the footprint shrinks to the post's.
    all_pts, _ = model.sample(config.sample_spacing_m, rng)
    slab = max(2 * config.sample_spacing_m, 0.01)
    levels = np.arange(top_plane, 0.0, -slab)
    width = np.zeros(len(levels))
    for i, y0 in enumerate(levels):
        s = all_pts[(all_pts[:, 1] <= y0) & (all_pts[:, 1] > y0 - slab), :][:, [0, 2]]
        if len(s):
            width[i] = np.ptp(s, axis=0).max()
    mid = (levels > 0.3 * height) & (levels < 0.6 * height)
    if not mid.any():
        raise ModelError(f"the bollard mesh {path} is too coarse to measure its post")
    post_w, head_w = float(np.median(width[mid])), float(width[: max(1, len(levels) // 4)].max())
    below = np.flatnonzero(width < post_w + 0.5 * (head_w - post_w))
    if head_w < 1.1 * post_w or len(below) == 0:
        raise ModelError(f"the bollard mesh {path} shows no head wider than its post")
    underside = float(levels[below[0]])

    top = up_faces & (centres[:, 1] >= underside + 0.5 * (top_plane - underside))
    top_c = (centres[top] * areas[top, None]).sum(0) / areas[top].sum()
    # Radii about the bollard's axis: the vertical through the top's centroid (where the eye is centred).
    r_axis = np.linalg.norm(v[:, [0, 2]] - top_c[[0, 2]], axis=1)
    head_r = float(r_axis[v[:, 1] >= underside].max())
    post_band = (v[:, 1] > 0.3 * height) & (v[:, 1] < underside)
    post_r = float(r_axis[post_band].max()) if post_band.any() else head_r
    # Put the origin under the head top's centroid so the bollard axis is the frame's y axis.
    shift = np.array([top_c[0], 0.0, top_c[2]])
    v = v - shift
    return BollardModel(
        vertices=v,
        faces=f,
        face_normals=normals,
        face_areas=areas,
        scale=config.scale,
        height_m=height,
        top_plane_height_m=top_plane,
        head_underside_m=underside,
        head_radius_m=head_r,
        post_radius_m=post_r,
        top_centroid=top_c - shift,
        top_area_m2=float(areas[top].sum()),
        source=str(path),
    )
