"""The idle CPUs' latency request (mooring.cell.idle): written as the kernel's PM QoS interface takes it."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest

from mooring.cell.idle import cpu_latency_bound


def test_the_request_is_one_native_int32_held_while_inside(tmp_path: Path) -> None:
    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    with cpu_latency_bound(0, str(device)):
        assert device.read_bytes() == struct.pack("=i", 0)
    with cpu_latency_bound(125, str(device)):
        pass
    assert struct.unpack("=i", device.read_bytes()[:4]) == (125,)


def test_no_bound_touches_nothing_and_a_bad_one_is_refused(tmp_path: Path) -> None:
    missing = tmp_path / "absent"
    with cpu_latency_bound(None, str(missing)):
        pass
    assert not missing.exists()
    with pytest.raises(ValueError, match="outside"), cpu_latency_bound(-1, str(missing)):
        pass
    with pytest.raises(FileNotFoundError), cpu_latency_bound(0, str(missing)):
        pass
