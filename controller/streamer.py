"""The EGM sensor: answer each of the controller's ``EgmRobot`` messages with the plan's next setpoint.

:class:`EgmStreamer` binds UDP on the configured host and port (loopback by default), waits for the first
``EgmRobot``, checks the controller's state and that the arm stands at the plan's start, then answers every
``EgmRobot`` with one ``EgmSensor`` (``MSGTYPE_CORRECTION``, increasing ``seqno``, ``planned.joints`` [deg],
``speedRef.joints`` [deg/s]). The plan advances one sample per answered controller cycle, so time is the
controller's: a lost or late cycle delays the plan and never makes it skip ahead, and after a silence it
resumes from the next sample, never with a jump. It always reads the socket to the newest queued message.
After the last sample it holds the final point until the feedback converges. The samples come from a
:class:`~controller.setpoints.SampleFeed`: a finished plan (``Setpoints``) or a closed loop that
computes each sample when the controller's cycle asks for it (``mooring.cell``: its length is then not
known up front, ``samples_total`` is None); every check above holds for both. A closed loop's own inputs
(a sensor's sweeps, a perception worker's answers: the feed's ``wakers``) are waited on with the controller's
socket once the stream runs, and taken in as they come (the feed's ``between_cycles``), not at the next cycle.

Any failure (no first message, arm away from the start, motors off, RAPID stopped, MCI not running, wrong
joint count, seqno reset, tracking error, silence longer than the timeout, no convergence) ends the stream
with a :class:`StreamReport` whose ``ok`` is False; a last message holds the last commanded position with
zero speed (at the start: the reported position), so the arm is never left with a speed reference.
"""

from __future__ import annotations

import ipaddress
import select
import socket
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from controller import egm_schema as egm
from controller.config import ControllerConfig
from controller.errors import LinkError
from controller.setpoints import SampleFeed, Setpoints, wakers
from controller.supervision import StreamReport, TrackingMonitor, feedback_deg, state_error

_HALF = 1 << 31
_MOD = 1 << 32


@dataclass
class _Session:
    """The stream's running state between controller cycles (times from ``time.perf_counter`` [s])."""

    last_seq: int | None = None
    last_rx: float = 0.0
    peer: Any = None
    last_sent: np.ndarray | None = None  # the last commanded position [deg]
    finished: bool = False  # the feed has no more samples: hold the last point until the arm settles
    hold_since: float | None = None
    first_rx: float | None = None  # when the first EgmRobot arrived
    converged_since: float | None = None
    tm_last: int | None = None  # the controller's header.tm [ms] of the newest EgmRobot
    t_controller_s: float = 0.0  # the controller's clock since its first EgmRobot, tm unwrapped [s]


