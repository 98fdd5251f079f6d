"""The organised lidar frame: one 64x1024 range image with all of its fields."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np


def field_names(dtype: np.dtype) -> tuple[str, ...]:
    """The field names of a structured point type (``TypeError`` for a plain dtype, which has none)."""
    if dtype.names is None:
        raise TypeError(f"a point type has named fields, not {dtype}")
    return dtype.names


def ring_shifts(pixel_shift: tuple[int, ...], height: int) -> np.ndarray:
    """(height,) int64: each ring's column shift of a staggered image, ``pixel_shift`` cycled over the
    rings (``np.resize``'s cycle, made once per stagger and height; a copy each call)."""
    return _ring_shifts(tuple(pixel_shift), int(height)).copy()


@lru_cache(maxsize=16)
def _ring_shifts(pixel_shift: tuple[int, ...], height: int) -> np.ndarray:
    shift = np.resize(np.asarray(pixel_shift, np.int64), height)
    shift.setflags(write=False)
    return shift


@dataclass(frozen=True)
class Scan:
    """An organised lidar scan, as read from a PCD file.

    ``points`` is a structured array in the file's own order (every field, original types), so a scan
    can be written back unchanged. ``order`` says how that flat order maps onto the ``height x width``
    range image: ``"column-major"`` (Ouster PCDs of this dataset: consecutive points are rings 0..63 of
    one column) or ``"row-major"`` (PCL's convention: consecutive points run along a ring).

    Images returned by :meth:`image` are indexed ``[ring, column]``. Coordinates are in the lidar's
    own frame (``lidar``), metres.
    """

    points: np.ndarray
    width: int
    height: int
    order: str = "column-major"
    source: str = "<memory>"
    viewpoint: tuple[float, ...] = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.order not in ("column-major", "row-major"):
            raise ValueError(f"order must be 'column-major' or 'row-major', not {self.order!r}")
        if self.points.shape != (self.width * self.height,):
            raise ValueError(
                f"{self.source}: {self.points.shape[0]} points do not fill a {self.height}x{self.width} image"
            )

    @property
    def field_names(self) -> tuple[str, ...]:
        return tuple(self.points.dtype.names or ())

    def image(self, name: str) -> np.ndarray:
        """Field ``name`` as a ``(height, width)`` image indexed ``[ring, column]`` (a view when possible)."""
        flat = self.points[name]
        if self.order == "column-major":
            return flat.reshape(self.width, self.height).T
        return flat.reshape(self.height, self.width)

    @property
    def xyz(self) -> np.ndarray:
        """``(height, width, 3)`` float64 image of point coordinates in the lidar frame [m]."""
        if "xyz" not in self._cache:
            self._cache["xyz"] = np.stack([self.image("x"), self.image("y"), self.image("z")], axis=-1).astype(
                np.float64
            )
        return self._cache["xyz"]

    def flat_xyz32(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The coordinate fields [m] in file order as contiguous float32 arrays (converted once per scan;
        an integer field is its value in metres, doubles are rounded)."""
        if "xyz32" not in self._cache:
            self._cache["xyz32"] = tuple(np.ascontiguousarray(self.points[c], dtype=np.float32) for c in "xyz")
        out: tuple[np.ndarray, np.ndarray, np.ndarray] = self._cache["xyz32"]
        return out

    @property
    def valid(self) -> np.ndarray:
        """``(height, width)`` mask of real returns (finite and not the ``0 0 0`` no-return marker)."""
        if "valid" not in self._cache:
            p = self.xyz
            self._cache["valid"] = np.isfinite(p).all(axis=-1) & (np.abs(p).sum(axis=-1) > 0.0)
        return self._cache["valid"]

    def points_xyz(self) -> np.ndarray:
        """``(N, 3)`` coordinates of the valid points [m], ring-major order."""
        return self.xyz[self.valid]

    @staticmethod
    def from_xyz_image(xyz: np.ndarray, extra: dict[str, np.ndarray] | None = None, source: str = "<memory>") -> Scan:
        """Build a column-major scan from a ``(height, width, 3)`` image (and optional ``(h, w)`` fields).

        No-returns are marked by NaN or ``0 0 0`` in ``xyz``; they are stored as ``0 0 0``.
        """
        h, w, _ = xyz.shape
        xyz = np.where(np.isfinite(xyz), xyz, 0.0)
        extra = extra or {}
        dtype = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")] + [(k, np.asarray(v).dtype.str) for k, v in extra.items()]
        pts = np.zeros(h * w, dtype=dtype)
        for i, k in enumerate("xyz"):
            pts[k] = xyz[..., i].T.reshape(-1)
        for k, v in extra.items():
            pts[k] = np.asarray(v).T.reshape(-1)
        return Scan(points=pts, width=w, height=h, order="column-major", source=source)
