"""A loopback ABB controller for tests and for users without a robot: ``python -m controller.sim``.

It plays the controller's side of an EGM joint session: every 4 ms it sends an ``EgmRobot`` (seqno from 0,
``tm`` [ms], feedback joints [deg], motors, MCI and RAPID state, convergence) to the sensor's address, and
follows the newest ``EgmSensor`` as the arm does (:mod:`robots.following`, the site file's
``[controller.following]``, ``--config``): a dead time, then the controller's first-order low-pass filter on
the reference (defaults 40 ms and 20 Hz, from field reports), each joint's speed clamped to its maximum. A reference outside the joint limits is an MCI error (the arm stops, ``mciState`` ERROR).
When the feedback stays within ``cond_band_deg`` of the reference for ``cond_time_s`` it reports
``mciConvergenceMet`` and ends the motion (RAPID's ``EGMRunJoint \\CondTime``); a sensor silent for
``comm_timeout_s`` ends it too (``EGMSetupUC \\CommTimeout``). :class:`Faults` injects what a real link does.

    python -m controller.sim --sensor 127.0.0.1:6510 --start-json out/plan.json
    python -m controller.sim --sensor 6510 --start deg:0,-12.7,27.6,0,75.1,90 --fault loss=0.02
    python -m controller.sim --sensor 6510 --start-json out/plan.json --config config/mooring.toml
"""

from __future__ import annotations

import argparse
import dataclasses
import heapq
import json
import select
import socket
import sys
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import configkit
from clikit.exits import ExitCode
from clikit.outputs import OutputError, OutputFile
from clikit.quote import os_error
from controller import egm_schema as egm
from controller.config import parse_endpoint
from controller.supervision import stats_ms
from robots.following import FollowingConfig

# IRB 4600-60/2.05 (abb-arm-facts.md): position limits [deg] and datasheet maximum speeds [deg/s]
IRB4600_Q_MIN_DEG = (-180.0, -90.0, -180.0, -400.0, -125.0, -400.0)
IRB4600_Q_MAX_DEG = (180.0, 150.0, 75.0, 400.0, 120.0, 400.0)
IRB4600_V_MAX_DEG_S = (175.0, 175.0, 175.0, 250.0, 250.0, 360.0)


@dataclass(frozen=True)
class Faults:
    """What to break. Cycle numbers count the simulator's cycles from 0; ``None`` means never.

    ``loss`` probability that an EgmRobot is not sent; ``burst_at``/``burst_cycles`` a run of unsent ones;
    ``delay_ms`` extra latency of every EgmRobot, ``jitter_ms`` a uniform random extra latency (reorders);
    ``duplicate`` probability that one is sent twice; ``silence_at``/``silence_ms`` the controller stops
    sending for a while; ``seqno_reset_at`` it restarts its seqno at 0; ``motors_off_at``, ``rapid_stopped_at``
    state changes (the arm stops); ``mci_stopped_until`` the MCI reports STOPPED until that cycle (EGM connected,
    EGMRunJoint not yet started: the arm does not follow); ``wrong_joint_count`` reports 7 joints; ``stall_at`` the arm stops
    following while reporting all well (a brake or collision). ``seed`` drives the random faults.
    """

    loss: float = 0.0
    burst_at: int | None = None
    burst_cycles: int = 0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    duplicate: float = 0.0
    silence_at: int | None = None
    silence_ms: float = 0.0
    seqno_reset_at: int | None = None
    motors_off_at: int | None = None
    rapid_stopped_at: int | None = None
    wrong_joint_count: bool = False
    stall_at: int | None = None
    mci_stopped_until: int | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"fault {name} = {getattr(self, name)!r} must be a probability in [0, 1]")
        for name in ("delay_ms", "jitter_ms", "silence_ms", "burst_cycles"):
            value = getattr(self, name)
            if not (np.isfinite(value) and 0 <= value <= 60_000):
                raise ValueError(f"fault {name} = {value!r} must lie in [0, 60000]")
        for name in (
            "burst_at", "silence_at", "seqno_reset_at", "motors_off_at", "rapid_stopped_at", "stall_at", "mci_stopped_until"
        ):  # fmt: skip
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 0):
                raise ValueError(f"fault {name} = {value!r} must be a cycle number >= 0")


