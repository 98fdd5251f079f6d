"""What perception hands to the rest of the stack."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Template:
    """A bollard head-top template: the points ICP aligns to a scan, and the point it reports.

    ``points`` [m] (N, 3) in the template's own frame; ``centroid`` [m] is the reported reference point
    (the top surface's centroid) in that frame; ``normal`` the top plane's unit normal (the bollard's up
    axis). ``kind`` is ``"cad"`` (3DFM, from the CAD model) or ``"calibration"`` (MFCM, from a scan).
    """

    points: np.ndarray
    centroid: np.ndarray
    normal: np.ndarray
    kind: str
    normals: np.ndarray  # (N, 3) unit surface normals of ``points``
    top_mask: np.ndarray  # (N,) bool: the point lies on the top surface
    scale: float = 1.0
    source: str = ""
    meta: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Detection:
    """The result of one frame's bollard detection, in the lidar frame.

    When ``found`` is False, ``reason`` says why in one sentence and the geometric fields may hold the
    best rejected candidate (for display only; never to be moved to).
    """

    found: bool
    method: str
    reason: str | None = None
    p_lidar: np.ndarray | None = None  # (3,) top-surface centroid [m]
    normal_lidar: np.ndarray | None = None  # (3,) bollard up axis (top plane normal), unit
    T_lidar_template: np.ndarray | None = None  # (4, 4) template pose in the lidar frame
    points_lidar: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # top-surface points [m]
    n_points: int = 0
    fitness: float = 0.0  # fraction of template points with a scan point within the inlier distance
    rmse_m: float = float("nan")  # RMS of inlier residuals [m]
    top_coverage: float = 0.0  # fraction of the template's top surface with scan points on it
    paper_error_m: float = float("nan")  # Algorithm 1 step 11: |c - o_i| after alignment [m]
    sigma_m: float = float("nan")  # 1-sigma position uncertainty of p_lidar [m]
    timing_ms: dict = field(default_factory=dict)
