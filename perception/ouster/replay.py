"""Replay a capture's lidar packets as live UDP, at the recorded pace, to 127.0.0.1 only.

    python -m perception.ouster.replay CAPTURE.pcap --meta META.json --port PORT [--speed 1.0] [--start-delay S]

Sends every lidar datagram of the capture (the metadata's lidar port) to ``127.0.0.1:PORT`` at the
capture's own time stamps (``--speed`` scales the pace; the first packet after ``--start-delay`` seconds).
A stand-in for a sensor in tests and benchmarks; it never sends to another address.
"""

from __future__ import annotations

import argparse
import socket
import sys
import time
from collections.abc import Sequence

from perception.errors import PerceptionError
from perception.ouster.meta import SensorMeta, load_meta
from perception.ouster.sources import capture_packets

LOOPBACK = "127.0.0.1"


def replay(path: str, meta: SensorMeta, port: int, speed: float = 1.0, start_delay_s: float = 0.0) -> int:
    """Send the capture's lidar packets to 127.0.0.1:``port`` at their recorded pace; returns how many."""
    if not 0 < port < 65536:
        raise ValueError(f"port {port} is not a UDP port")
    packets = list(capture_packets(path, meta))  # read (and checked) whole before the first send
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        t0_host = time.monotonic() + start_delay_s
        t0_cap = packets[0].host_ns
        for p in packets:
            due = t0_host + (p.host_ns - t0_cap) * 1e-9 / speed
            while (wait := due - time.monotonic()) > 0:
                time.sleep(min(wait, 0.002))
            sock.sendto(p.payload, (LOOPBACK, port))
    finally:
        sock.close()
    return len(packets)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m perception.ouster.replay", description=__doc__.split("\n\n")[0])
    ap.add_argument("capture")
    ap.add_argument("--meta", required=True)
    ap.add_argument("--port", type=int, required=True, help="the destination port on 127.0.0.1")
    ap.add_argument("--speed", type=float, default=1.0, help="pace factor (1: as recorded)")
    ap.add_argument("--start-delay", type=float, default=0.0, help="seconds before the first packet")
    args = ap.parse_args(argv)
    if not 0.01 <= args.speed <= 100.0 or not 0.0 <= args.start_delay <= 60.0:
        print("error: --speed must be within 0.01-100 and --start-delay within 0-60 s", file=sys.stderr)
        return 2
    try:
        n = replay(args.capture, load_meta(args.meta), args.port, args.speed, args.start_delay)
    except (PerceptionError, ValueError) as exc:
        print("error: " + " ".join(str(exc).split()), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    print(f"sent {n} lidar packets to {LOOPBACK}:{args.port}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
