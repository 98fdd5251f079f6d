"""``python -m mooring.plan SCENE.pcd``: find the bollard in a scan and plan the rope placement.

A thin shell over :class:`mooring.pipeline.MooringPipeline`: parse the arguments, read the scan, run the
pipeline, print a summary, write the JSON contract (``--json``) and the trajectory table (``--csv``),
and exit with a code that says what happened (see :class:`clikit.exits.ExitCode`):

    0 a verified plan was made        2 unreadable or invalid input (scan, joints, configuration, outputs)
    3 no bollard in the scan          4 the bollard was found but no safe plan exists
    5 the controller link failed or refused (``--egm``; see :mod:`controller`)
    130 interrupted (Ctrl-C) before a result was made

Every refusal is one line on stderr, ``error: <sentence>``; no traceback. The output paths are checked
before any work and written atomically (:mod:`clikit.outputs`).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from clikit import interrupt
from clikit.exits import ExitCode
from clikit.outputs import OutputError, Outputs
from mooring import controller_link as controller_cli
from mooring.export import SAMPLES, dumps_rows, joint_trajectory, trajectory_csv, trajectory_samples
from mooring.joints_csv import JOINTS_FILE, JointsFileError, parse_joint_text, read_joints_csv
from perception.evaluation.jsonable import jsonable
from perception.io import InputFileError, clip, read_regular_file

MAX_JOINTS_FILE_BYTES = 1024 * 1024  # cap on a joints.csv [bytes] (the bundled one: under 2 kB)
MAX_CONFIG_BYTES = 1024 * 1024  # cap on the --config file [bytes]
MAX_ARGUMENT_CHARS = 4096  # cap on one command-line argument [characters]
MAX_MESSAGE_CHARS = 500  # an error line is clipped to this many characters
NEGATIVE_VALUE = re.compile(r"-[0-9.]")  # "-0.8,0.3,...": a value, not an option
OPTIONS_WITH_NUMBERS = ("--joints",)

EMPTY_SAMPLES: dict[str, Any] = {"t": [], "q": [], "qd": [], "qdd": [], "phases": {}, "phase_timeline": []}
JSON_SAMPLES_DEFAULT = "q"  # the plan's samples in --json: positions (every sample); "full" adds qd, qdd


class InputError(ValueError):
    """Invalid command-line input (names the argument)."""


class UsageError(InputError):
    """The command line does not parse (argparse's message)."""


def parse_joints(text: str, n: int | None) -> np.ndarray:
    """``--joints``: see :func:`mooring.joints_csv.parse_joint_text` (the one parser); :class:`InputError`."""
    try:
        return parse_joint_text(text, n, "--joints")
    except ValueError as exc:
        raise InputError(str(exc)) from None


def result_json(
    result: Any, pipeline: Any, timing_ms: dict[str, float], samples: str = JSON_SAMPLES_DEFAULT
) -> dict[str, Any]:
    """The output contract (see the README): scene, method, bollard, plan, timing_ms. ``samples``: the
    plan's per-sample arrays, ``"q"`` (times and positions of every sample; ``qd``, ``qdd`` null) or
    ``"full"`` (:func:`mooring.export.trajectory_samples`)."""
    det = result.detection
    vec = lambda a: None if a is None else [float(v) for v in np.asarray(a).reshape(-1)]  # noqa: E731
    bollard = {
        "found": bool(det.found),
        "p_lidar": vec(det.p_lidar) if det.found else None,
        "p_base": vec(result.target.p_base) if result.target else None,
        "n_points": int(det.n_points),
        "fitness": float(det.fitness),
        "reason": det.reason,
        "normal_lidar": vec(det.normal_lidar) if det.found else None,
        "up_base": vec(result.target.up_base) if result.target else None,
        "rmse_m": float(det.rmse_m) if det.found else None,
        "sigma_m": float(det.sigma_m) if det.found else None,
        "paper_error_m": float(det.paper_error_m) if det.found else None,
        "occupied": det.occupied if det.found else None,
        "occupants": occupants_json(det, result.target.T_base_lidar) if result.target else None,
    }
    plan = result.plan
    traj = plan.trajectory if plan else None
    cfg = pipeline.config.planning
    plan_json = {
        "ok": plan is not None,
        "reason": (
            str(result.plan_error) if result.plan_error else None if plan else "no plan: the bollard was not found"
        ),
        "error": type(result.plan_error).__name__ if result.plan_error else None,
        "duration_s": float(traj.duration_s) if traj else 0.0,
        "dt_s": float(traj.dt_s) if traj else float(cfg.dt_s),
        "joint_names": list(pipeline.robot.joint_names),
        **(trajectory_samples(traj, samples) if traj else EMPTY_SAMPLES),  # t, q, qd, qdd, phases, phase_timeline
        "report": plan.report.as_dict() if plan else {},
    }
    return {
        "scene": result.scene,
        "method": result.method,
        "robot": pipeline.robot.name,
        "q_scan": vec(result.q_scan),
        "bollard": bollard,
        "plan": plan_json,
        "timing_ms": {k: round(float(v), 3) for k, v in timing_ms.items()},
    }


def occupants_json(det: Any, T_base_lidar: np.ndarray) -> dict[str, Any]:
    """``bollard.occupants``: each eye's lowest and highest point above the quay [m] and tilt [deg]; each
    line's direction (unit) and rise [deg] in the base frame, and its seen ends [m]."""
    occ = det.occupants
    if occ is None or occ.T_lidar_bollard is None:
        return {"eyes": [], "lines": []}
    T = np.asarray(T_base_lidar) @ occ.T_lidar_bollard
    R, t = T[:3, :3], T[:3, 3]
    vec = lambda a: [round(float(v), 6) for v in a]  # noqa: E731
    eyes = [{"low_m": e.low_m, "high_m": e.high_m, "tilt_deg": e.tilt_deg, "n_points": e.n_points} for e in occ.eyes]
    lines = []
    for line in occ.lines:
        d = R @ line.direction_b
        lines.append({
            "direction_base": vec(d),
            "rise_deg": float(np.degrees(np.arcsin(np.clip(d[2], -1.0, 1.0)))),
            "p_base_from": vec(R @ line.p_from_b + t),
            "p_base_to": vec(R @ line.p_to_b + t),
            "n_points": line.n_points,
        })  # fmt: skip
    return {"eyes": eyes, "lines": lines}


def summary(result: Any) -> str:
    det = result.detection
    lines = [f"scene    {result.scene}  (method {result.method})"]
    if not det.found:
        lines.append(f"bollard  NOT FOUND: {det.reason}")
        return "\n".join(lines)
    p_l, p_b = det.p_lidar, result.target.p_base
    lines.append(
        f"bollard  p_lidar = ({p_l[0]:+.3f}, {p_l[1]:+.3f}, {p_l[2]:+.3f}) m   fit {det.fitness:.0%}, "
        f"RMSE {1e3 * det.rmse_m:.1f} mm, {det.n_points} top points"
    )
    lines.append(f"         p_base  = ({p_b[0]:+.3f}, {p_b[1]:+.3f}, {p_b[2]:+.3f}) m")
    occ = det.occupants
    if occ is not None and occ.occupied:
        eyes = ", ".join(
            f"eye {e.low_m:.3f}-{e.high_m:.3f} m above the quay, tilt {e.tilt_deg:.0f} deg" for e in occ.eyes
        )
        lines.append(f"occupied {eyes or 'no eye seen'}; {len(occ.lines)} line(s) leading away")
    if result.plan:
        rep = result.plan.report
        traj = result.plan.trajectory
        deviation = max(rep.max_line_deviation_m.values(), default=float("nan"))
        lines.append(
            f"plan     OK: {traj.duration_s:.2f} s ({len(traj.t)} samples at {1e3 * traj.dt_s:.0f} ms; "
            f"Ruckig minimum {rep.ruckig_min_duration_sum_s:.2f} s + {rep.dwell_s:.1f} s release)"
        )
        lines.append(
            f"         descent off its line by {1e3 * deviation:.4f} mm; eye margin {1e3 * rep.eye_margin_m:.0f} mm "
            f"(needs {1e3 * rep.required_margin_m:.0f}); closest obstacle {1e3 * rep.min_collision_distance_m:.0f} mm"
        )
    else:
        lines.append(f"plan     REFUSED: {result.plan_error}")
    return "\n".join(lines)


def plain_integer(text: str) -> int:
    """An integer written in plain ASCII digits (``int`` would also take ``1_0``, ``٣`` and spaces)."""
    if not re.fullmatch(r"-?[0-9]{1,18}", text):
        raise argparse.ArgumentTypeError(f"{clip(text)} is not an integer in plain digits")
    return int(text)


class _Parser(argparse.ArgumentParser):
    """argparse, but a bad command line raises :class:`UsageError` (one sentence) instead of printing the
    usage and exiting."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(f"{message} (see --help)")


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(
        prog="python -m mooring.plan",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="exit codes: 0 plan made, 2 invalid input, 3 bollard not found, 4 no feasible plan, "
        "5 controller link failed, 130 interrupted (Ctrl-C)",
    )
    ap.add_argument(
        "scene",
        type=Path,
        nargs="?",
        help="the lidar scan (PCD: ascii, binary or binary_compressed), or an Ouster capture (.pcap, with --meta)",
    )
    ap.add_argument("--meta", type=Path, help="the Ouster sensor's metadata (JSON) of a .pcap scene")
    ap.add_argument(
        "--frame", type=plain_integer, help="which complete frame of a .pcap scene (0 = the first; default 0)"
    )
    ap.add_argument("--method", choices=("mfcm", "3dfm"), help="detector (default from the config: mfcm)")
    ap.add_argument(
        "--joints",
        help="the arm's joint angles when the scan was taken: 'q1,...,q6' [rad] or "
        "'deg:a1,...,a6' (a leading minus is fine: --joints -0.8,0.3,...); default: the scan folder's joints.csv row for this scan "
        "if there is one, else the documented observation pose",
    )
    ap.add_argument("--config", type=Path, help="site configuration (default config/mooring.toml)")
    ap.add_argument("--seed", type=plain_integer, help="perception's random seed (default from the configuration)")
    ap.add_argument(
        "--robot",
        help="the arm (robots/<name>: abb_irb4600, panda, ur10, ur5; default the site's), with its own cell, "
        "observation pose and planning defaults",
    )
    ap.add_argument("--cell", help="the cell (robots/cells/<name>; default the arm's own)")
    ap.add_argument("--json", type=Path, help="write the result (the output contract) here")
    ap.add_argument(
        "--json-samples",
        choices=SAMPLES,
        default=JSON_SAMPLES_DEFAULT,
        help="the plan's samples in --json: 'q' (default: the time and joint positions of every sample, qd and "
        "qdd null) or 'full' (velocities and accelerations too, about 4x the size)",
    )
    ap.add_argument(
        "--csv", type=Path, help="write the trajectory as a table here (t_s, phase, q_*_rad, qd_*_rad_per_s, ...)"
    )
    ap.add_argument(
        "--joint-trajectory",
        type=Path,
        metavar="OUT.json",
        help="write the trajectory as a trajectory_msgs/JointTrajectory document here",
    )
    ap.add_argument("--preview", action="store_true", help="serve a live Meshcat preview on 127.0.0.1 until Ctrl-C")
    ap.add_argument("--html", type=Path, help="write the preview as one self-contained HTML page")
    ap.add_argument("-q", "--quiet", action="store_true", help="no summary on stdout")
    ap.add_argument(
        "--dump-config",
        action="store_true",
        help="print the effective site configuration (every key of every section) as TOML and exit",
    )
    controller_cli.add_arguments(ap)  # --rapid, --egm
    return ap


def attach_negative_values(argv: Sequence[str]) -> list[str]:
    """``--joints -0.8,0.3,...`` -> ``--joints=-0.8,0.3,...``: argparse would take the value for an option."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        if argv[i] in OPTIONS_WITH_NUMBERS and i + 1 < len(argv) and NEGATIVE_VALUE.match(argv[i + 1]):
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """The CLI; returns the exit code (see the module docstring). Ctrl-C gives 130, never success."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        for i, arg in enumerate(argv):
            if len(arg) > MAX_ARGUMENT_CHARS:
                raise UsageError(f"argument {i + 1} is longer than {MAX_ARGUMENT_CHARS} characters ({clip(arg)})")
        args = build_parser().parse_args(attach_negative_values(argv))
        if args.dump_config:
            _check_config(args.config)
            return _dump_config(args.config)
        if args.scene is None:
            raise UsageError("the following arguments are required: scene (see --help)")
        with interrupt.latched_sigint():
            code = _run(args)
            interrupt.check()  # a Ctrl-C a library's callback swallowed is still no success
        return code
    except (InputError, OutputError) as exc:
        return _fail(ExitCode.BAD_INPUT, str(exc))
    except KeyboardInterrupt:
        return _fail(ExitCode.INTERRUPTED, "interrupted (Ctrl-C): no plan was made and no output was written")


def bundled_scene(scene: Path) -> Path:
    """``scene`` as given; a relative ``data/...`` path that does not exist here names the bundled data
    (so the README's commands work from any folder with an installed package, as config paths do)."""
    if scene.is_absolute() or scene.exists() or not scene.parts or scene.parts[0] != "data":
        return scene
    from configkit.resources import resolve

    bundled = resolve(scene)
    return bundled if bundled.exists() else scene


def _dump_config(path: Path | None) -> int:
    """``--dump-config``: the effective configuration as TOML on stdout (exit 0), or the refusal (exit 2)."""
    from mooring.config import ConfigError, dump_config, load_config

    try:
        text = dump_config(load_config(path))
    except ConfigError as exc:
        return _fail(ExitCode.BAD_INPUT, str(exc))
    sys.stdout.write(text)
    return int(ExitCode.OK)


def _fail(code: ExitCode, message: str, hint: str = "") -> int:
    """Print ``error: <message><hint>`` as exactly one line on stderr (the message clipped, the short
    ``hint`` kept whole); returns ``code``."""
    line = " ".join(message.split())
    if len(line) > MAX_MESSAGE_CHARS:
        line = line[: MAX_MESSAGE_CHARS - 3] + "..."
    print(f"error: {line}{hint}", file=sys.stderr)
    return int(code)


def _check_config(path: Path | None) -> None:
    """``--config`` must be a regular file of at most :data:`MAX_CONFIG_BYTES` (never a FIFO or a device)."""
    if path is None:
        return
    try:
        read_regular_file(path, MAX_CONFIG_BYTES, "configuration file")
    except InputFileError as exc:
        raise InputError(str(exc).rstrip(".")) from None


def _run(args: argparse.Namespace) -> int:
    # Everything the run will write is checked (and its temporary file opened) before any work.
    args.scene = bundled_scene(args.scene)
    inputs = tuple(p for p in (args.scene, args.config) if p is not None)
    requested = {
        "--json": args.json,
        "--csv": args.csv,
        "--joint-trajectory": args.joint_trajectory,
        "--html": args.html,
        "--rapid": args.rapid,
    }
    with Outputs(requested, inputs) as outputs:  # --rapid: checked here, written by controller
        return _plan(args, outputs)


def _plan(args: argparse.Namespace, outputs: Outputs) -> int:
    from perception.errors import PerceptionError
    from perception.io import read_pcd

    # Only light modules are loaded before t0 (as in the first release): everything the pipeline needs
    # (numba and its kernels, Pinocchio, coal, Ruckig, the configuration's sections) is imported after
    # t_read, so timing_ms.setup counts it (docs/performance.md, "The one-shot set-up").
    t0 = time.perf_counter()
    try:
        controller_cli.check_arguments(args)  # --egm's syntax, before any work
    except controller_cli.ConfigError as exc:
        return _fail(ExitCode.BAD_INPUT, str(exc))
    _check_config(args.config)
    q_given = None if args.joints is None else parse_joints(args.joints, None)  # the syntax, before any work
    capture = args.scene.suffix == ".pcap" or args.meta is not None
    try:
        scan = _read_capture(args) if capture else read_pcd(args.scene)
    except PerceptionError as exc:
        return _fail(ExitCode.BAD_INPUT, str(exc))
    if not capture and args.frame is not None:
        raise UsageError("--frame chooses a frame of a .pcap scene (with --meta), not of a PCD file")
    t_read = time.perf_counter()

    from mooring.arms import NoObservationPose
    from mooring.config import ConfigFileError
    from mooring.pipeline import MooringPipeline
    from planning.config import ConfigError as PlanningConfigError
    from robots.errors import RobotError
    from robots.kinematics import outside_limits

    try:
        pipeline = MooringPipeline.from_config(args.config, seed=args.seed, robot=args.robot, cell=args.cell)
        if args.html or args.preview:  # the arm's visual geometry (built on first use): a bad one is exit 2 now
            _ = pipeline.robot.visual_model
    except (
        ConfigFileError,
        PerceptionError,
        RobotError,
        PlanningConfigError,
        NoObservationPose,
        ValueError,
        OSError,
    ) as exc:
        return _fail(ExitCode.BAD_INPUT, str(exc))
    try:
        link_cfg = controller_cli.config_from_args(args, pipeline.config.controller, pipeline.config.planning.dt_s)
    except controller_cli.ConfigError as exc:
        return _fail(ExitCode.BAD_INPUT, str(exc))
    if capture:  # the capture's frames are destaggered already (perception.ouster)
        pipeline.perception = pipeline.perception.with_pixel_shift((0,))
    t_setup = time.perf_counter()

    robot = pipeline.robot
    joints_csv = args.scene.parent / JOINTS_FILE
    assumed = None  # the hint when the scan's joint angles are assumed (a notice, or part of the refusal)
    try:
        if q_given is not None:
            q = parse_joints(args.joints, robot.nq)
        elif joints_csv.exists():
            q = read_joints_csv(joints_csv, args.scene, robot.name, robot.nq)
        else:
            q = robot.q_observe.copy()
            assumed = (
                f"no --joints and no {JOINTS_FILE} beside {args.scene.name}: assuming it was taken from "
                f"{robot.name}'s observation pose in cell {pipeline.cell.name}"
            )
    except JointsFileError as exc:
        return _fail(ExitCode.BAD_INPUT, str(exc))
    outside = outside_limits(robot.limits, q)
    if outside is not None:
        raise InputError(
            f"joint {robot.joint_names[outside.joint]} = {outside.q_rad:.4f} rad is outside its limits "
            f"[{outside.q_min_rad:.4f}, {outside.q_max_rad:.4f}] rad: the arm cannot have taken the scan there"
        )

    result = pipeline.run(scan, q, args.method)
    timing = {"read": 1e3 * (t_read - t0), "setup": 1e3 * (t_setup - t_read), **result.timing_ms}
    timing.setdefault("plan", 0.0)
    link = (
        controller_cli.deliver(args, result, pipeline, link_cfg, outputs.get("--rapid"))
        if args.rapid or args.egm
        else None
    )
    if out := outputs.get("--json"):
        # Strict JSON for the tools that read it: numpy types made plain, NaN/inf written as null.
        doc = jsonable({**result_json(result, pipeline, timing, args.json_samples), **(link.json if link else {})})
        out.commit(dumps_rows(doc))
    if (out := outputs.get("--csv")) and result.plan:
        out.commit(trajectory_csv(result.plan.trajectory))
    if (out := outputs.get("--joint-trajectory")) and result.plan:
        out.commit(json.dumps(joint_trajectory(result.plan.trajectory), indent=1))
    if not args.quiet:
        print(summary(result))
    if args.html or args.preview:
        _preview(args, scan, result, pipeline, outputs)
    # A refusal stays one line on stderr: the assumed pose, often its cause, is said inside it.
    hint = f" ({assumed})" if assumed else ""
    if not result.detection.found:
        return _fail(ExitCode.NOT_FOUND, f"no bollard found in {args.scene}: {result.detection.reason}", hint)
    if result.plan is None:
        return _fail(ExitCode.NO_PLAN, f"no feasible plan: {result.plan_error}", hint)
    if link and link.code:
        return _fail(ExitCode(link.code), link.message, hint)
    if assumed:
        print(f"notice: {assumed}", file=sys.stderr)
    return int(ExitCode.OK)


def _read_capture(args: argparse.Namespace) -> Any:
    """Frame ``--frame`` (default 0) of the complete frames of an Ouster capture, in the lidar frame."""
    from perception.ouster.meta import load_meta
    from perception.ouster.sources import capture_scans

    if args.meta is None:
        raise UsageError(f"{args.scene} is an Ouster capture: give its sensor metadata with --meta META.json")
    k = 0 if args.frame is None else args.frame
    frames = capture_scans(args.scene, load_meta(args.meta))
    if not frames:
        raise InputError(f"capture {args.scene} holds no complete frame")
    if k >= len(frames):
        raise InputError(f"--frame {k} is past the {len(frames)} complete frame(s) of {args.scene}")
    return frames[k][1]


def _preview(args: argparse.Namespace, scan: Any, result: Any, pipeline: Any, outputs: Outputs) -> None:
    from mooring.preview import LoopbackViewer, PreviewScene, build_scene, write_html

    model = pipeline.perception.model
    det = result.detection
    mesh = None
    if det.T_lidar_template is not None:
        T = det.T_lidar_template
        mesh = (model.vertices @ T[:3, :3].T + T[:3, 3], model.faces)
    message = None if result.plan else (str(result.plan_error) if result.plan_error else None)
    scene = PreviewScene(
        scan=scan,
        detection=det,
        robot=pipeline.robot,
        trajectory=result.plan.trajectory if result.plan else None,
        T_base_lidar=result.target.T_base_lidar if result.target else None,
        bollard_mesh_lidar=mesh,
        eye_diameter_m=pipeline.config.planning.eye_diameter_m,
        cell=pipeline.cell,
        message=message,
        q_scan=result.q_scan,
    )
    if out := outputs.get("--html"):
        write_html(out.temporary_path, scene, pipeline.config.preview)
        print(f"preview  written to {out.commit_written()}")
    if args.preview:
        with LoopbackViewer(pipeline.config.preview.server) as viewer:
            build_scene(viewer.vis, scene, pipeline.config.preview)
            print(f"preview  {viewer.url}  (Ctrl-C to stop)", flush=True)
            viewer.wait()


def cli() -> NoReturn:
    """The process's entry (``python -m mooring.plan``, the ``mooring-plan`` script): :func:`main`'s code
    as the exit status, and the process leaves at once (``os._exit``) once stdout and stderr are flushed.

    ``main`` returns only after its ``with`` blocks: every output committed or removed, every file, socket
    and preview server closed. What the interpreter's own finalisation would still do is free the modules,
    and with numba's compiler loaded that took 0.4-1.1 s here, longer than the perception and the plan
    together (docs/performance.md, "The one-shot set-up"). Leaving at once also keeps a Ctrl-C's status
    130: a KeyboardInterrupt that broke into a library's code compiled at run time (numba's kernels on a
    first run) can leave the interpreter to re-raise SIGINT as it finalises (the status would read -2).
    Under a profiler or a tracer (``python -m cProfile``, coverage), which write their results as the
    interpreter exits, a run that was not interrupted leaves by ``sys.exit``."""
    code = main()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed or broken pipe: nothing more can be said on it
            pass
    if code == ExitCode.INTERRUPTED or (sys.getprofile() is None and sys.gettrace() is None):
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    cli()
