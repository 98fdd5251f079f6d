"""Read and write organised PCD files (v0.6/v0.7; DATA ascii, binary, binary_compressed) as `Scan`s.

A scan keeps every field with its PCD type, in file order, so ``write_pcd(read_pcd(f))`` reproduces the
file's values bit for bit. The header is parsed here rather than by pypcd4, which accepts truncated data,
POINTS != WIDTH*HEIGHT and fails with IndexError on short SIZE lines; LZF comes from pypcd4's own codec.

Storage order (how the flat point sequence maps onto the ``height x width`` image) is not part of the PCD
format. ``read_pcd`` takes it from its ``order`` argument, else from a ``ring`` field, else from the
``# ORDER`` comment that ``write_pcd`` writes, else :data:`DEFAULT_ORDER` (the dataset's Ouster layout).

Reading is bounded, whatever the file says: only a regular file is opened (never a FIFO or a device),
the header is at most :data:`MAX_HEADER_BYTES` with lines of at most :data:`MAX_HEADER_LINE` characters,
the declared point count at most ``max_points`` (default :data:`MAX_POINTS`) of at most
:data:`MAX_POINT_BYTES` bytes each, and no more bytes are read or inflated than the header implies.
"""

from __future__ import annotations

import difflib
import io
import os
import re
import stat
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import lzf
import numpy as np

from clikit.quote import QUOTE_CHARS, clip
from perception.errors import PerceptionError
from perception.scan import Scan, field_names

KEYWORDS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS", "DATA")
REQUIRED_KEYWORDS = ("FIELDS", "SIZE", "TYPE", "WIDTH", "HEIGHT", "POINTS", "DATA")
VERSIONS = ("0.6", ".6", "0.7", ".7")
WRITE_VERSION = "0.7"
DATA_KINDS = ("ascii", "binary", "binary_compressed")
ORDERS = ("column-major", "row-major")
DEFAULT_ORDER = "column-major"
REQUIRED_FIELDS = ("x", "y", "z")  # the fields a Scan reads; they must be finite (0 0 0 marks a no-return)
RING_FIELD = "ring"
DEFAULT_VIEWPOINT = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)  # translation (3), quaternion w x y z (4)
ORDER_COMMENT = re.compile(r"#\s*ORDER\s+(\S+)")
PCD_TYPES = {  # (TYPE, SIZE) -> little-endian numpy type
    ("F", 4): "<f4", ("F", 8): "<f8",
    ("U", 1): "u1", ("U", 2): "<u2", ("U", 4): "<u4", ("U", 8): "<u8",
    ("I", 1): "i1", ("I", 2): "<i2", ("I", 4): "<i4", ("I", 8): "<i8",
}  # fmt: skip
ASCII_FORMATS = {"f4": "%.9g", "f8": "%.17g"}  # enough digits to round-trip; integers use %d
LZF_HEADER = struct.Struct("<II")  # compressed size, uncompressed size [bytes]

# Resource bounds (a scan is about 65,536 points of 9 fields, 27 bytes each, here).
MAX_POINTS = 1_048_576  # default cap on WIDTH x HEIGHT: 4x an OS-1-128 frame in 2048-column mode (262,144)
MAX_POINT_BYTES = 128  # cap on one point's packed size [bytes] (the dataset's: 27)
MAX_FIELDS = 64  # cap on the FIELDS of a header
MAX_HEADER_BYTES = 65_536  # the header (comments included) must end within this many bytes
MAX_HEADER_LINE = 4_096  # cap on one header line [characters]
MAX_ASCII_BYTES = 128 * 1024 * 1024  # cap on an ASCII data block [bytes] (the dataset's: about 5 MB)
MAX_INTEGER_DIGITS = 12  # WIDTH, HEIGHT, POINTS, SIZE, COUNT: plain ASCII digits, at most this many
DECIMAL = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")  # plain ASCII decimal numbers


def token(text: str, limit: int = 20) -> str:
    """A short header token as is, a long or odd one quoted and clipped (see :func:`clip`)."""
    return text if len(text) <= limit and text.isascii() and text.isprintable() else clip(text)


