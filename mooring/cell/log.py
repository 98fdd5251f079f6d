"""The ``--json`` log: the issue's fields and the arm's name.

``robot`` (the arm's name: the joints are its joints), ``outcome`` ("placed" | "aborted"), ``reason``,
``dt_s``, ``t`` [s] and ``q`` [rad] (the commanded joints at every 4 ms sample, the start state first),
``q_actual`` [rad] (where the arm was at the same samples: the controller's feedback, or the simulated arm
following with its lag), ``lag_estimate_s`` (the loop's readings of that lag: ``[t_s, lag_s]`` pairs),
``release_index`` (the sample at which the eye is let go, null if never), ``T_tool0_eye`` (4x4: the eye's
centre, z along its axis, in tool0), ``eye_inner_radius_m``, ``head_radius_m``, ``head_depth_m``, ``frames``
(per frame: its time, found, the estimate in the base frame, latency), ``warm_up_ms`` (a live sensor's:
the times of the simulated frames perception was warmed up on before the sensor was listened to, empty
otherwise), and for the simulator
``bollard_true`` with ``p_top_base`` and ``up_base`` at every sample.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from mooring.cell.run import RunResult
from mooring.pipeline import MooringPipeline
from perception.evaluation.jsonable import jsonable
from robots.kinematics import fk


def samples_t_q(result: RunResult) -> tuple[np.ndarray, np.ndarray]:
    """Times (n,) [s] and commanded joints (n, nq) [rad] of the log, the start state first."""
    t = np.array([0.0] + [s.t_s for s in result.samples])
    q = np.vstack([result.q_start[None, :]] + [s.q[None, :] for s in result.samples])
    return t, q


def samples_q_actual(result: RunResult) -> np.ndarray:
    """Where the arm was (n, nq) [rad] at the log's samples (fed back or simulated), the start state first;
    the commanded joints for a result that has none (a log from before the arm's lag was modelled)."""
    if len(result.q_actual) == len(result.samples) + 1:
        return np.vstack(result.q_actual)
    return samples_t_q(result)[1]


def T_tool0_eye(app: MooringPipeline) -> np.ndarray:
    """The eye's pose in the flange frame (4x4), configuration-independent."""
    r = app.robot
    return np.linalg.inv(fk(r, r.q_observe, r.tool_frame)) @ fk(r, r.q_observe, r.tcp_frame)


def run_log(
    app: MooringPipeline, result: RunResult, truth: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]] | None
) -> dict[str, Any]:
    t, q = samples_t_q(result)
    q_actual = samples_q_actual(result)
    bollard_true = None
    if truth is not None:
        p, up = truth(t)
        bollard_true = {"p_top_base": p.tolist(), "up_base": up.tolist()}
    return {
        "robot": app.robot.name,  # the arm the joints are for (logs before it was added have none)
        "outcome": result.outcome.outcome or "aborted",
        "reason": result.outcome.reason,
        "dt_s": result.dt_s,
        "t": t.tolist(),
        "q": q.tolist(),
        "q_actual": q_actual.tolist(),
        "lag_estimate_s": [list(v) for v in result.lag_s],
        "release_index": result.outcome.release_index,
        "T_tool0_eye": T_tool0_eye(app).tolist(),
        "eye_inner_radius_m": app.config.planning.eye_radius_m,
        "head_radius_m": app.geometry.head_radius_m,
        "head_depth_m": app.geometry.head_depth_m,
        "frames": [f.as_dict() for f in result.frames],
        "warm_up_ms": list(result.warm_up_ms),
        "bollard_true": bollard_true,
    }


def write_log(path: str | Path, log: dict[str, Any]) -> None:
    """Strict JSON (NaN/inf as null), parent folders created."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(jsonable(log), allow_nan=False))
