"""Trimmed point-to-plane ICP of a small scan cloud onto a fixed template (KD-tree built once)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from perception._kernels import LUT_DTYPE, icp_align, icp_align_many, template_residuals
from perception.errors import TemplateError

MAX_TEMPLATE_POINTS = int(np.iinfo(LUT_DTYPE).max) - 1  # the table's entries index the points (and one sentinel)


@dataclass(frozen=True)
class IcpResult:
    """``T`` maps source points into the target's frame (4x4); residuals are point-to-plane [m]."""

    T: np.ndarray
    rmse_m: float  # RMS point-to-plane residual of the inliers [m]
    fitness: float  # fraction of source points with a target point within the final distance
    n_inliers: int
    iterations: int


@dataclass(frozen=True)
class IcpBatch:
    """:meth:`TemplateMatcher.align_many`'s results, one row per start (as :class:`IcpResult`'s fields)."""

    T: np.ndarray  # (K, 4, 4): each start's result
    rmse_m: np.ndarray  # (K,) [m]
    fitness: np.ndarray  # (K,)
    n_inliers: np.ndarray  # (K,)
    iterations: np.ndarray  # (K,)

    def result(self, k: int) -> IcpResult:
        """Row ``k`` as an :class:`IcpResult`."""
        return IcpResult(
            T=self.T[k],
            rmse_m=float(self.rmse_m[k]),
            fitness=float(self.fitness[k]),
            n_inliers=int(self.n_inliers[k]),
            iterations=int(self.iterations[k]),
        )


