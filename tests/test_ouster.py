"""The real sensor: the bundled Ouster captures converted and checked against the SDK's own decoding, the
frame layout, every refusal (truncated, corrupt, another sensor's metadata), incomplete frames (packets
removed, duplicated, reordered), the clock offset, and the live path: a capture replayed over 127.0.0.1
from another process gives the file's frames; a silent sensor is refused."""

from __future__ import annotations

import socket
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from perception.convert import main as convert
from perception.io import read_pcd
from perception.ouster.check import check_capture
from perception.ouster.meta import load_meta
from perception.ouster.sources import ClockOffset, FrameStream, capture_packets
from perception.sim import SCAN_DTYPE

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "data" / "ouster"
CAP64, META64 = DATA / "OS-1-64_1024x10_fw20.pcap", DATA / "OS-1-64_sensor_config_reduced.json"
CAP128, META128 = DATA / "OS-1-128_v2.3.0_1024x10_lb_n3.pcap", DATA / "OS-1-128_v2.3.0_1024x10.json"
CAPTURES = [(CAP64, META64, 64, 1), (CAP128, META128, 128, 3)]


def _records(path: Path) -> tuple[bytes, list[bytes]]:
    """A classic pcap's global header and its records (record header + data), for editing."""
    raw = path.read_bytes()
    out, off = [], 24
    while off < len(raw):
        incl = struct.unpack("<I", raw[off + 8 : off + 12])[0]
        out.append(raw[off : off + 16 + incl])
        off += 16 + incl
    return raw[:24], out


def _is_lidar(record: bytes) -> bool:
    return struct.unpack("!H", record[16 + 14 + 20 + 2 : 16 + 14 + 20 + 4])[0] == 7502


def _write(path: Path, head: bytes, records: list[bytes]) -> Path:
    path.write_bytes(head + b"".join(records))
    return path


def _refused(argv: list[str], capsys: pytest.CaptureFixture[str], match: str) -> None:
    assert convert(argv) == 2
    err = capsys.readouterr().err
    assert match in err and err.count("\n") == 1 and err.startswith("error: ") and "Traceback" not in err


@pytest.mark.parametrize("capture, meta, beams, n_frames", CAPTURES)
def test_converted_frames_equal_the_sdks_decoding(capture: Path, meta: Path, beams: int, n_frames: int) -> None:
    checks, _ = check_capture(capture, load_meta(meta))
    assert len(checks) == n_frames
    for c in checks:
        assert c.xyz_mm <= 1.0 and c.range_mm == 0 and c.t_us <= 1.0 and c.valid_mismatch == 0, c
        assert c.valid_pixels > 10_000


@pytest.mark.parametrize("capture, meta, beams, n_frames", CAPTURES)
def test_convert_writes_the_dataset_layout(
    tmp_path: Path, capture: Path, meta: Path, beams: int, n_frames: int
) -> None:
    out = tmp_path / "out"
    assert convert([str(capture), "--meta", str(meta), "--out", str(out)]) == 0
    files = sorted(out.glob("frame_*.pcd"))
    assert [f.name for f in files] == [f"frame_{k:04d}.pcd" for k in range(n_frames)]
    rows = (out / "frames.csv").read_text().splitlines()
    assert rows[0] == "file,frame_id,t_first_ns,t_last_ns,valid_columns" and len(rows) == n_frames + 1
    scan = read_pcd(files[0])
    assert (scan.height, scan.width) == (beams, 1024) and scan.order == "column-major"
    assert scan.points.dtype == SCAN_DTYPE
    assert (scan.image("ring") == np.arange(beams)[:, None]).all()
    valid = scan.valid
    rng = scan.image("range")
    assert (rng[~valid] == 0).all() and (rng[valid] > 0).all()  # no return: 0 0 0 and range 0
    # range [mm] is the distance along the beam (the beam origin sits off the sensor frame's origin)
    norm_mm = np.linalg.norm(scan.xyz, axis=-1)[valid] * 1e3
    assert np.median(np.abs(norm_mm - rng[valid])) < 40.0
    t = scan.image("t").astype(np.int64)
    assert t.min() == 0 and 99.0e6 < t.max() < 100.0e6  # ns since the frame's first column; a frame ~99.9 ms
    # destaggered: within a column, all rows fired within about a column's stagger (not a full sweep)
    spread = t.max(axis=0) - t.min(axis=0)
    assert np.median(spread) < 3e6
    _, first, last, cols = rows[1].split(",")[1:]
    assert int(last) - int(first) == int(t.max()) and int(cols) == 1024


def test_a_truncated_capture_is_refused_and_nothing_is_written(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    cut = tmp_path / "cut.pcap"
    cut.write_bytes(CAP128.read_bytes()[:1_000_000])
    out = tmp_path / "out"
    _refused([str(cut), "--meta", str(META128), "--out", str(out)], capsys, "is truncated in record")
    assert list(out.iterdir()) == []


def test_flipped_bits_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    head, recs = _records(CAP64)
    # a record header's captured length
    bad = bytearray(recs[5])
    bad[8 + 2] ^= 0x40
    _refused([str(_write(tmp_path / "a.pcap", head, recs[:5] + [bytes(bad)] + recs[6:])), "--meta", str(META64),
              "--out", str(tmp_path / "o1")], capsys, "record 6")  # fmt: skip
    # a column's measurement id (LEGACY: bytes 8-9 of each column header)
    lidar = [i for i, r in enumerate(recs) if _is_lidar(r)]
    bad = bytearray(recs[lidar[3]])
    bad[16 + 42 + 8 + 1] ^= 0x80
    _refused([str(_write(tmp_path / "b.pcap", head, recs[: lidar[3]] + [bytes(bad)] + recs[lidar[3] + 1 :])),
              "--meta", str(META64), "--out", str(tmp_path / "o2")], capsys, "measurement ids")  # fmt: skip
    # the pcap magic
    _refused([str(_write(tmp_path / "c.pcap", b"\x00" + head[1:], recs)), "--meta", str(META64),
              "--out", str(tmp_path / "o3")], capsys, "not a pcap file")  # fmt: skip


@pytest.mark.parametrize(
    "capture, meta, match",
    [
        (CAP64, META128, "12608-byte lidar packet 1"),
        (CAP128, META64, "8448-byte lidar packet 1"),
    ],
)
def test_another_sensors_metadata_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], capture: Path, meta: Path, match: str
) -> None:
    _refused([str(capture), "--meta", str(meta), "--out", str(tmp_path / "o")], capsys, match)