def parse_decimal(text: str) -> float | None:
    """A finite number written as a plain ASCII decimal (``-0.8``, ``1e-3``), else None.

    Refuses what ``float`` would take but a person did not mean as a number here: ``nan``, ``inf``,
    ``1e400`` (overflows to inf), non-ASCII digits (``٣``), ``0x1``, ``1_0``.
    """
    text = text.strip()
    if len(text) > 64 or not DECIMAL.fullmatch(text):
        return None
    value = float(text)
    return value if np.isfinite(value) else None


class InputFileError(PerceptionError, ValueError):
    """An input file cannot be read; ``path`` names it and ``problem`` says what is wrong."""

    what = "file"  # the kind of file, first word of the message

    def __init__(self, path: str | Path, problem: str, what: str | None = None) -> None:
        self.path = str(path)
        self.problem = problem
        self.what = what or type(self).what
        super().__init__(f"{self.what} {_shown(self.path)} {problem}.")


def _shown(path: str) -> str:
    """A path as shown in a message: whole unless absurdly long."""
    return path if len(path) <= 4 * QUOTE_CHARS else path[: 4 * QUOTE_CHARS] + "..."


def open_regular_file(path: str | Path, what: str = "file") -> BinaryIO:
    """Open ``path`` for binary reading if it is a regular file (never blocks on a FIFO, refuses devices).

    Raises :class:`InputFileError` (with ``what`` naming the kind of file) otherwise.
    """
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except FileNotFoundError:
        raise InputFileError(path, "does not exist", what) from None
    except (OSError, ValueError) as exc:  # ValueError: an embedded NUL
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise InputFileError(path, f"cannot be opened ({reason.lower()})", what) from None
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        kind = "a directory" if stat.S_ISDIR(mode) else "a FIFO" if stat.S_ISFIFO(mode) else "a device or socket"
        raise InputFileError(path, f"is {kind}, not a regular file", what)
    os.set_blocking(fd, True)
    return os.fdopen(fd, "rb")


def read_regular_file(path: str | Path, max_bytes: int, what: str = "file") -> bytes:
    """The bytes of a regular file of at most ``max_bytes`` bytes; :class:`InputFileError` otherwise."""
    with open_regular_file(path, what) as fh:
        data = fh.read(max_bytes + 1)
    if len(data) > max_bytes:
        raise InputFileError(path, f"is larger than {max_bytes} bytes", what)
    return data


class PcdError(InputFileError):
    """A PCD file cannot be read or written; ``path`` names it and ``problem`` says what is wrong."""

    what = "PCD file"


class PcdFormatError(PcdError):
    """The file is empty, not a regular file or not a PCD file at all."""


class PcdHeaderError(PcdError):
    """The header is incomplete or inconsistent; ``keyword`` is the header line at fault."""

    def __init__(self, path: str | Path, problem: str, keyword: str) -> None:
        self.keyword = keyword
        super().__init__(path, problem)


class PcdFieldError(PcdHeaderError):
    """A field a scan needs (``field``) is missing or has the wrong COUNT."""

    def __init__(self, path: str | Path, problem: str, field: str) -> None:
        self.field = field
        super().__init__(path, problem, keyword="FIELDS")


class PcdLimitError(PcdHeaderError):
    """The header declares more than this reader accepts (``limit``: points, bytes per point, fields...)."""

    def __init__(self, path: str | Path, problem: str, keyword: str, limit: int) -> None:
        self.limit = limit
        super().__init__(path, problem, keyword)


class PcdDataError(PcdError):
    """The data block does not hold what the header declares."""


class PcdTruncatedError(PcdDataError):
    """The data block ends early: ``found`` of ``expected`` values (ascii) or bytes (binary)."""

    def __init__(self, path: str | Path, problem: str, expected: int, found: int) -> None:
        self.expected = expected
        self.found = found
        super().__init__(path, problem)


