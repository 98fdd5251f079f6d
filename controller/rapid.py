"""Write a verified trajectory as a RAPID module for an IRC5/OmniCore controller.

The module holds the gripper's ``tooldata`` (TCP from the robot's configuration, load from
``ControllerConfig``) and ``PROC main()``: a first ``MoveAbsJ`` to the plan's start at a slow speed, then one
``MoveAbsJ ... \\T:=`` per knot (see :mod:`controller.knots`) so each move takes the plan's time,
fly-by zones between knots and ``fine`` on the last. Jointtargets are in degrees, with ``9E9`` for the six
unused external axes. The output depends only on its inputs (no date), so the same plan gives the same file.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from controller.config import ControllerConfig
from controller.knots import decimate, polyline_deviation, standstill_bounds

EXTERNAL_UNUSED = "[9E9,9E9,9E9,9E9,9E9,9E9]"
# Jointtargets are written to 1e-4 deg: the knots are chosen within the bound less this margin, so the
# module as written (each knot moved by at most sqrt(6) * 0.5e-4 deg) still holds the bound.
ROUNDING_MARGIN_DEG = 3e-4


@dataclass(frozen=True)
class ToolFrame:
    """The TCP in the flange frame tool0: ``xyz_m`` [m] and the rotation ``quat_wxyz`` (RAPID's q1..q4)."""

    xyz_m: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]


@dataclass(frozen=True)
class RapidProgram:
    """A written module and its figures: ``knots`` index the trajectory's samples."""

    text: str
    knots: np.ndarray
    max_deviation_deg: float  # largest sample distance from the knot polyline [deg]
    max_timed_deviation_deg: float  # largest sample distance from the constant-speed point at its time [deg]
    min_segment_s: float  # shortest knot-to-knot move [s]


def _num(v: float, digits: int = 4) -> str:
    """A RAPID num literal: fixed decimals, no '-0'."""
    text = f"{v:.{digits}f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def jointtarget(q_deg: np.ndarray) -> str:
    """``[[j1,...,j6],[9E9,...]]`` with joint angles [deg]."""
    return "[[" + ",".join(_num(float(v)) for v in q_deg) + "]," + EXTERNAL_UNUSED + "]"


def tooldata(tool: ToolFrame, cfg: ControllerConfig) -> str:
    """``[robhold, [[x,y,z] mm, [q1..q4]], [mass kg, [cog mm], [1,0,0,0], ix, iy, iz kgm2]]``."""
    xyz = ",".join(_num(1e3 * v, 2) for v in tool.xyz_m)
    quat = ",".join(_num(v, 6) for v in tool.quat_wxyz)
    cog = ",".join(_num(1e3 * v, 1) for v in cfg.tool_cog_m)
    inertia = ",".join(_num(v, 4) for v in cfg.tool_inertia_kgm2)
    return f"[TRUE,[[{xyz}],[{quat}]],[{_num(cfg.tool_mass_kg, 3)},[{cog}],[1,0,0,0],{inertia}]]"


def plan_digest(t: np.ndarray, q_rad: np.ndarray) -> str:
    """A short SHA-256 of the sampled trajectory (times [s] and joints [rad] rounded to 1e-9)."""
    data = np.round(np.column_stack([t, q_rad]), 9).astype("<f8").tobytes()
    return hashlib.sha256(data).hexdigest()[:16]


def write_program(
    t: np.ndarray,
    q_rad: np.ndarray,
    qd_rad_s: np.ndarray,
    dt_s: float,
    tool: ToolFrame,
    cfg: ControllerConfig,
    made_by: list[str],
    phase_bounds: tuple[int, ...] = (),
) -> RapidProgram:
    """The RAPID module for the trajectory ``t`` [s], ``q_rad`` (N, 6) [rad], ``qd_rad_s`` [rad/s].

    ``made_by`` are the comment lines that say what made it (tool, version, scene, plan digest);
    ``phase_bounds`` sample indices kept as knots (the plan's phase boundaries).
    """
    q_deg = np.degrees(q_rad)
    m = int(np.ceil(cfg.rapid_min_segment_s / dt_s - 1e-9))
    forced = [*phase_bounds, *standstill_bounds(np.degrees(qd_rad_s))]
    knots = decimate(q_deg, cfg.rapid_max_deviation_deg - ROUNDING_MARGIN_DEG, m, forced)
    deviation = float(polyline_deviation(q_deg, knots).max())
    timed = float(polyline_deviation(q_deg, knots, timed=True).max())
    durations = np.diff(t[knots])
    lines = [f"MODULE {cfg.module_name}"]
    lines += [f"    ! {line}" for line in made_by]
    lines += [
        f"    ! {len(t)} samples at {1e3 * dt_s:g} ms, {float(t[-1] - t[0]):.3f} s -> {len(knots)} knots, "
        f"shortest move {durations.min():.3f} s (minimum {cfg.rapid_min_segment_s:g} s)",
        f"    ! every sample within {deviation:.3f} deg of the knot path and {timed:.3f} deg of its point at the "
        f"sample's time (bound {cfg.rapid_max_deviation_deg:g} deg, joint space)",
        "    ! Joint angles [deg]; \\T is each move's time [s]; the first move goes to the plan's start.",
        f"    PERS tooldata {cfg.tool_name} := {tooldata(tool, cfg)};",
        "",
        "    PROC main()",
        f"        MoveAbsJ {jointtarget(q_deg[0])}, {cfg.rapid_start_speed}, fine, {cfg.tool_name};",
    ]
    for i, (k, T) in enumerate(zip(knots[1:], durations)):
        zone = "fine" if i == len(durations) - 1 else cfg.rapid_zone
        lines.append(
            f"        MoveAbsJ {jointtarget(q_deg[k])}, {cfg.rapid_speed}\\T:={_num(float(T), 3)}, {zone}, "
            f"{cfg.tool_name};"
        )
    lines += ["    ENDPROC", "ENDMODULE", ""]
    return RapidProgram(
        text="\n".join(lines),
        knots=knots,
        max_deviation_deg=deviation,
        max_timed_deviation_deg=timed,
        min_segment_s=float(durations.min()),
    )
