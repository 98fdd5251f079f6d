"""How long building a frame from its packets takes, ours against the SDK's, in steady state.

    python -m perception.ouster.decode_bench [CAPTURE.pcap --meta META.json] [--repeats 20]

The capture's lidar packets are read into memory once (default: the bundled OS-1-128, 128 x 1024); then,
``--repeats`` times over all of them, each path builds every frame from its packets, timed per frame
from its first packet to its finished image:

- **ours**: :class:`~perception.ouster.frames.FrameAssembler` (every packet's headers checked and
  book-kept, the channel fields decoded in one pass at the frame's end) and
  :func:`~perception.ouster.frames.frame_scan` (the dataset's fields, destaggered, x y z in the sensor
  frame) with the sensor's tables made once;
- **SDK**: ``FrameBatcher.batch`` on each ``LidarPacket`` (made beforehand), then ``XYZLut`` (made once)
  and ``destagger`` of x y z and range.

Prints the median [ms] per frame of each, ours per packet [us] (packets only, the frame's decoding
left out) and the share of a 4 ms cycle the packets of one cycle cost on average (the sensor's packet
rate times 4 ms times that, plus one frame's decoding spread over the cycles of a frame).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence

import numpy as np

from configkit.resources import resolve

CAPTURE = "data/ouster/OS-1-128_v2.3.0_1024x10_lb_n3.pcap"
META = "data/ouster/OS-1-128_v2.3.0_1024x10.json"
CYCLE_S = 0.004  # the loop's cycle [s]


def ours_ms(payloads: list[tuple[bytes, int]], meta: object, repeats: int) -> tuple[list[float], list[float]]:
    """Our frame times [ms] (first packet -> scan) and per-packet times [us] (headers and book-keeping)."""
    from perception.ouster.frames import FrameAssembler, ScanTables, frame_scan

    tables = ScanTables.of(meta, "sensor")  # type: ignore[arg-type]
    frames_ms, packet_us = [], []
    for _ in range(repeats):
        asm = FrameAssembler(meta, "bench")  # type: ignore[arg-type]
        t0 = time.perf_counter()
        for payload, host_ns in payloads:
            tp = time.perf_counter()
            ended = asm.add(payload, host_ns)
            if not ended:
                packet_us.append(1e6 * (time.perf_counter() - tp))
            for frame in ended:
                if frame.complete:
                    frame_scan(frame, meta, tables)  # type: ignore[arg-type]
                    frames_ms.append(1e3 * (time.perf_counter() - t0))
                t0 = time.perf_counter()
    return frames_ms, packet_us


def sdk_ms(payloads: list[tuple[bytes, int]], meta: object, repeats: int) -> list[float]:
    """The SDK's frame times [ms]: batcher, XYZ lookup and destagger."""
    from ouster.sdk import core

    info = meta.info  # type: ignore[attr-defined]
    pf = core.PacketFormat(info)
    lut = core.XYZLut(info, use_extrinsics=False)
    packets = []
    for payload, host_ns in payloads:
        p = core.LidarPacket(pf)
        p.buf[:] = np.frombuffer(payload, np.uint8)
        p.host_timestamp = host_ns  # (the batcher ends no LEGACY frame without it)
        packets.append(p)
    out = []
    for _ in range(repeats):
        batcher, frame = core.FrameBatcher(info), core.LidarFrame(info)
        t0 = time.perf_counter()
        for p in packets:
            if batcher.batch(p, frame):
                if frame.complete():
                    rng = frame.field("RANGE")
                    core.destagger(info, lut(rng))
                    core.destagger(info, rng)
                    out.append(1e3 * (time.perf_counter() - t0))
                frame = core.LidarFrame(info)
                t0 = time.perf_counter()
    return out


def main(argv: Sequence[str] | None = None) -> int:
    from perception.errors import PerceptionError
    from perception.ouster.meta import load_meta
    from perception.ouster.sources import capture_packets

    ap = argparse.ArgumentParser(prog="python -m perception.ouster.decode_bench", description=__doc__.split("\n\n")[0])
    ap.add_argument("--capture", default=CAPTURE)
    ap.add_argument("--meta", default=META)
    ap.add_argument("--repeats", type=int, default=20, help="passes over the capture's packets (1-1000)")
    args = ap.parse_args(argv)
    if not 1 <= args.repeats <= 1000:
        print(f"error: --repeats {args.repeats} must be within 1-1000", file=sys.stderr)
        return 2
    try:
        meta = load_meta(resolve(args.meta))
        payloads = [(p.payload, p.host_ns) for p in capture_packets(str(resolve(args.capture)), meta)]
    except PerceptionError as exc:
        print("error: " + " ".join(str(exc).split()), file=sys.stderr)
        return 2
    frames, per_packet = ours_ms(payloads, meta, args.repeats)
    sdk = sdk_ms(payloads, meta, args.repeats)
    if not frames or not sdk:
        print("error: the capture holds no complete frame", file=sys.stderr)
        return 2
    ours, theirs, pkt = float(np.median(frames)), float(np.median(sdk)), float(np.median(per_packet))
    packets_per_frame = meta.columns // meta.columns_per_packet
    decode_ms = max(0.0, ours - 1e-3 * pkt * packets_per_frame)  # the frame's own decoding, past its packets
    cycles_per_frame = 1.0 / (meta.frame_rate_hz * CYCLE_S)
    per_cycle_ms = 1e-3 * pkt * packets_per_frame / cycles_per_frame + decode_ms / cycles_per_frame
    print(
        f"{meta.describe()}: {len(frames)} frames built per path; per frame, first packet -> finished image: "
        f"ours {ours:.2f} ms (p90 {np.percentile(frames, 90):.2f}), SDK {theirs:.2f} ms (p90 "
        f"{np.percentile(sdk, 90):.2f}); ours per packet {pkt:.1f} us; a 4 ms cycle's share on average "
        f"{per_cycle_ms:.3f} ms ({100 * per_cycle_ms / (1e3 * CYCLE_S):.1f} %)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