class PcdNonFiniteError(PcdDataError):
    """Point ``index`` (flat file index) has a NaN or infinite coordinate in ``field``."""

    def __init__(self, path: str | Path, problem: str, index: int, field: str) -> None:
        self.index = index
        self.field = field
        super().__init__(path, problem)


class PcdOrderError(PcdError):
    """The ``ring`` field fits neither storage order."""


@dataclass(frozen=True)
class PcdHeader:
    """A validated PCD header. ``viewpoint`` is the sensor pose: translation [m], quaternion (w, x, y, z)."""

    fields: tuple[str, ...]
    types: tuple[str, ...]
    sizes: tuple[int, ...]
    counts: tuple[int, ...]
    width: int
    height: int
    viewpoint: tuple[float, ...]
    data: str
    order: str | None  # from a "# ORDER ..." comment, if any

    @property
    def points(self) -> int:
        return self.width * self.height

    @property
    def dtype(self) -> np.dtype:
        """The packed little-endian structured type of one point (COUNT > 1 fields become subarrays)."""
        return np.dtype([
            (f, PCD_TYPES[t, s], (c,)) if c > 1 else (f, PCD_TYPES[t, s])
            for f, t, s, c in zip(self.fields, self.types, self.sizes, self.counts)
        ])  # fmt: skip


def read_pcd(path: str | Path, order: str | None = None, max_points: int = MAX_POINTS) -> Scan:
    """Read an organised PCD file into a :class:`Scan` (all fields, original types, file order).

    ``order`` (``"column-major"`` or ``"row-major"``) overrides the inferred storage order; a header
    declaring more than ``max_points`` points is refused before any data is read. Raises a
    :class:`PcdError` subclass naming the file and the problem; coordinates ``x y z`` [m] must be finite.
    """
    if order is not None and order not in ORDERS:
        raise ValueError(f"order must be one of {ORDERS}, not {order!r}")
    with _open_pcd(path) as fh:
        head = fh.read(MAX_HEADER_BYTES)
        header, offset = parse_header(head, path, max_points=max_points)
        fh.seek(offset)
        decode = {"ascii": _decode_ascii, "binary": _decode_binary, "binary_compressed": _decode_compressed}
        points = decode[header.data](fh, header, path)
    order = order or _ring_order(points, header, path) or header.order or DEFAULT_ORDER
    _check_finite(points, header, order, path)
    return Scan(points, header.width, header.height, order, source=str(path), viewpoint=header.viewpoint)


def _open_pcd(path: str | Path) -> BinaryIO:
    try:
        return open_regular_file(path, PcdError.what)
    except InputFileError as exc:
        raise PcdFormatError(path, exc.problem) from None


def parse_header(raw: bytes, path: str | Path, max_points: int = MAX_POINTS) -> tuple[PcdHeader, int]:
    """Parse and validate the header at the start of ``raw`` (a file's first bytes, at least its header or
    :data:`MAX_HEADER_BYTES`); returns it and the data block's byte offset."""
    if not raw or raw[:MAX_HEADER_BYTES].isspace():
        raise PcdFormatError(path, "is empty")
    items: dict[str, list[str]] = {}
    comments: list[str] = []
    pos = 0
    while "DATA" not in items:
        if pos >= MAX_HEADER_BYTES:
            problem = f"has no DATA header line within its first {MAX_HEADER_BYTES} bytes"
            raise PcdLimitError(path, problem, keyword="DATA", limit=MAX_HEADER_BYTES)
        if pos >= len(raw):
            if not items:
                raise PcdFormatError(path, "has no PCD header, only comments")
            raise PcdHeaderError(path, "lacks the DATA header line", keyword="DATA")
        end = raw.find(b"\n", pos, pos + MAX_HEADER_LINE + 2)
        if end < 0 and len(raw) - pos > MAX_HEADER_LINE + 1:
            if not items and not comments:
                raise PcdFormatError(path, "is not a PCD file (its first line is very long)")
            problem = f"has a header line longer than {MAX_HEADER_LINE} characters"
            raise PcdLimitError(path, problem, keyword="?", limit=MAX_HEADER_LINE)
        end = len(raw) if end < 0 else end
        line = raw[pos:end].decode("ascii", errors="replace").strip()  # non-ASCII: U+FFFD, never a keyword or value
        pos = end + 1
        if not line:
            continue
        if line.startswith("#"):
            comments.append(line)
            continue
        key, *values = line.split()
        if key not in KEYWORDS:
            # Only short tokens go to the fuzzy matcher (its cost grows with the product of the lengths).
            guess = difflib.get_close_matches(key.upper(), KEYWORDS, n=1, cutoff=0.6) if len(key) <= 16 else []
            if not items and not guess:
                raise PcdFormatError(path, f"is not a PCD file (it starts with {clip(line, 40)})")
            hint = f" (did you mean {guess[0]}?)" if guess else ""
            raise PcdHeaderError(path, f"has an unknown header keyword {clip(key)}{hint}", keyword=key[:QUOTE_CHARS])
        if key in items:
            raise PcdHeaderError(path, f"repeats the {key} header line", keyword=key)
        items[key] = values
    return _validate_header(items, comments, path, max_points), pos


