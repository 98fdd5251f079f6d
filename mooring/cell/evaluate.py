"""Judging an attempt against the truth (the simulator's bollard): contact, miss distance, time to place.

The eye is a ring of inner radius r_e held perpendicular to the bollard's axis; the head a cylinder of
radius r_h from its top down to its underside (``head_depth_m``). While the eye's centre is level with
the head (height above the true top in ``[-head_depth, 0]``) its rim passes through the head when its
centre's distance d from the true axis lies between ``r_e - r_h`` and ``r_e + r_h`` (beyond, the whole
ring is beside the head: no contact; the arm's links are the collision checks' business). ``miss`` is that distance at the release sample: the
eye is placed when it is let go below the head's underside with ``miss < r_e - r_h``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from robots.batch_fk import frame_placements
from robots.robot import Robot


@dataclass(frozen=True)
class Judgement:
    """``contact``: the eye touched the head while held; ``min_clearance_m`` the smallest clearance
    ``r_e - r_h - d`` while level with the head, not wholly beside it, and held [m] (inf if never); ``miss_m`` the eye's distance from the true
    axis at release [m] (None if never released); ``time_to_place_s`` the release time [s]; ``placed``:
    released around the head without contact; ``tracking_rms_m``: the RMS of the eye's distance from the
    true moving axis over the tracked samples (the descent) [m], None without any."""

    contact: bool
    min_clearance_m: float
    miss_m: float | None
    release_height_m: float | None
    time_to_place_s: float | None
    placed: bool
    tracking_rms_m: float | None = None


def judge(
    robot: Robot,
    t_s: np.ndarray,
    q: np.ndarray,
    release_index: int | None,
    truth: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    eye_radius_m: float,
    head_radius_m: float,
    head_depth_m: float,
    tracked: np.ndarray | None = None,
) -> Judgement:
    """The attempt ``q`` (n, nq) [rad] at times ``t_s`` (n,) [s] against the true bollard ``truth(t)``;
    ``tracked`` (n,) bool: the samples over which the tracking error is taken."""
    _, p_eye = frame_placements(robot, q, robot.tcp_frame)
    return judge_eye(t_s, p_eye, release_index, truth, eye_radius_m, head_radius_m, head_depth_m, tracked)


def judge_eye(
    t_s: np.ndarray,
    p_eye: np.ndarray,
    release_index: int | None,
    truth: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    eye_radius_m: float,
    head_radius_m: float,
    head_depth_m: float,
    tracked: np.ndarray | None = None,
) -> Judgement:
    """:func:`judge` on the eye's centre ``p_eye`` (n, 3) [m] in the base frame at times ``t_s``."""
    held = slice(0, len(t_s) if release_index is None else release_index)
    p_top, up = truth(t_s[held])
    p_eye_held = p_eye[held]
    rel = p_eye_held - p_top
    h = np.einsum("ij,ij->i", rel, up)
    offset = np.linalg.norm(rel - h[:, None] * up, axis=1)
    level = (h >= -head_depth_m) & (h <= 0.0) & (offset < eye_radius_m + head_radius_m)
    clearance = eye_radius_m - head_radius_m - offset
    min_clearance = float(clearance[level].min()) if level.any() else float("inf")
    contact = bool(level.any() and min_clearance < 0.0)
    miss = height = None
    if release_index is not None:
        p, u = truth(t_s[release_index : release_index + 1])
        r = p_eye[release_index] - p[0]
        height = float(r @ u[0])
        miss = float(np.linalg.norm(r - height * u[0]))
    placed = (
        not contact
        and miss is not None
        and height is not None
        and miss < eye_radius_m - head_radius_m
        and height < -head_depth_m
    )
    t_place = None if release_index is None else float(t_s[release_index])
    rms = None
    if tracked is not None and np.any(tracked):
        p_t, u_t = truth(t_s[tracked])
        r_t = p_eye[tracked] - p_t
        across = r_t - np.einsum("ij,ij->i", r_t, u_t)[:, None] * u_t
        rms = float(np.sqrt(np.mean(np.sum(across**2, axis=1))))
    return Judgement(contact, min_clearance, miss, height, t_place, bool(placed), rms)
