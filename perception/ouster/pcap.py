"""A packet capture's structure, record by record: the UDP datagrams it holds, by port, with their times.

The SDK's own pcap reader skips what it cannot use without a word: a datagram of another size than the
metadata's (another profile, another sensor) is dropped, a record cut short ends the capture. A capture
that is not what it claims must be refused instead, so the file is read here, bounded: the classic pcap
format (microsecond or nanosecond time stamps, either byte order), link types Ethernet, Linux cooked
(SLL) and BSD loopback, IPv4 (fragments reassembled, as the SDK's recorder writes datagrams larger than
its 1500-byte MTU) and UDP. The payloads are then parsed by the SDK's ``PacketFormat``.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from perception.io import InputFileError, open_regular_file
from perception.ouster.errors import OusterPacketError

MAX_CAPTURE_BYTES = 4 * 1024**3  # a capture larger than this is refused [bytes]
MAX_RECORD_BYTES = 262_144  # one record's captured length, at most (pcap's own snap length) [bytes]
MAGIC = {  # magic number -> (byte order, time stamp unit [ns])
    b"\xd4\xc3\xb2\xa1": ("<", 1000),
    b"\xa1\xb2\xc3\xd4": (">", 1000),
    b"\x4d\x3c\xb2\xa1": ("<", 1),
    b"\xa1\xb2\x3c\x4d": (">", 1),
}
LINK_ETHERNET, LINK_NULL, LINK_SLL = 1, 0, 113
ETHERTYPE_IPV4, ETHERTYPE_VLAN = 0x0800, 0x8100
IP_UDP = 17


@dataclass(frozen=True)
class Datagram:
    """One UDP datagram of the capture: ``index`` its place (0-based), ``t_ns`` the capture time [ns]
    (the host's clock), the destination ``port`` and the ``payload``."""

    index: int
    t_ns: int
    port: int
    payload: bytes


def read_datagrams(path: str | Path) -> Iterator[Datagram]:
    """The capture's UDP datagrams in file order; :class:`OusterPacketError` for a truncated or corrupt
    capture (naming the record), raised when the reader gets there."""
    name = str(path)
    try:
        fh = open_regular_file(path, "capture")
    except InputFileError as exc:
        raise OusterPacketError(name, exc.problem) from None
    with fh:
        head = fh.read(24)
        if len(head) < 24:
            raise OusterPacketError(name, f"is too short for a pcap file ({len(head)} bytes)")
        if head[:4] not in MAGIC:
            if head[:4] == b"\x0a\x0d\x0d\x0a":
                raise OusterPacketError(name, "is a pcapng file; save it as classic pcap (editcap -F pcap)")
            raise OusterPacketError(name, "is not a pcap file (its first bytes are no pcap magic number)")
        order, unit_ns = MAGIC[head[:4]]
        link = struct.unpack(order + "I", head[20:24])[0] & 0xFFFF
        if link not in (LINK_ETHERNET, LINK_NULL, LINK_SLL):
            raise OusterPacketError(name, f"has link type {link}, not Ethernet, Linux cooked or loopback")
        record = struct.Struct(order + "IIII")
        fragments: dict[tuple[bytes, bytes, int], dict[int, bytes]] = {}
        index = 0
        n = 0
        while True:
            rh = fh.read(record.size)
            if not rh:
                return
            n += 1
            if len(rh) < record.size:
                raise OusterPacketError(name, f"is truncated in the header of record {n}")
            sec, frac, incl, orig = record.unpack(rh)
            if incl > MAX_RECORD_BYTES or incl > orig or frac >= 1_000_000_000 // unit_ns:
                raise OusterPacketError(name, f"is corrupt at record {n} (captured length {incl}, original {orig})")
            data = fh.read(incl)
            if len(data) < incl:
                raise OusterPacketError(name, f"is truncated in record {n} ({len(data)} of its {incl} bytes)")
            if incl < orig:
                raise OusterPacketError(name, f"holds record {n} cut to {incl} of {orig} bytes (snap length)")
            ip = _ipv4(data, link)
            if ip is None:
                continue
            got = _udp(ip, fragments, name, n)
            if got is None:
                continue
            port, payload = got
            yield Datagram(index, sec * 1_000_000_000 + frac * unit_ns, port, payload)
            index += 1


def _ipv4(frame: bytes, link: int) -> bytes | None:
    """The IPv4 packet inside a link-layer frame, None for anything else (ARP, IPv6, ...)."""
    if link == LINK_ETHERNET:
        off, ethertype = 14, int.from_bytes(frame[12:14], "big") if len(frame) >= 14 else 0
        if ethertype == ETHERTYPE_VLAN and len(frame) >= 18:
            off, ethertype = 18, int.from_bytes(frame[16:18], "big")
        return frame[off:] if ethertype == ETHERTYPE_IPV4 else None
    if link == LINK_SLL:
        return frame[16:] if len(frame) >= 16 and int.from_bytes(frame[14:16], "big") == ETHERTYPE_IPV4 else None
    family = int.from_bytes(frame[:4], "little") if len(frame) >= 4 else 0
    return frame[4:] if family == 2 else None


def _udp(
    ip: bytes, fragments: dict[tuple[bytes, bytes, int], dict[int, bytes]], name: str, n: int
) -> tuple[int, bytes] | None:
    """(destination port, payload) of a UDP datagram, reassembling IPv4 fragments; None if not UDP or not
    yet whole."""
    if len(ip) < 20 or ip[0] >> 4 != 4:
        return None
    ihl = (ip[0] & 0x0F) * 4
    total = int.from_bytes(ip[2:4], "big")
    if ihl < 20 or total < ihl or total > len(ip):
        raise OusterPacketError(name, f"is corrupt at record {n} (IPv4 length {total} in {len(ip)} bytes)")
    if ip[9] != IP_UDP:
        return None
    flags = int.from_bytes(ip[6:8], "big")
    more, offset = bool(flags & 0x2000), (flags & 0x1FFF) * 8
    body = ip[ihl:total]
    if more or offset:
        key = (ip[12:16], ip[16:20], int.from_bytes(ip[4:6], "big"))
        parts = fragments.setdefault(key, {})
        parts[offset] = body
        if more:
            return None
        whole = b""
        for off in sorted(parts):
            if off != len(whole):
                del fragments[key]
                raise OusterPacketError(name, f"lacks an IPv4 fragment of the datagram ending at record {n}")
            whole += parts[off]
        del fragments[key]
        body = whole
    if len(body) < 8:
        raise OusterPacketError(name, f"is corrupt at record {n} (a UDP header of {len(body)} bytes)")
    port, length = int.from_bytes(body[2:4], "big"), int.from_bytes(body[4:6], "big")
    if length != len(body):
        raise OusterPacketError(name, f"is corrupt at record {n} (UDP length {length}, {len(body)} bytes present)")
    return port, body[8:]