def _validate_header(
    items: dict[str, list[str]], comments: list[str], path: str | Path, max_points: int = MAX_POINTS
) -> PcdHeader:
    for key in REQUIRED_KEYWORDS:
        if key not in items:
            raise PcdHeaderError(path, f"lacks the {key} header line", keyword=key)
    version = _single(items, "VERSION", path, default=WRITE_VERSION)
    if version not in VERSIONS:
        raise PcdHeaderError(path, f"has VERSION {token(version)}, not {' or '.join(VERSIONS)}", keyword="VERSION")
    data = _single(items, "DATA", path)
    if data not in DATA_KINDS:
        raise PcdHeaderError(path, f"has DATA {clip(data)}, not {' or '.join(DATA_KINDS)}", keyword="DATA")
    fields = tuple(items["FIELDS"])
    if len(fields) > MAX_FIELDS:
        raise PcdLimitError(path, f"has {len(fields)} FIELDS, more than {MAX_FIELDS}", "FIELDS", MAX_FIELDS)
    if not fields or len(set(fields)) != len(fields):
        problem = f"has FIELDS {clip(' '.join(fields))}, not a list of distinct names"
        raise PcdHeaderError(path, problem, keyword="FIELDS")
    types = tuple(items["TYPE"])
    for key in ("SIZE", "TYPE", "COUNT"):
        values = items.get(key, ["1"] * len(fields))
        if len(values) != len(fields):
            problem = f"has {len(values)} {key} values for {len(fields)} FIELDS"
            raise PcdHeaderError(path, problem, keyword=key)
    sizes = tuple(_integer(v, "SIZE", path) for v in items["SIZE"])
    counts = tuple(_integer(v, "COUNT", path) for v in items.get("COUNT", ["1"] * len(fields)))
    for f, t, s, c in zip(fields, types, sizes, counts):
        if (t, s) not in PCD_TYPES:
            problem = f"declares field {clip(f)} as TYPE {token(t)} SIZE {s}, which PCD lacks"
            raise PcdHeaderError(path, problem, keyword="TYPE")
        if c < 1:
            raise PcdHeaderError(path, f"declares field {clip(f)} with COUNT {c}", keyword="COUNT")
    point_bytes = sum(s * c for s, c in zip(sizes, counts))
    if point_bytes > MAX_POINT_BYTES:
        problem = f"declares {point_bytes} bytes per point, more than {MAX_POINT_BYTES}"
        raise PcdLimitError(path, problem, keyword="SIZE", limit=MAX_POINT_BYTES)
    for name in REQUIRED_FIELDS:
        if name not in fields:
            raise PcdFieldError(path, f"has no {name!r} field, which a scan needs", field=name)
        if (count := counts[fields.index(name)]) != 1:
            raise PcdFieldError(path, f"has COUNT {count} for {name!r}, not 1", field=name)
    width = _integer(_single(items, "WIDTH", path), "WIDTH", path)
    height = _integer(_single(items, "HEIGHT", path), "HEIGHT", path)
    points = _integer(_single(items, "POINTS", path), "POINTS", path)
    if points != width * height:
        problem = f"declares POINTS {points} but WIDTH {width} x HEIGHT {height} = {width * height}"
        raise PcdHeaderError(path, problem, keyword="POINTS")
    if points > max_points:
        problem = f"declares {points} points, more than the {max_points} this reader accepts"
        raise PcdLimitError(path, problem, keyword="POINTS", limit=max_points)
    if points == 0:
        raise PcdHeaderError(path, f"declares no points (WIDTH {width} x HEIGHT {height})", keyword="POINTS")
    viewpoint = tuple(_number(v, path) for v in items.get("VIEWPOINT", map(str, DEFAULT_VIEWPOINT)))
    if len(viewpoint) != len(DEFAULT_VIEWPOINT):
        problem = f"has {len(viewpoint)} VIEWPOINT values, not {len(DEFAULT_VIEWPOINT)}"
        raise PcdHeaderError(path, problem, keyword="VIEWPOINT")
    hints = [m.group(1) for m in map(ORDER_COMMENT.fullmatch, comments) if m and m.group(1) in ORDERS]
    order = hints[0] if hints else None
    return PcdHeader(fields, types, sizes, counts, width, height, viewpoint, data, order)


