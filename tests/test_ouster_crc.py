"""Firmware 3.x's packet CRC: a packet whose CRC-64 does not hold is never used and its frame is incomplete;
on firmware 2.x (the bundled captures) the footer is not a CRC and is not checked."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from perception.ouster.frames import FrameAssembler
from perception.ouster.meta import load_meta
from perception.ouster.sources import capture_packets

DATA = Path(__file__).resolve().parents[1] / "data" / "ouster"
CAP, META = DATA / "OS-1-128_v2.3.0_1024x10_lb_n3.pcap", DATA / "OS-1-128_v2.3.0_1024x10.json"


def _fw3_meta(tmp_path: Path) -> Path:
    path = tmp_path / "fw3.json"
    path.write_text(META.read_text().replace('"build_rev": "v2.3.0"', '"build_rev": "v3.0.1"'))
    return path


def _with_crc(payloads: list[bytes], pf: object) -> list[bytes]:
    out = []
    for p in payloads:
        b = np.frombuffer(p, np.uint8).copy()
        crc = int(pf.calculate_crc(b))  # type: ignore[attr-defined]
        b[-8:] = np.frombuffer(crc.to_bytes(8, "little"), np.uint8)
        out.append(b.tobytes())
    return out


def _frames(meta_path: Path, payloads: list[bytes]) -> list:
    meta = load_meta(meta_path)
    asm = FrameAssembler(meta, "test")
    out = []
    for k, p in enumerate(payloads):
        out += asm.add(p, k)
    return out


def test_a_packet_failing_its_crc_makes_its_frame_incomplete_on_firmware_3(tmp_path: Path) -> None:
    fw3 = _fw3_meta(tmp_path)
    meta = load_meta(fw3)
    assert meta.firmware.startswith("v3")
    raw = [p.payload for p in capture_packets(CAP, load_meta(META))]
    good = _with_crc(raw, meta.format)
    assert [f.complete for f in _frames(fw3, good)] == [True, True, True]
    bad = list(good)
    flipped = bytearray(bad[64 + 10])
    flipped[200] ^= 0x10  # a bit of a pixel's range in the second frame's 11th packet
    bad[64 + 10] = bytes(flipped)
    frames = _frames(fw3, bad)
    assert [f.complete for f in frames] == [True, False, True]
    assert any("failed its CRC" in p for p in frames[1].problems)
    assert any("never came" in p for p in frames[1].problems)  # its columns were not used


def test_firmware_2_footers_are_not_checked() -> None:
    raw = [p.payload for p in capture_packets(CAP, load_meta(META))]  # their footers are no CRC
    assert [f.complete for f in _frames(META, raw)] == [True, True, True]
