"""Where the eye's tracking error comes from: one simulated attempt's error against the true axis, split
along the loop's chain, per phase.

    python -m mooring.cell.tracking --sea-state hs:1.5 --seed 13

For the sample ``k`` commanded at ``t_k`` the loop aimed at the eye's target on the axis it predicted for
``t_k + lag`` (the lag it read); the arm got there at ``t_j``, ``j = k + lag / dt``. The eye's error against
the true axis at ``t_j`` is the sum of three parts, each taken across the true axis there:

- **prediction**: the predicted axis point at the eye's height minus the true one (perception's noise
  passed through the filter, and the filter's extrapolation over the measurement's age, the perception
  latency and the lag); split further into the **nowcast** (the filter's estimate for the cycle's own
  time ``t_k - dt`` against the truth then) and the **extrapolation** (the rest);
- **pursuit**: the commanded eye minus its target (the velocity servo's lag behind the moving target);
- **following**: where the arm was at ``t_j`` minus where it was commanded at ``t_k`` (the lag model's
  filter against the pure delay the loop assumes).

Beside them, the **rate error**: the velocity of the head top the loop fed forward (the tracker's, for
``t_k + lag``) minus the true one at ``t_j`` [mm/s]. A persistent one holds the pursuit off by about
``2 error / pursuit_omega_radps`` (``docs/sea.md``).

The truth is the simulator's: this is a diagnosis, the loop never sees it.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass

import numpy as np

from clikit.exits import ExitCode
from mooring.cell.config import replace
from mooring.cell.errors import CellError
from mooring.cell.evaluate import Judgement
from mooring.config import ConfigFileError
from mooring.pipeline import MooringPipeline

COMPONENTS = ("total", "prediction", "nowcast", "extrapolation", "pursuit", "following")


@dataclass(frozen=True)
class Decomposition:
    """Per sample ``k`` (commanded at ``t_s[k]``): its ``phase`` and the across-axis error vectors [m] of
    each of :data:`COMPONENTS` (``errors[name]`` (n, 3)), ``head_speed_mps`` the true head top's speed
    and ``head_accel_mps2`` its acceleration at the arm's time ``t_j``."""

    t_s: np.ndarray
    phase: np.ndarray
    errors: dict[str, np.ndarray]
    head_speed_mps: np.ndarray
    head_accel_mps2: np.ndarray
    p_target_base: np.ndarray | None = None  # the eye's target (n, 3) [m]
    p_eye_cmd_base: np.ndarray | None = None  # the commanded eye (n, 3) [m]
    up_true_base: np.ndarray | None = None  # the true axis at the arm's time (n, 3)
    v_error_mps: np.ndarray | None = None  # the fed-forward head velocity minus the true one (n, 3) [m/s]

    def rms_mm(self, name: str, phase: str) -> float:
        """The RMS [mm] of component ``name`` over the samples of ``phase`` (NaN without any)."""
        sel = self.phase == phase
        if not sel.any():
            return float("nan")
        e = self.errors[name][sel]
        return float(1e3 * np.sqrt(np.mean(np.sum(e**2, axis=1))))


def _across(v: np.ndarray, up: np.ndarray) -> np.ndarray:
    return v - np.einsum("ij,ij->i", v, up)[:, None] * up


