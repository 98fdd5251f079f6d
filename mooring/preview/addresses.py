"""Which addresses the preview's server may bind: loopback ones only."""

from __future__ import annotations

import ipaddress


def is_loopback(host: str) -> bool:
    """True if ``host`` is a literal loopback address (127.0.0.0/8 or ::1); host names are not accepted."""
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False
