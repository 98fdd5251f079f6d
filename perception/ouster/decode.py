"""A frame's channel fields decoded from its packets in one vectorised pass, at the SDK's own layout.

The SDK's ``PacketFormat.packet_field`` decodes one field of one packet per call (about 7 us each, and a
packet's Python bookkeeping around three of them costs ten times that). :class:`FieldDecoder` instead
decodes a field for any number of packets at once with numpy. The layout is not written down here: it is
read off the SDK once per sensor. Each bit of a pixel's bytes is set alone in an otherwise empty packet
and the SDK's ``packet_field`` says which bit of which field it becomes; a field is decodable when its bits
form one little-endian run that lands, in order, on the value's bits from some shift up (RANGE on
RNG15_RFL8_NIR8: pixel bits 0-14 on value bits 3-17, the profile's 8 mm unit). The decoder then checks
itself against the SDK on random packets, every field, every pixel; a profile whose fields are not such
runs, or any difference, and it is not used (``FieldDecoder.of`` returns None: the caller keeps the SDK's
per-packet path). ``python -m perception.ouster.check`` holds the frames equal to the SDK's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

SELF_CHECK_PACKETS = 4  # random packets the decoder is checked on against the SDK


@dataclass(frozen=True)
class FieldRun:
    """One field in a pixel: bits ``lo`` .. ``lo + bits - 1`` of the pixel's bytes (little-endian), which
    are the value's bits ``shift`` .. ``shift + bits - 1`` (the value's lower bits are 0)."""

    lo: int
    bits: int
    shift: int


@dataclass(frozen=True)
class FieldDecoder:
    """Decodes the ``runs``' fields of whole packets (see the module doc). ``pixel_offset`` is the
    byte offset of a column's first pixel from the column's start; the packet's columns follow its header
    every ``col_size`` bytes, ``pixels`` pixels of ``pixel_bytes`` each."""

    runs: dict[str, FieldRun]
    header_bytes: int
    col_size: int
    pixel_offset: int
    pixel_bytes: int
    columns: int
    pixels: int

    @staticmethod
    def of(pf: object, fields: tuple[str, ...], seed: int = 0) -> FieldDecoder | None:
        """The decoder of ``fields`` for the SDK's ``PacketFormat`` ``pf``, or None if one of them is not a
        bit run or the decoder differs from the SDK on random packets."""
        fmt: object = pf
        cols, pixels = int(fmt.columns_per_packet), int(fmt.pixels_per_column)  # type: ignore[attr-defined]
        col_size, col_header = int(fmt.col_size), int(fmt.col_header_size)  # type: ignore[attr-defined]
        pixel_total = col_size - col_header - int(fmt.col_footer_size)  # type: ignore[attr-defined]
        if pixel_total <= 0 or pixel_total % pixels:
            return None
        pixel_bytes = pixel_total // pixels
        header = int(fmt.packet_header_size)  # type: ignore[attr-defined]
        size = int(fmt.lidar_packet_size)  # type: ignore[attr-defined]
        field = fmt.packet_field  # type: ignore[attr-defined]
        first = header + col_header  # column 0's pixel 0
        lit: dict[str, list[tuple[int, int]]] = {f: [] for f in fields}  # field -> (pixel bit, value bit)
        buf = np.zeros(size, np.uint8)
        for bit in range(8 * pixel_bytes):
            buf[:] = 0
            buf[first + bit // 8] = 1 << (bit % 8)
            for f in fields:
                v = int(np.asarray(field(f, buf))[0, 0])
                if v == 0:
                    continue
                if v & (v - 1):  # more than one value bit from one pixel bit: not a plain run
                    return None
                lit[f].append((bit, v.bit_length() - 1))
        runs = {}
        for f, pairs in lit.items():
            if not pairs:
                return None
            lo, shift = pairs[0][0], pairs[0][1] - pairs[0][0]
            if any(b != lo + i or vb != b + shift for i, (b, vb) in enumerate(pairs)):
                return None
            runs[f] = FieldRun(lo, len(pairs), lo + shift)
        dec = FieldDecoder(runs, header, col_size, col_header, pixel_bytes, cols, pixels)
        rng = np.random.default_rng(seed)
        bufs = rng.integers(0, 256, (SELF_CHECK_PACKETS, size), dtype=np.uint8)
        for f in fields:
            ours = dec.decode(bufs, f)
            for k in range(SELF_CHECK_PACKETS):
                sdk = np.asarray(field(f, bufs[k]))  # (pixels, columns)
                if not np.array_equal(ours[k], sdk):
                    return None
        return dec

    def decode(self, bufs: np.ndarray, name: str) -> np.ndarray:
        """Field ``name`` of packets ``bufs`` (n, packet bytes) uint8 as ``(n, pixels, columns)`` (uint32, or
        uint64 for a field wider than that)."""
        run = self.runs[name]
        n = bufs.shape[0]
        span = self.columns * self.col_size
        cols = bufs[:, self.header_bytes : self.header_bytes + span].reshape(n, self.columns, self.col_size)
        pix = cols[:, :, self.pixel_offset : self.pixel_offset + self.pixels * self.pixel_bytes]
        pix = pix.reshape(n, self.columns, self.pixels, self.pixel_bytes)
        b0, b1 = run.lo // 8, (run.lo + run.bits - 1) // 8
        word: Any
        aligned = [w for w in (1, 2, 4, 8) if self.pixel_bytes % w == 0 and b0 // w == b1 // w]
        if aligned:  # the run lies in one aligned little-endian word of the pixel: a strided view, no copy
            width = aligned[0]
            word = pix.view(f"<u{width}")[..., b0 // width]
            lo = run.lo - 8 * width * (b0 // width)
        else:  # its bytes copied into one word
            width = next(w for w in (1, 2, 4, 8) if w >= b1 - b0 + 1)
            raw = np.zeros((n, self.columns, self.pixels, width), np.uint8)
            raw[..., : b1 - b0 + 1] = pix[..., b0 : b1 + 1]
            word, lo = raw.view(f"<u{width}")[..., 0], run.lo - 8 * b0
        out = np.uint32 if run.bits + run.shift <= 32 and width <= 4 else np.uint64
        value = (word.astype(out) >> out(lo)) & out((1 << run.bits) - 1)
        if run.shift:
            value <<= out(run.shift)
        return value.transpose(0, 2, 1)  # (n, pixels, columns): as the SDK's packet_field
