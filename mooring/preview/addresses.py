"""Which addresses the preview's server may bind: IPv4 loopback ones only (127.0.0.0/8)."""

from __future__ import annotations

import ipaddress


def is_loopback(host: str) -> bool:
    """True if ``host`` is a literal IPv4 loopback address (127.0.0.0/8); names and IPv6 are refused.

    (IPv6's ``::1`` is loopback too, but meshcat's URLs and ZMQ endpoints are built for IPv4 literals.)
    """
    try:
        address = ipaddress.ip_address(host)
    except ValueError:
        return False
    return address.version == 4 and address.is_loopback
