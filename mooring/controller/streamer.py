"""The EGM sensor: answer each of the controller's ``EgmRobot`` messages with the plan's next setpoint.

:class:`EgmStreamer` binds UDP on the configured host and port (loopback by default), waits for the first
``EgmRobot``, checks the controller's state and that the arm stands at the plan's start, then answers every
``EgmRobot`` with one ``EgmSensor`` (``MSGTYPE_CORRECTION``, increasing ``seqno``, ``planned.joints`` [deg],
``speedRef.joints`` [deg/s]). The plan advances one sample per answered controller cycle, so time is the
controller's: a lost or late cycle delays the plan and never makes it skip ahead, and after a silence it
resumes from the next sample, never with a jump. It always reads the socket to the newest queued message.
After the last sample it holds the final point until the feedback converges.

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
from typing import Any

import numpy as np

from mooring.controller import egm_schema as egm
from mooring.controller.config import ControllerConfig
from mooring.controller.errors import LinkError
from mooring.controller.setpoints import Setpoints
from mooring.controller.supervision import StreamReport, TrackingMonitor, feedback_deg, state_error

_HALF = 1 << 31
_MOD = 1 << 32


class EgmStreamer:
    """One EGM session streaming ``setpoints`` under ``cfg``; use as a context manager (binds on enter)."""

    def __init__(self, setpoints: Setpoints, cfg: ControllerConfig) -> None:
        if abs(setpoints.dt_s - cfg.cycle_s) > 1e-9:
            raise ValueError(
                f"the plan's period {1e3 * setpoints.dt_s:g} ms differs from the controller's cycle "
                f"{1e3 * cfg.cycle_s:g} ms: one sample per cycle would change the plan's timing"
            )
        self.setpoints = setpoints
        self.cfg = cfg
        self.sock: socket.socket | None = None
        self._seqno = 0
        self._t0 = 0.0
        self._last_sent: np.ndarray | None = None  # the last commanded position [deg]
        self._peer: Any = None  # the controller's address (where its EgmRobot came from)
        self._clock_last: tuple[int, int] | None = None  # (seqno, tm [ms]) of the last accepted EgmRobot
        self._clock_steps: list[float] = []
        self._first_seq = (
            0  # the controller's first seqno of this session  # the controller's ms per seqno step, first cycles
        )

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

    # --- the loop -------------------------------------------------------------------------------------------

    def run(self) -> StreamReport:
        """Stream the plan; the report says how it ended (never raises for a link failure)."""
        report = StreamReport(samples_total=len(self.setpoints))
        self._t0 = time.perf_counter()
        try:
            self._loop(report)
            report.ok = True
        except LinkError as exc:
            report.ok, report.reason, report.fault = False, str(exc), exc.reason
        except KeyboardInterrupt:  # the operator stopped it: hold where commanded, report, exit 5
            self._hold(self._peer, self._last_sent)
            report.ok, report.fault = False, "interrupted"
            report.reason = (
                f"the stream was interrupted by the operator at sample {report.samples_sent} of {len(self.setpoints)}"
            )
        return report

    def _loop(self, report: StreamReport) -> None:
        cfg, sp, sock = self.cfg, self.setpoints, self.sock
        assert sock is not None, "bind first (use the streamer as a context manager)"
        tracker = TrackingMonitor(int(round(cfg.tracking_window_s / cfg.cycle_s)) + 1, sp.q_deg[0])
        last_seq: int | None = None
        last_rx = 0.0
        peer: Any = None
        k = 0  # the next sample to send
        last_sent = sp.q_deg[0]
        hold_since: float | None = None
        first_rx: float | None = None  # when the first EgmRobot arrived
        converged_since: float | None = None
        first_deadline = self._t0 + cfg.first_message_timeout_s
        while True:
            now = time.perf_counter()
            if last_seq is None:
                wait = first_deadline - now
                if wait <= 0:
                    raise LinkError(
                        "no_controller",
                        f"no EgmRobot arrived on {self.address[0]}:{self.address[1]} within "
                        f"{cfg.first_message_timeout_s:g} s: is the controller's UDPUC device pointed here "
                        f"and EGMRunJoint running?",
                    )
            else:
                wait = last_rx + cfg.comm_timeout_s - now
                if wait <= 0:
                    self._hold(peer, last_sent)
                    raise LinkError(
                        "comm_timeout",
                        f"the controller fell silent for more than {1e3 * cfg.comm_timeout_s:.0f} ms "
                        f"({cfg.comm_timeout_cycles} cycles) at sample {k} of {len(sp)}",
                        cycle=report.cycles,
                    )
            ready, _, _ = select.select([sock], [], [], wait)
            if not ready:
                continue
            newest, last_seq = self._drain(report, last_seq)
            if newest is None:
                continue
            msg, peer, t_rx = newest
            self._peer = peer
            self._check_clock(msg, report)
            if report.cycles and last_rx:
                report.period_s.append(t_rx - last_rx)
            last_rx = t_rx
            first = report.cycles == 0
            feedback, err = feedback_deg(msg, sp.nq)
            if err is not None:
                raise err
            assert feedback is not None
            state = state_error(msg, first)
            if state is not None and first:
                # before the motion: the controller may still be getting ready (EGM connected, MCI not yet
                # running); hold the reported position for up to start_state_wait_s, then refuse
                first_rx = first_rx if first_rx is not None else t_rx
                if t_rx - first_rx < cfg.start_state_wait_s:
                    self._send(peer, feedback, np.zeros(sp.nq))
                    report.wait_cycles += 1
                    continue
                raise LinkError(state.reason, f"{state} for {cfg.start_state_wait_s:g} s: nothing was streamed")
            if state is not None:
                self._hold(peer, last_sent)
                raise state
            if first:
                offset = np.abs(feedback - sp.q_deg[0])
                if offset.max() > cfg.start_tolerance_deg:
                    j = int(offset.argmax())
                    self._hold(peer, feedback)  # no motion: hold where the arm is
                    raise LinkError(
                        "away_from_start",
                        f"the arm is {offset[j]:.2f} deg from the plan's start at joint {j + 1} (tolerance "
                        f"{cfg.start_tolerance_deg:g} deg): move it to the start first; nothing was streamed",
                    )
            error = tracker.error(feedback)
            report.max_tracking_error_deg = tracker.max_error_deg
            if error > cfg.tracking_error_deg:
                self._hold(peer, last_sent)
                raise LinkError(
                    "tracking_error",
                    f"the arm is {error:.2f} deg from the commanded path (bound {cfg.tracking_error_deg:g} deg) "
                    f"at sample {k} of {len(sp)}",
                    cycle=report.cycles,
                )
            if k < len(sp):
                q_cmd, v_cmd = sp.q_deg[k], sp.qd_deg_s[k]
                k += 1
            else:
                q_cmd, v_cmd = sp.q_deg[-1], np.zeros(sp.nq)
            self._send(peer, q_cmd, v_cmd)
            t_tx = time.perf_counter()
            report.answer_s.append(t_tx - t_rx)
            report.cycles += 1
            report.samples_sent = k
            report.duration_s = t_tx - self._t0
            tracker.sent(q_cmd)
            last_sent = self._last_sent = q_cmd
            if k == len(sp):
                hold_since = hold_since or t_tx
                if np.abs(feedback - sp.q_deg[-1]).max() <= cfg.converge_deg:
                    converged_since = converged_since or t_tx
                    if msg.mciConvergenceMet or t_tx - converged_since >= cfg.settle_s:
                        return
                else:
                    converged_since = None
                if t_tx - hold_since > cfg.final_hold_timeout_s:
                    self._hold(peer, last_sent)
                    raise LinkError(
                        "no_convergence",
                        f"the arm did not settle within {cfg.converge_deg:g} deg of the plan's last point in "
                        f"{cfg.final_hold_timeout_s:g} s",
                        cycle=report.cycles,
                    )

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
