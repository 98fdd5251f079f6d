"""``ControllerConfig``: every setting of the controller link (EGM streaming and RAPID export), validated.

Units are in the names: ``_s`` seconds, ``_deg`` degrees, ``_m`` metres, ``_kg`` kilograms. A bad value is
refused at construction (a :class:`configkit.ConfigError` naming the key, value and what is allowed), so
no stream or module is ever made from it. It is the ``[controller]`` section of the site configuration
(:mod:`mooring.config`). ``host`` must be a loopback address, or one listed in ``allowed_hosts`` (the controller-facing
network interface of this computer); every interface (``0.0.0.0`` / ``::``) only when listed there too.
"""

from __future__ import annotations

import dataclasses
import ipaddress
import re
from dataclasses import dataclass, field
from typing import Any, Literal

from configkit import Checked, setting
from controller.errors import ControllerConfigError
from robots.following import FollowingConfig

SPEEDS = (
    "v5", "v10", "v20", "v30", "v40", "v50", "v60", "v80", "v100", "v150", "v200", "v300", "v400", "v500",
    "v600", "v800", "v1000", "v1500", "v2000", "v2500", "v3000", "v4000", "v5000", "v6000", "v7000",
)  # fmt: skip
Zone = Literal["fine", "z0", "z1", "z5", "z10", "z15", "z20", "z30", "z40", "z50"]
RAPID_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,31}$")  # a RAPID identifier: letter first, at most 32 chars


@dataclass(frozen=True)
class ControllerConfig(Checked):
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
      ``following`` (``[controller.following]``): how the arm follows the streamed setpoints, a dead time
      and the controller's low-pass filter (:mod:`robots.following`); the offline loop's simulated arm and
      the loopback controller simulator both move so.
    RAPID export:
      ``rapid_max_deviation_deg``: largest joint-space (Euclidean, degrees) distance of any 4 ms sample from
      the piecewise-linear path through the knots, and from that path's constant-speed point at the
      sample's time (see :mod:`controller.knots`); ``rapid_min_segment_s`` the shortest move [s];
      ``rapid_zone`` fly-by zone between knots; ``rapid_speed`` the speeddata the ``\\T`` moves carry;
      ``rapid_start_speed`` the first move to the plan's start; ``module_name``, ``tool_name`` identifiers.
    The tool (the rope gripper; the TCP comes from the robot's configuration):
      ``tool_mass_kg``, ``tool_cog_m`` (in tool0, [m]), ``tool_inertia_kgm2`` (ix, iy, iz about the centre
      of gravity, axes of tool0). Placeholders until the real gripper is weighed (RAPID ``LoadIdentify``).
    """

    host: str = "127.0.0.1"
    port: int = setting(6510, ge=0, le=65535)
    allowed_hosts: tuple[str, ...] = ()
    cycle_s: float = setting(0.004, ge=0.004, le=0.1, unit="s")
    first_message_timeout_s: float = setting(30.0, ge=0.01, le=600.0, unit="s")
    start_state_wait_s: float = setting(2.0, ge=0.0, le=60.0, unit="s")
    comm_timeout_cycles: int = setting(25, ge=2, le=2500)
    start_tolerance_deg: float = setting(0.5, ge=1e-3, le=5.0, unit="deg")
    tracking_error_deg: float = setting(2.0, ge=0.01, le=20.0, unit="deg")
    tracking_window_s: float = setting(0.12, ge=0.0, le=1.0, unit="s")
    converge_deg: float = setting(0.1, ge=1e-3, le=5.0, unit="deg")
    settle_s: float = setting(0.2, ge=0.0, le=10.0, unit="s")
    final_hold_timeout_s: float = setting(3.0, ge=0.01, le=60.0, unit="s")
    rapid_max_deviation_deg: float = setting(0.5, ge=1e-3, le=0.5, unit="deg")
    rapid_min_segment_s: float = setting(0.04, ge=0.004, le=2.0, unit="s")
    rapid_zone: Zone = "z1"
    rapid_speed: str = setting("v1000", choices=SPEEDS)
    rapid_start_speed: str = setting("v100", choices=SPEEDS)
    module_name: str = "MooringPlan"
    tool_name: str = "tRopeGripper"
    tool_mass_kg: float = setting(12.0, ge=1e-3, le=60.0, unit="kg")  # <= the IRB 4600-60's rated payload
    tool_cog_m: tuple[float, float, float] = setting((0.0, 0.0, 0.25), ge=-2.0, le=2.0, unit="m")
    tool_inertia_kgm2: tuple[float, float, float] = setting((0.35, 0.35, 0.05), ge=0.0, le=100.0, unit="kg m^2")
    following: FollowingConfig = field(default_factory=FollowingConfig)

    def __post_init__(self) -> None:
        super().__post_init__()  # types and ranges (configkit)
        self._check_host()
        if abs(self.cycle_s / 0.004 - round(self.cycle_s / 0.004)) > 1e-9:
            raise ControllerConfigError("cycle_s", self.cycle_s, "must be a multiple of 4 ms (EGM's SampleRate)")
        for key in ("module_name", "tool_name"):
            if not RAPID_NAME.match(getattr(self, key)):
                raise ControllerConfigError(key, getattr(self, key), "must be a RAPID identifier (letter first)")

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
        raise ControllerConfigError("--egm", text, "must be [HOST:]PORT with an integer port") from None
    return host, port
