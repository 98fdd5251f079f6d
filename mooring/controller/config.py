"""``ControllerConfig``: every setting of the controller link (EGM streaming and RAPID export), validated.

Units are in the names: ``_s`` seconds, ``_deg`` degrees, ``_m`` metres, ``_kg`` kilograms. A bad value is
refused at construction (``ControllerConfigError`` names the key), so no stream or module is ever made
from it. ``host`` must be a loopback address, or one listed in ``allowed_hosts`` (the controller-facing
network interface of this computer); every interface (``0.0.0.0`` / ``::``) only when listed there too.
"""

from __future__ import annotations

import dataclasses
import ipaddress
import math
import re
from dataclasses import dataclass
from typing import Any

from mooring.controller.errors import ControllerConfigError

ZONES = ("fine", "z0", "z1", "z5", "z10", "z15", "z20", "z30", "z40", "z50")
SPEEDS = ("v5", "v10", "v20", "v30", "v40", "v50", "v60", "v80", "v100", "v150", "v200", "v300", "v400", "v500")
SPEEDS_FAST = ("v600", "v800", "v1000", "v1500", "v2000", "v2500", "v3000", "v4000", "v5000", "v6000", "v7000")
RAPID_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,31}$")  # a RAPID identifier: letter first, at most 32 chars


