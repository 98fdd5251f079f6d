"""The EGM sensor against the loopback controller simulator, in-process on 127.0.0.1 with ephemeral ports.

Short plans (0.6-1 s of 4 ms samples) keep each run about a second; the full-length run through the CLI is
in ``test_controller_cli.py``. Timing is judged by rates over a run, never by a single cycle.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest

from controller import egm_schema as egm
from controller.bench import START_DEG
from controller.config import ControllerConfig
from controller.setpoints import Setpoints
from controller.sim import (
    IRB4600_Q_MAX_DEG,
    IRB4600_Q_MIN_DEG,
    IRB4600_V_MAX_DEG_S,
    ControllerSim,
    Faults,
    SimConfig,
    SimResult,
)
from controller.streamer import EgmStreamer
from controller.supervision import StreamReport

pytestmark = pytest.mark.realtime  # judged on the wall clock: make test runs these alone, after the rest

AMPLITUDE_DEG = np.array([10.0, 8.0, -8.0, 15.0, -10.0, 20.0])
# Runs that must ride through use a 400 ms communication timeout: the simulator shares this process (and a
# loaded 2-core machine), and a scheduler stall of its thread is not a link failure. The default 100 ms is
# what the long-silence case checks.
RIDE = ControllerConfig(port=0, first_message_timeout_s=3.0, comm_timeout_cycles=100)


def min_jerk(duration_s: float, dt_s: float = 0.004) -> Setpoints:
    """Rest to rest from START_DEG by AMPLITUDE_DEG in ``duration_s`` [s]."""
    t = np.arange(0.0, duration_s + 1e-9, dt_s)
    s = t / duration_s
    p = 10 * s**3 - 15 * s**4 + 6 * s**5
    pd = (30 * s**2 - 60 * s**3 + 30 * s**4) / duration_s
    return Setpoints(START_DEG + p[:, None] * AMPLITUDE_DEG, pd[:, None] * AMPLITUDE_DEG, dt_s)


def stream(
    plan: Setpoints,
    faults: Faults | None = None,
    cfg: ControllerConfig | None = None,
    start_offset_deg: np.ndarray | None = None,
    with_sim: bool = True,
    before: Callable[[tuple[str, int]], None] | None = None,
    **sim_changes: object,
) -> tuple[StreamReport, SimResult | None]:
    cfg = cfg or ControllerConfig(port=0, first_message_timeout_s=3.0)
    start = plan.q_deg[0] + (0.0 if start_offset_deg is None else start_offset_deg)
    with EgmStreamer(plan, cfg) as streamer:
        if not with_sim:
            return streamer.run(), None
        sim_cfg = SimConfig(
            sensor=streamer.address, start_deg=tuple(start), comm_timeout_s=0.5, first_answer_timeout_s=0.5, max_s=20
        )
        sim = ControllerSim(replace(sim_cfg, **sim_changes), faults)
        box: dict[str, SimResult] = {}
        thread = threading.Thread(target=lambda: box.setdefault("r", sim.run()))
        thread.start()
        intruder = threading.Thread(target=before, args=(streamer.address,)) if before else None
        if intruder:
            intruder.start()
        try:
            report = streamer.run()
        finally:
            thread.join(timeout=30)
            if intruder:
                intruder.join(timeout=30)
    return report, box["r"]


def received(sim: SimResult) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    q = np.array([r[2] for r in sim.received]).reshape(-1, 6)
    v = np.array([r[3] for r in sim.received]).reshape(-1, 6)
    return q, v, np.array([r[1] for r in sim.received], int)


def assert_plan_in_order(plan: Setpoints, q: np.ndarray, upto: int | None = None) -> None:
    """The received setpoints are the plan's samples in order (never skipped, never repeated) [deg]."""
    n = min(len(plan), len(q)) if upto is None else upto
    assert np.abs(q[:n] - plan.q_deg[:n]).max() <= 0.05


def max_step(q: np.ndarray) -> float:
    return float(np.abs(np.diff(q, axis=0)).max())


@pytest.fixture(scope="module")
def nominal() -> tuple[Setpoints, StreamReport, SimResult]:
    plan = min_jerk(1.0)
    report, sim = stream(plan, cfg=RIDE)
    assert sim is not None
    return plan, report, sim