def _single(items: dict[str, list[str]], key: str, path: str | Path, default: str | None = None) -> str:
    values = items.get(key, [] if default is None else [default])
    if len(values) != 1:
        raise PcdHeaderError(path, f"has {len(values)} values on its {key} line, not one", keyword=key)
    return values[0]


def _integer(text: str, key: str, path: str | Path) -> int:
    """A header count: plain ASCII digits only (``str.isdigit`` would take ``٣`` and ``²``)."""
    if not (0 < len(text) <= MAX_INTEGER_DIGITS and text.isascii() and text.isdigit()):
        raise PcdHeaderError(path, f"has {key} value {clip(text)}, not a non-negative integer", keyword=key)
    return int(text)


def _number(text: str, path: str | Path) -> float:
    value = parse_decimal(text)
    if value is None:
        problem = f"has VIEWPOINT value {clip(text)}, not a finite number"
        raise PcdHeaderError(path, problem, keyword="VIEWPOINT")
    return value


def _decode_ascii(fh: BinaryIO, header: PcdHeader, path: str | Path) -> np.ndarray:
    """One point per line; np.loadtxt with the structured type is the fastest parser measured here."""
    n_columns = sum(header.counts)
    expected = header.points * n_columns
    text = fh.read(MAX_ASCII_BYTES + 1)
    if len(text) > MAX_ASCII_BYTES:
        problem = f"has more than {MAX_ASCII_BYTES} bytes of ASCII data"
        raise PcdLimitError(path, problem, keyword="DATA", limit=MAX_ASCII_BYTES)
    if not text or text.isspace():
        raise PcdTruncatedError(path, "has no data", expected=expected, found=0)
    try:
        points = np.loadtxt(io.BytesIO(text), dtype=header.dtype, comments=None, ndmin=1, max_rows=header.points + 1)
    except ValueError as err:
        lines = text.rstrip().split(b"\n")
        if len(lines) <= header.points and len(lines[-1].split()) < n_columns:
            found = (len(lines) - 1) * n_columns + len(lines[-1].split())
            problem = f"is truncated mid-point ({found} of {expected} values)"
            raise PcdTruncatedError(path, problem, expected=expected, found=found) from None
        detail = clip(str(err).rstrip("."), 2 * QUOTE_CHARS).strip("'\"").replace(". ", "; ")
        raise PcdDataError(path, f"has malformed ASCII data ({detail})") from None
    if len(points) < header.points:
        problem = f"is truncated ({len(points)} of {header.points} points)"
        raise PcdTruncatedError(path, problem, expected=expected, found=len(points) * n_columns)
    if len(points) > header.points:
        raise PcdDataError(path, f"has more than the {header.points} points its header declares")
    return points