class EgmStreamer:
    """One EGM session streaming ``source`` under ``cfg``; use as a context manager (binds on enter).

    ``source`` is a finished :class:`Setpoints` plan or any :class:`SampleFeed` (asked for one sample per
    answered controller cycle, with that cycle's joint feedback; the time it takes is in ``answer_s``).
    """

    def __init__(self, source: Setpoints | SampleFeed, cfg: ControllerConfig) -> None:
        feed: SampleFeed = source.feed() if isinstance(source, Setpoints) else source
        if abs(feed.dt_s - cfg.cycle_s) > 1e-9:
            raise ValueError(
                f"the plan's period {1e3 * feed.dt_s:g} ms differs from the controller's cycle "
                f"{1e3 * cfg.cycle_s:g} ms: one sample per cycle would change the plan's timing"
            )
        self.feed = feed
        self.start_deg = np.array(feed.start_deg, float)
        self.cfg = cfg
        self.sock: socket.socket | None = None
        self._seqno = 0
        self._t0 = 0.0
        self._last_sent: np.ndarray | None = None  # the last commanded position [deg]
        self._peer: Any = None  # the controller's address (where its EgmRobot came from)
        self._clock_last: tuple[int, int] | None = None  # (seqno, tm [ms]) of the last accepted EgmRobot
        self._clock_steps: list[float] = []  # the controller's ms per seqno step, first cycles
        self._first_seq = 0  # the controller's first seqno of this session

    def __enter__(self) -> EgmStreamer:
        family = socket.AF_INET6 if ipaddress.ip_address(self.cfg.host).version == 6 else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            sock.bind((self.cfg.host, self.cfg.port))
        except OSError:
            sock.close()
            raise
        sock.setblocking(False)
        self.sock = sock
        return self

    def __exit__(self, *exc: object) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    @property
    def address(self) -> tuple[str, int]:
        """The bound (host, port): the port the controller's UDPUC device must send to."""
        assert self.sock is not None, "bind first (use the streamer as a context manager)"
        host, port = self.sock.getsockname()[:2]
        return str(host), int(port)

    def _at(self, k: int) -> str:
        """'sample k of N' (N only when the feed knows it up front)."""
        total = self.feed.samples_total
        return f"sample {k}" if total is None else f"sample {k} of {total}"

    # --- the loop -------------------------------------------------------------------------------------------

    def run(self) -> StreamReport:
        """Stream the plan; the report says how it ended (never raises for a link failure; an exception
        of the feed itself is raised after one message holding the last commanded point)."""
        report = StreamReport(samples_total=self.feed.samples_total)
        self._t0 = time.perf_counter()
        try:
            self._loop(report)
            report.ok = True
        except LinkError as exc:
            report.ok, report.reason, report.fault = False, str(exc), exc.reason
        except KeyboardInterrupt:  # the operator stopped it: hold where commanded, report, exit 5
            self._hold(self._peer, self._last_sent)
            report.ok, report.fault = False, "interrupted"
            report.reason = f"the stream was interrupted by the operator at {self._at(report.samples_sent)}"
        return report

    def _loop(self, report: StreamReport) -> None:
        cfg, sock = self.cfg, self.sock
        assert sock is not None, "bind first (use the streamer as a context manager)"
        tracker = TrackingMonitor(int(round(cfg.tracking_window_s / cfg.cycle_s)) + 1, self.start_deg)
        ss = _Session(last_sent=self.start_deg)
        first_deadline = self._t0 + cfg.first_message_timeout_s
        while True:
            wait = self._wait_s(ss, report, first_deadline)
            others = wakers(self.feed) if report.cycles else []  # the feed's own inputs, once it streams
            ready, _, _ = select.select([sock, *others], [], [], wait)
            if ready and sock not in ready:  # the feed's work between two cycles (it never waits)
                self.feed.between_cycles()  # type: ignore[attr-defined]
                continue
            if not ready:
                continue
            newest, ss.last_seq = self._drain(report, ss.last_seq)
            if newest is None:
                continue
            msg, ss.peer, t_rx = newest
            self._peer = ss.peer
            self._check_clock(msg, report)
            self._controller_clock(msg, ss)
            if report.cycles and ss.last_rx:
                report.period_s.append(t_rx - ss.last_rx)
            ss.last_rx = t_rx
            feedback = self._accepted_feedback(msg, ss, report, t_rx)
            if feedback is None:
                continue
            error = tracker.error(feedback)
            report.max_tracking_error_deg = tracker.max_error_deg
            if error > cfg.tracking_error_deg:
                self._hold(ss.peer, ss.last_sent)
                raise LinkError(
                    "tracking_error",
                    f"the arm is {error:.2f} deg from the commanded path (bound {cfg.tracking_error_deg:g} deg) "
                    f"at {self._at(report.samples_sent)}",
                    cycle=report.cycles,
                )
            q_cmd = self._command(ss, report, feedback, t_rx)
            tracker.sent(q_cmd)
            if ss.finished and self._settled(ss, report, msg, feedback):
                return

    def _wait_s(self, ss: _Session, report: StreamReport, first_deadline: float) -> float:
        """How long to wait for the next EgmRobot [s]; raises when the first or the next is overdue."""
        cfg, now = self.cfg, time.perf_counter()
        if ss.last_seq is None:
            wait = first_deadline - now
            if wait <= 0:
                raise LinkError(
                    "no_controller",
                    f"no EgmRobot arrived on {self.address[0]}:{self.address[1]} within "
                    f"{cfg.first_message_timeout_s:g} s: is the controller's UDPUC device pointed here "
                    f"and EGMRunJoint running?",
                )
            return wait
        wait = ss.last_rx + cfg.comm_timeout_s - now
        if wait <= 0:
            self._hold(ss.peer, ss.last_sent)
            raise LinkError(
                "comm_timeout",
                f"the controller fell silent for more than {1e3 * cfg.comm_timeout_s:.0f} ms "
                f"({cfg.comm_timeout_cycles} cycles) at {self._at(report.samples_sent)}",
                cycle=report.cycles,
            )
        return wait

    def _accepted_feedback(self, msg: Any, ss: _Session, report: StreamReport, t_rx: float) -> np.ndarray | None:
        """The message's feedback [deg] once joint count, state and (first) start position are acceptable;
        None while the controller is still getting ready (answered with a hold of the reported position)."""
        cfg, nq = self.cfg, self.feed.nq
        first = report.cycles == 0
        feedback, err = feedback_deg(msg, nq)
        if err is not None:
            raise err
        assert feedback is not None
        state = state_error(msg, first)
        if state is not None and first:
            # before the motion: the controller may still be getting ready (EGM connected, MCI not yet
            # running); hold the reported position for up to start_state_wait_s, then refuse
            ss.first_rx = ss.first_rx if ss.first_rx is not None else t_rx
            if t_rx - ss.first_rx < cfg.start_state_wait_s:
                self._send(ss.peer, feedback, np.zeros(nq))
                report.wait_cycles += 1
                return None
            raise LinkError(state.reason, f"{state} for {cfg.start_state_wait_s:g} s: nothing was streamed")
        if state is not None:
            self._hold(ss.peer, ss.last_sent)
            raise state
        if first:
            offset = np.abs(feedback - self.start_deg)
            if offset.max() > cfg.start_tolerance_deg:
                j = int(offset.argmax())
                self._hold(ss.peer, feedback)  # no motion: hold where the arm is
                raise LinkError(
                    "away_from_start",
                    f"the arm is {offset[j]:.2f} deg from the plan's start at joint {j + 1} (tolerance "
                    f"{cfg.start_tolerance_deg:g} deg): move it to the start first; nothing was streamed",
                )
        return feedback

    def _next_sample(self, ss: _Session, feedback: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """The feed's next sample, checked (shape, finite); an exception of the feed holds, then rises."""
        nq = self.feed.nq
        try:
            nxt = self.feed.next(feedback, ss.t_controller_s)
        except BaseException:
            self._hold(ss.peer, ss.last_sent)
            raise
        if nxt is None:
            return None
        q_cmd, v_cmd = (np.asarray(v, float) for v in nxt)
        if q_cmd.shape != (nq,) or v_cmd.shape != (nq,) or not (np.isfinite(q_cmd).all() and np.isfinite(v_cmd).all()):
            self._hold(ss.peer, ss.last_sent)
            raise LinkError(
                "bad_setpoint", f"the feed's setpoint is not {nq} finite joint values: nothing more is sent"
            )
        return q_cmd, v_cmd

    def _command(self, ss: _Session, report: StreamReport, feedback: np.ndarray, t_rx: float) -> np.ndarray:
        """Answer this cycle: the feed's next sample, or after the last the last point at zero speed."""
        nq = self.feed.nq
        nxt = None if ss.finished else self._next_sample(ss, feedback)
        if nxt is None:
            ss.finished = True
            assert ss.last_sent is not None
            q_cmd, v_cmd = ss.last_sent, np.zeros(nq)
        else:
            q_cmd, v_cmd = nxt
            report.samples_sent += 1
        self._send(ss.peer, q_cmd, v_cmd)
        t_tx = time.perf_counter()
        report.answer_s.append(t_tx - t_rx)
        report.cycles += 1
        report.duration_s = t_tx - self._t0
        ss.last_sent = self._last_sent = q_cmd
        total = self.feed.samples_total
        if total is not None and report.samples_sent >= total:
            ss.finished = True  # a plan of known length: settling starts with its last sample
        return q_cmd

    def _settled(self, ss: _Session, report: StreamReport, msg: Any, feedback: np.ndarray) -> bool:
        """After the last sample: True once the feedback stayed within ``converge_deg`` of the last point
        for ``settle_s`` (or the controller reports convergence); raises after ``final_hold_timeout_s``."""
        cfg, t_tx = self.cfg, time.perf_counter()
        assert ss.last_sent is not None
        ss.hold_since = ss.hold_since or t_tx
        if np.abs(feedback - ss.last_sent).max() <= cfg.converge_deg:
            ss.converged_since = ss.converged_since or t_tx
            if msg.mciConvergenceMet or t_tx - ss.converged_since >= cfg.settle_s:
                return True
        else:
            ss.converged_since = None
        if t_tx - ss.hold_since > cfg.final_hold_timeout_s:
            self._hold(ss.peer, ss.last_sent)
            raise LinkError(
                "no_convergence",
                f"the arm did not settle within {cfg.converge_deg:g} deg of the plan's last point in "
                f"{cfg.final_hold_timeout_s:g} s",
                cycle=report.cycles,
            )
        return False

    @staticmethod
    def _controller_clock(msg: Any, ss: _Session) -> None:
        """Advance ``ss.t_controller_s`` [s] by the message's ``header.tm`` step (modulo 2^32 ms): the
        controller's own time stamps, which count its cycles whether or not each one was answered."""
        tm = int(msg.header.tm)
        if ss.tm_last is not None:
            step = (tm - ss.tm_last) % _MOD
            if step < _HALF:  # a message overtaken by a newer one never turns the clock back
                ss.t_controller_s += 1e-3 * step
        ss.tm_last = tm

    def _check_clock(self, msg: Any, report: StreamReport) -> None:
        """The controller's own clock (``header.tm`` [ms] per seqno step) must tick at the plan's period:
        one sample per cycle is then the plan's timing. Judged on the median of the first 25 cycles."""
        seq, tm = int(msg.header.seqno), int(msg.header.tm)
        if self._clock_last is not None and len(self._clock_steps) < 25:
            last_seq, last_tm = self._clock_last
            steps = (seq - last_seq) % _MOD
            if 0 < steps < _HALF:
                self._clock_steps.append(((tm - last_tm) % _MOD) / steps)
            if len(self._clock_steps) == 25:
                cycle_ms = float(np.median(self._clock_steps))
                if abs(cycle_ms - 1e3 * self.cfg.cycle_s) > 1.0:
                    self._hold(self._peer, self._last_sent)
                    raise LinkError(
                        "sample_rate",
                        f"the controller's EGM cycle is {cycle_ms:.1f} ms but the plan's samples are "
                        f"{1e3 * self.cfg.cycle_s:g} ms apart: set \\SampleRate:={1e3 * self.cfg.cycle_s:g} in EGMActJoint",
                        cycle=report.cycles,
                    )
        self._clock_last = (seq, tm)

    def _drain(self, report: StreamReport, last_seq: int | None) -> tuple[Any, int | None]:
        """Read every queued datagram; return the newest acceptable ``(msg, peer, t_rx)`` and the seqno."""
        assert self.sock is not None
        newest = None
        while True:
            try:
                data, peer = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            t_rx = time.perf_counter()
            if self._peer is not None and peer != self._peer:
                continue  # not the controller of this session: ignored
            try:
                msg = egm.EgmRobot.FromString(data)
            except Exception:  # a datagram that is not an EgmRobot: counted as lost when its seqno is missed
                continue
            seq = int(msg.header.seqno)
            if last_seq is not None:
                step = (seq - last_seq) % _MOD
                if step == 0:
                    report.duplicates += 1
                    continue
                if step >= _HALF:  # backwards: a new session, or an old datagram overtaken by newer ones
                    if seq == 0:
                        self._hold(peer, self._last_sent)
                        raise LinkError(
                            "seqno_reset",
                            f"the controller restarted its EGM session (seqno {last_seq} -> 0) mid-stream",
                            cycle=report.cycles,
                        )
                    report.late_cycles += 1  # it arrived after all: counted late, no longer lost
                    report.lost_cycles = max(0, report.lost_cycles - 1)
                    continue
                report.lost_cycles += step - 1
            else:
                self._first_seq = seq
                self._peer = peer  # the session's controller: datagrams from elsewhere are ignored from now
            if newest is not None:
                report.late_cycles += 1
            newest, last_seq = (msg, peer, t_rx), seq
            report.controller_cycles = (seq - self._first_seq) % _MOD + 1
        return newest, last_seq

    def _send(self, peer: Any, q_deg: np.ndarray, v_deg_s: np.ndarray) -> None:
        assert self.sock is not None
        self._seqno += 1
        msg = egm.EgmSensor()
        msg.header.seqno = self._seqno
        msg.header.tm = int(1e3 * (time.perf_counter() - self._t0)) % _MOD
        msg.header.mtype = egm.MSGTYPE_CORRECTION
        msg.planned.joints.joints.extend(float(v) for v in q_deg)
        msg.speedRef.joints.joints.extend(float(v) for v in v_deg_s)
        self.sock.sendto(msg.SerializeToString(), peer)

    def _hold(self, peer: Any, q_deg: np.ndarray | None) -> None:
        """One last message: stay at ``q_deg`` [deg] with zero speed (nothing if unknown)."""
        if peer is None or q_deg is None:
            return
        try:
            self._send(peer, q_deg, np.zeros_like(q_deg))
        except OSError:
            pass