def _small_motion(x: np.ndarray) -> np.ndarray:
    """4x4 transform of the small motion ``x = (rx, ry, rz, tx, ty, tz)`` (exact rotation, Rodrigues)."""
    w, t = x[:3], x[3:]
    th = float(np.linalg.norm(w))
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if th < 1e-12:
        R = np.eye(3) + K
    else:
        R = np.eye(3) + np.sin(th) / th * K + (1.0 - np.cos(th)) / th**2 * (K @ K)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def lookup_table(points: np.ndarray, cell_m: float, reach_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(origin [m], dims, lut)`` of the voxel lookup table of ``points`` (see :class:`TemplateMatcher`),
    from the artefact cache when it holds it (keyed by the points' bytes, the cell, the reach and this
    module's source; :mod:`perception.cache`), else built (a Euclidean distance transform of the grid:
    0.2-0.8 s for the CAD template) and stored."""
    from perception.cache import array_digest, cached_arrays, source_digest

    def build() -> dict[str, np.ndarray]:
        from scipy import ndimage  # only to build a table (about 0.3-0.5 s of import the cache saves)

        origin = points.min(axis=0) - reach_m
        dims = np.ceil((points.max(axis=0) + reach_m - origin) / cell_m).astype(np.int64) + 1
        # Nearest occupied voxel of every cell (Euclidean distance transform), then that voxel's point.
        ijk = np.floor((points - origin) / cell_m).astype(np.int64)
        occupied = np.zeros(tuple(dims), bool)
        occupied[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = True
        owner = np.full(tuple(dims), -1, np.int64)
        owner[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = np.arange(len(points))
        dist, (ni, nj, nk) = ndimage.distance_transform_edt(~occupied, return_indices=True)
        lut = owner[ni, nj, nk]
        lut[dist * cell_m > reach_m + cell_m] = len(points)
        lut[[0, -1], :, :] = lut[:, [0, -1], :] = lut[:, :, [0, -1]] = len(points)  # off-grid sentinel
        return {"origin": origin, "dims": dims, "lut": lut.astype(LUT_DTYPE).ravel()}

    parts = {
        "points": array_digest({"p": points}),
        "cell_m": cell_m,
        "reach_m": reach_m,
        "code": source_digest([__file__]),
    }

    def valid(a: dict[str, np.ndarray]) -> bool:  # the compiled lookups index with these: in range or rebuilt
        dims, lut = a["dims"], a["lut"]
        return (
            a["origin"].shape == (3,)
            and dims.shape == (3,)
            and bool((dims >= 2).all())
            and lut.dtype == LUT_DTYPE
            and lut.shape == (int(np.prod(dims)),)
            and int(lut.min()) >= 0
            and int(lut.max()) <= len(points)
        )

    arrays, _ = cached_arrays("template-lut", parts, build, valid)
    return arrays["origin"].astype(np.float64), arrays["dims"].astype(np.int64), arrays["lut"]


def _cache_line_rows(rows: np.ndarray) -> np.ndarray:
    """``rows`` (n, 6) as float64 rows of 8 (two zeros of padding) starting on a 64-byte boundary: each
    row one cache line (a 48-byte row straddles two lines every other row, and a looked-up neighbour then
    costs two fetches)."""
    n = len(rows)
    buf = np.zeros(n * 8 + 8)
    first = (-(buf.ctypes.data // 8)) % 8  # elements to the next 64-byte boundary (numpy aligns to 8 at least)
    out = buf[first : first + n * 8].reshape(n, 8)
    out[:, :6] = rows
    return out


class TemplateMatcher:
    """A target cloud with normals, ready for repeated point-to-plane ICP from many starts.

    Nearest neighbours come from a voxel lookup table built once: every cell of a ``cell_m`` grid
    around the template holds a template point of the nearest occupied cell (a Euclidean distance
    transform at build time), so a per-frame query is a floor and a gather. The looked-up point is within
    about one cell of the true nearest; point-to-plane residuals use its normal, which is what matters
    on a smooth surface. Distances are exact to the looked-up point.
    """

    def __init__(self, points: np.ndarray, normals: np.ndarray, cell_m: float = 0.004, reach_m: float = 0.06) -> None:
        if len(points) > MAX_TEMPLATE_POINTS:
            raise TemplateError(
                f"a template of {len(points)} points is more than the ICP's lookup table indexes "
                f"({MAX_TEMPLATE_POINTS}); sample the model or the calibration surface more coarsely"
            )
        self.points = np.ascontiguousarray(points, dtype=np.float64)
        self.normals = np.ascontiguousarray(normals, dtype=np.float64)
        self.cell_m = float(cell_m)
        self.origin, self.dims, lut = lookup_table(self.points, self.cell_m, float(reach_m))
        self.lut = lut
        self.strides = np.array([self.dims[1] * self.dims[2], self.dims[2], 1], dtype=np.int64)
        # A far-away sentinel point makes "no neighbour" fall out of the distance test for free.
        self.points_s = np.vstack([self.points, np.full((1, 3), 1e6)])
        self.normals_s = np.vstack([self.normals, np.zeros((1, 3))])
        self.packed = _cache_line_rows(np.hstack([self.points_s, self.normals_s]))  # rows x y z nx ny nz 0 0

    def lookup(self, p: np.ndarray) -> np.ndarray:
        """Index of the (approximately) nearest template point of each row of ``p``; ``len(points)`` if none."""
        ijk = ((p - self.origin) * (1.0 / self.cell_m)).astype(np.int64)
        np.clip(ijk, 0, self.dims - 1, out=ijk)
        return self.lut[ijk @ self.strides]

    def nearest(self, p: np.ndarray, max_dist: float) -> tuple[np.ndarray, np.ndarray]:
        """Distance [m] (inf beyond ``max_dist`` or off the grid) and index of the nearest template point."""
        idx = self.lookup(p)
        d = np.linalg.norm(p - self.points_s[idx], axis=1)
        d[d > max_dist] = np.inf
        return d, np.minimum(idx, len(self.points) - 1)

    def residuals(self, src: np.ndarray, T: np.ndarray, max_dist: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nearest-neighbour distance (inf beyond ``max_dist``), point-to-plane residual and target index of
        ``T @ src`` (one compiled pass)."""
        return template_residuals(
            src, T, self.packed, self.lut, self.origin, 1.0 / self.cell_m, self.dims, self.strides, float(max_dist)
        )

    def align(
        self,
        src: np.ndarray,
        T0: np.ndarray,
        max_dist: float,
        iterations: int,
        convergence_m: float = 1e-4,
        huber_m: float = 0.01,
    ) -> IcpResult:
        """Point-to-plane ICP with a Huber kernel [m], pairs farther than ``max_dist`` [m] left out.

        Stops after ``iterations`` or when a step moves less than ``convergence_m`` (and 1e-4 rad).
        """
        src = np.ascontiguousarray(src, dtype=np.float64)
        T, it, n_in, ss = icp_align(
            src,
            np.ascontiguousarray(T0, dtype=np.float64),
            self.packed,
            self.lut,
            self.origin,
            1.0 / self.cell_m,
            self.dims,
            self.strides,
            float(max_dist),
            int(iterations),
            float(huber_m),
            float(convergence_m),
        )
        rmse = float(np.sqrt(ss / n_in)) if n_in else float("inf")
        return IcpResult(T=T, rmse_m=rmse, fitness=n_in / max(len(src), 1), n_inliers=int(n_in), iterations=it)

    def align_many(
        self,
        src: np.ndarray,
        T0s: list[np.ndarray] | np.ndarray,
        max_dist: float,
        iterations: int,
        convergence_m: float = 1e-4,
        huber_m: float = 0.01,
    ) -> IcpBatch:
        """:meth:`align` of one source from each of several starts (``(K, 4, 4)``), in one compiled call (the
        same results, as one batch's arrays)."""
        src = np.ascontiguousarray(src, dtype=np.float64)
        if len(T0s) == 0:
            empty = np.zeros(0)
            return IcpBatch(np.zeros((0, 4, 4)), empty, empty, np.zeros(0, np.int64), np.zeros(0, np.int64))
        Ts, its, n_in, ss = icp_align_many(
            src,
            np.ascontiguousarray(np.array(T0s), dtype=np.float64),
            self.packed,
            self.lut,
            self.origin,
            1.0 / self.cell_m,
            self.dims,
            self.strides,
            float(max_dist),
            int(iterations),
            float(huber_m),
            float(convergence_m),
        )
        with np.errstate(divide="ignore", invalid="ignore"):  # a start without inliers: RMSE inf
            rmse = np.where(n_in > 0, np.sqrt(ss / n_in), np.inf)
        return IcpBatch(T=Ts, rmse_m=rmse, fitness=n_in / max(len(src), 1), n_inliers=n_in, iterations=its)
