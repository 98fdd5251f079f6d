"""The controller link's part of ``python -m mooring.plan`` (the package :mod:`controller` does the work): the ``--rapid`` and ``--egm`` options.

``add_arguments`` declares them, ``config_from_args`` validates them before any work is done (a bad
endpoint is the CLI's exit 2), and ``deliver`` runs after a verified plan: it writes the RAPID module and/or
streams the plan over EGM, and returns what the JSON gains (``stream``) and the exit code when the link failed
(5) or the plan cannot be written as a program (4).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from clikit.exits import ExitCode
from clikit.outputs import OutputError, OutputFile
from configkit import ConfigError
from controller.errors import ControllerConfigError, RapidExportError

if TYPE_CHECKING:
    from controller.config import ControllerConfig

# The controller's modules (its configuration, which imports the arms' package and so Pinocchio; the RAPID
# writer; the EGM streamer with protobuf) are imported where they are used: a plain plan, without --rapid or
# --egm, does not load them before its set-up (docs/performance.md, "The one-shot set-up").


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """``--rapid OUT.mod`` and ``--egm [HOST:]PORT``."""
    ap.add_argument("--rapid", type=Path, metavar="OUT.mod", help="write the plan as a RAPID module (MoveAbsJ \\T)")
    ap.add_argument(
        "--egm",
        metavar="[HOST:]PORT",
        help="stream the plan to an ABB controller over EGM, listening on HOST (default: [controller] host, "
        "127.0.0.1) and PORT",
    )


def check_arguments(args: argparse.Namespace) -> None:
    """``--egm``'s syntax (``[HOST:]PORT``, an integer port in range), before any work; ``ConfigError``.
    Whether HOST may be bound is judged with the site's ``[controller]`` section (:func:`config_from_args`)."""
    if getattr(args, "egm", None):
        from controller.config import parse_endpoint

        _, port = parse_endpoint(args.egm, "127.0.0.1")
        if not 0 <= port <= 65535:
            raise ControllerConfigError("--egm", args.egm, "needs a port in [0, 65535]")


def config_from_args(
    args: argparse.Namespace, base: ControllerConfig | None = None, plan_dt_s: float | None = None
) -> ControllerConfig:
    """The site's controller settings (``base``; defaults when None) with ``--egm``'s endpoint applied;
    ``ConfigError`` when the result is not allowed (a host that is not loopback nor in allowed_hosts, or,
    for ``--egm``, a plan period ``plan_dt_s`` [s] other than the controller's cycle)."""
    from controller.config import ControllerConfig

    cfg = base if base is not None else ControllerConfig()
    if not getattr(args, "egm", None):
        return cfg
    cfg = cfg.with_endpoint(args.egm)
    if plan_dt_s is not None and abs(plan_dt_s - cfg.cycle_s) > 1e-9:
        raise ControllerConfigError(
            "controller.cycle_s",
            cfg.cycle_s,
            f"must equal planning.dt_s ({plan_dt_s:g} s) for --egm: one plan sample is streamed per controller cycle",
        )
    return cfg


@dataclass
class Delivery:
    """What ``deliver`` did: ``json`` entries for the output document, and a failure's exit code."""

    json: dict[str, Any] = field(default_factory=dict)
    code: int = 0
    message: str = ""


def _version() -> str:
    from importlib import metadata

    try:
        return metadata.version("mooring-stack")
    except metadata.PackageNotFoundError:
        return "unknown"