@dataclass(frozen=True)
class SimConfig:
    """The simulated controller: where the sensor is, where the arm starts [deg], the servo and the limits."""

    sensor: tuple[str, int]
    start_deg: tuple[float, ...]
    bind: tuple[str, int] = ("127.0.0.1", 0)
    cycle_s: float = 0.004
    following: FollowingConfig = field(default_factory=FollowingConfig)
    q_min_deg: tuple[float, ...] = IRB4600_Q_MIN_DEG
    q_max_deg: tuple[float, ...] = IRB4600_Q_MAX_DEG
    v_max_deg_s: tuple[float, ...] = IRB4600_V_MAX_DEG_S
    cond_band_deg: float = 0.1
    cond_time_s: float = 60.0  # MooringEGM.mod: long, so the sensor ends the motion (see its comments)
    comm_timeout_s: float = 0.5  # MooringEGM.mod comm_timeout
    first_answer_timeout_s: float = 30.0
    max_s: float = 120.0

    def __post_init__(self) -> None:
        n = len(self.start_deg)
        if n == 0 or not np.isfinite(self.start_deg).all():
            raise ValueError(f"start_deg {self.start_deg!r} must be finite joint angles [deg]")
        for name in ("q_min_deg", "q_max_deg", "v_max_deg_s"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"{name} must have {n} entries like start_deg")
        if (
            not (np.array(self.q_min_deg) <= self.start_deg).all()
            or not (self.start_deg <= np.array(self.q_max_deg)).all()
        ):
            raise ValueError(f"start_deg {self.start_deg!r} is outside the joint limits")
        if not 0.004 <= self.cycle_s <= 0.1:
            raise ValueError("cycle_s must be in [0.004, 0.1] s")
        for name in ("cond_band_deg", "cond_time_s", "comm_timeout_s", "first_answer_timeout_s", "max_s"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"{name} must be a positive number")


@dataclass
class SimResult:
    """What happened: ``end`` (converged, comm_timeout, no_sensor, max_time) and the recorded traces."""

    end: str = ""
    cycles: int = 0
    send_times_s: list[float] = field(default_factory=list)
    rtt_s: list[float] = field(default_factory=list)
    received: list[tuple[int, int, list[float], list[float]]] = field(default_factory=list)  # cycle, seq, q, v
    feedback_deg: list[list[float]] = field(default_factory=list)
    mci_error: str | None = None

    def summary(self) -> dict:
        return {
            "end": self.end,
            "cycles": self.cycles,
            "setpoints_received": len(self.received),
            "mci_error": self.mci_error,
            "period_ms": stats_ms(np.diff(self.send_times_s)),
            "rtt_ms": stats_ms(self.rtt_s),
        }