def test_nominal_stream_is_the_plan_one_setpoint_per_cycle(nominal: tuple[Setpoints, StreamReport, SimResult]) -> None:
    plan, report, sim = nominal
    assert report.ok and report.reason is None and report.samples_sent == len(plan)
    q, v, seq = received(sim)
    assert len(q) == report.cycles  # one EgmSensor per answered EgmRobot
    assert np.array_equal(seq, np.arange(1, len(seq) + 1))  # increasing seqno
    assert_plan_in_order(plan, q)
    assert np.abs(v[: len(plan)] - plan.qd_deg_s).max() <= 0.05  # speedRef = the plan's velocities [deg/s]
    tail = q[len(plan) :]
    assert len(tail) > 0 and np.abs(tail - plan.q_deg[-1]).max() == 0 and np.abs(v[len(plan) :]).max() == 0
    assert np.abs(q[-1] - plan.q_deg[-1]).max() <= 1e-9  # ends on the last point
    assert (q >= IRB4600_Q_MIN_DEG).all() and (q <= IRB4600_Q_MAX_DEG).all()
    assert (np.abs(v) <= IRB4600_V_MAX_DEG_S).all()
    assert np.abs(np.array(sim.feedback_deg[-1]) - plan.q_deg[-1]).max() <= ControllerConfig().converge_deg
    assert report.max_tracking_error_deg < ControllerConfig().tracking_error_deg


def test_cycle_timing_rates(nominal: tuple[Setpoints, StreamReport, SimResult]) -> None:
    """Rates over the run, robust to a loaded machine (the figures themselves: ``python -m
    controller.bench``). The controller's clock keeps 250 Hz on average (a late wake-up is caught up,
    as a controller's clock would be); every controller cycle is accounted for as answered, late or lost;
    the sensor answers most cycles, and answers within a cycle."""
    _, report, sim = nominal
    period = np.diff(sim.send_times_s)
    assert 0.0036 <= float(np.median(period)) <= 0.0044
    assert abs(float(np.mean(period)) - 0.004) <= 0.0002
    assert report.cycles + report.late_cycles + report.lost_cycles + report.wait_cycles == report.controller_cycles
    assert report.controller_cycles <= len(sim.send_times_s)
    assert report.cycles / report.controller_cycles >= 0.5
    assert float(np.median(sim.rtt_s)) < 0.004


@pytest.mark.parametrize(
    "faults, check",
    [
        (Faults(loss=0.05, seed=3), lambda r: 0.015 <= r.lost_cycles / r.cycles <= 0.1),
        (Faults(burst_at=40, burst_cycles=10), lambda r: r.lost_cycles >= 10),
        (Faults(silence_at=40, silence_ms=120.0), lambda r: r.lost_cycles >= 29),
        (Faults(duplicate=0.2, seed=1), lambda r: r.duplicates > 10),
        (Faults(jitter_ms=6.0, seed=2), lambda r: r.late_cycles > 0),
        (Faults(delay_ms=20.0), lambda r: r.max_tracking_error_deg < ControllerConfig().tracking_error_deg),
    ],
    ids=["loss", "burst", "short-silence", "duplicates", "jitter", "delay"],
)
def test_faults_the_stream_rides_through(faults: Faults, check) -> None:
    plan = min_jerk(0.6)
    report, sim = stream(plan, faults, cfg=RIDE)
    assert sim is not None
    assert report.ok, report.reason
    assert check(report)
    q, _, _ = received(sim)
    assert_plan_in_order(plan, q)  # lost or late cycles delay the plan, never skip it ahead
    assert max_step(q) <= max_step(plan.q_deg) + 1e-9  # no jump after a gap
    assert np.abs(q[-1] - plan.q_deg[-1]).max() <= 1e-9


@pytest.mark.parametrize(
    "faults, fault, words",
    [
        (Faults(silence_at=40, silence_ms=300.0), "comm_timeout", "silent for more than 100 ms"),
        (Faults(seqno_reset_at=40), "seqno_reset", "restarted its EGM session"),
        (Faults(motors_off_at=40), "motors_off", "motors off mid-stream"),
        (Faults(rapid_stopped_at=40), "rapid_stopped", "RAPID stopped mid-stream"),
        (Faults(stall_at=40), "tracking_error", "from the commanded path"),
    ],
    ids=["long-silence", "seqno-reset", "motors-off", "rapid-stopped", "stall"],
)
def test_faults_that_end_the_stream_mid_way(faults: Faults, fault: str, words: str) -> None:
    plan = min_jerk(0.6)
    report, sim = stream(plan, faults)
    assert sim is not None
    assert not report.ok and report.fault == fault and words in (report.reason or "")
    assert report.reason is not None and report.reason.count(". ") == 0  # one sentence
    assert 0 < report.samples_sent < len(plan)
    q, v, _ = received(sim)
    assert_plan_in_order(plan, q[:-1])
    # the last message holds the last commanded point with zero speed: no jump, no speed left behind
    assert np.abs(q[-1] - q[-2]).max() == 0 and np.abs(v[-1]).max() == 0
    assert max_step(q) <= max_step(plan.q_deg) + 1e-9


def test_a_controller_clock_at_another_sample_rate_is_refused() -> None:
    """EGM at \\SampleRate 8 ms would run a 4 ms plan at half speed: refused from the controller's own tm."""
    report, sim = stream(min_jerk(0.6), cycle_s=0.008)
    assert sim is not None
    assert report.fault == "sample_rate" and "8.0 ms" in (report.reason or "") and report.samples_sent <= 30