def decompose(app: MooringPipeline, sea: str, seed: int, method: str = "3dfm") -> tuple[Decomposition, Judgement]:
    """Run the loop of ``sea`` and ``seed`` as the study does, recording each cycle's prediction, and split
    its tracking error (see the module doc). Returns the decomposition and the attempt's judgement."""
    from mooring.cell.attempts import judge_loop, motion_for, search_radius_m, sim_world, start_pose, tracker_for
    from mooring.cell.run import CellLoop, SimSource
    from mooring.cell.sea import resolve_sea_state
    from robots.batch_fk import frame_placements

    sea_motion = resolve_sea_state(sea, app.config.cell.vessel)
    loop = replace(app.config.cell.loop, frame_rate_hz=sea_motion.sensor_rate_hz)
    loop = replace(loop, search_radius_m=search_radius_m(sea_motion, app.cell.p_base_head_top))
    world = sim_world(app, motion_for(sea_motion, seed), loop, seed)
    n_frames = int(np.ceil((loop.timeout_s + 15.0) * loop.frame_rate_hz))
    q0 = start_pose(app, sea_motion)
    dt = loop.dt_s
    t_k, phase, target, now_p, now_up, now_t, v_fed = [], [], [], [], [], [], []
    tracker = tracker_for(app.config.cell.tracker, sea_motion)
    with CellLoop(app, SimSource(world.lidar, loop, n_frames), loop, tracker, method, q0) as cell:
        while (sample := cell.step()) is not None:
            tr = cell.tracker
            t_k.append(sample.t_s)
            phase.append(sample.phase)
            if tr.initialized:
                # the same prediction the step used: the tracker is unchanged since (fused before it)
                pred = tr.predict(sample.t_s + cell.lag.lag_s)
                target.append(pred.p_top_base + cell.placement.s[0] * pred.up_base)
                v_fed.append(pred.v_base)
                nc = tr.predict(sample.t_s - dt)
                now_p.append(nc.p_top_base)
                now_up.append(nc.up_base)
            else:
                target.append(np.full(3, np.nan))
                v_fed.append(np.full(3, np.nan))
                now_p.append(np.full(3, np.nan))
                now_up.append(np.array([0.0, 0.0, 1.0]))
            now_t.append(sample.t_s - dt)
        result = cell.result()
    result.truth = world.truth
    judgement = judge_loop(app, result)
    lag = float(np.median([v for _, v in result.lag_s])) if result.lag_s else 0.0
    shift = int(round(lag / dt))
    q_cmd = np.vstack([s.q for s in result.samples])
    q_act = np.vstack(result.q_actual[1:])
    n = len(q_cmd) - shift
    _, eye_cmd = frame_placements(app.robot, q_cmd[:n], app.robot.tcp_frame)
    _, eye_act = frame_placements(app.robot, q_act[shift : shift + n], app.robot.tcp_frame)
    t = np.array(t_k[:n])
    t_j = np.array(t_k[shift : shift + n])
    p_true, up_true = world.truth(t_j)
    P = np.array(target[:n])
    s_eye = np.einsum("ij,ij->i", P - p_true, up_true)  # the eye target's height on the true axis
    point_true = p_true + s_eye[:, None] * up_true
    pn, upn = np.array(now_p[:n]), np.array(now_up[:n])
    p_now, up_now = world.truth(np.array(now_t[:n]))
    h_now = np.einsum("ij,ij->i", P - pn, upn)  # nowcast at the same height above its own top
    nowcast = (pn + h_now[:, None] * upn) - (p_now + h_now[:, None] * up_now)
    errors = {
        "total": eye_act - p_true,
        "prediction": P - point_true,
        "nowcast": nowcast,
        "pursuit": eye_cmd - P,
        "following": eye_act - eye_cmd,
    }
    errors = {k: _across(v, up_true) for k, v in errors.items()}
    errors["extrapolation"] = errors["prediction"] - errors["nowcast"]
    h = 1e-3
    p_a, _ = world.truth(t_j - h)
    p_b, _ = world.truth(t_j + h)
    v_true = (p_b - p_a) / (2 * h)
    speed = np.linalg.norm(v_true, axis=1)
    accel = np.linalg.norm(p_b - 2 * p_true + p_a, axis=1) / h**2
    v_error = np.array(v_fed[:n]) - v_true
    return Decomposition(t, np.array(phase[:n]), errors, speed, accel, P, eye_cmd, up_true, v_error), judgement


def report(d: Decomposition, phases: tuple[str, ...] = ("approach", "hover", "descend", "release")) -> str:
    """A table: per phase, the RMS of each component [mm] and the true head's mean speed and acceleration."""
    head = (
        "| phase | samples | "
        + " | ".join(COMPONENTS)
        + " | rate error [mm/s] | head speed [m/s] | head accel [m/s^2] |"
    )
    lines = [head, "|" + "---|" * (len(COMPONENTS) + 5)]
    for ph in phases:
        sel = d.phase == ph
        if not sel.any():
            continue
        cells = " | ".join(f"{d.rms_mm(c, ph):.1f}" for c in COMPONENTS)
        rate = (
            "n/a" if d.v_error_mps is None else f"{1e3 * np.sqrt(np.mean(np.sum(d.v_error_mps[sel] ** 2, axis=1))):.0f}"
        )
        lines.append(
            f"| {ph} | {int(sel.sum())} | {cells} | {rate} | {d.head_speed_mps[sel].mean():.2f} "
            f"| {d.head_accel_mps2[sel].mean():.2f} |"
        )
    speed, accel = d.head_speed_mps.mean(), d.head_accel_mps2.mean()
    lines.append(f"(the whole attempt: head speed {speed:.2f} m/s, acceleration {accel:.2f} m/s^2)")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m mooring.cell.tracking", description=__doc__.split("\n")[0])
    p.add_argument("--sea-state", default="hs:1.5", help="calm | moderate | rough, or hs:HS[,TP]")
    p.add_argument("--seed", type=int, nargs="+", default=[0], help="one or more seeds")
    p.add_argument("--method", choices=("mfcm", "3dfm"), default="3dfm")
    p.add_argument("--config", default=None, help="site configuration (default config/mooring.toml)")
    args = p.parse_args(argv)
    try:
        app = MooringPipeline.from_config(args.config)
        for seed in args.seed:
            d, j = decompose(app, args.sea_state, seed, args.method)
            rms = "n/a" if j.tracking_rms_m is None else f"{1e3 * j.tracking_rms_m:.1f} mm"
            print(f"{args.sea_state} seed {seed}: placed {j.placed}, contact {j.contact}, tracking RMS {rms}")
            print(report(d))
    except (CellError, ConfigFileError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return int(ExitCode.BAD_INPUT)
    return 0


if __name__ == "__main__":
    sys.exit(main())
