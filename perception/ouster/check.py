"""Check the converted frames against the SDK's own decoding, on captures, and print the figures.

    python -m perception.ouster.check [CAPTURE.pcap --meta META.json ...]   (default: the bundled captures)

For every complete frame: our path (our capture reader, :class:`~perception.ouster.frames.FrameAssembler`,
:func:`~perception.ouster.frames.frame_scan`, written with ``write_pcd`` and read back with ``read_pcd``)
against the SDK's (``PcapPacketSource`` -> ``FrameBatcher`` -> ``XYZLut(use_extrinsics=False)`` ->
``destagger``), matched by frame id: the largest x/y/z difference [mm] (target <= 1), the range
difference [mm] (target 0), the t difference [us] (target <= 1), the pixels valid in one and not the
other (target 0), and each path's decoding time per frame [ms]. Exit 0 when every target holds, 1 if not,
2 for bad input.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from configkit.resources import resolve
from perception.errors import PerceptionError
from perception.io import read_pcd, write_pcd
from perception.ouster.frames import ScanTables, frame_scan
from perception.ouster.meta import SensorMeta, load_meta
from perception.ouster.sources import FrameStream, capture_packets

BUNDLED = (
    ("data/ouster/OS-1-64_1024x10_fw20.pcap", "data/ouster/OS-1-64_sensor_config_reduced.json"),
    ("data/ouster/OS-1-128_v2.3.0_1024x10_lb_n3.pcap", "data/ouster/OS-1-128_v2.3.0_1024x10.json"),
)
XYZ_TOL_MM, T_TOL_US = 1.0, 1.0


@dataclass(frozen=True)
class FrameCheck:
    """One frame compared: differences (max over valid pixels) and pixel disagreements."""

    frame_id: int
    xyz_mm: float
    range_mm: int
    t_us: float
    valid_mismatch: int
    valid_pixels: int

    @property
    def ok(self) -> bool:
        return self.xyz_mm <= XYZ_TOL_MM and self.range_mm == 0 and self.t_us <= T_TOL_US and self.valid_mismatch == 0


@dataclass(frozen=True)
class Reference:
    """The SDK's decoding of one frame, destaggered: xyz (h, w, 3) [m], range [mm], t [ns], valid."""

    frame_id: int
    xyz: np.ndarray
    range_mm: np.ndarray
    t_ns: np.ndarray
    valid: np.ndarray


def sdk_frames(path: str | Path, meta: SensorMeta, timing: list[float]) -> Iterator[Reference]:
    """The SDK's own frames of a capture (complete ones), decoded as the SDK documents it."""
    from ouster.sdk import core, pcap

    info = meta.info
    lut = core.XYZLut(info, use_extrinsics=False)
    batcher = core.FrameBatcher(info)
    frame = core.LidarFrame(info)
    t0 = time.perf_counter()
    for _, packet in pcap.PcapPacketSource(str(path), sensor_info=[info]):
        if not isinstance(packet, core.LidarPacket) or not batcher.batch(packet, frame):
            continue
        if frame.complete():
            rng = frame.field("RANGE")
            xyz = core.destagger(info, lut(rng))
            ts = frame.timestamp.astype(np.int64)
            valid_cols = frame.status != 0
            first = int(ts[np.flatnonzero(valid_cols)[0]])
            t = core.destagger(info, np.ascontiguousarray(np.broadcast_to(ts - first, rng.shape)))
            r = core.destagger(info, rng)
            timing.append(1e3 * (time.perf_counter() - t0))
            yield Reference(int(frame.frame_id), xyz, r, t, r > 0)
        frame = core.LidarFrame(info)
        t0 = time.perf_counter()


def check_capture(path: str | Path, meta: SensorMeta) -> tuple[list[FrameCheck], dict[str, float]]:
    """Compare every complete frame of ``path``; also the median decoding times [ms] of both paths."""
    ours: dict[int, Any] = {}
    ours_ms: list[float] = []
    tables = ScanTables.of(meta, "sensor")
    with tempfile.TemporaryDirectory() as tmp:
        stream = FrameStream(capture_packets(path, meta), meta, str(path))
        t0 = time.perf_counter()
        for frame in stream:
            if frame.complete:
                scan = frame_scan(frame, meta, tables)
                ours_ms.append(1e3 * (time.perf_counter() - t0))
                file = Path(tmp) / f"{frame.frame_id}.pcd"
                write_pcd(file, scan)
                ours[frame.frame_id] = read_pcd(file)
            t0 = time.perf_counter()
    sdk_ms: list[float] = []
    checks = []
    for ref in sdk_frames(path, meta, sdk_ms):
        scan = ours.pop(ref.frame_id, None)
        if scan is None:
            checks.append(FrameCheck(ref.frame_id, np.inf, 1 << 30, np.inf, int(ref.valid.sum()), 0))
            continue
        valid = scan.valid
        both = valid & ref.valid
        xyz_mm = float(np.abs(scan.xyz[both] - ref.xyz[both]).max() * 1e3) if both.any() else 0.0
        rng = int(np.abs(scan.image("range").astype(np.int64) - ref.range_mm.astype(np.int64)).max())
        t_us = (
            float(np.abs(scan.image("t").astype(np.int64)[both] - ref.t_ns[both]).max() * 1e-3) if both.any() else 0.0
        )
        checks.append(FrameCheck(ref.frame_id, xyz_mm, rng, t_us, int((valid != ref.valid).sum()), int(valid.sum())))
    for frame_id, scan in ours.items():  # frames we call complete that the SDK never gave
        checks.append(FrameCheck(frame_id, np.inf, 1 << 30, np.inf, int(scan.valid.sum()), int(scan.valid.sum())))
    med = lambda v: float(np.median(v)) if v else float("nan")  # noqa: E731
    return checks, {"ours_ms": med(ours_ms), "sdk_ms": med(sdk_ms)}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m perception.ouster.check", description=__doc__.split("\n\n")[0])
    ap.add_argument("captures", nargs="*", help="captures (.pcap); default: the two bundled ones")
    ap.add_argument("--meta", action="append", default=[], help="the metadata of each capture, in order")
    args = ap.parse_args(argv)
    if len(args.meta) != len(args.captures):
        print("error: give one --meta for every capture", file=sys.stderr)
        return 2
    pairs = list(zip(args.captures, args.meta)) or [(str(resolve(c)), str(resolve(m))) for c, m in BUNDLED]
    all_ok = True
    for capture, meta_path in pairs:
        try:
            meta = load_meta(meta_path)
            checks, ms = check_capture(capture, meta)
        except PerceptionError as exc:
            print("error: " + " ".join(str(exc).split()), file=sys.stderr)
            return 2
        ok = bool(checks) and all(c.ok for c in checks)
        all_ok &= ok

        def worst(key: str, checks: list[FrameCheck] = checks) -> Any:
            return max((getattr(c, key) for c in checks), default=float("nan"))

        print(
            f"{Path(capture).name}: {len(checks)} frame(s) ({meta.beams} x {meta.columns}, {meta.profile}); "
            f"xyz max {worst('xyz_mm'):.4f} mm, range max {worst('range_mm')} mm, t max {worst('t_us'):.3f} us, "
            f"valid pixels differing {worst('valid_mismatch')} (of {worst('valid_pixels')}); decode per frame "
            f"ours {ms['ours_ms']:.1f} ms, SDK {ms['sdk_ms']:.1f} ms: {'ok' if ok else 'MISMATCH'}"
        )
    return 0 if all_ok else 1


if __name__ == "__main__":
    sys.exit(main())
