"""The vectorised Ouster decoding (``perception.ouster.decode``, ``ScanTables``) against the SDK's and the
per-packet path, on both bundled captures; the live window's scan against the whole sweep's."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from perception.ouster.decode import FieldDecoder
from perception.ouster.frames import (
    FrameAssembler,
    ScanTables,
    frame_scan,
    lidar_scan,
    tables_scan,
    to_lidar_frame,
)
from perception.ouster.meta import load_meta
from perception.ouster.sources import capture_packets

DATA = Path(__file__).resolve().parents[1] / "data" / "ouster"
CAPTURES = [
    (DATA / "OS-1-64_1024x10_fw20.pcap", DATA / "OS-1-64_sensor_config_reduced.json"),
    (DATA / "OS-1-128_v2.3.0_1024x10_lb_n3.pcap", DATA / "OS-1-128_v2.3.0_1024x10.json"),
]


def _frames(cap: Path, meta_path: Path, decoded: bool) -> list:
    meta = load_meta(meta_path)
    asm = FrameAssembler(meta, str(cap))
    if not decoded:
        asm.decoder = None  # the SDK's packet_field, packet by packet
    out = []
    for p in capture_packets(cap, meta):
        out += asm.add(p.payload, p.host_ns, p.where)
    return out


@pytest.mark.parametrize("cap, meta_path", CAPTURES, ids=["os1-64-legacy", "os1-128-rng15"])
def test_the_decoder_equals_the_sdks_packet_field_on_every_packet(cap: Path, meta_path: Path) -> None:
    from ouster.sdk import core

    meta = load_meta(meta_path)
    pf = core.PacketFormat(meta.info)
    fields = tuple(f for f in ("RANGE", "REFLECTIVITY", "NEAR_IR", "SIGNAL") if f in set(pf.fields))
    dec = FieldDecoder.of(pf, fields)
    assert dec is not None, "the bundled profiles' fields are bit runs"
    bufs = np.stack([np.frombuffer(p.payload, np.uint8) for p in capture_packets(cap, meta)])
    for name in fields:
        ours = dec.decode(bufs, name)
        sdk = np.stack([np.asarray(pf.packet_field(name, b)) for b in bufs])
        np.testing.assert_array_equal(ours, sdk, err_msg=name)


@pytest.mark.parametrize("cap, meta_path", CAPTURES, ids=["os1-64-legacy", "os1-128-rng15"])
def test_frames_decoded_in_one_pass_equal_the_per_packet_path(cap: Path, meta_path: Path) -> None:
    fast, slow = _frames(cap, meta_path, True), _frames(cap, meta_path, False)
    assert [f.frame_id for f in fast] == [f.frame_id for f in slow] and fast
    for a, b in zip(fast, slow):
        assert a.problems == b.problems
        for name in ("range_mm", "reflectivity", "near_ir", "signal", "timestamp_ns", "valid"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


class _NotARun:
    """A packet format whose one field takes two value bits from one pixel bit (not a plain run)."""

    columns_per_packet, pixels_per_column, col_size, col_header_size, col_footer_size = 1, 1, 8, 4, 0
    packet_header_size, lidar_packet_size = 0, 8

    def packet_field(self, name: str, buf: np.ndarray) -> np.ndarray:
        return np.array([[int(buf[4]) * 3]], np.uint32)


def test_a_layout_that_is_not_a_bit_run_is_not_decoded_by_numpy() -> None:
    assert FieldDecoder.of(_NotARun(), ("RANGE",)) is None


def test_a_duplicated_packet_fills_its_columns_from_the_later_copy() -> None:
    from ouster.sdk import core

    cap, meta_path = CAPTURES[1]
    meta = load_meta(meta_path)
    pf = core.PacketFormat(meta.info)
    packets = list(capture_packets(cap, meta))
    again = core.LidarPacket(pf)  # packet 4 again, its ranges changed
    again.buf[:] = np.frombuffer(packets[4].payload, np.uint8)
    later = (np.asarray(pf.packet_field("RANGE", again.buf)) + 800).astype(np.uint32)
    pf.set_field(again, "RANGE", later)
    later = np.asarray(pf.packet_field("RANGE", again.buf))  # as the profile holds it (8 mm units)
    cols = np.asarray(pf.packet_header(core.ColHeader.MEASUREMENT_ID, again.buf), np.int64)
    got = []
    for decoded in (True, False):
        asm = FrameAssembler(meta, str(cap))
        if not decoded:
            asm.decoder = None
        out = []
        for k, p in enumerate(packets[:70]):
            payload = bytes(again.buf) if k == 5 else p.payload
            out += asm.add(payload, p.host_ns, p.where)
        frame = out[0]
        assert not frame.complete and "came twice" in " ".join(frame.problems)
        np.testing.assert_array_equal(frame.range_mm[:, cols], later)
        got.append(frame.range_mm)
    np.testing.assert_array_equal(got[0], got[1])


@pytest.mark.parametrize("cap, meta_path", CAPTURES, ids=["os1-64-legacy", "os1-128-rng15"])
def test_the_lidar_tables_give_to_lidar_frames_points(cap: Path, meta_path: Path) -> None:
    meta = load_meta(meta_path)
    frame = next(f for f in _frames(cap, meta_path, True) if f.complete)
    old = to_lidar_frame(frame_scan(frame, meta), meta)
    new = lidar_scan(frame, meta)
    for name in "xyz":
        assert np.abs(old.points[name].astype(float) - new.points[name].astype(float)).max() < 1e-5
        none = new.points["range"] == 0
        assert np.all(new.points[name][none] == 0) and not np.signbit(new.points[name][none]).any()
    for name in ("intensity", "t", "reflectivity", "ring", "noise", "range"):
        np.testing.assert_array_equal(old.points[name], new.points[name], err_msg=name)
    with pytest.raises(ValueError, match="lidar frame"):
        frame_scan(frame, meta, ScanTables.of(meta, "lidar"))


def test_a_window_scan_is_the_whole_sweeps_columns() -> None:
    cap, meta_path = CAPTURES[1]
    meta = load_meta(meta_path)
    frame = next(f for f in _frames(cap, meta_path, True) if f.complete)
    tables = ScanTables.of(meta, "lidar")
    cols = (np.arange(-128, 129) + 700) % meta.columns  # a window across nothing in particular
    cols = np.concatenate([cols, (np.arange(1000, 1040)) % meta.columns])  # and one across the wrap
    whole = tables_scan(frame, tables)
    win = tables_scan(frame, tables, columns=cols)
    assert (win.width, win.height) == (cols.size, meta.beams)
    expect = whole.points.reshape(meta.columns, meta.beams)[cols].reshape(-1)
    np.testing.assert_array_equal(win.points, expect)
    one = cols[:257]  # one run of consecutive columns: the tables read as views
    assert len(tables.points_of(one)) == 1 and len(tables.points_of(cols)) == 3
    expect = whole.points.reshape(meta.columns, meta.beams)[one].reshape(-1)
    np.testing.assert_array_equal(tables_scan(frame, tables, columns=one).points, expect)