def _decode_binary(fh: BinaryIO, header: PcdHeader, path: str | Path) -> np.ndarray:
    """Point after point, packed little-endian; bytes after the last point are neither read nor used."""
    need = header.points * header.dtype.itemsize
    block = fh.read(need)
    if len(block) < need:
        problem = f"is truncated ({len(block)} of {need} data bytes)"
        raise PcdTruncatedError(path, problem, expected=need, found=len(block))
    return np.frombuffer(block, header.dtype).copy()


def lzf_bound(size: int) -> int:
    """The most bytes LZF can emit for ``size`` input bytes (its worst-case expansion, with slack) [bytes]."""
    return size + size // 16 + 64


def _decode_compressed(fh: BinaryIO, header: PcdHeader, path: str | Path) -> np.ndarray:
    """PCL's binary_compressed: two uint32 sizes [bytes], then LZF of the fields one after another."""
    dtype = header.dtype
    need = header.points * dtype.itemsize
    points = np.zeros(header.points, dtype)
    sizes = fh.read(LZF_HEADER.size)
    if len(sizes) < LZF_HEADER.size:
        problem = "is truncated before its compressed-size words"
        raise PcdTruncatedError(path, problem, expected=LZF_HEADER.size, found=len(sizes))
    compressed_size, size = LZF_HEADER.unpack(sizes)
    if size != need:
        raise PcdDataError(path, f"declares {size} uncompressed bytes but its header implies {need}")
    if compressed_size > lzf_bound(need):
        problem = f"declares {compressed_size} compressed bytes, more than LZF makes of {need} bytes"
        raise PcdDataError(path, problem)
    payload = fh.read(compressed_size)
    if len(payload) < compressed_size:
        problem = f"is truncated ({len(payload)} of {compressed_size} compressed bytes)"
        raise PcdTruncatedError(path, problem, expected=compressed_size, found=len(payload))
    try:
        raw = lzf.decompress(payload, size)  # never more than ``size`` bytes out
    except ValueError:
        raw = None
    if raw is None or len(raw) != size:
        raise PcdDataError(path, f"has a corrupt compressed block that does not expand to {size} bytes")
    offset = 0
    for name in field_names(dtype):
        field = dtype[name]
        count = header.points * field.itemsize // field.base.itemsize
        points[name] = np.frombuffer(raw, field.base, count, offset).reshape(points[name].shape)
        offset += header.points * field.itemsize
    return points


def _ring_order(points: np.ndarray, header: PcdHeader, path: str | Path) -> str | None:
    """The storage order the ``ring`` field implies, or None without a (single-valued) ring field."""
    if RING_FIELD not in header.fields or header.points == 0:
        return None
    if header.counts[header.fields.index(RING_FIELD)] != 1:
        return None
    ring = points[RING_FIELD]
    by_column = ring.reshape(header.width, header.height)  # column-major: one row here = one column's rings
    if (by_column == by_column[0]).all() and np.unique(by_column[0]).size == header.height:
        return "column-major"
    by_ring = ring.reshape(header.height, header.width)
    if (by_ring == by_ring[:, :1]).all() and np.unique(by_ring[:, 0]).size == header.height:
        return "row-major"
    raise PcdOrderError(path, f"has a {RING_FIELD!r} field that fits neither column-major nor row-major")


def _check_finite(points: np.ndarray, header: PcdHeader, order: str, path: str | Path) -> None:
    """Refuse NaN/inf coordinates: these scans mark no-returns as 0 0 0, and downstream relies on it."""
    bad = np.zeros(header.points, bool)
    for name in REQUIRED_FIELDS:
        bad |= ~np.isfinite(points[name])
    if bad.any():
        index = int(np.flatnonzero(bad)[0])
        name = next(n for n in REQUIRED_FIELDS if not np.isfinite(points[n][index]))
        if order == "column-major":
            column, ring = divmod(index, header.height)
        else:
            ring, column = divmod(index, header.width)
        where = f"point {index} (ring {ring}, column {column})"
        problem = f"has {name} = {points[name][index]} at {where}"
        raise PcdNonFiniteError(path, problem, index=index, field=name)