@dataclass(frozen=True)
class ControllerConfig:
    """The link to an ABB IRC5/OmniCore controller.

    EGM (the sensor side of the UDP link):
      ``host``, ``port``: where this program listens for the controller's ``EgmRobot`` messages.
      ``allowed_hosts``: non-loopback addresses that may be bound (the NIC facing the controller).
      ``cycle_s``: the controller's EGM sample time [s] (RAPID ``\\SampleRate`` 4 ms); must equal the plan's.
      ``first_message_timeout_s``: how long to wait for the first ``EgmRobot`` [s]; ``start_state_wait_s``
      how long after it the controller may still report motors off / RAPID stopped / MCI not running (the
      sensor answers with a hold of the reported position meanwhile) before the stream is refused [s].
      ``comm_timeout_cycles``: a silence longer than this many cycles ends the stream (default 25 = 100 ms).
      ``start_tolerance_deg``: largest |feedback - plan start| per joint before streaming starts [deg].
      ``tracking_error_deg``: largest per-joint distance of the feedback from the recent setpoints [deg].
      ``tracking_window_s``: how far back the setpoints reach for that distance (the servo's lag) [s].
      ``converge_deg``: final-point convergence band per joint [deg]; ``settle_s`` how long the feedback
      must stay in it [s] unless the controller reports ``mciConvergenceMet``; ``final_hold_timeout_s``
      the longest hold after the last sample [s].
    RAPID export:
      ``rapid_max_deviation_deg``: largest joint-space (Euclidean, degrees) distance of any 4 ms sample from
      the piecewise-linear path through the knots, and from that path's constant-speed point at the
      sample's time (see :mod:`mooring.controller.knots`); ``rapid_min_segment_s`` the shortest move [s];
      ``rapid_zone`` fly-by zone between knots; ``rapid_speed`` the speeddata the ``\\T`` moves carry;
      ``rapid_start_speed`` the first move to the plan's start; ``module_name``, ``tool_name`` identifiers.
    The tool (the rope gripper; the TCP comes from the robot's configuration):
      ``tool_mass_kg``, ``tool_cog_m`` (in tool0, [m]), ``tool_inertia_kgm2`` (ix, iy, iz about the centre
      of gravity, axes of tool0). Placeholders until the real gripper is weighed (RAPID ``LoadIdentify``).
    """

    host: str = "127.0.0.1"
    port: int = 6510
    allowed_hosts: tuple[str, ...] = ()
    cycle_s: float = 0.004
    first_message_timeout_s: float = 30.0
    start_state_wait_s: float = 2.0
    comm_timeout_cycles: int = 25
    start_tolerance_deg: float = 0.5
    tracking_error_deg: float = 2.0
    tracking_window_s: float = 0.12
    converge_deg: float = 0.1
    settle_s: float = 0.2
    final_hold_timeout_s: float = 3.0
    rapid_max_deviation_deg: float = 0.5
    rapid_min_segment_s: float = 0.04
    rapid_zone: str = "z1"
    rapid_speed: str = "v1000"
    rapid_start_speed: str = "v100"
    module_name: str = "MooringPlan"
    tool_name: str = "tRopeGripper"
    tool_mass_kg: float = 12.0
    tool_cog_m: tuple[float, float, float] = (0.0, 0.0, 0.25)
    tool_inertia_kgm2: tuple[float, float, float] = (0.35, 0.35, 0.05)

    def __post_init__(self) -> None:
        self._check_host()
        _int_range("port", self.port, 0, 65535)
        _range("cycle_s", self.cycle_s, 0.004, 0.1)
        if abs(self.cycle_s / 0.004 - round(self.cycle_s / 0.004)) > 1e-9:
            raise ControllerConfigError("cycle_s", self.cycle_s, "must be a multiple of 4 ms (EGM's SampleRate)")
        _range("first_message_timeout_s", self.first_message_timeout_s, 0.01, 600.0)
        _range("start_state_wait_s", self.start_state_wait_s, 0.0, 60.0)
        _int_range("comm_timeout_cycles", self.comm_timeout_cycles, 2, 2500)
        _range("start_tolerance_deg", self.start_tolerance_deg, 1e-3, 5.0)
        _range("tracking_error_deg", self.tracking_error_deg, 0.01, 20.0)
        _range("tracking_window_s", self.tracking_window_s, 0.0, 1.0)
        _range("converge_deg", self.converge_deg, 1e-3, 5.0)
        _range("settle_s", self.settle_s, 0.0, 10.0)
        _range("final_hold_timeout_s", self.final_hold_timeout_s, 0.01, 60.0)
        _range("rapid_max_deviation_deg", self.rapid_max_deviation_deg, 1e-3, 0.5)
        _range("rapid_min_segment_s", self.rapid_min_segment_s, 0.004, 2.0)
        if self.rapid_zone not in ZONES:
            raise ControllerConfigError("rapid_zone", self.rapid_zone, f"must be one of {', '.join(ZONES)}")
        for key in ("rapid_speed", "rapid_start_speed"):
            value = getattr(self, key)
            if value not in SPEEDS + SPEEDS_FAST:
                raise ControllerConfigError(key, value, "must be a predefined speeddata (v5 ... v7000)")
        for key in ("module_name", "tool_name"):
            if not isinstance(getattr(self, key), str) or not RAPID_NAME.match(getattr(self, key)):
                raise ControllerConfigError(key, getattr(self, key), "must be a RAPID identifier (letter first)")
        _range("tool_mass_kg", self.tool_mass_kg, 1e-3, 60.0)  # the IRB 4600-60's rated payload
        _vector("tool_cog_m", self.tool_cog_m, -2.0, 2.0)
        _vector("tool_inertia_kgm2", self.tool_inertia_kgm2, 0.0, 100.0)

    def _check_host(self) -> None:
        if not isinstance(self.allowed_hosts, tuple) or not all(isinstance(h, str) for h in self.allowed_hosts):
            raise ControllerConfigError("allowed_hosts", self.allowed_hosts, "must be a tuple of addresses")
        try:
            address = ipaddress.ip_address(self.host)
        except (ValueError, TypeError):
            raise ControllerConfigError("host", self.host, "is not an IP address") from None
        if address.is_loopback or self.host in self.allowed_hosts:
            return
        what = "binds every interface" if address.is_unspecified else "is not a loopback address"
        raise ControllerConfigError("host", self.host, f"{what}; list it in allowed_hosts to use it")

    @property
    def comm_timeout_s(self) -> float:
        """The longest silence tolerated [s]."""
        return self.comm_timeout_cycles * self.cycle_s

    def replace(self, **changes: Any) -> ControllerConfig:
        """A copy with ``changes``, validated again."""
        return dataclasses.replace(self, **changes)

    def with_endpoint(self, text: str) -> ControllerConfig:
        """A copy bound to ``"[HOST:]PORT"`` (``"[::1]:PORT"`` for IPv6); HOST defaults to this config's."""
        host, port = parse_endpoint(text, self.host)
        return self.replace(host=host, port=port)


def parse_endpoint(text: str, default_host: str) -> tuple[str, int]:
    """``"6510"``, ``"127.0.0.1:6510"`` or ``"[::1]:6510"`` -> (host, port); ``ControllerConfigError``."""
    text = text.strip()
    host, _, port_text = text.rpartition(":")
    host = host.strip("[]") or default_host
    try:
        port = int(port_text)
    except ValueError:
        raise ControllerConfigError("egm endpoint", text, "must be [HOST:]PORT with an integer port") from None
    return host, port


def _range(key: str, value: object, lo: float, hi: float) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ControllerConfigError(key, value, "must be a finite number")
    if not lo <= value <= hi:
        raise ControllerConfigError(key, value, f"must lie in [{lo:g}, {hi:g}]")


def _int_range(key: str, value: object, lo: int, hi: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ControllerConfigError(key, value, "must be an integer")
    if not lo <= value <= hi:
        raise ControllerConfigError(key, value, f"must lie in [{lo}, {hi}]")


def _vector(key: str, value: object, lo: float, hi: float) -> None:
    if not isinstance(value, tuple) or len(value) != 3:
        raise ControllerConfigError(key, value, "must be a tuple of 3 numbers")
    for v in value:
        _range(key, v, lo, hi)