def test_datagrams_from_another_address_are_ignored() -> None:
    """Once the session's controller is known, a stranger's EgmRobot (here a seqno 0 far from the plan, which
    from the controller would end the stream) changes nothing."""
    plan = min_jerk(0.6)
    stranger = egm.EgmRobot()
    stranger.header.seqno = 0
    stranger.feedBack.joints.joints.extend([50.0] * 6)

    def intrude(address: tuple[str, int]) -> None:
        time.sleep(0.25)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.sendto(stranger.SerializeToString(), address)
            s.sendto(b"not protobuf", address)

    report, sim = stream(plan, cfg=RIDE, before=intrude)
    assert sim is not None and report.ok, report.reason
    assert_plan_in_order(plan, received(sim)[0])


def test_the_stream_waits_while_the_mci_is_not_yet_running() -> None:
    """EGM connected before EGMRunJoint runs: the sensor holds the reported position, then streams."""
    plan = min_jerk(0.6)
    report, sim = stream(plan, Faults(mci_stopped_until=50), cfg=RIDE)
    assert sim is not None and report.ok, report.reason
    assert report.wait_cycles >= 40
    q, v, _ = received(sim)
    wait = q[: report.wait_cycles]
    assert np.abs(wait - plan.q_deg[0]).max() <= 1e-9 and not np.abs(v[: report.wait_cycles]).any()
    assert_plan_in_order(plan, q[report.wait_cycles :])


def test_motors_off_at_the_start_is_refused_after_the_wait() -> None:
    plan = min_jerk(0.6)
    cfg = ControllerConfig(port=0, first_message_timeout_s=3.0, start_state_wait_s=0.2)
    report, sim = stream(plan, Faults(motors_off_at=0), cfg=cfg)
    assert sim is not None
    assert report.fault == "motors_off" and "at the start for 0.2 s" in (report.reason or "")
    assert report.samples_sent == 0 and report.wait_cycles > 0
    q, v, _ = received(sim)
    assert np.abs(q - plan.q_deg[0]).max() <= 1e-9 and not np.abs(v).any()  # holds of the reported position only


def test_wrong_joint_count_is_refused_before_any_motion() -> None:
    report, sim = stream(min_jerk(0.6), Faults(wrong_joint_count=True))
    assert sim is not None
    assert report.fault == "joint_count" and "7 joints" in (report.reason or "") and sim.received == []


def test_arm_away_from_the_start_gets_no_motion_only_a_hold() -> None:
    plan = min_jerk(0.6)
    offset = np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    report, sim = stream(plan, start_offset_deg=offset)
    assert sim is not None
    assert report.fault == "away_from_start" and "joint 2" in (report.reason or "") and report.samples_sent == 0
    q, v, _ = received(sim)
    assert len(q) <= 1 and np.allclose(q, plan.q_deg[0] + offset, atol=1e-9) and not np.abs(v).any()
    assert np.abs(np.array(sim.feedback_deg) - (plan.q_deg[0] + offset)).max() <= 1e-9  # it never moved


def test_a_reference_outside_the_joint_limits_is_an_mci_error() -> None:
    plan = min_jerk(0.6)
    q_max = list(IRB4600_Q_MAX_DEG)
    q_max[0] = float(plan.q_deg[0, 0] + 5.0)  # the controller's J1 limit 5 deg ahead of the start
    report, sim = stream(plan, q_max_deg=tuple(q_max))
    assert sim is not None and sim.mci_error is not None and "joint 1" in sim.mci_error
    assert report.fault == "mci_not_running" and "error" in (report.reason or "")


def test_no_controller_ends_after_the_configured_wait() -> None:
    report, _ = stream(min_jerk(0.2), cfg=ControllerConfig(port=0, first_message_timeout_s=0.3), with_sim=False)
    assert report.fault == "no_controller" and "within 0.3 s" in (report.reason or "") and report.cycles == 0


def test_the_stream_report_is_the_json_section(nominal: tuple[Setpoints, StreamReport, SimResult]) -> None:
    doc = nominal[1].to_json()
    for key in ("ok", "reason", "cycles", "late_cycles", "lost_cycles", "max_tracking_error_deg", "duration_s"):
        assert key in doc
    assert doc["ok"] is True and doc["cycles"] == nominal[1].cycles and doc["duration_s"] > 1.0


