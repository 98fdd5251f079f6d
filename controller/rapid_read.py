"""Read a RAPID module written by :mod:`controller.rapid` back: the tool and every MoveAbsJ.

A strict reader of the subset the writer produces (it refuses what it does not understand, naming the
line), so tests and users can check a module against the plan it came from:
``python -m controller.rapid_read OUT.mod --plan PLAN.json`` prints the parse-back figures.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from clikit.exits import ExitCode
from clikit.quote import os_error

_NUM = r"[-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?"
_MOVE = re.compile(
    r"^\s*MoveAbsJ\s+\[\[(?P<j>[^\]]*)\],\[(?P<e>[^\]]*)\]\]\s*,\s*(?P<speed>v\d+)"
    rf"(?:\\T:=(?P<T>{_NUM}))?\s*,\s*(?P<zone>fine|z\d+)\s*,\s*(?P<tool>\w+)\s*;\s*$"
)
_TOOL = re.compile(r"^\s*PERS\s+tooldata\s+(?P<name>\w+)\s*:=\s*(?P<value>\[.*\])\s*;\s*$")


class RapidParseError(ValueError):
    """A line of the module is not what the writer produces (names the line)."""

    def __init__(self, line_no: int, line: str, detail: str) -> None:
        self.line_no = line_no
        super().__init__(f"line {line_no} ({line.strip()[:60]!r}): {detail}")


@dataclass(frozen=True)
class Move:
    joints_deg: np.ndarray  # (6,)
    external: tuple[float, ...]
    speed: str
    time_s: float | None  # \T, None for the first move
    zone: str
    tool: str


@dataclass(frozen=True)
class RapidModule:
    name: str
    comments: tuple[str, ...]
    tool_name: str
    tool: list  # nested tooldata value: [robhold, [[x,y,z],[q1..q4]], [mass, [cog], [aom], ix, iy, iz]]
    moves: tuple[Move, ...]


def _numbers(text: str, line_no: int, line: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",")]
    except ValueError:
        raise RapidParseError(line_no, line, "expected comma-separated numbers") from None


def parse_module(text: str) -> RapidModule:
    """Parse the module text; ``RapidParseError`` on anything unexpected."""
    lines = text.splitlines()
    body = [(i + 1, ln) for i, ln in enumerate(lines) if ln.strip()]
    if not body or not re.match(r"^MODULE\s+\w+\s*$", body[0][1]) or body[-1][1].strip() != "ENDMODULE":
        raise RapidParseError(1, lines[0] if lines else "", "a module is MODULE <name> ... ENDMODULE")
    name = body[0][1].split()[1]
    comments, moves, tool_name, tool, state = [], [], "", None, "decl"
    for no, ln in body[1:-1]:
        s = ln.strip()
        if s.startswith("!"):
            comments.append(s[1:].strip())
        elif state == "decl" and (m := _TOOL.match(ln)):
            tool_name, tool = m["name"], json.loads(m["value"].replace("TRUE", "true").replace("FALSE", "false"))
        elif state == "decl" and s == "PROC main()":
            state = "proc"
        elif state == "proc" and (m := _MOVE.match(ln)):
            joints = _numbers(m["j"], no, ln)
            external = _numbers(m["e"], no, ln)
            if len(joints) != 6 or len(external) != 6:
                raise RapidParseError(no, ln, "a jointtarget has 6 robot and 6 external axes")
            moves.append(
                Move(
                    joints_deg=np.array(joints),
                    external=tuple(external),
                    speed=m["speed"],
                    time_s=None if m["T"] is None else float(m["T"]),
                    zone=m["zone"],
                    tool=m["tool"],
                )
            )
        elif state == "proc" and s == "ENDPROC":
            state = "done"
        else:
            raise RapidParseError(no, ln, f"not expected here ({state})")
    if state != "done" or tool is None:
        raise RapidParseError(len(lines), "", "the module needs a tooldata and PROC main() ... ENDPROC")
    return RapidModule(name, tuple(comments), tool_name, tool, tuple(moves))


@dataclass(frozen=True)
class ParseBack:
    """How a parsed module matches a trajectory (all in degrees and seconds)."""

    n_moves: int
    start_error_deg: float  # first MoveAbsJ vs the plan's first sample (max over joints)
    end_error_deg: float  # last MoveAbsJ vs the plan's last sample
    duration_s: float  # sum of \T
    plan_duration_s: float
    max_knot_time_error_s: float  # knot's cumulative \T vs the time of the plan's sample at that knot
    max_path_deviation_deg: float  # every sample's distance from the knot polyline (Euclidean)
    max_timed_deviation_deg: float  # every sample's distance from the knot path's point at its time
    max_speed_ratio: float  # largest |dq|/T over v_max of a move (<= 1 within the speed limits)
    max_limit_excess_deg: float  # largest excursion of a jointtarget beyond the position limits (<= 0 inside)


def compare(
    module: RapidModule,
    t: np.ndarray,
    q_deg: np.ndarray,
    v_max_deg_s: np.ndarray,
    q_min_deg: np.ndarray,
    q_max_deg: np.ndarray,
) -> ParseBack:
    """Check the module against the trajectory ``t`` [s], ``q_deg`` (N, 6) [deg] and the arm's limits."""
    moves = module.moves
    knots_deg = np.array([mv.joints_deg for mv in moves])
    times = np.concatenate([[t[0]], t[0] + np.cumsum([mv.time_s or 0.0 for mv in moves[1:]])])
    # each knot is matched to the plan's sample nearest to it in time; the path is judged independently
    idx = np.clip(np.searchsorted(t, times - 1e-9), 0, len(t) - 1)
    knot_err_s = np.abs(t[idx] - times)
    # the polyline through the knots covers every sample: distance of each sample to the nearest segment
    dev = np.full(len(q_deg), np.inf)
    for a in range(len(knots_deg) - 1):
        seg = knots_deg[a + 1] - knots_deg[a]
        p = q_deg - knots_deg[a]
        length2 = float(seg @ seg)
        s = np.clip(p @ seg / length2, 0.0, 1.0) if length2 > 1e-18 else np.zeros(len(p))
        dev = np.minimum(dev, np.linalg.norm(p - s[:, None] * seg, axis=1))
    on_path = np.stack([np.interp(t, times, knots_deg[:, j]) for j in range(knots_deg.shape[1])], axis=1)
    timed = np.linalg.norm(on_path - q_deg, axis=1)
    speed = np.abs(np.diff(knots_deg[1:], axis=0)) / np.array([mv.time_s for mv in moves[2:]])[:, None]
    return ParseBack(
        n_moves=len(moves),
        start_error_deg=float(np.abs(knots_deg[0] - q_deg[0]).max()),
        end_error_deg=float(np.abs(knots_deg[-1] - q_deg[-1]).max()),
        duration_s=float(times[-1] - times[0]),
        plan_duration_s=float(t[-1] - t[0]),
        max_knot_time_error_s=float(knot_err_s.max()),
        max_path_deviation_deg=float(dev.max()),
        max_timed_deviation_deg=float(timed.max()),
        max_speed_ratio=float((speed / v_max_deg_s).max()) if len(speed) else 0.0,
        max_limit_excess_deg=float(np.maximum(knots_deg - q_max_deg, q_min_deg - knots_deg).max()),
    )


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m controller.rapid_read", description=__doc__.split("\n")[0])
    ap.add_argument("module", type=Path, help="a RAPID module written by mooring.plan --rapid")
    ap.add_argument("--plan", type=Path, required=True, help="the JSON output of the same plan (--json)")
    args = ap.parse_args(argv)
    try:
        doc = json.loads(args.plan.read_text())
        module = parse_module(args.module.read_text())
        t, q = np.array(doc["plan"]["t"], float), np.degrees(np.array(doc["plan"]["q"], float))
        robot_name = str(doc["robot"])
    except RecursionError:
        print(f"error: the plan {args.plan} is nested too deeply to be a plan.", file=sys.stderr)
        return int(ExitCode.BAD_INPUT)
    except OSError as exc:
        print(f"error: {os_error(exc)}.", file=sys.stderr)
        return int(ExitCode.BAD_INPUT)
    except (ValueError, KeyError, TypeError, IndexError) as exc:
        print(f"error: cannot read the module or the plan: {exc}", file=sys.stderr)
        return int(ExitCode.BAD_INPUT)
    import robots

    limits = robots.load(robot_name).limits
    fig = compare(module, t, q, np.degrees(limits.v_max), np.degrees(limits.q_min), np.degrees(limits.q_max))
    print(f"module   {module.name}: {fig.n_moves} MoveAbsJ (1 to the start + {fig.n_moves - 1} knots)")
    print(f"ends     start {fig.start_error_deg:.5f} deg, end {fig.end_error_deg:.5f} deg off the plan")
    print(
        f"timing   sum of \\T {fig.duration_s:.3f} s vs plan {fig.plan_duration_s:.3f} s "
        f"({100 * abs(fig.duration_s / fig.plan_duration_s - 1):.2f} %); knots off their samples' times by "
        f"<= {1e3 * fig.max_knot_time_error_s:.2f} ms"
    )
    print(
        f"path     every sample within {fig.max_path_deviation_deg:.3f} deg of the knot polyline and "
        f"{fig.max_timed_deviation_deg:.3f} deg of its point at the sample's time (constant speed between knots)"
    )
    print(
        f"limits   moves at <= {100 * fig.max_speed_ratio:.0f} % of {robot_name}'s joint speeds; jointtargets "
        f"{-fig.max_limit_excess_deg:.2f} deg or more inside the position limits"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
