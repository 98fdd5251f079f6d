"""The closed loop's log (``python -m mooring.cell --json``) read for the preview: checked key by key.

:func:`parse_log` turns the log's JSON object into a :class:`CellRun` of arrays, or refuses it with a
:class:`LogError` naming the key at fault (``q``, ``frames[3].estimate_p_top_base``, ...). :func:`check_robot`
refuses a log made by another arm than the one the preview draws. Logs written before the log named its
``robot`` are read too (the arm is then only checked by its number of joints).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from mooring.preview.errors import SceneError
from robots.robot import Robot

OUTCOMES = ("placed", "aborted")
REQUIRED = (
    "outcome", "dt_s", "t", "q", "release_index", "T_tool0_eye", "eye_inner_radius_m", "head_radius_m",
    "head_depth_m", "frames",
)  # fmt: skip


class LogError(SceneError):
    """A closed-loop log that cannot be drawn; ``key`` names the field at fault (also as ``what``)."""

    def __init__(self, key: str, message: str) -> None:
        self.key = self.what = key
        Exception.__init__(self, f"the log's {key!r} {message}")


@dataclass(frozen=True)
class CellRun:
    """One closed-loop run, as the log says it went (base frame, which moves with the ship).

    ``t_s`` (n,) [s] and ``q`` (n, nq) [rad]: the commanded samples, the start first; ``release_index``: the
    sample at which the eye is let go (None: held throughout); ``T_tool0_eye`` (4, 4): the eye's centre, z
    along its axis, in the flange frame. ``p_top_base``, ``up_base`` (n, 3): the true head top on the axis
    [m] and the axis at every sample (simulator), else None. ``n_frames`` frames, the bollard found in
    ``n_found``; ``meas_t_s`` (m,) [s], ``p_meas_base`` (m, 3) [m] and ``up_meas_base`` (m, 3): the frames'
    measurements (time, head top, axis); ``est_t_s`` (e,) [s] and ``p_est_base`` (e, 3) [m]: the filter's
    estimate after fusing each (a measurement still pending at the run's end has none).
    """

    robot: str | None
    outcome: str
    reason: str | None
    dt_s: float
    t_s: np.ndarray
    q: np.ndarray
    release_index: int | None
    T_tool0_eye: np.ndarray
    eye_inner_radius_m: float
    head_radius_m: float
    head_depth_m: float
    n_frames: int
    n_found: int
    meas_t_s: np.ndarray
    p_meas_base: np.ndarray
    up_meas_base: np.ndarray
    est_t_s: np.ndarray
    p_est_base: np.ndarray
    p_top_base: np.ndarray | None = None
    up_base: np.ndarray | None = None

    @property
    def has_truth(self) -> bool:
        return self.p_top_base is not None


def _array(value: Any, key: str, shape: tuple[int | None, ...]) -> np.ndarray:
    """``value`` as a finite float array of ``shape`` (None: any length), else ``LogError(key)``."""
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise LogError(key, "is not an array of numbers") from None
    if a.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, a.shape)):
        want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        raise LogError(key, f"has shape {a.shape}, not {want}")
    if not np.all(np.isfinite(a)):
        raise LogError(key, "has a value that is not a finite number")
    return a


def _positive(doc: Mapping[str, Any], key: str) -> float:
    value = doc[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise LogError(key, f"is {value!r}, not a positive number")
    return float(value)


@dataclass(frozen=True)
class _Frames:
    n: int
    n_found: int
    meas_t_s: np.ndarray
    p_meas_base: np.ndarray
    up_meas_base: np.ndarray
    est_t_s: np.ndarray
    p_est_base: np.ndarray


def _rows(rows: list[np.ndarray]) -> np.ndarray:
    return np.array(rows, dtype=np.float64).reshape(-1, 3)


def _frames(value: Any) -> _Frames:
    """The frames' measurements and estimates, where given (a frame found at the run's end may have neither:
    its measurement was not yet available, so not fused)."""
    if not isinstance(value, list):
        raise LogError("frames", f"is a {type(value).__name__}, not a list")
    n_found, meas_t, meas, up, est_t, est = 0, [], [], [], [], []
    for k, frame in enumerate(value):
        key = f"frames[{k}]"
        if not isinstance(frame, Mapping):
            raise LogError(key, f"is a {type(frame).__name__}, not an object")
        if "found" not in frame or not isinstance(frame["found"], bool):
            raise LogError(f"{key}.found", f"is {frame.get('found')!r}, not true or false")
        n_found += frame["found"]
        given = {name: frame.get(name) is not None for name in ("t_s", "p_top_base", "up_base", "estimate_p_top_base")}
        if not any(given.values()):
            continue
        for name in ("t_s", "p_top_base", "up_base"):  # a measurement comes whole
            if not given[name]:
                raise LogError(f"{key}.{name}", "is missing in a frame with a measurement")
        t = _array(frame["t_s"], f"{key}.t_s", ())
        meas_t.append(t)
        meas.append(_array(frame["p_top_base"], f"{key}.p_top_base", (3,)))
        up.append(_array(frame["up_base"], f"{key}.up_base", (3,)))
        if given["estimate_p_top_base"]:
            est_t.append(t)
            est.append(_array(frame["estimate_p_top_base"], f"{key}.estimate_p_top_base", (3,)))
    return _Frames(
        len(value), n_found, np.array(meas_t, dtype=np.float64), _rows(meas), _rows(up),
        np.array(est_t, dtype=np.float64), _rows(est),
    )  # fmt: skip


def parse_log(doc: Any) -> CellRun:
    """The log ``doc`` (the JSON object :func:`mooring.cell.log.run_log` makes) checked; ``LogError`` naming
    the first key that is missing or wrong."""
    if not isinstance(doc, Mapping):
        raise LogError("(top level)", f"is a JSON {type(doc).__name__}, not an object: not a mooring.cell log")
    for key in REQUIRED:
        if key not in doc:
            raise LogError(key, "is missing: not a mooring.cell log")
    outcome = doc["outcome"]
    if outcome not in OUTCOMES:
        raise LogError("outcome", f"is {outcome!r}, not one of {', '.join(OUTCOMES)}")
    reason = doc.get("reason")
    if reason is not None and not isinstance(reason, str):
        raise LogError("reason", f"is {reason!r}, not a string or null")
    robot = doc.get("robot")
    if robot is not None and (not isinstance(robot, str) or not robot):
        raise LogError("robot", f"is {robot!r}, not an arm's name")
    dt_s = _positive(doc, "dt_s")
    t_s = _array(doc["t"], "t", (None,))
    if len(t_s) == 0:
        raise LogError("t", "is empty: the run has no samples")
    if np.any(np.diff(t_s) <= 0):
        raise LogError("t", f"does not increase (at sample {int(np.argmax(np.diff(t_s) <= 0)) + 1})")
    q = _array(doc["q"], "q", (len(t_s), None))
    ri = doc["release_index"]
    if ri is not None and (isinstance(ri, bool) or not isinstance(ri, int) or not 0 <= ri < len(t_s)):
        raise LogError("release_index", f"is {ri!r}, not null or a sample index in [0, {len(t_s)})")
    T = _array(doc["T_tool0_eye"], "T_tool0_eye", (4, 4))
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0]) or not np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-6):
        raise LogError("T_tool0_eye", "is not a rigid transform")
    frames = _frames(doc["frames"])
    p_top = up_true = None
    truth = doc.get("bollard_true")
    if truth is not None:
        if not isinstance(truth, Mapping):
            raise LogError("bollard_true", f"is a {type(truth).__name__}, not an object or null")
        for name in ("p_top_base", "up_base"):
            if name not in truth:
                raise LogError(f"bollard_true.{name}", "is missing")
        p_top = _array(truth["p_top_base"], "bollard_true.p_top_base", (len(t_s), 3))
        up_true = _array(truth["up_base"], "bollard_true.up_base", (len(t_s), 3))
        norms = np.linalg.norm(up_true, axis=1)
        if np.any(np.abs(norms - 1.0) > 1e-3):
            raise LogError("bollard_true.up_base", f"has an axis of length {norms[np.argmax(np.abs(norms - 1))]:.4g}")
    return CellRun(
        robot=robot, outcome=outcome, reason=reason, dt_s=dt_s, t_s=t_s, q=q, release_index=ri, T_tool0_eye=T,
        eye_inner_radius_m=_positive(doc, "eye_inner_radius_m"), head_radius_m=_positive(doc, "head_radius_m"),
        head_depth_m=_positive(doc, "head_depth_m"), n_frames=frames.n, n_found=frames.n_found,
        meas_t_s=frames.meas_t_s, p_meas_base=frames.p_meas_base, up_meas_base=frames.up_meas_base,
        est_t_s=frames.est_t_s, p_est_base=frames.p_est_base, p_top_base=p_top, up_base=up_true,
    )  # fmt: skip


def check_robot(run: CellRun, robot: Robot) -> None:
    """``LogError`` if the log was made by another arm than ``robot`` (by name, or by its joint count)."""
    if run.robot is not None and run.robot != robot.name:
        raise LogError("robot", f"is {run.robot!r}, but the preview is for {robot.name!r} (give --robot {run.robot})")
    if run.q.shape[1] != robot.nq:
        raise LogError("q", f"has {run.q.shape[1]} joints per sample, but robot {robot.name!r} has {robot.nq}")
    q_min, q_max = np.asarray(robot.limits.q_min, dtype=np.float64), np.asarray(robot.limits.q_max, dtype=np.float64)
    outside = (run.q < q_min - 1e-9) | (run.q > q_max + 1e-9)
    if outside.any():
        k, j = (int(v[0]) for v in np.nonzero(outside))
        name = robot.joint_names[j]
        raise LogError("q", f"sample {k} has joint {name} = {run.q[k, j]:.4f} rad outside {robot.name!r}'s limits")
