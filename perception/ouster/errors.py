"""The Ouster input's errors: each names the file or address at fault and says what is wrong in one sentence."""

from __future__ import annotations

from perception.errors import PerceptionError


class OusterError(PerceptionError, ValueError):
    """An Ouster input cannot be used; ``source`` names it (a file, ``udp://...``), ``problem`` says why."""

    what = "Ouster input"

    def __init__(self, source: str, problem: str) -> None:
        self.source = str(source)
        self.problem = problem
        super().__init__(f"{self.what} {self.source} {problem}.")


class OusterMetaError(OusterError):
    """The metadata file is unreadable, or not this sensor's (beams, columns, profile, packet size)."""

    what = "sensor metadata"


class OusterPacketError(OusterError):
    """The capture or the packets are truncated, corrupt, or of another profile or sensor."""

    what = "capture"


class SensorSilent(OusterError):
    """No lidar packet came within the timeout (``timeout_s`` [s])."""

    what = "sensor"

    def __init__(self, source: str, timeout_s: float) -> None:
        self.timeout_s = timeout_s
        super().__init__(source, f"sent no lidar packet for {timeout_s:g} s")
