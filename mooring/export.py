"""The planned trajectory in the forms other tools read: JSON samples, a CSV table, a ROS JointTrajectory.

- :func:`trajectory_samples`: the JSON contract's per-sample arrays (``t`` [s], ``q`` [rad], ``qd`` [rad/s],
  ``qdd`` [rad/s^2]) and the phases, both as sample ranges and as a named timeline with times [s];
- :func:`trajectory_csv` / :func:`write_trajectory_csv`: one row per sample, a header whose names carry the units, a ``phase`` column;
- :func:`joint_trajectory`: a ``trajectory_msgs/msg/JointTrajectory`` as a JSON-ready dict (``header``,
  ``joint_names``, ``points`` with ``positions``, ``velocities``, ``accelerations``, ``effort`` and
  ``time_from_start`` as ``{sec, nanosec}``), e.g. for ``ros2 topic pub`` or a ``FollowJointTrajectory`` goal.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

import numpy as np

from planning.types import Trajectory

DECIMALS = 9  # JSON/CSV rounding of joint values [rad, rad/s, rad/s^2]: far below any controller's resolution
NS_PER_S = 1_000_000_000


def phase_of_samples(trajectory: Trajectory) -> list[str]:
    """The phase name of every sample (``""`` for a sample no phase covers)."""
    names = [""] * len(trajectory.t)
    for name, (start, stop) in trajectory.phases.items():
        names[start:stop] = [name] * (stop - start)
    return names


def phase_timeline(trajectory: Trajectory) -> list[dict[str, Any]]:
    """The phases in time order: ``name``, sample range ``start``..``stop`` (stop exclusive), and the times
    of their first and last samples ``t_start_s``, ``t_end_s`` [s]."""
    t = trajectory.t
    rows = []
    for name, (start, stop) in sorted(trajectory.phases.items(), key=lambda item: item[1][0]):
        if stop <= start:
            continue
        rows.append(
            {"name": name, "start": int(start), "stop": int(stop), "t_start_s": float(t[start]), "t_end_s": float(t[stop - 1])}
        )  # fmt: skip
    return rows


SAMPLES = ("q", "full")  # --json-samples: positions only (the default) or positions, velocities, accelerations


def trajectory_samples(trajectory: Trajectory, samples: str = "full") -> dict[str, Any]:
    """The JSON contract's sample arrays and phases of ``trajectory`` (plain lists).

    ``samples="q"`` keeps every sample's time and joint positions (what the plan's readers use: the RAPID
    check, the controller simulator's start, a comparison with what was streamed) and writes ``qd`` and
    ``qdd`` as null: a few seconds' plan is then about a quarter of the size. ``"full"`` writes them too
    (``mooring.plan --json-samples full``; ``--csv`` and ``--joint-trajectory`` always carry them)."""
    if samples not in SAMPLES:
        raise ValueError(f"samples must be one of {SAMPLES}, not {samples!r}")
    full = samples == "full"
    return {
        "t": [float(v) for v in trajectory.t],
        "q": np.round(trajectory.q, DECIMALS).tolist(),
        "qd": np.round(trajectory.qd, DECIMALS).tolist() if full else None,
        "qdd": np.round(trajectory.qdd, DECIMALS).tolist() if full else None,
        "samples": samples,
        "phases": {k: [int(v[0]), int(v[1])] for k, v in trajectory.phases.items()},
        "phase_timeline": phase_timeline(trajectory),
    }


def dumps_rows(doc: Any, indent: int = 1) -> str:
    """``json.dumps(doc, indent=indent)``, but every list of numbers (a sample row, a vector) on one line:
    the same JSON value, without one line per number (a 5 s plan's samples: 2.5x smaller as text)."""
    import json
    import re

    rows: list[str] = []

    def fold(value: Any) -> Any:
        if isinstance(value, dict):
            return {k: fold(v) for k, v in value.items()}
        if isinstance(value, list):
            if value and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
                rows.append(json.dumps(value, separators=(",", ":"), allow_nan=False))
                return f"\u0000row{len(rows) - 1}\u0000"  # a string no document holds (a NUL each side)
            return [fold(v) for v in value]
        return value

    text = json.dumps(fold(doc), indent=indent, allow_nan=False)
    return re.sub(r'"\\u0000row(\d+)\\u0000"', lambda m: rows[int(m.group(1))], text)


def csv_header(joint_names: tuple[str, ...] | list[str]) -> list[str]:
    """Column names with their units: ``t_s``, ``phase``, ``q_<joint>_rad``, ``qd_<joint>_rad_per_s``,
    ``qdd_<joint>_rad_per_s2``."""
    return (
        ["t_s", "phase"]
        + [f"q_{n}_rad" for n in joint_names]
        + [f"qd_{n}_rad_per_s" for n in joint_names]
        + [f"qdd_{n}_rad_per_s2" for n in joint_names]
    )


def trajectory_csv(trajectory: Trajectory) -> str:
    """The trajectory as CSV text, one row per sample: time [s], phase, q [rad], qd [rad/s], qdd [rad/s^2]
    of every joint, under a header whose names carry the units (:func:`csv_header`)."""
    buffer = io.StringIO(newline="")
    writer = csv.writer(buffer)
    writer.writerow(csv_header(trajectory.joint_names))
    values = np.column_stack([trajectory.q, trajectory.qd, trajectory.qdd])
    for t, phase, row in zip(trajectory.t, phase_of_samples(trajectory), values):
        writer.writerow([f"{t:.9g}", phase] + [f"{v:.9g}" for v in row])
    return buffer.getvalue()


def write_trajectory_csv(path: Path, trajectory: Trajectory) -> Path:
    """:func:`trajectory_csv` written to ``path`` (its folder made if needed); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(trajectory_csv(trajectory), newline="")
    return path


def duration_msg(t_s: float) -> dict[str, int]:
    """``builtin_interfaces/Duration`` of ``t_s`` [s] >= 0: whole seconds and nanoseconds (< 1e9)."""
    if not (t_s >= 0.0 and np.isfinite(t_s)):
        raise ValueError(f"time_from_start must be finite and not negative, got {t_s!r} s")
    sec, nanosec = divmod(int(round(t_s * NS_PER_S)), NS_PER_S)
    return {"sec": int(sec), "nanosec": int(nanosec)}


def joint_trajectory(trajectory: Trajectory, frame_id: str = "") -> dict[str, Any]:
    """``trajectory_msgs/msg/JointTrajectory`` of ``trajectory`` as nested dicts (``header.stamp`` zero: start
    when received)."""
    q, qd, qdd = (np.round(a, DECIMALS) for a in (trajectory.q, trajectory.qd, trajectory.qdd))
    points = [
        {
            "positions": q[k].tolist(),
            "velocities": qd[k].tolist(),
            "accelerations": qdd[k].tolist(),
            "effort": [],
            "time_from_start": duration_msg(float(trajectory.t[k])),
        }
        for k in range(len(trajectory.t))
    ]
    return {
        "header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": frame_id},
        "joint_names": list(trajectory.joint_names),
        "points": points,
    }