def deliver(
    args: argparse.Namespace, result: Any, pipeline: Any, cfg: ControllerConfig, rapid_out: OutputFile | None = None
) -> Delivery:
    """Write ``--rapid`` (through ``rapid_out``, the checked output file: atomically) and/or stream ``--egm``
    for a verified plan (nothing when there is none)."""
    from controller.supervision import StreamReport

    out = Delivery()
    if result.plan is None or result.plan.trajectory is None:
        if args.egm:  # the JSON still says that nothing was streamed, and why
            out.json["stream"] = StreamReport(reason="no verified plan to stream", fault="no_plan").to_json()
        return out
    robot, traj = pipeline.robot, result.plan.trajectory
    if robot.nq != 6 or not robot.name.startswith("abb"):
        out.code, out.message = (
            int(ExitCode.BAD_INPUT),
            (
                f"--rapid and --egm drive a six-axis ABB arm; the configured robot is {robot.name} with {robot.nq} joints"
            ),
        )
        return out
    if args.rapid:
        try:
            _write_rapid(rapid_out or OutputFile("--rapid", Path(args.rapid)), traj, robot, result, cfg)
        except RapidExportError as exc:
            out.code, out.message = int(ExitCode.NO_PLAN), f"no RAPID program within the bounds: {exc}"
            return out
        except OutputError as exc:
            out.code, out.message = int(ExitCode.BAD_INPUT), str(exc)
            return out
    if args.egm:
        return _stream(traj, robot, cfg, out, quiet=bool(getattr(args, "quiet", False)))
    return out


def _write_rapid(out: OutputFile, traj: Any, robot: Any, result: Any, cfg: ControllerConfig) -> None:
    from controller.rapid import plan_digest, write_program
    from controller.tool import tool_frame

    made_by = [
        f"Made by mooring-stack {_version()} (python -m mooring.plan --rapid, controller.rapid)",
        f"scene {result.scene}, method {result.method}, robot {robot.name}, plan sha256 "
        f"{plan_digest(traj.t, traj.q)}; tool {cfg.tool_name}: TCP {robot.tcp_frame} in {robot.tool_frame}",
    ]
    bounds = tuple(sorted({int(i) for span in traj.phases.values() for i in (span[0], span[1] - 1)}))
    program = write_program(traj.t, traj.q, traj.qd, traj.dt_s, tool_frame(robot), cfg, made_by, bounds)
    path = out.commit(program.text)
    print(
        f"rapid    {path}: the start + {len(program.knots) - 1} timed moves, path within {program.max_deviation_deg:.3f} deg of the plan "
        f"({program.max_timed_deviation_deg:.3f} deg in time), "
        f"shortest move {program.min_segment_s:.3f} s"
    )


def _stream(traj: Any, robot: Any, cfg: ControllerConfig, out: Delivery, quiet: bool) -> Delivery:
    from controller.setpoints import SetpointOutOfLimits, Setpoints
    from controller.streamer import EgmStreamer

    try:
        setpoints = Setpoints.from_trajectory(traj.q, traj.qd, traj.dt_s)
        setpoints.check_limits(np.degrees(robot.limits.q_min), np.degrees(robot.limits.q_max))
        streamer = EgmStreamer(setpoints, cfg)
    except (SetpointOutOfLimits, ValueError) as exc:
        out.code, out.message = int(ExitCode.NO_PLAN), str(exc)
        return out
    try:
        with streamer:
            host, port = streamer.address
            print(
                f"egm      listening on {host}:{port} for the controller (up to {cfg.first_message_timeout_s:g} s); "
                f"plan {traj.duration_s:.2f} s, {len(setpoints)} setpoints",
                flush=True,
            )
            report = streamer.run()
    except OSError as exc:
        out.code = int(ExitCode.LINK_FAILED)
        out.message = f"cannot listen on {cfg.host}:{cfg.port}: {exc.strerror or exc}"
        out.json["stream"] = {"ok": False, "reason": out.message, "cycles": 0}
        return out
    out.json["stream"] = report.to_json()
    if not quiet:
        period = report.to_json()["period_ms"]
        timing = "" if period["p50"] is None else f", period p50/p99 {period['p50']:.2f}/{period['p99']:.2f} ms"
        state = "OK" if report.ok else "FAILED"
        print(
            f"egm      {state}: {report.cycles} cycles, {report.samples_sent}/{report.samples_total} samples, "
            f"{report.lost_cycles} lost, {report.late_cycles} late, tracking <= "
            f"{report.max_tracking_error_deg:.3f} deg{timing}"
        )
    if not report.ok:
        out.code, out.message = int(ExitCode.LINK_FAILED), f"the controller link failed: {report.reason}"
    return out


__all__ = [
    "ConfigError",
    "ControllerConfigError",
    "Delivery",
    "check_arguments",
    "add_arguments",
    "config_from_args",
    "deliver",
]
