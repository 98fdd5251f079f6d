"""PCD reading and writing: exact round trips, the dataset's layout, and every refusal."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
import time
from pathlib import Path

import lzf
import numpy as np
import pytest
from pypcd4 import PointCloud

from perception.errors import PerceptionError
from perception.io import (
    PcdDataError,
    PcdError,
    PcdFieldError,
    PcdFormatError,
    PcdHeaderError,
    PcdLimitError,
    PcdNonFiniteError,
    PcdOrderError,
    PcdTruncatedError,
    read_pcd,
    write_pcd,
)
from perception.scan import Scan

REPO = Path(__file__).resolve().parents[1]
BUNDLED = REPO / "data" / "scans"
SHARED_SCANS = REPO.parent / "shared" / "data" / "scans"
BUNDLED_IDS = (99, 54, 4, 0, 35, 65, 80)
KINDS = ("ascii", "binary", "binary_compressed")


def same_points(a: np.ndarray, b: np.ndarray) -> bool:
    """Same field names, types and order, and the same bits in every field."""
    return a.dtype == b.dtype and a.tobytes() == b.tobytes()


def synthetic_scan(order: str = "row-major") -> Scan:
    """A 3x4 scan with every PCD type, a COUNT-3 field, signed zeros, extremes and no-returns (0 0 0)."""
    height, width = 3, 4
    dtype = np.dtype([
        ("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("d", "<f8"), ("normal", "<f4", (3,)),
        ("u1", "u1"), ("u2", "<u2"), ("u4", "<u4"), ("u8", "<u8"),
        ("i1", "i1"), ("i2", "<i2"), ("i4", "<i4"), ("i8", "<i8"),
    ])  # fmt: skip
    rng = np.random.default_rng(7)
    n = height * width
    pts = np.zeros(n, dtype)
    for name in ("x", "y", "z"):
        pts[name] = rng.normal(scale=3.0, size=n).astype(np.float32)
    pts["x"][[0, 5]] = [-0.0, np.float32(1e-38)]  # negative zero, a subnormal
    pts["y"][1] = np.finfo(np.float32).max
    for name in ("x", "y", "z"):
        pts[name][7] = 0.0  # a no-return
    pts["d"] = rng.normal(size=n) * 1e-300
    pts["d"][2] = 5e-324
    pts["normal"] = rng.normal(size=(n, 3)).astype(np.float32)
    for name in ("u1", "u2", "u4", "u8", "i1", "i2", "i4", "i8"):
        info = np.iinfo(pts.dtype[name])
        pts[name] = rng.integers(info.min, info.max, size=n, dtype=pts.dtype[name], endpoint=True)
        pts[name][:2] = (info.min, info.max)
    return Scan(points=pts, width=width, height=height, order=order, viewpoint=(1.5, -2.0, 0.25, 0.0, 0.0, 1.0, 0.0))


@pytest.mark.parametrize("kind", KINDS)
def test_round_trip_bundled_scan(tmp_path: Path, kind: str) -> None:
    scan = read_pcd(BUNDLED / "point_cloud_99.pcd")
    back = read_pcd(write_pcd(tmp_path / f"s.{kind}.pcd", scan, data=kind))
    assert same_points(back.points, scan.points)
    assert (back.width, back.height, back.order, back.viewpoint) == (1024, 64, "column-major", scan.viewpoint)
    assert np.array_equal(back.valid, scan.valid)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("order", ("row-major", "column-major"))
def test_round_trip_synthetic_scan(tmp_path: Path, kind: str, order: str) -> None:
    scan = synthetic_scan(order)
    back = read_pcd(write_pcd(tmp_path / "s.pcd", scan, data=kind))
    assert same_points(back.points, scan.points)
    assert (back.width, back.height, back.order, back.viewpoint) == (4, 3, order, scan.viewpoint)
    assert np.array_equal(back.image("u8"), scan.image("u8"))


def test_written_file_reads_in_pypcd4(tmp_path: Path) -> None:
    """Interoperability: an independent reader sees the same values and header."""
    scan = read_pcd(BUNDLED / "point_cloud_54.pcd")
    cloud = PointCloud.from_path(write_pcd(tmp_path / "s.pcd", scan))
    assert (cloud.metadata.width, cloud.metadata.height) == (scan.width, scan.height)
    assert cloud.fields == scan.field_names
    assert same_points(cloud.pc_data, scan.points)


def test_big_endian_fields_are_written_little_endian(tmp_path: Path) -> None:
    scan = synthetic_scan()
    swapped = scan.points.astype(scan.points.dtype.newbyteorder(">"))
    back = read_pcd(write_pcd(tmp_path / "s.pcd", Scan(points=swapped, width=4, height=3, order="row-major")))
    assert all(np.array_equal(back.points[n], scan.points[n]) for n in scan.field_names)


@pytest.mark.parametrize("scan_id", BUNDLED_IDS)
def test_bundled_scan_equals_original_ascii(scan_id: int) -> None:
    """The re-encoded file holds exactly the values of the dataset's ASCII file (read by pypcd4)."""
    original = SHARED_SCANS / f"point_cloud_{scan_id}.pcd"
    if not original.exists():
        pytest.skip(f"the dataset's ASCII scans are not beside the clone ({SHARED_SCANS})")
    reference = PointCloud.from_path(original)
    scan = read_pcd(BUNDLED / original.name)
    assert scan.field_names == reference.fields
    assert same_points(scan.points, reference.pc_data)
    assert same_points(read_pcd(original).points, reference.pc_data)