class ControllerSim:
    """The simulated controller; :meth:`run` blocks until the motion ends."""

    def __init__(self, cfg: SimConfig, faults: Faults | None = None) -> None:
        self.cfg = cfg
        self.faults = faults or Faults()
        self.sock = socket.socket(socket.AF_INET6 if ":" in cfg.bind[0] else socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(cfg.bind)
        self.sock.setblocking(False)
        self.stop_requested = False
        self.last_send_s: float | None = None

    def close(self) -> None:
        self.sock.close()

    def run(self) -> SimResult:
        try:
            return self._run()
        finally:
            self.close()

    def _run(self) -> SimResult:
        cfg, f = self.cfg, self.faults
        rng = np.random.default_rng(f.seed)
        res = SimResult()
        dt = cfg.cycle_s
        q_min, q_max, v_max = (np.array(v, float) for v in (cfg.q_min_deg, cfg.q_max_deg, cfg.v_max_deg_s))
        pos = np.array(cfg.start_deg, float)
        ref, vref = pos.copy(), np.zeros_like(pos)
        pipeline: deque[tuple[np.ndarray, np.ndarray]] = deque([(ref, vref)] * cfg.following.delay_cycles(dt))
        alpha = cfg.following.alpha(dt)
        outbox: list[tuple[float, int, bytes]] = []  # (due time, order, datagram) for delayed sends
        seq, tm_ms = 0, 0
        mci = egm.MCI_RUNNING
        answered_at: float | None = None  # time of the sensor's last message
        converged_for = 0.0
        have_setpoint = False
        t0 = t_start = time.perf_counter()
        n = 0
        while not self.stop_requested:
            deadline = t0 + n * dt
            if time.perf_counter() - deadline > 25 * dt:  # far behind (a stalled process): re-anchor the clock
                t0 = time.perf_counter() - n * dt
                deadline = t0 + n * dt
            # wait for the cycle's deadline, receiving the sensor's answers and sending delayed datagrams
            while True:
                now = time.perf_counter()
                while outbox and outbox[0][0] <= now:
                    self._sendto(heapq.heappop(outbox)[2])
                if now >= deadline:
                    break
                wake = min(deadline, outbox[0][0]) if outbox else deadline
                ready, _, _ = select.select([self.sock], [], [], max(0.0, wake - now))
                if ready:
                    for data, t_rx in self._recv_all():
                        try:
                            msg = egm.EgmSensor.FromString(data)
                        except Exception:
                            continue
                        q_new = np.array(msg.planned.joints.joints, float)
                        v_new = np.array(msg.speedRef.joints.joints, float)
                        if q_new.shape != pos.shape:
                            continue
                        if v_new.shape != pos.shape:
                            v_new = np.zeros_like(pos)
                        res.received.append((n, int(msg.header.seqno), q_new.tolist(), v_new.tolist()))
                        if self.last_send_s is not None:
                            res.rtt_s.append(t_rx - self.last_send_s)
                            self.last_send_s = None
                        ref, vref, have_setpoint, answered_at = q_new, v_new, True, t_rx
            now = time.perf_counter()
            # the end conditions of EGMRunJoint
            if answered_at is None and now - t_start > cfg.first_answer_timeout_s:
                res.end = "no_sensor"
                break
            if answered_at is not None and now - answered_at > cfg.comm_timeout_s:
                res.end = "comm_timeout"
                break
            if now - t_start > cfg.max_s:
                res.end = "max_time"
                break
            # the servo
            motors_on = f.motors_off_at is None or n < f.motors_off_at
            rapid_running = f.rapid_stopped_at is None or n < f.rapid_stopped_at
            pipeline.append((ref, vref))
            r, _ = pipeline.popleft()
            if mci == egm.MCI_RUNNING and have_setpoint and ((r < q_min) | (r > q_max)).any():
                j = int(np.argmax(np.maximum(r - q_max, q_min - r)))
                mci = egm.MCI_ERROR
                res.mci_error = f"joint {j + 1} reference {r[j]:.3f} deg outside [{q_min[j]:g}, {q_max[j]:g}]"
            mci_reported = egm.MCI_STOPPED if f.mci_stopped_until is not None and n < f.mci_stopped_until else mci
            moving = (
                motors_on
                and rapid_running
                and mci_reported == egm.MCI_RUNNING
                and (f.stall_at is None or n < f.stall_at)
            )
            if moving and have_setpoint:
                speed = np.clip(alpha * (r - pos) / dt, -v_max, v_max)  # the filter, within the speed limits
                pos = pos + speed * dt
            # convergence (\CondTime): the feedback within the band of the newest reference
            if have_setpoint and np.abs(pos - ref).max() <= cfg.cond_band_deg:
                converged_for += dt
            else:
                converged_for = 0.0
            converged = converged_for >= cfg.cond_time_s
            # the EgmRobot of this cycle
            if f.seqno_reset_at is not None and n == f.seqno_reset_at:
                seq = 0
            out = egm.EgmRobot()
            out.header.seqno = seq
            out.header.tm = tm_ms
            out.header.mtype = egm.MSGTYPE_DATA
            joints = [*pos.tolist(), 0.0] if f.wrong_joint_count else pos.tolist()
            out.feedBack.joints.joints.extend(joints)
            out.feedBack.time.sec = int(tm_ms // 1000)
            out.feedBack.time.usec = int(tm_ms % 1000) * 1000
            out.planned.joints.joints.extend(ref.tolist())
            out.motorState.state = egm.MOTORS_ON if motors_on else egm.MOTORS_OFF
            out.mciState.state = mci_reported
            out.rapidExecState.state = egm.RAPID_RUNNING if rapid_running else egm.RAPID_STOPPED
            out.mciConvergenceMet = converged
            data = out.SerializeToString()
            seq, tm_ms = seq + 1, tm_ms + int(round(1e3 * dt))
            silent = f.silence_at is not None and f.silence_at <= n < f.silence_at + round(1e-3 * f.silence_ms / dt)
            burst = f.burst_at is not None and f.burst_at <= n < f.burst_at + f.burst_cycles
            if not (silent or burst or (f.loss > 0 and rng.random() < f.loss)):
                extra = 1e-3 * (f.delay_ms + (rng.uniform(0.0, f.jitter_ms) if f.jitter_ms > 0 else 0.0))
                copies = 2 if f.duplicate > 0 and rng.random() < f.duplicate else 1
                for c in range(copies):
                    if extra > 0:
                        heapq.heappush(outbox, (time.perf_counter() + extra, 2 * n + c, data))
                    else:
                        self._sendto(data)
                t_send = time.perf_counter()
                res.send_times_s.append(t_send - t_start)
            res.feedback_deg.append(pos.tolist())
            res.cycles = n + 1
            n += 1
            if converged:
                res.end = "converged"
                break
        while outbox:  # datagrams still in flight are delivered before the motion ends
            time.sleep(max(0.0, outbox[0][0] - time.perf_counter()))
            self._sendto(heapq.heappop(outbox)[2])
        return res

    def _sendto(self, data: bytes) -> None:
        self.last_send_s = time.perf_counter()  # the round trip runs from the datagram's actual send
        try:
            self.sock.sendto(data, self.cfg.sensor)
        except OSError:
            pass  # nobody listening yet: the datagram is lost, as on a real network

    def _recv_all(self) -> list[tuple[bytes, float]]:
        out: list[tuple[bytes, float]] = []
        while True:
            try:
                data, _ = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError, ConnectionRefusedError):
                return out
            out.append((data, time.perf_counter()))


def parse_fault(text: str) -> dict[str, Any]:
    """``"loss=0.05"`` / ``"wrong_joint_count"`` -> a keyword of :class:`Faults` (typed as declared)."""
    name, _, value = text.partition("=")
    fields = {f.name: f for f in dataclasses.fields(Faults)}
    if name not in fields:
        raise ValueError(f"unknown fault {name!r}; known: {', '.join(fields)}")
    if fields[name].type in ("bool",):
        return {name: value.lower() not in ("0", "false", "no")}
    kind = int if "int" in str(fields[name].type) else float
    return {name: kind(value)}


def start_from(args: argparse.Namespace) -> tuple[float, ...]:
    if args.start_json:
        doc = json.loads(Path(args.start_json).read_text())
        q = doc["plan"]["q"][0] if doc.get("plan", {}).get("q") else doc["q_scan"]
        return tuple(float(np.degrees(v)) for v in q)
    text = args.start
    unit = 1.0 if text.startswith("deg:") else 180.0 / np.pi
    return tuple(unit * float(v) for v in text.removeprefix("deg:").split(","))


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m controller.sim", description=__doc__.split("\n")[0])
    ap.add_argument("--sensor", required=True, help="[HOST:]PORT where the EGM sensor listens (host 127.0.0.1)")
    group = ap.add_mutually_exclusive_group(required=True)
    group.add_argument("--start", help="the arm's start joints: 'q1,...' [rad] or 'deg:a1,...'")
    group.add_argument("--start-json", help="start at the first sample of a plan written by mooring.plan --json")
    ap.add_argument("--fault", action="append", default=[], help="NAME=VALUE of a fault (repeatable), e.g. loss=0.05")
    ap.add_argument("--record", type=Path, help="write the received setpoints and the feedback here (JSON)")
    ap.add_argument("--max-s", type=float, default=120.0, help="end after this long [s]")
    ap.add_argument("--config", type=Path, help="a site file whose [controller.following] the arm follows with")
    args = ap.parse_args(argv)
    record: OutputFile | None = None
    try:
        record = OutputFile("--record", args.record) if args.record else None  # checked before the run
        sensor = parse_endpoint(args.sensor, "127.0.0.1")
        faults = Faults(**{k: v for text in args.fault for k, v in parse_fault(text).items()})
        start = start_from(args)
        following = configkit.load(FollowingConfig, args.config, "controller.following") if args.config else None
        cfg = SimConfig(sensor=sensor, start_deg=start, max_s=args.max_s, following=following or FollowingConfig())
        sim = ControllerSim(cfg, faults)
    except (RecursionError, ValueError, KeyError, OSError, TypeError, IndexError) as exc:  # OutputError: a ValueError
        if record is not None:
            record.discard()
        if isinstance(exc, RecursionError):
            message = f"--start-json {args.start_json} is nested too deeply to be a plan"
        elif isinstance(exc, OSError):
            message = os_error(exc)
        elif isinstance(exc, KeyError | TypeError | IndexError):
            message = f"--start-json {args.start_json} is not a plan of mooring.plan --json (no plan.q or q_scan)"
        else:
            message = str(exc).rstrip(".")
        print(f"error: {message}.", file=sys.stderr)
        return int(ExitCode.BAD_INPUT)
    print(
        f"sim      EGM controller on {sim.sock.getsockname()[0]}:{sim.sock.getsockname()[1]} -> sensor "
        f"{sensor[0]}:{sensor[1]}, start {', '.join(f'{v:.2f}' for v in start)} deg",
        flush=True,
    )
    try:
        res = sim.run()
    except KeyboardInterrupt:
        if record is not None:
            record.discard()
        return 0
    s = res.summary()
    why = {
        "comm_timeout": "the sensor stopped answering (how a MooringEGM.mod session ends)",
        "converged": "convergence met for CondTime",
        "no_sensor": "no answer from the sensor",
        "max_time": "--max-s reached",
    }.get(s["end"], s["end"])
    print(
        f"sim      ended: {why}, after {s['cycles']} cycles, {s['setpoints_received']} setpoints received"
        + (f"; MCI error: {s['mci_error']}" if s["mci_error"] else "")
    )
    p, r = s["period_ms"], s["rtt_ms"]
    if p["p50"] is not None and r["p50"] is not None:
        print(
            f"timing   period p50/p99/max {p['p50']:.3f}/{p['p99']:.3f}/{p['max']:.3f} ms; round trip "
            f"{r['p50']:.3f}/{r['p99']:.3f}/{r['max']:.3f} ms"
        )
    if record is not None:
        try:
            record.commit(json.dumps({**s, "received": res.received, "feedback_deg": res.feedback_deg}))
        except OutputError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return int(ExitCode.BAD_INPUT)
    return 0


if __name__ == "__main__":
    sys.exit(main())