def test_not_metadata_and_not_a_capture_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    junk = tmp_path / "meta.json"
    junk.write_text('{"hello": 1}')
    _refused([str(CAP64), "--meta", str(junk), "--out", str(tmp_path / "o")], capsys, "sensor metadata")
    _refused(
        [str(CAP64), "--meta", str(tmp_path / "none.json"), "--out", str(tmp_path / "o")], capsys, "does not exist"
    )
    _refused([str(META64), "--meta", str(META64), "--out", str(tmp_path / "o")], capsys, "not a pcap file")


def _frames(path: Path, meta: Path) -> list:
    m = load_meta(meta)
    return list(FrameStream(capture_packets(path, m), m, str(path)))


def test_removed_duplicated_and_reordered_packets_give_incomplete_frames(tmp_path: Path) -> None:
    head, recs = _records(CAP128)
    lidar = [i for i, r in enumerate(recs) if _is_lidar(r)]
    assert len(lidar) == 192
    k = lidar[64 + 20]  # a packet in the middle of the second frame
    cases = {
        "removed": recs[:k] + recs[k + 1 :],
        "duplicated": recs[: k + 1] + [recs[k]] + recs[k + 1 :],
        "reordered": recs[:k] + [recs[lidar[64 + 21]], recs[k]] + [r for i, r in enumerate(recs) if i > k and i != lidar[64 + 21]],
    }  # fmt: skip
    words = {"removed": "never came", "duplicated": "twice", "reordered": "out of order"}
    for name, records in cases.items():
        frames = _frames(_write(tmp_path / f"{name}.pcap", head, records), META128)
        assert [f.complete for f in frames] == [True, False, True], name
        assert any(words[name] in p for p in frames[1].problems), (name, frames[1].problems)
    # a whole frame's worth removed from the end: the last frame is incomplete, never written
    frames = _frames(_write(tmp_path / "end.pcap", head, recs[: lidar[150]]), META128)
    assert [f.complete for f in frames] == [True, True, False]
    assert frames[-1].valid_columns == (150 - 128) * 16


def test_the_clock_offset_is_the_smallest_arrival_delay() -> None:
    clock = ClockOffset(window=100)
    rng = np.random.default_rng(0)
    offset = 1_700_000_000_000_000_000
    for k in range(200):
        t = 1_000_000 * k
        clock.update(t, t + offset + 50_000 + int(rng.exponential(200_000)))
    assert abs(clock.offset_ns - (offset + 50_000)) < 20_000
    assert 50_000 < clock.spread_ns < 400_000
    assert clock.host_ns(123) == 123 + clock.offset_ns


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.parametrize("capture, meta, beams, n_frames", CAPTURES)
def test_a_capture_replayed_over_loopback_gives_the_files_frames(
    tmp_path: Path, capture: Path, meta: Path, beams: int, n_frames: int
) -> None:
    port = _free_port()
    replayer = subprocess.Popen(
        [sys.executable, "-m", "perception.ouster.replay", str(capture), "--meta", str(meta), "--port", str(port),
         "--start-delay", "1.0"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    try:
        live, offline = tmp_path / "live", tmp_path / "file"
        argv = ["--meta", str(meta), "--frames", str(n_frames), "--timeout", "10"]
        assert convert([f"udp://127.0.0.1:{port}", *argv, "--out", str(live)]) == 0
    finally:
        out, err = replayer.communicate(timeout=30)
    assert replayer.returncode == 0, err
    assert convert([str(capture), "--meta", str(meta), "--out", str(offline)]) == 0
    for k in range(n_frames):
        a, b = read_pcd(live / f"frame_{k:04d}.pcd"), read_pcd(offline / f"frame_{k:04d}.pcd")
        assert a.points.tobytes() == b.points.tobytes()
    assert (live / "frames.csv").read_text() == (offline / "frames.csv").read_text()


def test_a_silent_sensor_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    argv = [f"udp://127.0.0.1:{_free_port()}", "--meta", str(META64), "--out", str(out), "--timeout", "0.3"]
    _refused(argv, capsys, "sent no lidar packet for 0.3 s")
    assert list(out.iterdir()) == []


@pytest.mark.parametrize("mode", ["1024x20", "2048x10", "512x10"])
def test_metadata_of_another_lidar_mode_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], mode: str
) -> None:
    """The same sensor's metadata in another mode: packets of the same size, columns at another pace."""
    meta = tmp_path / "meta.json"
    meta.write_text(META64.read_text().replace('"1024x10"', f'"{mode}"'))
    assert load_meta(meta).lidar_mode == mode
    argv = [str(CAP64), "--meta", str(meta), "--out", str(tmp_path / "o")]
    _refused(argv, capsys, "another lidar mode")