def test_column_major_mapping_matches_ring_field() -> None:
    scan = read_pcd(BUNDLED / "point_cloud_4.pcd")
    k = np.arange(scan.width * scan.height)
    assert scan.order == "column-major"
    assert np.array_equal(scan.points["ring"], k % 64)
    rings, columns = np.meshgrid(np.arange(64), np.arange(1024), indexing="ij")
    assert np.array_equal(scan.image("ring"), rings)
    assert np.array_equal(scan.image("range"), scan.points["range"][columns * 64 + rings])
    assert np.array_equal(scan.xyz[k % 64, k // 64, 0], scan.points["x"].astype(np.float64))


def test_row_major_copy_of_a_real_scan_is_recognised(tmp_path: Path) -> None:
    """Re-order a real scan ring after ring (PCL's layout); the ring field must reveal the new order."""
    scan = read_pcd(BUNDLED / "point_cloud_99.pcd")
    ring_major = scan.points.reshape(scan.width, scan.height).T.reshape(-1)
    written = write_pcd(tmp_path / "rm.pcd", Scan(points=ring_major, width=scan.width, height=scan.height))
    back = read_pcd(written)  # the writer's "# ORDER column-major" comment is wrong here; the ring field wins
    assert back.order == "row-major"
    assert np.array_equal(back.xyz, scan.xyz)
    assert np.array_equal(back.image("range"), scan.image("range"))


def test_bundled_scans_have_zero_no_returns_and_finite_points() -> None:
    for scan_id in BUNDLED_IDS:
        scan = read_pcd(BUNDLED / f"point_cloud_{scan_id}.pcd")
        xyz = np.stack([scan.points[n] for n in "xyz"], axis=1)
        no_return = (xyz == 0).all(axis=1)
        assert 0.1 < no_return.mean() < 0.3
        assert scan.valid.sum() == (~no_return).sum()


# --- small hand-written files -------------------------------------------------------------------------

HEADER = {
    "VERSION": "0.7", "FIELDS": "x y z ring", "SIZE": "4 4 4 1", "TYPE": "F F F U", "COUNT": "1 1 1 1",
    "WIDTH": "3", "HEIGHT": "2", "VIEWPOINT": "0 0 0 1 0 0 0", "POINTS": "6", "DATA": "ascii",
}  # fmt: skip
RINGS_COLUMN_MAJOR = [0, 1, 0, 1, 0, 1]
RINGS_ROW_MAJOR = [0, 0, 0, 1, 1, 1]
XYZ = np.arange(18, dtype=np.float32).reshape(6, 3) + 1.0


def ascii_rows(xyz: np.ndarray = XYZ, rings: list[int] = RINGS_COLUMN_MAJOR) -> bytes:
    return b"".join(b"%r %r %r %d\n" % (*map(float, p), r) for p, r in zip(xyz, rings))


def binary_rows(xyz: np.ndarray = XYZ, rings: list[int] = RINGS_COLUMN_MAJOR) -> bytes:
    pts = np.zeros(len(xyz), [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("ring", "u1")])
    pts["x"], pts["y"], pts["z"], pts["ring"] = xyz[:, 0], xyz[:, 1], xyz[:, 2], rings
    return pts.tobytes()


def compressed_rows(xyz: np.ndarray = XYZ, rings: list[int] = RINGS_COLUMN_MAJOR) -> bytes:
    soa = b"".join([xyz[:, i].astype("<f4").tobytes() for i in range(3)] + [bytes(rings)])
    packed = lzf.compress(soa, len(soa) + 64)  # small inputs may not shrink
    return struct.pack("<II", len(packed), len(soa)) + packed


def pcd_bytes(body: bytes, drop: tuple[str, ...] = (), rename: dict | None = None, **values: str) -> bytes:
    """A small PCD file: HEADER with ``values`` replaced, keywords in ``drop`` left out, keys ``rename``d."""
    merged = {**HEADER, **values}
    lines = [f"{(rename or {}).get(k, k)} {v}" for k, v in merged.items() if k not in drop]
    return ("\n".join(lines) + "\n").encode() + body


def pcd(tmp_path: Path, content: bytes) -> Path:
    path = tmp_path / "t.pcd"
    path.write_bytes(content)
    return path


@pytest.mark.parametrize(
    "rows, data", [(ascii_rows(), "ascii"), (binary_rows(), "binary"), (compressed_rows(), "binary_compressed")]
)
def test_small_files_in_each_encoding(tmp_path: Path, rows: bytes, data: str) -> None:
    scan = read_pcd(pcd(tmp_path, pcd_bytes(rows, DATA=data)))
    assert scan.order == "column-major"
    assert np.array_equal(np.stack([scan.points[n] for n in "xyz"], axis=1), XYZ)
    assert np.array_equal(scan.xyz[:, 1], XYZ[2:4])  # column 1 = points 2, 3


def test_version_06_crlf_without_viewpoint_or_count(tmp_path: Path) -> None:
    content = pcd_bytes(ascii_rows(), drop=("VIEWPOINT", "COUNT"), VERSION=".6").replace(b"\n", b"\r\n")
    scan = read_pcd(pcd(tmp_path, content))
    assert scan.viewpoint == (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    assert np.array_equal(scan.points["z"], XYZ[:, 2])


def test_order_inferred_from_ring_field(tmp_path: Path) -> None:
    row_major = read_pcd(pcd(tmp_path, pcd_bytes(ascii_rows(rings=RINGS_ROW_MAJOR))))
    assert row_major.order == "row-major"
    assert np.array_equal(row_major.image("ring"), [[0, 0, 0], [1, 1, 1]])
    assert np.array_equal(row_major.xyz[1, 0], XYZ[3])  # ring 1, column 0 = point 3
    assert read_pcd(pcd(tmp_path, pcd_bytes(ascii_rows()))).order == "column-major"


def test_ring_field_outranks_order_comment(tmp_path: Path) -> None:
    content = b"# ORDER column-major\n" + pcd_bytes(ascii_rows(rings=RINGS_ROW_MAJOR))
    assert read_pcd(pcd(tmp_path, content)).order == "row-major"


def test_explicit_order_overrides_inference(tmp_path: Path) -> None:
    path = pcd(tmp_path, pcd_bytes(ascii_rows(rings=[5, 5, 5, 5, 5, 5])))  # fits neither order
    with pytest.raises(PcdOrderError, match="neither"):
        read_pcd(path)
    assert read_pcd(path, order="row-major").order == "row-major"
    with pytest.raises(ValueError, match="order"):
        read_pcd(path, order="diagonal")


def test_default_order_without_ring_field(tmp_path: Path) -> None:
    rows = b"".join(b"%r %r %r\n" % tuple(map(float, p)) for p in XYZ)
    content = pcd_bytes(rows, FIELDS="x y z", SIZE="4 4 4", TYPE="F F F", COUNT="1 1 1")
    assert read_pcd(pcd(tmp_path, content)).order == "column-major"


NAN_ROWS = ascii_rows(np.where(np.arange(18).reshape(6, 3) == 13, np.nan, XYZ))  # point 4, y
INF_ROWS = binary_rows(np.where(np.arange(18).reshape(6, 3) == 17, -np.inf, XYZ))  # point 5, z
LZF = "binary_compressed"

REFUSALS = [  # (id, file content, error class, context attribute, its value, message fragment)
    ("empty", b"", PcdFormatError, None, None, "is empty"),
    ("whitespace", b"  \n\n \r\n", PcdFormatError, None, None, "is empty"),
    ("binary-junk", b"\x89PNG\r\n\x1a\n" + bytes(range(256)), PcdFormatError, None, None, "not a PCD file"),
    ("text", b"# notes\nhello world\n", PcdFormatError, None, None, "not a PCD file"),
    ("only-comments", b"# a\n# b\n", PcdFormatError, None, None, "no PCD header"),
    ("feilds", pcd_bytes(ascii_rows(), rename={"FIELDS": "FEILDS"}), PcdHeaderError, "keyword", "FEILDS",
     "did you mean FIELDS"),
    ("repeated", pcd_bytes(ascii_rows(), rename={"COUNT": "SIZE"}), PcdHeaderError, "keyword", "SIZE", "repeats"),
    ("no-width", pcd_bytes(ascii_rows(), drop=("WIDTH",)), PcdHeaderError, "keyword", "WIDTH", "lacks the WIDTH"),
    ("no-data-line", pcd_bytes(b"", drop=("DATA",)), PcdHeaderError, "keyword", "DATA", "lacks the DATA"),
    ("short-size", pcd_bytes(ascii_rows(), SIZE="4 4 4"), PcdHeaderError, "keyword", "SIZE", "3 SIZE values"),
    ("long-type", pcd_bytes(ascii_rows(), TYPE="F F F U U"), PcdHeaderError, "keyword", "TYPE", "5 TYPE values"),
    ("short-count", pcd_bytes(ascii_rows(), COUNT="1 1"), PcdHeaderError, "keyword", "COUNT", "2 COUNT values"),
    ("bad-type", pcd_bytes(ascii_rows(), TYPE="F F F X"), PcdHeaderError, "keyword", "TYPE", "'ring' as TYPE X"),
    ("points", pcd_bytes(ascii_rows(), POINTS="5"), PcdHeaderError, "keyword", "POINTS", "POINTS 5 but"),
    ("width-text", pcd_bytes(ascii_rows(), WIDTH="three"), PcdHeaderError, "keyword", "WIDTH", "'three'"),
    ("version", pcd_bytes(ascii_rows(), VERSION="0.5"), PcdHeaderError, "keyword", "VERSION", "VERSION 0.5"),
    ("data-kind", pcd_bytes(ascii_rows(), DATA="binary_lz4"), PcdHeaderError, "keyword", "DATA", "binary_lz4"),
    ("viewpoint", pcd_bytes(ascii_rows(), VIEWPOINT="0 0 0 1"), PcdHeaderError, "keyword", "VIEWPOINT", "4 VIEW"),
    ("no-z", pcd_bytes(b"", FIELDS="x y w ring"), PcdFieldError, "field", "z", "no 'z' field"),
    ("ascii-mid-point", pcd_bytes(ascii_rows()[:-30]), PcdTruncatedError, "expected", 24, "truncated mid-point"),
    ("ascii-lines", pcd_bytes(b"".join(ascii_rows().splitlines(True)[:4])), PcdTruncatedError, "found", 16,
     "4 of 6 points"),
    ("ascii-none", pcd_bytes(b"\n"), PcdTruncatedError, "found", 0, "no data"),
    ("ascii-extra", pcd_bytes(ascii_rows() * 2), PcdDataError, None, None, "more than the 6 points"),
    ("ascii-junk", pcd_bytes(ascii_rows().replace(b"7.0", b"abc")), PcdDataError, None, None, "malformed"),
    ("binary", pcd_bytes(binary_rows()[:-1], DATA="binary"), PcdTruncatedError, "found", 77, "77 of 78"),
    ("lzf-sizes", pcd_bytes(compressed_rows()[:5], DATA=LZF), PcdTruncatedError, "found", 5, "compressed-size"),
    ("lzf-payload", pcd_bytes(compressed_rows()[:-3], DATA=LZF), PcdTruncatedError, None, None, "compressed bytes"),
    ("lzf-corrupt", pcd_bytes(compressed_rows()[:8] + b"\xff" * 60, DATA=LZF), PcdDataError, None, None,
     "corrupt"),
    ("lzf-size", pcd_bytes(struct.pack("<II", 4, 99) + b"abcd", DATA=LZF), PcdDataError, None, None, "99 uncomp"),
    ("nan", pcd_bytes(NAN_ROWS), PcdNonFiniteError, "index", 4, "y = nan at point 4 (ring 0, column 2)"),
    ("arabic-digit", pcd_bytes(ascii_rows(), WIDTH="\u0663"), PcdHeaderError, "keyword",
     "WIDTH", "not a non-negative integer"),
    ("superscript", pcd_bytes(ascii_rows(), HEIGHT="\u00b2"), PcdHeaderError, "keyword", "HEIGHT", "not a non-neg"),
    ("huge-integer", pcd_bytes(ascii_rows(), POINTS="9" * 30), PcdHeaderError, "keyword", "POINTS", "not a non-neg"),
    ("viewpoint-nan", pcd_bytes(ascii_rows(), VIEWPOINT="0 0 nan 1 0 0 0"), PcdHeaderError, "keyword", "VIEWPOINT",
     "'nan', not a finite number"),
    ("viewpoint-underscore", pcd_bytes(ascii_rows(), VIEWPOINT="0 0 1_0 1 0 0 0"), PcdHeaderError, "keyword",
     "VIEWPOINT", "'1_0'"),
    ("viewpoint-overflow", pcd_bytes(ascii_rows(), VIEWPOINT="0 0 1e400 1 0 0 0"), PcdHeaderError, "keyword",
     "VIEWPOINT", "'1e400'"),
    ("no-points", pcd_bytes(b"", WIDTH="0", POINTS="0"), PcdHeaderError, "keyword", "POINTS", "declares no points"),
    ("too-many-points", pcd_bytes(b"", WIDTH="2048", HEIGHT="1024", POINTS=str(2048 * 1024)), PcdLimitError, "limit",
     1_048_576, "more than the 1048576"),
    ("fat-points", pcd_bytes(b"", COUNT="1 1 1 200"), PcdLimitError, "limit", 128, "212 bytes per point"),
    ("many-fields", pcd_bytes(b"", FIELDS=" ".join(f"f{i}" for i in range(70)), SIZE="4 " * 70, TYPE="F " * 70,
     COUNT="1 " * 70), PcdLimitError, "limit", 64, "70 FIELDS"),
    ("lzf-size-lie", pcd_bytes(struct.pack("<II", 2**31, 78) + b"abcd", DATA=LZF), PcdDataError, None, None,
     "2147483648 compressed bytes, more than LZF makes of 78"),
    ("long-line", pcd_bytes(ascii_rows()).replace(b"FIELDS", b"# " + b"c" * 5000 + b"\nFIELDS"), PcdLimitError,
     "limit", 4096, "longer than 4096"),
    ("long-first-line", b"A" * 100_000, PcdFormatError, None, None, "very long"),
    ("long-header", b"# c\n" * 20_000 + pcd_bytes(ascii_rows()), PcdLimitError, "limit", 65536, "first 65536"),
    ("inf", pcd_bytes(INF_ROWS, DATA="binary"), PcdNonFiniteError, "field", "z", "z = -inf at point 5"),
]  # fmt: skip


@pytest.mark.parametrize("name, content, error, attribute, value, fragment", REFUSALS, ids=[c[0] for c in REFUSALS])
def test_refusals(tmp_path: Path, name: str, content: bytes, error: type, attribute: str | None, value: object,
                  fragment: str) -> None:  # fmt: skip
    path = pcd(tmp_path, content)
    with pytest.raises(error) as caught:
        read_pcd(path)
    message = str(caught.value)
    assert isinstance(caught.value, PcdError) and isinstance(caught.value, ValueError)
    assert isinstance(caught.value, PerceptionError)
    assert message.startswith(f"PCD file {path} ") and message.endswith(".") and ". " not in message
    assert fragment in message
    if attribute:
        assert getattr(caught.value, attribute) == value


def test_writer_refusals(tmp_path: Path) -> None:
    scan = synthetic_scan()
    with pytest.raises(PcdError, match="DATA 'lzf'"):
        write_pcd(tmp_path / "a.pcd", scan, data="lzf")
    half = np.zeros(12, [("x", "<f4"), ("y", "<f4"), ("z", "<f2")])
    with pytest.raises(PcdError, match="'z'"):
        write_pcd(tmp_path / "b.pcd", Scan(points=half, width=4, height=3))
    with pytest.raises(PcdFieldError, match="'y'"):
        write_pcd(tmp_path / "d.pcd", Scan(points=np.zeros(2, [("x", "<f4"), ("z", "<f4")]), width=2, height=1))
    holes = Scan.from_xyz_image(np.ones((2, 3, 3)))
    holes.points["y"][4] = np.nan  # from_xyz_image maps NaN to 0 0 0; put one back
    with pytest.raises(PcdNonFiniteError, match="point 4"):
        write_pcd(tmp_path / "c.pcd", holes)
    assert not any(tmp_path.iterdir())


def test_example_prints_the_scan_summary() -> None:
    result = subprocess.run(
        [sys.executable, str(REPO / "examples" / "read_scan.py")], capture_output=True, text=True, check=True
    )
    scan = read_pcd(BUNDLED / "point_cloud_99.pcd")
    assert "64 rings x 1024 columns = 65536 points (column-major)" in result.stdout
    assert f"valid points: {scan.valid.sum()} " in result.stdout
    assert "range image: (64, 1024)" in result.stdout


# --- bounded reading: what the file is, how much it says, how much is read ------------------------------


@pytest.mark.parametrize("kind", ["fifo", "directory", "dev-zero", "missing"])
def test_only_regular_files_are_read(tmp_path: Path, kind: str) -> None:
    path = tmp_path / "s.pcd"
    if kind == "fifo":
        os.mkfifo(path)  # opening it for reading would block until a writer comes: it must not be opened so
    elif kind == "directory":
        path.mkdir()
    elif kind == "dev-zero":
        path.symlink_to("/dev/zero")
    with pytest.raises(PcdFormatError) as caught:
        read_pcd(path)
    expected = {"fifo": "is a FIFO", "directory": "is a directory", "dev-zero": "device", "missing": "does not exist"}
    assert expected[kind] in str(caught.value)


def _zeros_pcd(width: int, height: int, data: str = "binary_compressed") -> bytes:
    n = width * height
    body = bytes(12 * n)
    if data == "binary_compressed":
        packed = lzf.compress(body, len(body) + len(body) // 16 + 64)
        body = struct.pack("<II", len(packed), len(body)) + packed
    return pcd_bytes(
        body, FIELDS="x y z", SIZE="4 4 4", TYPE="F F F", COUNT="1 1 1", WIDTH=str(width), HEIGHT=str(height),
        POINTS=str(n), DATA=data,
    )  # fmt: skip


def test_point_cap_admits_an_os1_128_frame_and_is_configurable(tmp_path: Path) -> None:
    path = pcd(tmp_path, _zeros_pcd(2048, 128))  # OS-1-128 in 2048-column mode: 262,144 points
    assert read_pcd(path).points.shape == (262_144,)
    with pytest.raises(PcdLimitError, match="more than the 100000") as caught:
        read_pcd(path, max_points=100_000)
    assert caught.value.limit == 100_000 and caught.value.keyword == "POINTS"


def test_binary_reads_only_the_declared_bytes_of_a_sparse_2gb_file(tmp_path: Path) -> None:
    path = tmp_path / "sparse.pcd"
    with path.open("wb") as fh:
        fh.write(_zeros_pcd(4, 3, "binary"))
        fh.truncate(2**31)  # a hole: no disk used, but reading it whole would take 2 GB
    t0 = time.perf_counter()
    scan = read_pcd(path)
    assert scan.points.shape == (12,) and time.perf_counter() - t0 < 5.0


def test_huge_misspelt_keyword_is_not_fed_to_the_fuzzy_matcher_nor_echoed(tmp_path: Path) -> None:
    content = pcd_bytes(ascii_rows()).replace(b"FIELDS", b"FEILDS" + b"S" * 3000)
    with pytest.raises(PcdHeaderError) as caught:
        read_pcd(pcd(tmp_path, content))
    message = str(caught.value)
    assert "did you mean" not in message and len(message) < len(str(tmp_path)) + 200 and "(3006 characters)" in message
