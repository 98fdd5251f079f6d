"""What the EGM sensor checks on every ``EgmRobot``, and the stream's report.

Each check returns ``None`` when the message is acceptable or a :class:`LinkError` naming what failed; the
streamer ends the stream on the first one (exit 5). Timing statistics are summarised as p50/p99/max.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from controller import egm_schema as egm
from controller.errors import LinkError

_MOTORS = {0: "undefined", 1: "on", 2: "off"}
_MCI = {0: "undefined", 1: "error", 2: "stopped", 3: "running"}
_RAPID = {0: "undefined", 1: "stopped", 2: "running"}


def feedback_deg(msg: Any, nq: int) -> tuple[np.ndarray | None, LinkError | None]:
    """The feedback joints [deg] of an ``EgmRobot``, or the refusal (missing, wrong count, not finite)."""
    if not msg.HasField("feedBack") or not msg.feedBack.HasField("joints"):
        return None, LinkError("no_feedback", "the controller's EgmRobot carries no joint feedback")
    q = np.array(msg.feedBack.joints.joints, float)
    if q.shape != (nq,):
        return None, LinkError(
            "joint_count", f"the controller reports {len(q)} joints but the plan has {nq}: wrong robot or EGM setup"
        )
    if not np.isfinite(q).all():
        return None, LinkError("feedback_not_finite", "the controller's joint feedback is not finite")
    return q, None


def state_error(msg: Any, first: bool) -> LinkError | None:
    """Motors on, MCI running, RAPID running (or undefined, a controller quirk after restart)."""
    motors = msg.motorState.state if msg.HasField("motorState") else 0
    mci = msg.mciState.state if msg.HasField("mciState") else 0
    rapid = msg.rapidExecState.state if msg.HasField("rapidExecState") else 0
    when = "at the start" if first else "mid-stream"
    if motors != egm.MOTORS_ON:
        return LinkError("motors_off", f"the controller reports motors {_MOTORS.get(motors, motors)} {when}")
    if rapid not in (egm.RAPID_RUNNING, egm.RAPID_UNDEFINED):
        return LinkError("rapid_stopped", f"the controller reports RAPID {_RAPID.get(rapid, rapid)} {when}")
    if mci != egm.MCI_RUNNING:
        return LinkError("mci_not_running", f"the controller reports the EGM motion {_MCI.get(mci, mci)} {when}")
    return None


class TrackingMonitor:
    """Per-joint distance [deg] of the feedback from the nearest setpoint of the last ``window_cycles``.

    The servo lags its reference by its delay and time constant, so the feedback is compared with the
    recent setpoints (the path just commanded), not only with the newest one. A ring buffer holds them.
    """

    def __init__(self, window_cycles: int, start_deg: np.ndarray) -> None:
        self.buffer = np.repeat(np.asarray(start_deg, float)[None], max(1, window_cycles), axis=0)
        self.count = 0
        self.max_error_deg = 0.0

    def sent(self, setpoint_deg: np.ndarray) -> None:
        self.buffer[self.count % len(self.buffer)] = setpoint_deg
        self.count += 1

    def error(self, feedback: np.ndarray) -> float:
        refs = self.buffer[: max(1, min(self.count, len(self.buffer)))]
        err = float(np.abs(refs - feedback).max(axis=1).min())
        self.max_error_deg = max(self.max_error_deg, err)
        return err


def stats_ms(intervals_s: list[float] | np.ndarray) -> dict[str, float | None]:
    """p50 / p99 / max of intervals, in ms (None when there are none)."""
    a = 1e3 * np.asarray(intervals_s, float)
    if a.size == 0:
        return {"p50": None, "p99": None, "max": None}
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)), "max": float(a.max())}


@dataclass
class StreamReport:
    """The stream's outcome; ``to_json`` is the ``stream`` section of the plan's JSON.

    ``cycles`` EgmSensor messages sent (one per answered EgmRobot), ``controller_cycles`` the span of the
    controller's seqno seen (every one of them answered, late or lost), ``lost_cycles`` controller cycles whose
    EgmRobot never arrived (gaps in its seqno), ``late_cycles`` EgmRobot messages already superseded by a
    newer one when read (answered only the newest), ``duplicates`` repeated seqnos (ignored).
    ``samples_sent`` distinct samples of the feed sent, ``samples_total`` the feed's length (None for a live
    feed, which computes each sample when asked), ``answer_s`` each cycle's receive-to-answer time [s].
    """

    ok: bool = False
    reason: str | None = None
    fault: str | None = None
    cycles: int = 0
    late_cycles: int = 0
    lost_cycles: int = 0
    duplicates: int = 0
    controller_cycles: int = 0  # the controller's cycles seen: its seqno span (= cycles + late + lost + wait)
    wait_cycles: int = 0  # cycles answered with a hold of the reported position before the motion started
    max_tracking_error_deg: float = 0.0
    duration_s: float = 0.0
    samples_sent: int = 0
    samples_total: int | None = 0  # None: a live feed, its length not known up front
    period_s: list[float] = field(default_factory=list)
    answer_s: list[float] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {
            "ok": self.ok,
            "reason": self.reason,
            "fault": self.fault,
            "cycles": self.cycles,
            "late_cycles": self.late_cycles,
            "lost_cycles": self.lost_cycles,
            "duplicates": self.duplicates,
            "controller_cycles": self.controller_cycles,
            "wait_cycles": self.wait_cycles,
            "max_tracking_error_deg": round(self.max_tracking_error_deg, 6),
            "duration_s": round(self.duration_s, 6),
            "samples_sent": self.samples_sent,
            "samples_total": self.samples_total,
            "period_ms": stats_ms(self.period_s),
            "answer_ms": stats_ms(self.answer_s),
        }