class _OneByOne:
    """A live-style feed: the plan's samples handed out one per call, the length unknown up front; it keeps
    the feedback it was given, and raises at ``fail_at`` (a bug in the loop behind it)."""

    def __init__(self, plan: Setpoints, fail_at: int | None = None) -> None:
        self.plan, self.k, self.fail_at = plan, 0, fail_at
        self.feedback: list[np.ndarray] = []
        self.times: list[float] = []  # the controller's time stamps of the feedback [s]
        self.nq, self.dt_s, self.start_deg, self.samples_total = plan.nq, plan.dt_s, plan.q_deg[0], None

    def next(self, feedback_deg: np.ndarray, t_s: float) -> tuple[np.ndarray, np.ndarray] | None:
        self.feedback.append(np.array(feedback_deg))
        self.times.append(t_s)
        if self.k == self.fail_at:
            raise RuntimeError("the loop failed")
        if self.k >= len(self.plan):
            return None
        self.k += 1
        return self.plan.q_deg[self.k - 1], self.plan.qd_deg_s[self.k - 1]


def _stream_feed(feed: _OneByOne) -> tuple[StreamReport | BaseException, SimResult]:
    with EgmStreamer(feed, RIDE) as streamer:
        sim_cfg = SimConfig(
            sensor=streamer.address, start_deg=tuple(feed.start_deg), first_answer_timeout_s=0.5, max_s=20
        )
        sim = ControllerSim(sim_cfg)
        box: dict[str, SimResult] = {}
        thread = threading.Thread(target=lambda: box.setdefault("r", sim.run()))
        thread.start()
        try:
            out: StreamReport | BaseException = streamer.run()
        except RuntimeError as exc:
            out = exc
        finally:
            thread.join(timeout=30)
    return out, box["r"]


def test_a_feed_of_unknown_length_is_streamed_sample_by_sample_with_the_feedback() -> None:
    """A feed asked once per answered cycle, given that cycle's feedback: the same stream as the plan's,
    ``samples_total`` unknown (None in the JSON), the last point held until the arm settles."""
    plan = min_jerk(0.6)
    feed = _OneByOne(plan)
    report, sim = _stream_feed(feed)
    assert isinstance(report, StreamReport) and report.ok, report
    assert report.samples_sent == len(plan) and report.samples_total is None
    assert report.to_json()["samples_total"] is None
    q, v, _ = received(sim)
    assert_plan_in_order(plan, q)
    assert np.abs(q[len(plan) :] - plan.q_deg[-1]).max() == 0 and np.abs(v[len(plan) :]).max() == 0
    fed = np.array(feed.feedback)
    assert len(fed) == len(plan) + 1  # asked until it said None, then only held
    sim_feedback = np.array(sim.feedback_deg)
    assert all(np.abs(sim_feedback - f).max(axis=1).min() < 1e-9 for f in fed)  # the controller's own numbers


def test_a_feed_that_raises_holds_the_last_point_then_the_error_rises() -> None:
    plan = min_jerk(0.6)
    out, sim = _stream_feed(_OneByOne(plan, fail_at=50))
    assert isinstance(out, RuntimeError)
    q, v, _ = received(sim)
    assert len(q) == 51 and np.abs(q[-1] - plan.q_deg[49]).max() == 0 and np.abs(v[-1]).max() == 0


class _WithInputs(_OneByOne):
    """A closed loop's feed with inputs of its own (a sensor's sweeps): a byte in its socket before the
    stream starts and one written during cycle 20, both to be taken in between two cycles."""

    def __init__(self, plan: Setpoints) -> None:
        super().__init__(plan)
        self.mine, self.theirs = socket.socketpair()
        self.theirs.send(b"s")  # in before the controller's first cycle
        self.taken: list[tuple[int, int]] = []  # (samples asked for so far, bytes taken in)

    def next(self, feedback_deg: np.ndarray, t_s: float) -> tuple[np.ndarray, np.ndarray] | None:
        if self.k == 20:
            self.theirs.send(b"s")
        return super().next(feedback_deg, t_s)

    def wakers(self) -> list[socket.socket]:
        return [self.mine]

    def between_cycles(self) -> None:
        self.taken.append((len(self.feedback), len(self.mine.recv(16))))


def test_a_feeds_own_inputs_are_taken_in_between_cycles_once_it_streams() -> None:
    """The streamer waits on the feed's inputs with the controller's socket and hands them over as they
    come: the byte sent during cycle 20 is taken in before cycle 21 asks for a sample, the one in before
    the stream only once the first cycle was answered; the stream is the plan's, one sample per cycle."""
    plan = min_jerk(0.4)
    feed = _WithInputs(plan)
    try:
        report, sim = _stream_feed(feed)
    finally:
        feed.mine.close()
        feed.theirs.close()
    assert isinstance(report, StreamReport) and report.ok, report
    assert feed.taken and feed.taken[0][0] >= 1  # not before the stream ran
    assert sum(n for _, n in feed.taken) == 2 and any(asked == 21 for asked, _ in feed.taken), feed.taken
    q, _, _ = received(sim)
    assert_plan_in_order(plan, q)