def write_pcd(path: str | Path, scan: Scan, data: str = "binary_compressed") -> Path:
    """Write ``scan`` as a PCD v0.7 file (``data``: ascii, binary or binary_compressed); returns the path.

    Fields, their order and types, WIDTH/HEIGHT, VIEWPOINT and the point order are kept; the storage order
    goes into an ``# ORDER`` comment. ASCII uses enough digits for every float to read back exactly.
    """
    if data not in DATA_KINDS:
        raise PcdError(path, f"cannot be written with DATA {data!r}, which is not {' or '.join(DATA_KINDS)}")
    header = _header_of(scan, data, path)
    points = scan.points.astype(header.dtype, copy=False)
    _check_finite(points, header, scan.order, path)  # never write what read_pcd refuses
    encode = {"ascii": _encode_ascii, "binary": _encode_binary, "binary_compressed": _encode_compressed}
    body = encode[data](points, path)
    Path(path).write_bytes(_header_text(header).encode("ascii") + body)
    return Path(path)


def _header_of(scan: Scan, data: str, path: str | Path) -> PcdHeader:
    dtype = scan.points.dtype
    to_pcd = {np.dtype(v): k for k, v in PCD_TYPES.items()}
    columns = []  # (name, TYPE, SIZE, COUNT)
    for name in dtype.names or ():
        field = dtype[name]
        base = field.base.newbyteorder("<") if field.base.byteorder == ">" else field.base
        if base not in to_pcd or len(field.shape) > 1:
            raise PcdError(path, f"cannot store field {name!r} of type {field}, which PCD lacks")
        columns.append((name, *to_pcd[base], field.shape[0] if field.shape else 1))
    fields, types, sizes, counts = (tuple(c) for c in zip(*columns)) if columns else ((),) * 4
    for name in REQUIRED_FIELDS:
        if name not in fields or counts[fields.index(name)] != 1:
            raise PcdFieldError(path, f"cannot be written without a single-valued {name!r} field", field=name)
    viewpoint = tuple(float(v) for v in scan.viewpoint)
    return PcdHeader(fields, types, sizes, counts, scan.width, scan.height, viewpoint, data, scan.order)


def _header_text(header: PcdHeader) -> str:
    lines = [
        f"# .PCD v{WRITE_VERSION} - Point Cloud Data file format",
        f"# ORDER {header.order}",
        f"VERSION {WRITE_VERSION}",
        "FIELDS " + " ".join(header.fields),
        "SIZE " + " ".join(map(str, header.sizes)),
        "TYPE " + " ".join(header.types),
        "COUNT " + " ".join(map(str, header.counts)),
        f"WIDTH {header.width}",
        f"HEIGHT {header.height}",
        "VIEWPOINT " + " ".join(f"{v:.17g}" for v in header.viewpoint),
        f"POINTS {header.points}",
        f"DATA {header.data}",
    ]
    return "\n".join(lines) + "\n"


def _encode_ascii(points: np.ndarray, path: str | Path) -> bytes:
    columns = [points[name].reshape(len(points), -1) for name in field_names(points.dtype)]
    formats = [ASCII_FORMATS.get(c.dtype.str[1:], "%d") for c in columns for _ in range(c.shape[1])]
    flat = [c[:, j].tolist() for c in columns for j in range(c.shape[1])]
    line = " ".join(formats)
    return "".join(line % row + "\n" for row in zip(*flat)).encode("ascii")


def _encode_binary(points: np.ndarray, path: str | Path) -> bytes:
    return points.tobytes()


def _encode_compressed(points: np.ndarray, path: str | Path) -> bytes:
    raw = b"".join(np.ascontiguousarray(points[name]).tobytes() for name in field_names(points.dtype))
    if not raw:
        return LZF_HEADER.pack(0, 0)
    compressed = lzf.compress(raw, len(raw) + len(raw) // 16 + 64)  # LZF's worst-case expansion bound
    if compressed is None:
        raise PcdError(path, f"could not be written because LZF failed on {len(raw)} bytes")
    return LZF_HEADER.pack(len(compressed), len(raw)) + compressed
