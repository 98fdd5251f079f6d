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
class EyeSeen:
    """A rope eye around the bollard's post (:mod:`perception.occupants`), frame ``bollard`` (+y up the
    axis, ``y`` the height above the quay [m]).

    ``low_m``, ``high_m``: its lowest and highest point above the quay [m], its plane at its returns
    (``high_m`` is the top of the rope seen from the lidar; ``low_m`` the lowest seen surface, not the
    underside); ``tilt_deg``: its
    plane from the bollard's horizontal [deg]; ``sector_share``: the share of the 16 sectors about the
    axis its returns fall in; ``points_b`` (N, 3) its returns [m].
    """

    low_m: float
    high_m: float
    tilt_deg: float
    sector_share: float
    n_points: int
    points_b: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    normal_b: np.ndarray = field(default_factory=lambda: np.array([0.0, 1.0, 0.0]))  # its plane's normal (up)
    centroid_b: np.ndarray = field(default_factory=lambda: np.zeros(3))  # a point of its plane [m]
    spread_m: float = 0.0  # the returns' 75th-percentile distance from the plane [m] (range noise, tube)

    def top_within_m(self, radius_m: float) -> float:
        """The eye's top [m] above the quay within ``radius_m`` [m] of the bollard's axis (where another
        eye of that radius drops): its plane's height at its returns there plus ``spread_m`` (a margin for
        planning); ``high_m + spread_m`` when none of its returns is that close."""
        q = self.points_b
        near = np.hypot(q[:, 0], q[:, 2]) <= radius_m
        if not near.any():
            return self.high_m + self.spread_m
        along = (q[near] - self.centroid_b) @ self.normal_b
        on_plane_y = q[near, 1] - along * self.normal_b[1]
        return float(on_plane_y.max() + self.spread_m)


@dataclass(frozen=True)
class LineSeen:
    """A line leading away from the bollard, frame ``bollard`` [m]: from its seen end nearer the axis
    ``p_from_b`` to its farther one ``p_to_b``; ``direction_b`` unit, away from the bollard;
    ``rise_deg`` above the bollard's horizontal plane [deg]."""

    p_from_b: np.ndarray
    p_to_b: np.ndarray
    direction_b: np.ndarray
    rise_deg: float
    n_points: int


@dataclass(frozen=True)
class Occupants:
    """What is already on a found bollard: ``occupied`` when any eye or line is; ``T_lidar_bollard`` (4x4)
    the frame their coordinates are in (the detection's registration)."""

    occupied: bool
    eyes: tuple[EyeSeen, ...] = ()
    lines: tuple[LineSeen, ...] = ()
    T_lidar_bollard: np.ndarray | None = None

    @property
    def highest_eye_m(self) -> float | None:
        """The highest eye's top above the quay [m], None without an eye."""
        return max((e.high_m for e in self.eyes), default=None)

    def highest_eye_within_m(self, radius_m: float) -> float | None:
        """The highest eye's top [m] within ``radius_m`` [m] of the axis (:meth:`EyeSeen.top_within_m`)."""
        return max((e.top_within_m(radius_m) for e in self.eyes), default=None)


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
    T_lidar_model: np.ndarray | None = None  # (4, 4) that pose refined on the CAD model (the shape check's):
    #   the frame occupants are measured in (MFCM's calibration template holds the head's top only, and
    #   its axis strayed 2-6 deg from 3DFM's on scans 0 and 4: 3-5 cm in a height 0.5 m from the axis)
    points_lidar: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # top-surface points [m]
    n_points: int = 0
    fitness: float = 0.0  # fraction of template points with a scan point within the inlier distance
    rmse_m: float = float("nan")  # RMS of inlier residuals [m]
    top_coverage: float = 0.0  # fraction of the template's top surface with scan points on it
    paper_error_m: float = float("nan")  # Algorithm 1 step 11: |c - o_i| after alignment [m]
    sigma_m: float = float("nan")  # 1-sigma position uncertainty of p_lidar [m]
    timing_ms: dict = field(default_factory=dict)
    occupants: Occupants | None = None  # what is already on a found bollard (None: not looked for)
    thin_lidar: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # thin returns (rope) the search
    #   left out [m] (perception.thin), where perception.occupants looks for eyes and lines

    @property
    def occupied(self) -> bool | None:
        """Whether rope is already on the found bollard (None when nothing was found or not looked)."""
        return None if self.occupants is None else self.occupants.occupied
