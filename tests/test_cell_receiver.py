"""The live receiver's logic (``mooring.cell.ouster_receiver.receive``) on the bundled OS-1-128 capture's
packets, the shared sweep ring (``mooring.cell.sweep_slots``) and the aimed live window
(``mooring.cell.sensor_window.aimed_half_deg``): the window's scan, decoded as its packets come and
written into the ring, equals the whole sweep's cut to the window; a window missing a packet is incomplete
and has no scan; a slot written again is never read as the sweep it held."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from configkit import ConfigError
from mooring.cell.config import LoopConfig
from mooring.cell.ouster_receiver import SweepMessage, SweepWriter, failure_message, failure_of, receive
from mooring.cell.sensor_window import WindowCache, aimed_half_deg, window_of
from mooring.cell.sweep_slots import SharedScan, SlotRef, SlotsSpec, SweepOverwritten, SweepSlots
from perception.ouster.errors import OusterPacketError, SensorSilent
from perception.ouster.frames import FrameAssembler, ScanTables, lidar_scan
from perception.ouster.meta import load_meta
from perception.ouster.sources import capture_packets
from perception.scan import Scan
from perception.sim import SCAN_DTYPE

DATA = Path(__file__).resolve().parents[1] / "data" / "ouster"
CAP128, META128 = DATA / "OS-1-128_v2.3.0_1024x10_lb_n3.pcap", DATA / "OS-1-128_v2.3.0_1024x10.json"


def _received(
    packets: list, half_deg: float = 45.0, azimuth: float | None = None, to_worker: list | None = None
) -> tuple[list, SweepSlots]:
    meta = load_meta(META128)
    ring = SweepSlots.create(meta.beams * meta.columns)
    sent: list = []

    def worker(shared: object) -> None:  # the worker's pipe: what it got, and how much the loop had by then
        assert to_worker is not None
        to_worker.append((shared, len(sent)))

    writer = SweepWriter(meta, "udp", ring)
    receive(iter(packets), meta, str(CAP128), True, lambda: (azimuth, half_deg), writer, sent.append,
            to_worker=None if to_worker is None else worker)  # fmt: skip
    return sent, ring


def _whole_sweeps() -> list:
    meta = load_meta(META128)
    asm, tables = FrameAssembler(meta, "x"), ScanTables.of(meta, "lidar")
    out = []
    for p in capture_packets(CAP128, meta):
        out += [(f.frame_id, lidar_scan(f, meta, tables)) for f in asm.add(p.payload, p.host_ns, p.where) if f.complete]
    return out


@pytest.mark.parametrize("half_deg", [45.0, 20.0])
def test_the_window_written_into_the_ring_is_the_whole_sweeps_window(half_deg: float) -> None:
    meta = load_meta(META128)
    packets = list(capture_packets(CAP128, meta))
    sent, ring = _received(packets, half_deg)
    try:
        assert sent[0] == ("first", packets[0].host_ns)
        sweeps = [m for kind, m in sent if kind == "sweep"]
        whole = dict(_whole_sweeps())
        win = WindowCache(meta).get(None, half_deg)
        used = [m for m in sweeps if m.note.frame_id in whole]
        assert len(used) == 3 and all(isinstance(m, SweepMessage) and m.note.complete and m.ref for m in used)
        for m in used:
            assert m.width == win.columns.size and m.height == meta.beams
            got = ring.read(m.ref)
            want = window_of(whole[m.note.frame_id], win.columns).points
            for name in ("x", "y", "z", "range", "reflectivity", "noise", "ring", "intensity"):
                assert np.array_equal(got[name], want[name]), name
            # t counts from the window's first raw column here, from the sweep's first in the whole sweep
            hit = want["range"] > 0
            assert np.unique(want["t"][hit].astype(np.int64) - got["t"][hit].astype(np.int64)).size == 1
            # ready at the arrival of the packet that brought the window's last raw column (no wrap here)
            last = next(p for p in packets if p.host_ns == m.note.host_ready_ns)
            c0 = _first_column(meta, last)
            assert c0 <= int(win.raw.max()) < c0 + meta.columns_per_packet
    finally:
        ring.close()


def test_a_window_missing_a_packet_is_incomplete_and_has_no_scan() -> None:
    meta = load_meta(META128)
    packets = list(capture_packets(CAP128, meta))
    win = WindowCache(meta).get(None, 45.0)
    per = meta.columns_per_packet
    # the second frame's packet holding the window's middle raw column
    cols = [_first_column(meta, p) for p in packets]
    second = next(i for i in range(1, len(cols)) if cols[i] < cols[i - 1])
    k = second + int(win.raw[win.raw.size // 2]) // per
    assert cols[k] <= int(win.raw[win.raw.size // 2]) < cols[k] + per
    sent, ring = _received(packets[:k] + packets[k + 1 :])
    try:
        sweeps = [m for kind, m in sent if kind == "sweep"]
        hit = [m for m in sweeps if not m.note.complete]
        assert hit and all(m.ref is None for m in hit)
        assert any("never came" in (m.note.problem or "") for m in hit)
    finally:
        ring.close()


def _first_column(meta: object, packet: object) -> int:
    from ouster.sdk import core

    pf = core.PacketFormat(meta.info)  # type: ignore[attr-defined]
    buf = np.frombuffer(packet.payload, np.uint8)  # type: ignore[attr-defined]
    return int(np.asarray(pf.packet_header(core.ColHeader.MEASUREMENT_ID, buf))[0])


def test_the_rest_of_a_used_sweep_is_not_decoded_and_cannot_be_made_a_scan() -> None:
    meta = load_meta(META128)
    asm = FrameAssembler(meta, "x")
    packets = list(capture_packets(CAP128, meta))
    win = WindowCache(meta).get(None, 45.0)
    ended = []
    for p in packets:
        ended += asm.add(p.payload, p.host_ns, p.where)
        cur = asm.current
        if cur is not None and not cur.fields_dropped:
            asm.fill(cur, win.raw_mask)
            assert all(not win.raw_mask[c : c + meta.columns_per_packet].any() for _, c in cur.pending)
            if cur.seen[win.raw].all():
                asm.drop_fields(cur)
    used = [f for f in ended if f.fields_dropped]
    assert used and all(not f.pending for f in used)
    with pytest.raises(ValueError, match="dropped"):
        lidar_scan(used[0], meta)


@contextlib.contextmanager
def _ring_with_a_sweep() -> Iterator[tuple[SweepSlots, SweepSlots, SlotRef]]:
    """A ring of two 10-point slots, a reader attached to it (another process's side) and a first sweep
    (every range 7) published: ``(ring, reader, the sweep's reference)``; both closed after."""
    ring = SweepSlots.create(10, slots=2)
    other = SweepSlots.attach(ring.spec)
    try:
        ring.writable(0)["range"][:10] = 7
        yield ring, other, ring.publish(0, 10)
    finally:
        other.close()
        ring.close()


def test_a_slot_written_again_is_never_read_as_the_sweep_it_held() -> None:
    with _ring_with_a_sweep() as (ring, other, ref):
        assert other.read(ref)["range"].tolist() == [7] * 10
        ring.writable(1)
        ring.publish(1, 5)
        assert other.read(ref)["range"].tolist() == [7] * 10  # a slot of its own
        ring.writable(2)  # the first slot again
        with pytest.raises(SweepOverwritten):
            other.read(ref)
        with pytest.raises(ValueError, match="does not fit"):
            ring.publish(2, 11)


def test_a_slot_seen_in_place_is_the_sweeps_until_the_writer_comes_round() -> None:
    with _ring_with_a_sweep() as (ring, other, ref):
        view = other.view(ref)
        try:
            assert view["range"].tolist() == [7] * 10 and np.shares_memory(view, other.data[0])  # not copied
            ring.writable(1)
            ring.publish(1, 5)
            assert other.holds(ref)  # a slot of its own
            ring.writable(2)["range"][:10] = 9  # the first slot again, while the view is in use
            assert not other.holds(ref)  # so whoever used the view knows its points may be another sweep's
            with pytest.raises(SweepOverwritten):
                other.view(ref)
            ring.publish(2, 10)
            assert not other.holds(ref)
        finally:
            del view  # the shared memory closes only once no view of it is left


def test_the_receivers_failures_cross_the_pipe_as_their_kind() -> None:
    silent = failure_of(failure_message(SensorSilent("udp://127.0.0.1:7502", 2.0)), "udp")
    assert isinstance(silent, SensorSilent) and "2 s" in str(silent)
    refused = failure_of(failure_message(OusterPacketError("udp://x", "has a 12608-byte lidar packet")), "udp")
    assert type(refused) is OusterPacketError and "12608" in str(refused)


def test_the_aimed_window_holds_the_head_within_its_floor_and_cap() -> None:
    loop = LoopConfig()
    r = 0.158
    far = aimed_half_deg(loop, np.array([0.0, -1.15, 0.0]), -0.5 * np.pi, 0.005, r)
    near = aimed_half_deg(loop, np.array([0.0, -0.6, 0.0]), -0.5 * np.pi, 0.005, r)
    assert far == loop.window_min_half_deg  # 1.15 m below: the head and its margin subtend 16 deg
    assert loop.window_min_half_deg < near < loop.window_half_deg
    assert near == pytest.approx(np.degrees(np.arcsin((r + loop.window_margin_m + 3 * 0.005) / 0.6)))
    # the head predicted off the window's centre widens it by that angle; an uncertain one by its sigmas
    off = aimed_half_deg(loop, np.array([0.6 * np.sin(0.2), -0.6 * np.cos(0.2), 0.0]), -0.5 * np.pi, 0.005, r)
    assert off == pytest.approx(near + np.degrees(0.2))
    assert aimed_half_deg(loop, np.array([0.0, -1.15, 0.0]), -0.5 * np.pi, 0.5, r) == loop.window_half_deg
    assert aimed_half_deg(loop, np.array([0.0, -0.2, 0.0]), -0.5 * np.pi, 0.0, r) == loop.window_half_deg


def test_a_floor_wider_than_the_window_is_refused() -> None:
    with pytest.raises(ConfigError, match="window_min_half_deg"):
        LoopConfig(window_min_half_deg=50.0)


def test_an_address_the_receiver_cannot_listen_on_is_the_sources_failure() -> None:
    from mooring.cell.frames import PerceptionFailed
    from mooring.cell.ouster import live_ouster_source
    from perception.ouster.errors import OusterError

    source = live_ouster_source("udp://192.0.2.1:7502", str(META128), LoopConfig(), 1.0)  # not this host's
    try:
        source.start()
        assert isinstance(source.failure, OusterError) and "cannot be listened on" in str(source.failure)
        assert not source.bound
        with pytest.raises(PerceptionFailed, match="cannot be listened on"):
            source.plan(0, None, True)
    finally:
        source.close()
    assert source._proc is None and source._slots is None  # the receiver and the ring are gone


def test_the_worker_is_sent_each_complete_windows_slot_first_and_never_an_incomplete_one() -> None:
    """With the worker's pipe, each complete window's slot goes to the worker (to detect ahead) just before
    the loop's message of it, the same slot and layout; an incomplete window (a packet lost) never."""
    meta = load_meta(META128)
    packets = list(capture_packets(CAP128, meta))
    win = WindowCache(meta).get(None, 45.0)
    per = meta.columns_per_packet
    lost = next(
        i for i, p in enumerate(packets) if _first_column(meta, p) <= int(win.raw[3]) < _first_column(meta, p) + per
    )
    early: list = []
    sent, ring = _received(packets[:lost] + packets[lost + 1 :], to_worker=early)
    try:
        sweeps = [m for kind, m in sent if kind == "sweep"]
        complete = [m for m in sweeps if m.ref is not None]
        assert complete and any(m.ref is None and not m.note.complete for m in sweeps)  # the one with the loss
        assert [e.ref for e, _ in early] == [m.ref for m in complete]
        for (shared, before), m in zip(early, complete, strict=True):
            assert isinstance(shared, SharedScan) and shared.slots == ring.spec
            assert (shared.width, shared.height, shared.source) == (m.width, m.height, m.source)
            assert sent[before][1] is m  # the loop's message of it came right after
    finally:
        ring.close()


def test_a_detection_ahead_is_used_by_its_own_job_only() -> None:
    """The worker's bookkeeping of detections ahead: the newest early sweep only; a job takes the detection
    of its own slot (once); a detection of an older sweep than the job's is dropped (the loop went on to a
    newer sweep), one of a newer sweep is kept for that sweep's job; an early sweep the loop's jobs already
    passed is never detected."""
    from mooring.cell.measure import Detected
    from mooring.cell.sensor_worker import Ahead
    from perception.types import Detection

    spec = SlotsSpec("ring", 16, 10)

    def shared(seq: int) -> SharedScan:
        return SharedScan(spec, SlotRef(seq % 16, seq, 10), 1, 10, f"udp#{seq}")

    scan = Scan(points=np.zeros(10, SCAN_DTYPE), width=1, height=10, order="column-major")
    det = Detected(Detection(found=False, method="3dfm"), 8.0, 8.0)
    ahead = Ahead()
    ahead.offer(shared(3))
    ahead.offer(shared(4))  # the newest only
    sweep = ahead.take_pending()
    assert sweep is not None and sweep.ref.seq == 4 and ahead.take_pending() is None
    ahead.keep(4, scan, det, 1.0)
    assert ahead.for_job(3) is None  # an older sweep's job: detected when it comes, the one ahead kept
    assert ahead.for_job(4) == (scan, det, 1.0) and ahead.for_job(4) is None  # its own job, once
    ahead.offer(shared(4))  # an early sweep already taken by its job: never detected again
    assert ahead.take_pending() is None
    ahead.offer(shared(5))
    sweep = ahead.take_pending()
    assert sweep is not None
    ahead.keep(5, scan, det, 2.0)
    assert ahead.for_job(6) is None and ahead.for_job(5) is None  # the loop went on to 6: 5's is dropped
    ahead.offer(shared(7))
    assert ahead.for_job(7) is None and ahead.take_pending() is None  # its job came first: not detected ahead


@pytest.mark.parametrize("half_deg, at_wrap", [(45.0, False), (20.0, False), (20.0, True)])
def test_the_window_projected_as_it_comes_is_the_windows_scan_value_for_value(
    half_deg: float, at_wrap: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The receiver projects a window's points as its packets come and only finishes them at its last
    packet: every field of every point (``t`` too) is the whole window's projection at that packet, bit
    for bit (the same windows with the projection turned off), about the image's wrap too."""
    from mooring.cell.ouster_receiver import WindowProjection

    meta = load_meta(META128)
    packets = list(capture_packets(CAP128, meta))
    azimuth = float(WindowCache(meta).column_azimuth_rad[0]) if at_wrap else None
    finished: list[int] = []
    finish = WindowProjection.finish
    monkeypatch.setattr(WindowProjection, "finish", lambda self, view: finished.append(1) or finish(self, view))
    as_it_came, ring = _received(packets, half_deg, azimuth)
    assert len(finished) == 3  # each window projected as it came, finished at its last packet
    try:
        got = [ring.read(m.ref) for kind, m in as_it_came if kind == "sweep" and m.ref is not None]
    finally:
        ring.close()
    monkeypatch.setattr(WindowProjection, "complete", lambda self, view: False)  # the whole window at the end
    at_once, ring = _received(packets, half_deg, azimuth)
    try:
        want = [ring.read(m.ref) for kind, m in at_once if kind == "sweep" and m.ref is not None]
    finally:
        ring.close()
    assert len(got) == len(want) == 3
    win = WindowCache(meta).get(azimuth, half_deg)
    assert not at_wrap or (0 in win.columns and meta.columns - 1 in win.columns)
    for a, b in zip(got, want, strict=True):
        assert a.tobytes() == b.tobytes()
