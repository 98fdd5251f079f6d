"""How deep the host's idle CPUs may sleep while the live loop runs: the kernel's PM QoS request.

Between two 4 ms cycles the loop sleeps; an idle CPU then halts, and on a virtual machine a halted vCPU
gives its core back to the host, so the next cycle starts on cold caches (measured here, docs/sensor.md:
the cycle's computation 1.7-2.1 ms after a 2.5 ms sleep against 0.5-0.6 ms back to back, the samples
the same). Holding ``/dev/cpu_dma_latency`` open at a latency bound [us] (the kernel's PM QoS interface,
as real-time test tools do) keeps the idle CPUs out of idle states slower to leave than that: at 0 they
poll. The request holds while the file is open and ends when it is closed (or the process ends).
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterator
from contextlib import contextmanager

DEVICE = "/dev/cpu_dma_latency"
MAX_LATENCY_US = 2_000_000_000  # the largest request the interface takes (an int32) [us]


@contextmanager
def cpu_latency_bound(latency_us: int | None, device: str = DEVICE) -> Iterator[None]:
    """Hold the PM QoS CPU latency request ``latency_us`` [us] (None: none) while inside. ``ValueError``
    for a bound outside 0-2e9 us, ``OSError`` if the device cannot be written (not root, no such device)."""
    if latency_us is None:
        yield
        return
    if not 0 <= latency_us <= MAX_LATENCY_US:
        raise ValueError(f"a CPU latency bound of {latency_us} us is outside 0-{MAX_LATENCY_US} us")
    fd = os.open(device, os.O_WRONLY)
    try:
        os.write(fd, struct.pack("=i", latency_us))
        yield
    finally:
        os.close(fd)
