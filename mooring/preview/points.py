"""The scan as a point cloud for display: thinned evenly, colour-mapped by height or reflectivity."""

from __future__ import annotations

import matplotlib
import numpy as np

from mooring.preview.config import ScanStyle
from mooring.preview.errors import SceneError
from perception.scan import Scan


def thin_evenly(n: int, max_points: int) -> np.ndarray:
    """Indices of at most ``max_points`` of ``n`` items, evenly spread and in order (deterministic)."""
    if n <= max_points:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, max_points).round().astype(np.int64))


MIN_RANGE_POINTS = 10  # fewer points than this near the lidar: the colour range is taken over all


def colour_map(
    values: np.ndarray, colormap: str, clip_percentiles: tuple[float, float], range_mask: np.ndarray | None = None
) -> np.ndarray:
    """``(N, 3)`` RGB in [0, 1] of ``values`` through ``colormap``.

    The colour range is the given percentiles of the values selected by ``range_mask`` (all when None or
    when it selects too few); values outside it get the colormap's ends.
    """
    if len(values) == 0:
        return np.zeros((0, 3))
    basis = values if range_mask is None or range_mask.sum() < MIN_RANGE_POINTS else values[range_mask]
    lo, hi = np.percentile(basis, clip_percentiles)
    t = np.clip((values - lo) / (hi - lo), 0.0, 1.0) if hi > lo else np.full(len(values), 0.5)
    return np.asarray(matplotlib.colormaps[colormap](t))[:, :3]


def scan_values(scan: Scan, style: ScanStyle) -> tuple[np.ndarray, np.ndarray]:
    """The valid points ``p_lidar`` (N, 3) [m] of ``scan`` and the value each is coloured by.

    ``height``: the coordinate along ``style.height_axis_lidar`` [m]; ``reflectivity``: the scan's own
    field. ``SceneError`` if the scan has no such field or the style names another quantity.
    """
    valid = scan.valid
    p_lidar = scan.xyz[valid]
    if style.colour_by == "height":
        axis = np.asarray(style.height_axis_lidar, dtype=np.float64)
        return p_lidar, p_lidar @ (axis / np.linalg.norm(axis))
    if style.colour_by == "reflectivity":
        if "reflectivity" not in scan.field_names:
            raise SceneError(f"scan {scan.source}", "it has no 'reflectivity' field to colour by")
        return p_lidar, scan.image("reflectivity")[valid].astype(np.float64)
    raise SceneError("preview config [scan].colour_by", f"{style.colour_by!r} is neither 'height' nor 'reflectivity'")


def scan_cloud(scan: Scan, style: ScanStyle) -> tuple[np.ndarray, np.ndarray]:
    """The displayed cloud: ``p_lidar`` (M, 3) [m] and RGB (M, 3) in [0, 1], M <= ``style.max_points``.

    The colour range comes from the valid points within ``range_radius_m`` of the lidar, before thinning.
    """
    p_lidar, values = scan_values(scan, style)
    near = np.linalg.norm(p_lidar, axis=1) < style.range_radius_m
    rgb = colour_map(values, style.colormap, style.clip_percentiles, near)
    keep = thin_evenly(len(p_lidar), style.max_points)
    return p_lidar[keep], rgb[keep]
