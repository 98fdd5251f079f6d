"""A seeded fuzz campaign against ``python -m mooring.plan``: mutated PCDs, arguments and configurations;
and against every command line of the stack, three classes of malformed input (family ``malformed``): a
path that cannot be resolved (symlink loops), an output under a pseudo-filesystem where no folder can be
made (``/proc``, ``/sys``), and a configuration or JSON document nested deeper than a parser's recursion.

Every case runs as its own subprocess of ``python -m mooring.plan`` (or of its own command line, ``Case.module``;
in a fresh folder, with a timeout);
its peak memory and CPU time come from GNU ``/usr/bin/time`` (``ru_maxrss`` of that one run), its wall
time from the clock.
A case fails the campaign if it tracebacks, hangs (killed at the timeout), exits outside {0, 2, 3, 4}
(130 for the SIGINT cases), prints anything but one ``error: ...`` line on stderr when it refuses, leaves
a half-written or temporary output behind (or any output when it exits 2), uses more than 1 GB or more
than 10 s of CPU, or (for inputs known to be invalid) does not exit 2.

    python scripts/fuzz.py                    # the full campaign (make fuzz), seed 0
    python scripts/fuzz.py --subset 40 -j 2   # a seeded sample of the cases that refuse early

Prints one line per failing case and a summary (counts per family and exit code, worst memory, worst time).
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import struct
import subprocess
import sys
import tempfile
import time
import tomllib
from collections import Counter
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SCAN = REPO / "data" / "scans" / "point_cloud_54.pcd"
SITE = REPO / "config" / "mooring.toml"
PLANNING_DEFAULTS = REPO / "planning" / "default.toml"
OK_CODES = frozenset({0, 2, 3, 4})
MAX_RSS_BYTES = 1 << 30  # 1 GB
MAX_CPU_S = 10.0  # CPU time (user + system) of one run: the 10 s bound, free of other users' load
TIMEOUT_S = 60.0  # a hang: killed here (well above 10 s, so a loaded machine is told apart from a hang)
TIME = "/usr/bin/time"  # GNU time: peak RSS and CPU time of the run alone
MB = 1024 * 1024

# Nasty values for header fields, arguments and configuration values.
TOKENS = [
    "0", "1", "-1", "2", "8", "64", "1024", "65536", "262144", "1048577", "4294967296", "99999999999999999999",
    "1e9", "1.5", "nan", "inf", "-inf", "1e400", "\u0663", "\u00b2", "0x10", "1_0", "", "x", "F", "U", "I", "ascii",
    "binary", "binary_compressed", "lzf", "A" * 5000, "\u00e9\u00e8", "-0", "+3",
]  # fmt: skip
CASE_DIR = "@CASE@"  # in a file's bytes: the case's folder (a configuration names its files by absolute path)
Content = bytes | Callable[[Path], object]  # a file's bytes, or what makes it (a FIFO, a symlink, a big file)
KEYWORDS = ["VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS", "DATA"]


@dataclass
class Case:
    """One run: ``argv`` after ``-m module``; ``files`` made in the case's folder first (bytes, or a
    callable making the file); ``expect`` the exit codes allowed; ``early``: refuses before planning."""

    name: str
    family: str
    argv: list[str]
    files: dict[str, Content] = field(default_factory=dict)
    expect: frozenset[int] = OK_CODES
    early: bool = True
    sigint_after_s: float | None = None
    module: str = "mooring.plan"


@dataclass
class Outcome:
    case: Case
    code: int | None  # None: killed at the timeout
    wall_s: float
    cpu_s: float  # user + system [s]
    rss_bytes: int
    stderr: str
    problems: list[str]


# ---------------------------------------------------------------------------------------------- PCD cases


def _split(pcd: bytes) -> tuple[list[bytes], bytes]:
    """Header lines (through DATA) and the data block."""
    lines, pos = [], 0
    while True:
        end = pcd.index(b"\n", pos)
        lines.append(pcd[pos:end])
        pos = end + 1
        if lines[-1].startswith(b"DATA"):
            return lines, pcd[pos:]


def _join(lines: list[bytes], data: bytes) -> bytes:
    return b"\n".join(lines) + b"\n" + data


def _bases() -> dict[str, bytes]:
    """The bundled scan 54 as binary_compressed (as shipped), binary and ASCII, and a 3x4 ASCII scan."""
    sys.path.insert(0, str(REPO))
    from perception.io import read_pcd, write_pcd

    scan = read_pcd(SCAN)
    out = {"lzf": SCAN.read_bytes()}
    with tempfile.TemporaryDirectory() as tmp:
        for kind, key in (("binary", "bin"), ("ascii", "ascii")):
            out[key] = write_pcd(Path(tmp) / f"{key}.pcd", scan, data=kind).read_bytes()
    rows = "".join(f"{i * 0.1:.1f} {-1.0 - i * 0.01:.2f} {0.05 * i:.2f}\n" for i in range(12))
    out["tiny"] = (
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 4\nHEIGHT 3\n"
        f"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 12\nDATA ascii\n{rows}"
    ).encode()
    return out


def _retype_xyz(lines: list[bytes], data: bytes, to: str) -> bytes:
    """A valid binary scan whose x/y/z are stored as ``to`` (F8 doubles, I4 integers, U1 ...)."""
    import numpy as np

    sys.path.insert(0, str(REPO))
    from perception.io import parse_header

    header, _ = parse_header(_join(lines, b""), "base")
    old = np.frombuffer(data[: header.points * header.dtype.itemsize], header.dtype)
    numpy_type = {"F8": "<f8", "I4": "<i4", "I2": "<i2", "U1": "u1", "I8": "<i8"}[to]
    new_dtype = np.dtype([(n, numpy_type if n in "xyz" else old.dtype[n]) for n in old.dtype.names or ()])
    new = np.zeros(len(old), new_dtype)
    for n in old.dtype.names or ():
        values = old[n] if n not in "xyz" or to == "F8" else np.clip(np.round(old[n] * 10), 0, 100)
        new[n] = values  # integers: decimetres, clipped (a meaningful PCD but no bollard at that scale)
    sizes = b"SIZE " + b" ".join(str(new_dtype[n].itemsize).encode() for n in new_dtype.names or ())
    kinds = {"f": b"F", "i": b"I", "u": b"U"}
    types = b"TYPE " + b" ".join(kinds[new_dtype[n].kind] for n in new_dtype.names or ())
    out = [sizes if ln.startswith(b"SIZE") else types if ln.startswith(b"TYPE") else ln for ln in lines]
    return _join(out, new.tobytes())


def pcd_cases(rng: random.Random, bases: dict[str, bytes], n_random: int) -> list[Case]:
    cases: list[Case] = []

    def add(name: str, content: Content, early: bool = True, expect=OK_CODES) -> None:
        cases.append(Case(name, "pcd", ["scan.pcd", "-q"], {"scan.pcd": content}, expect=expect, early=early))

    # Deterministic cases: each named bad input of the issue.
    bin_lines, bin_data = _split(bases["bin"])
    lzf_lines, lzf_data = _split(bases["lzf"])
    bad = frozenset({2})
    for to in ("F8", "I4", "I2", "U1", "I8"):  # valid files with other coordinate types: plan or no bollard
        add(f"xyz-as-{to}", _retype_xyz(bin_lines, bin_data, to), early=False)

    def xyz_header(width: int, height: int, data: str) -> list[bytes]:
        return [b"VERSION 0.7", b"FIELDS x y z", b"SIZE 4 4 4", b"TYPE F F F", b"COUNT 1 1 1", b"WIDTH %d" % width,
                b"HEIGHT %d" % height, b"VIEWPOINT 0 0 0 1 0 0 0", b"POINTS %d" % (width * height),
                b"DATA " + data.encode()]  # fmt: skip

    for w, h in ((1024, 1024), (2048, 128), (1024, 1025), (4096, 4096), (2**20, 2**12)):
        n = w * h
        if n <= 1 << 20:  # within the cap: a real, consistent LZF block of zeros (no returns: exit 3)
            import lzf

            raw = bytes(12 * n)
            comp = lzf.compress(raw, len(raw) + len(raw) // 16 + 64)
            block = struct.pack("<II", len(comp), len(raw)) + comp
            add(f"lzf-consistent-{w}x{h}", _join(xyz_header(w, h, "binary_compressed"), block), early=False)
        else:  # over the cap: refused from the header (the 14 MB file inflating to 2.4 GB)
            block = struct.pack("<II", 2**31, 12 * n % 2**32) + bytes(1000)
            add(f"lzf-huge-{w}x{h}", _join(xyz_header(w, h, "binary_compressed"), block), expect=bad)
    add("lzf-size-lie-big", _join(lzf_lines, struct.pack("<II", 2**32 - 1, 27 * 65536) + lzf_data[8:]), expect=bad)
    add("lzf-size-lie-small", _join(lzf_lines, struct.pack("<II", 100, 27 * 65536) + lzf_data[8:]), expect=bad)
    add("lzf-raw-lie", _join(lzf_lines, struct.pack("<II", len(lzf_data) - 8, 2**32 - 1) + lzf_data[8:]), expect=bad)
    add("long-first-line", lambda p: p.write_bytes(b"A" * (100 * MB)), expect=bad)  # fed whole to difflib once
    long_line = [lzf_lines[0], b"# " + b"c" * (8 * MB)] + lzf_lines[1:]
    add("long-header-line", lambda p: p.write_bytes(_join(long_line, lzf_data)), expect=bad)
    add("many-comments", b"# c\n" * 400_000 + bases["tiny"], expect=bad)
    add("misspelt-huge-key", b"FIELDZ" + b"Z" * (2 * MB) + b" x y z\n" + bases["tiny"], expect=bad)
    add("binary-junk", bytes(rng.randrange(256) for _ in range(100_000)), expect=bad)
    add("empty", b"", expect=bad)
    add("nul-bytes", bytes(4096), expect=bad)

    def sparse_2gb(path: Path) -> None:  # a valid binary header, then a 2 GB hole: only the declared bytes
        with path.open("wb") as fh:
            fh.write(_join(xyz_header(1024, 64, "binary"), b""))
            fh.truncate(2**31)

    def fifo(path: Path) -> None:
        os.mkfifo(path)

    def directory(path: Path) -> None:
        path.mkdir()

    def dev_zero(path: Path) -> None:
        path.symlink_to("/dev/zero")

    def dev_null(path: Path) -> None:
        path.symlink_to("/dev/null")

    def loop(path: Path) -> None:
        path.symlink_to(path.name)

    def unreadable(path: Path) -> None:
        path.write_bytes(bases["tiny"])
        path.chmod(0)

    add("sparse-2GB", sparse_2gb, early=False)
    for name, make in (("fifo", fifo), ("directory", directory), ("dev-zero", dev_zero), ("dev-null", dev_null),
                       ("symlink-loop", loop)):  # fmt: skip
        add(f"special-{name}", make, expect=bad)
    add("special-unreadable", unreadable, early=False)  # root reads it anyway: then it is the tiny scan

    # Random mutations of the three encodings and the tiny scan.
    def header_mutation(lines: list[bytes]) -> list[bytes]:
        lines = list(lines)
        i = rng.randrange(len(lines))
        op = rng.randrange(7)
        words = lines[i].split(b" ")
        if op == 0 and len(words) > 1:  # one value replaced by a nasty token
            words[rng.randrange(1, len(words))] = rng.choice(TOKENS).encode()
            lines[i] = b" ".join(words)
        elif op == 1:
            del lines[i]
        elif op == 2:
            lines.insert(i, lines[i])
        elif op == 3:
            j = rng.randrange(len(lines))
            lines[i], lines[j] = lines[j], lines[i]
        elif op == 4:  # a misspelt or lower-case keyword
            word = words[0].decode("latin-1")
            word = word.lower() if rng.random() < 0.5 else word[:-1] + rng.choice("XYZE")
            lines[i] = b" ".join([word.encode("latin-1")] + words[1:])
        elif op == 5:  # an extra or a missing value
            lines[i] = lines[i] + b" 1" if rng.random() < 0.5 else b" ".join(words[:-1])
        else:  # a keyword's line replaced by a nasty one
            lines[i] = rng.choice(KEYWORDS).encode() + b" " + rng.choice(TOKENS).encode()
        return lines

    def writer(base: str, lines: list[bytes] | None, cut: int | None, flips: list[tuple[int, int]]):
        """The file made only when the case runs (hundreds of multi-megabyte mutants are not held at once)."""

        def make(path: Path) -> None:
            head, data = _split(bases[base])
            whole = bytearray(_join(head if lines is None else lines, data))
            for pos, bit in flips:
                whole[pos] ^= 1 << bit
            path.write_bytes(bytes(whole[:cut]) if cut is not None else bytes(whole))

        return make

    for k in range(n_random):
        base = rng.choice(["lzf", "bin", "ascii", "tiny"])
        lines, data = _split(bases[base])
        size, head_size = len(lines) + sum(map(len, lines)) + len(data), sum(map(len, lines)) + len(lines)
        op = rng.choice(["header", "header", "header", "truncate", "flip", "flip-header"])
        if op == "header":
            make = writer(base, header_mutation(lines), None, [])
        elif op == "truncate":
            make = writer(base, None, rng.randrange(size), [])
        else:
            span = head_size if op == "flip-header" else size
            make = writer(base, None, None, [(rng.randrange(span), rng.randrange(8)) for _ in range(rng.randint(1, 8))])
        add(f"random-{k:03d}-{base}-{op}", make, early=False)
    return cases


# ------------------------------------------------------------------------------------------ argument cases


def argument_cases(rng: random.Random, n_random: int) -> list[Case]:
    scan = str(SCAN)
    bad = frozenset({2})
    fixed: list[tuple[str, list[str], frozenset[int], bool]] = [
        ("no-arguments", [], bad, True),
        ("two-scenes", [scan, scan], bad, True),
        ("missing-scene", ["no/such.pcd"], bad, True),
        ("empty-scene", [""], bad, True),
        ("unknown-option", [scan, "--bogus"], bad, True),
        ("bad-method", [scan, "--method", "icp"], bad, True),
        ("joints-negative-readme", [scan, "--joints", "-0.8,0.3,0.2,0.1,1.2,0.4", "-q"], OK_CODES, False),
        ("joints-negative-deg", [scan, "--joints", "deg:-10,20,10,0,80,30", "-q"], OK_CODES, False),
        ("joints-missing-value", [scan, "--joints"], bad, True),
        ("joints-empty", [scan, "--joints", ""], bad, True),
        ("joints-empty-field", [scan, "--joints", "0,,0,0,0,0"], bad, True),
        ("joints-trailing-comma", [scan, "--joints", "0,0,0,0,0,0,"], bad, True),
        ("joints-nan", [scan, "--joints", "nan,0,0,0,0,0"], bad, True),
        ("joints-inf", [scan, "--joints", "0,inf,0,0,0,0"], bad, True),
        ("joints-1e400", [scan, "--joints", "1e400,0,0,0,0,0"], bad, True),
        ("joints-arabic-digit", [scan, "--joints", "\u0663,0,0,0,0,0"], bad, True),
        ("joints-hex", [scan, "--joints", "0x1,0,0,0,0,0"], bad, True),
        ("joints-underscore", [scan, "--joints", "1_0,0,0,0,0,0"], bad, True),
        ("joints-five", [scan, "--joints", "0,0,0,0,0"], bad, True),
        ("joints-seven", [scan, "--joints", "0,0,0,0,0,0,0"], bad, True),
        ("joints-outside-limits", [scan, "--joints", "0,0,0,0,9,0"], bad, False),
        ("joints-huge-token", [scan, "--joints", "1," * 2000], bad, True),
        ("argument-too-long", [scan, "--joints", "1" * 10_000], bad, True),
        ("json-directory", [scan, "--json", "."], bad, True),
        ("json-file-child", [scan, "--json", str(SCAN) + "/out.json"], bad, True),
        ("json-dev-full", [scan, "--json", "/dev/full"], bad, True),
        ("csv-dev-null", [scan, "--csv", "/dev/null"], bad, True),
        ("html-directory", [scan, "--html", "/tmp"], bad, True),
        ("json-over-scene", [scan, "--json", scan], bad, True),
        ("json-equals-csv", [scan, "--json", "o.txt", "--csv", "o.txt"], bad, True),
        ("json-empty", [scan, "--json", ""], bad, True),
        ("json-in-proc", [scan, "--json", "/proc/self/nope/x.json"], bad, True),
        ("rapid-directory", [scan, "--rapid", "."], bad, True),
        ("rapid-over-scene", [scan, "--rapid", scan], bad, True),
        ("json-new-folder", [scan, "--json", "new/folder/out.json", "--csv", "t.csv", "-q"], OK_CODES, False),
        ("config-missing", [scan, "--config", "no/such.toml"], bad, True),
        ("config-directory", [scan, "--config", "."], bad, True),
        ("config-dev-zero", [scan, "--config", "/dev/zero"], bad, True),
        ("help", ["--help"], frozenset({0}), True),
        ("seed-underscore", [scan, "--seed", "1_0"], bad, True),
        ("seed-arabic-digit", [scan, "--seed", "\u0663"], bad, True),
        ("seed-float", [scan, "--seed", "1.5"], bad, True),
        ("seed-huge", [scan, "--seed", "9" * 40], bad, True),
        ("seed-negative", [scan, "--seed", "-1", "-q"], OK_CODES, False),
    ]
    cases = [Case(n, "args", a, expect=e, early=early) for n, a, e, early in fixed]
    options = ["--method", "--joints", "--json", "--csv", "--html", "--rapid", "--config", "--seed", "-q", "--nope"]
    for k in range(n_random):
        argv = [scan] if rng.random() < 0.9 else []
        for _ in range(rng.randint(1, 4)):
            opt = rng.choice(options)
            argv.append(opt)
            if opt in ("-q", "--quiet"):
                continue
            if opt == "--joints" and rng.random() < 0.6:
                n = rng.choice([5, 6, 6, 6, 7])
                argv.append(",".join(rng.choice(TOKENS[:20] + ["-0.5", "0.25", ""]) for _ in range(n)))
            elif rng.random() < 0.8:
                argv.append(rng.choice(TOKENS + [".", "/dev/full", "/tmp", str(SCAN), "-1.5,2", "--json"]))
        cases.append(Case(f"random-{k:03d}", "args", argv, expect=OK_CODES, early=False))
    scan_bytes = SCAN.read_bytes()
    good_row = SCAN.name + ",0.0,0.3,0.2,0.0,1.2,0.4\n"
    joints_files: list[tuple[str, Content]] = [
        ("nan", ("scene,q1,q2,q3,q4,q5,q6\n" + good_row.replace("0.3", "nan")).encode()),
        ("inf", ("scene,q1,q2,q3,q4,q5,q6\n" + good_row.replace("0.3", "-inf")).encode()),
        ("not-utf8", b"scene,q1,q2,q3,q4,q5,q6\n" + SCAN.name.encode() + b",\xff\xfe,0,0,0,0,0\n"),
        ("directory", lambda p: p.mkdir()),
        ("fifo", lambda p: os.mkfifo(p)),
        ("dev-zero", lambda p: p.symlink_to("/dev/zero")),
        ("short-row", ("scene,q1,q2,q3,q4,q5,q6\n" + SCAN.name + ",0,0\n").encode()),
        ("no-row", b"scene,q1,q2,q3,q4,q5,q6\nother.pcd,0,0,0,0,0,0\n"),
        ("nul", b"scene,q1\n\x00\x00\n"),
        ("hex", ("scene,q1,q2,q3,q4,q5,q6\n" + good_row.replace("0.3", "0x1")).encode()),
        ("huge", b"scene,q1\n" + b"x" * (3 * MB)),
    ]
    for name, content in joints_files:
        files = {SCAN.name: scan_bytes, "joints.csv": content}
        cases.append(Case(f"joints-csv-{name}", "args", [SCAN.name, "-q"], files, expect=bad, early=False))
    cases.append(Case("sigint-during-run", "args", [scan, "-q"], expect=frozenset({130}), early=False,
                      sigint_after_s=1.2))  # fmt: skip
    return cases


# ------------------------------------------------------------------------------------- configuration cases


def _planning_in_site() -> bool:
    """Whether the site file takes a ``[planning]`` table (the single configuration) or, as before,
    ``app.planning_config`` points at a planning file of its own."""
    return "planning" in tomllib.loads(SITE.read_text())


def _toml_value(value: object) -> str:
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return {float("inf"): "inf", float("-inf"): "-inf"}.get(value, "nan" if value != value else repr(value))
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return str(value)


def _site_with(settings: dict[str, dict[str, object]], planning_file: str = "planning.toml") -> dict[str, Content]:
    """The bundled site file with ``settings`` (table -> key -> value) laid over it; planning keys go to
    the site's ``[planning]`` table or to a planning file, whichever the loader takes."""
    site = tomllib.loads(SITE.read_text())
    files: dict[str, Content] = {}
    tables: dict[str, dict[str, object]] = {}

    def flatten(prefix: str, table: dict[str, object]) -> None:
        plain = {k: v for k, v in table.items() if not isinstance(v, dict)}
        if plain or not prefix:
            tables.setdefault(prefix, {}).update(plain)
        for k, v in table.items():
            if isinstance(v, dict):
                flatten(f"{prefix}.{k}" if prefix else k, v)

    flatten("", site)
    tables.pop("", None)
    in_site = _planning_in_site()
    planning: dict[str, dict[str, object]] = {}
    for table, values in settings.items():
        if table.split(".")[0] == "planning" and not in_site:
            planning.setdefault(table.partition(".")[2], {}).update(values)
        else:
            tables.setdefault(table, {}).update(values)
    for name in ("calibration_template",):
        value = tables.get("app", {}).get(name)
        if isinstance(value, str) and not os.path.isabs(value) and (REPO / value).exists():
            tables["app"][name] = str(REPO / value)
    mesh = tables.get("perception.bollard", {}).get("mesh")
    if isinstance(mesh, str) and not os.path.isabs(mesh) and (REPO / mesh).exists():
        tables["perception.bollard"]["mesh"] = str(REPO / mesh)
    if planning:
        text = "".join(f"{k} = {_toml_value(v)}\n" for k, v in planning.pop("", {}).items())
        for table, values in planning.items():
            text += f"[{table}]\n" + "".join(f"{k} = {_toml_value(v)}\n" for k, v in values.items())
        files[planning_file] = text.encode()
        tables.setdefault("app", {})["planning_config"] = planning_file
    text = ""
    for table, values in tables.items():
        text += f"[{table}]\n" + "".join(f"{k} = {_toml_value(v)}\n" for k, v in values.items())
    files["site.toml"] = text.encode()
    return files


# (table, key, value): each one invalid (out of range, wrong type, non-finite, a cap exceeded).
INVALID_SETTINGS: list[tuple[str, str, object]] = [
    ("planning", "collision_padding_m", -10.0), ("planning", "sigma_factor", -1000.0),
    ("planning", "dt_s", 1e-7), ("planning", "dt_s", 0.0), ("planning", "dt_s", float("nan")),
    ("planning", "eye_diameter_m", -0.62), ("planning", "release_dwell_s", -1.0),
    ("planning", "self_collision_padding_m", -0.1), ("planning", "clearance_m", float("inf")),
    ("planning", "synchronization", "sideways"), ("planning", "dt_s", "fast"),
    ("planning.line", "ik_stride", 0), ("planning.line", "ik_max_iterations", 10**9),
    ("planning.line", "v_mps", -0.25), ("planning.line", "max_slowdowns", -1),
    ("planning.bollard", "head_depth_m", -0.075), ("planning.keepout", "max_axis_tilt_rad", -1.0),
    ("perception.support", "ransac_iterations", 100_000_000), ("perception.support", "ransac_iterations", 0),
    ("perception.accept", "min_fitness", -1.0), ("perception.accept", "max_rmse_m", -1.0),
    ("perception.accept", "min_top_coverage", 2.0), ("perception.accept", "min_shape_fitness", -1.0),
    ("perception.icp", "fine_iterations", 10**9), ("perception.icp", "yaw_hypotheses", 0),
    ("perception.roi", "expected_depth_m", float("nan")), ("perception.roi", "depth_tolerance_m", -0.4),
    ("perception.denoise", "min_neighbours", -3), ("perception.bollard", "scale", 0.0),
    ("perception.bollard", "scale", -0.62), ("perception.bollard", "sample_spacing_m", 1e-9),
    ("perception.sensor", "pixel_shift", ["a", "b"]), ("perception.roi", "expected_depth_m", "deep"),
    ("perception.roi", "bogus_key", 1.0), ("planning", "bogus_key", 1.0), ("app", "bogus_key", 1),
    ("app", "robot", "abb_irb9999"), ("app", "cell", "no_such_cell"), ("app", "method", "icp"),
    ("app", "robot", 5), ("app", "calibration_template", "no/such/template.npz"),
    ("app", "robot_config", "no/such/config.toml"), ("perception.bollard", "mesh", "no/such/mesh.obj"),
]  # fmt: skip
VALID_SETTINGS: list[tuple[str, str, object]] = [  # controls: the mutation mechanism itself plans
    ("planning", "collision_padding_m", 0.03), ("perception.support", "ransac_iterations", 80),
    ("planning.line", "ik_stride", 4), ("app", "method", "3dfm"),
]  # fmt: skip


def config_cases(rng: random.Random, n_random: int) -> list[Case]:
    bad = frozenset({2})
    cases: list[Case] = []

    def add(name: str, files: dict[str, Content], expect=bad, early=False) -> None:
        argv = [str(SCAN), "--config", "site.toml", "-q"]
        cases.append(Case(name, "config", argv, files, expect=expect, early=early))

    for table, key, value in INVALID_SETTINGS:
        add(f"invalid-{table}.{key}={str(value)[:12]}", dict(_site_with({table: {key: value}})))
    for table, key, value in VALID_SETTINGS:
        add(f"valid-{table}.{key}={value}", dict(_site_with({table: {key: value}})), expect=frozenset({0, 3, 4}))
    text = SITE.read_bytes()
    add("robot-panda", dict(_site_with({"app": {"robot": "panda"}})), expect=OK_CODES)
    add("robot-ur10-cell", dict(_site_with({"app": {"robot": "ur10", "cell": "ur10"}})), expect=OK_CODES)
    add("not-utf8", {"site.toml": b'[app]\nrobot = "\xff\xfe"\n'}, early=True)
    add("not-toml", {"site.toml": b"[app\nrobot = abb\n"}, early=True)
    add("app-is-5", {"site.toml": b"app = 5\n"}, early=True)
    add("unknown-table", {"site.toml": text + b"\n[nonsense]\na = 1\n"}, early=True)
    add("binary-junk", {"site.toml": bytes(rng.randrange(256) for _ in range(5000))}, early=True)
    add("huge", {"site.toml": b"# " + b"x" * (4 * MB) + b"\n"}, early=True)
    add("fifo", {"site.toml": lambda p: os.mkfifo(p)}, early=True)
    add("dev-zero", {"site.toml": lambda p: p.symlink_to("/dev/zero")}, early=True)
    garbage_npz = bytes(rng.randrange(256) for _ in range(5000))
    for name, content in (
        ("garbage", garbage_npz),
        ("truncated", (REPO / "data/templates/calibration_99.npz").read_bytes()[:3000]),
    ):
        files = dict(_site_with({"app": {"calibration_template": f"{CASE_DIR}/t.npz"}}))
        files["t.npz"] = content
        add(f"template-{name}", files)
    files = dict(_site_with({"app": {"calibration_template": f"{CASE_DIR}/t.npz"}}))
    files["t.npz"] = lambda p: os.mkfifo(p)
    add("template-fifo", files)
    for name, content in (
        ("garbage", b"\xff\x00 not toml ["),
        ("unknown-key", b"bogus = 1\n"),
        ("looser-limit", b"[limits]\nv_max = [99.0]\n"),
    ):
        files = dict(_site_with({"app": {"robot_config": f"{CASE_DIR}/robot.toml"}}))
        files["robot.toml"] = content
        add(f"robot-config-{name}", files)
    for name, make in (("fifo", lambda p: os.mkfifo(p)), ("dev-zero", lambda p: p.symlink_to("/dev/zero"))):
        files = dict(_site_with({"app": {"robot_config": f"{CASE_DIR}/robot.toml"}}))
        files["robot.toml"] = make
        add(f"robot-config-{name}", files)
        files = dict(_site_with({"perception.bollard": {"mesh": f"{CASE_DIR}/mesh.obj"}}))
        files["mesh.obj"] = make
        add(f"mesh-{name}", files)
    for name, content in (
        ("garbage", b"v 1 2 x\nf 1 2 3\n"),
        ("bad-index", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n"),
        ("not-utf8", b"v \xff 0 0\n"),
        ("nan", b"v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"),
    ):
        files = dict(_site_with({"perception.bollard": {"mesh": f"{CASE_DIR}/mesh.obj"}}))
        files["mesh.obj"] = content
        add(f"mesh-{name}", files)
    # Random: one to three invalid settings together, and random type/value swaps on valid keys.
    for k in range(n_random):
        chosen = rng.sample(INVALID_SETTINGS, rng.randint(1, 3))
        settings: dict[str, dict[str, object]] = {}
        for table, key, value in chosen:
            settings.setdefault(table, {})[key] = value
        add(f"random-{k:03d}", dict(_site_with(settings)))
    return cases


# ------------------------------------------------------------------------------ malformed-input classes
# Three classes of input that once gave tracebacks, each a generator of cases over every command line that
# takes such an input: every case must exit 2 with one "error: ..." line and write nothing.

# (module, argv with {IN} for an input file, or {OUT} for an output path, or {CFG} for a configuration)
INPUT_USES: list[tuple[str, list[str]]] = [
    ("mooring.plan", ["{IN}", "-q"]),
    ("mooring.plan", [str(SCAN), "--config", "{IN}", "-q"]),
    ("mooring.cell", ["--source", "sim", "--config", "{IN}"]),
    ("mooring.cell", ["--source", "sim", "--motion", "{IN}"]),
    ("mooring.cell.view", ["{IN}", "--html", "page.html"]),
    ("mooring.scene", ["--robot", "ur10", "--config", "{IN}", "--out", "scene"]),
    ("perception.bench", ["{IN}", "--repeat", "1"]),
    ("perception.calibrate", ["{IN}"]),
    ("perception.evaluate", [str(SCAN.parent), "--reference", "{IN}", "--out", "eval", "--no-progress"]),
    ("controller.rapid_read", ["{IN}", "--plan", "{IN}"]),
    ("controller.sim", ["--sensor", "1", "--start-json", "{IN}", "--max-s", "0.1"]),
    ("robots.export", ["--robot", "ur10", "--config", "{IN}", "--out", "export"]),
]
OUTPUT_USES: list[tuple[str, list[str]]] = [
    ("mooring.plan", [str(SCAN), "--json", "{OUT}", "-q"]),
    ("mooring.plan", [str(SCAN), "--csv", "{OUT}", "--json", "ok.json", "-q"]),
    ("mooring.plan", [str(SCAN), "--html", "{OUT}", "-q"]),
    ("mooring.plan", [str(SCAN), "--rapid", "{OUT}", "-q"]),
    ("mooring.cell", ["--source", "sim", "--json", "{OUT}"]),
    ("mooring.cell", ["--source", "sim", "--html", "{OUT}"]),
    ("mooring.cell.study", ["--seeds", "1", "--out", "{OUT}"]),
    ("mooring.scene", ["--robot", "ur10", "--out", "{OUT}"]),
    ("perception.evaluate", [str(SCAN.parent), "--out", "{OUT}", "--no-progress"]),
    ("perception.calibrate", [str(SCAN), "--out", "{OUT}"]),
    ("perception.study", ["--distances", "2", "--repeats", "1", "--out", "{OUT}", "--no-progress"]),
    ("controller.sim", ["--sensor", "1", "--start", "deg:0,0,0,0,0,0", "--record", "{OUT}", "--max-s", "0.1"]),
    ("robots.export", ["--robot", "ur10", "--out", "{OUT}"]),
]
CONFIG_USES: list[tuple[str, list[str]]] = [
    ("mooring.plan", [str(SCAN), "--config", "{CFG}", "-q"]),
    ("mooring.cell", ["--source", "sim", "--config", "{CFG}"]),
    ("mooring.cell.study", ["--seeds", "1", "--config", "{CFG}", "--out", "study"]),
    ("mooring.scene", ["--robot", "ur10", "--config", "{CFG}", "--out", "scene"]),
    ("perception.bench", [str(SCAN), "--config", "{CFG}"]),
    ("perception.calibrate", [str(SCAN), "--config", "{CFG}"]),
    ("perception.evaluate", [str(SCAN.parent), "--config", "{CFG}", "--out", "eval", "--no-progress"]),
    ("perception.evaluate", [str(SCAN.parent), "--eval-config", "{CFG}", "--out", "eval", "--no-progress"]),
    ("perception.study", ["--config", "{CFG}", "--out", "study", "--no-progress"]),
    ("robots.export", ["--robot", "ur10", "--config", "{CFG}", "--out", "export"]),
]
JSON_USES: list[tuple[str, list[str]]] = [
    ("mooring.cell.view", ["{IN}", "--html", "page.html"]),
    ("controller.rapid_read", [str(REPO / "controller" / "robotware" / "MooringEGM.mod"), "--plan", "{IN}"]),
    ("controller.sim", ["--sensor", "1", "--start-json", "{IN}", "--max-s", "0.1"]),
]
PSEUDO_ROOTS = ["/proc", "/proc/self", "/proc/sys", "/proc/1", "/sys", "/sys/kernel", "/sys/class", "/sys/fs"]


def _fill(argv: list[str], **values: str) -> list[str]:
    return [a.format(**values) if "{" in a else a for a in argv]


def unresolvable_path_cases(rng: random.Random) -> list[Case]:
    """An input that cannot be resolved: a link to itself, a two-link cycle, a loop as a folder on the way
    (``loop/x``), a link into a loop; each kind for every command line that reads an input file."""
    bad = frozenset({2})

    def self_loop(path: Path) -> None:
        path.symlink_to(path.name)

    def cycle(path: Path) -> None:  # path -> path.b -> path
        (path.parent / f"{path.name}.b").symlink_to(path.name)
        path.symlink_to(f"{path.name}.b")

    def into_loop(path: Path) -> None:  # path -> a link that points at itself
        (path.parent / "loop").symlink_to("loop")
        path.symlink_to("loop")

    kinds: list[tuple[str, Callable[[Path], object], str]] = [
        ("self", self_loop, "in"), ("cycle", cycle, "in"), ("into-loop", into_loop, "in"),
        ("loop-folder", self_loop, "loop/in"),
    ]  # fmt: skip
    cases = []
    for k, (module, argv) in enumerate(INPUT_USES):
        for name, make, target in rng.sample(kinds, 3):
            files = {"loop" if target == "loop/in" else "in": make}
            cases.append(Case(f"loop-{name}-{module}-{k}", "malformed", _fill(argv, IN=target), files, bad, True,
                              module=module))  # fmt: skip
    return cases


def pseudo_filesystem_output_cases(rng: random.Random) -> list[Case]:
    """An output under a pseudo-filesystem where no folder can be made: ``/proc/...``, ``/sys/...`` (a
    missing folder or two below a random root, or a file right in it), for every option that writes."""
    bad = frozenset({2})
    cases = []
    for k, (module, argv) in enumerate(OUTPUT_USES):
        for j in range(3):
            root = rng.choice(PSEUDO_ROOTS)
            depth = rng.choice([0, 1, 1, 2]) if j else 1
            folders = [f"fuzz{rng.randrange(10**6)}" for _ in range(depth)]
            out = "/".join([root, *folders, rng.choice(["out.json", "plan.csv", "page.html", "x.mod", "out"])])
            cases.append(Case(f"pseudo-fs-{module}-{k}-{j}", "malformed", _fill(argv, OUT=out), {}, bad, True,
                              module=module))  # fmt: skip
    return cases


def _nested(rng: random.Random, depth: int, kind: str) -> str:
    """A TOML or JSON value nested ``depth`` deep: arrays, inline tables/objects, or both alternating."""
    if kind == "array":
        return "[" * depth + "1" + "]" * depth
    if kind == "toml-table":
        return "{a = " * depth + "1" + "}" * depth
    if kind == "json-object":
        return '{"a": ' * depth + "1" + "}" * depth
    opens = [rng.choice(["[", "{a = "]) for _ in range(depth)]
    return "".join(opens) + "1" + "".join("]" if o == "[" else "}" for o in reversed(opens))


def deep_nesting_cases(rng: random.Random) -> list[Case]:
    """A configuration (TOML) or a JSON document nested deeper than the parser's recursion (a few hundred
    to tens of thousands of levels), as a known key's value, an unknown key's or inside a table."""
    bad = frozenset({2})
    cases = []
    for k, (module, argv) in enumerate(CONFIG_USES):
        for j in range(3):
            depth = rng.choice([600, 1500, 5000, 40_000])
            value = _nested(rng, depth, rng.choice(["array", "toml-table", "mixed"]))
            where = rng.choice([f"[planning]\ncollision_padding_m = {value}\n", f"deep = {value}\n",
                                f"[app]\nrobot = {value}\n"])  # fmt: skip
            files = {"deep.toml": where.encode()}
            cases.append(Case(f"deep-toml-{module}-{k}-{j}-{depth}", "malformed", _fill(argv, CFG="deep.toml"), files,
                              bad, True, module=module))  # fmt: skip
    for k, (module, argv) in enumerate(JSON_USES):
        for j in range(3):
            depth = rng.choice([1500, 5000, 100_000])
            kind = rng.choice(["array", "json-object"])
            files = {"deep.json": _nested(rng, depth, kind).encode()}
            cases.append(Case(f"deep-json-{module}-{k}-{j}-{depth}", "malformed", _fill(argv, IN="deep.json"), files,
                              bad, True, module=module))  # fmt: skip
    return cases


def malformed_cases(rng: random.Random) -> list[Case]:
    """The three classes, over every command line that takes such an input."""
    return unresolvable_path_cases(rng) + pseudo_filesystem_output_cases(rng) + deep_nesting_cases(rng)


# --------------------------------------------------------------------------------------------- the runner


def _make_files(folder: Path, files: dict[str, Content]) -> None:
    for name, content in files.items():
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if callable(content):
            content(path)
        else:
            path.write_bytes(content.replace(CASE_DIR.encode(), str(folder).encode()))


def run_case(case: Case, python: str = sys.executable) -> Outcome:
    """Run one case in a fresh folder; measure its wall time, CPU time and peak RSS.

    The case runs under ``/usr/bin/time`` (GNU time, a small process): a child's ``ru_maxrss`` counts the
    memory of the process that forked it, so measuring from this (large) process would add its own size.
    """
    with tempfile.TemporaryDirectory(prefix="fuzz-") as tmp:
        folder = Path(tmp)
        _make_files(folder, case.files)
        before = {p.name for p in folder.iterdir()}
        env = dict(os.environ, PYTHONPATH=str(REPO))
        usage = folder / ".usage"
        cmd = [TIME, "-f", "%M %U %S", "-o", str(usage), python, "-m", case.module, *case.argv]
        with (folder / ".stderr").open("wb") as err, open(os.devnull, "wb") as out:
            t0 = time.perf_counter()
            proc = subprocess.Popen(cmd, cwd=folder, stdout=out, stderr=err, env=env, stdin=subprocess.DEVNULL,
                                    start_new_session=True)  # fmt: skip
            killed, sent = False, False
            while proc.poll() is None:
                elapsed = time.perf_counter() - t0
                if case.sigint_after_s is not None and not sent and elapsed > case.sigint_after_s:
                    os.killpg(proc.pid, signal.SIGINT)  # GNU time ignores it; the run gets it as from a terminal
                    sent = True
                if elapsed > TIMEOUT_S:
                    os.killpg(proc.pid, signal.SIGKILL)
                    killed = True
                    proc.wait()
                    break
                time.sleep(0.01)
            wall = time.perf_counter() - t0
        code = proc.returncode
        stderr = (folder / ".stderr").read_text(errors="replace")
        rss, cpu = 0, 0.0
        try:
            kb, user, system = usage.read_text().strip().splitlines()[-1].split()
            rss, cpu = int(kb) * 1024, float(user) + float(system)
        except (OSError, ValueError, IndexError):  # GNU time killed with the run: no usage line
            pass
        hidden = {".stderr", ".usage"}
        new = [str(p.relative_to(folder)) for p in folder.rglob("*") if p.name not in before | hidden]
        problems = []
        if killed:
            problems.append(f"killed after {wall:.1f} s (a hang)")
            code = None
        elif "Traceback" in stderr:
            problems.append("traceback")
        if code is not None and code not in case.expect:
            problems.append(f"exit {code}, expected {sorted(case.expect)}")
        lines = [ln for ln in stderr.strip().splitlines() if not ln.startswith("Command ")]  # GNU time's note
        if code not in (0, None) and not (len(lines) == 1 and lines[0].startswith("error: ")):
            problems.append(f"stderr is {len(lines)} lines, not one 'error: ...' line")
        if any(len(line) > 600 for line in lines):
            problems.append("an error line longer than 600 characters")
        if rss > MAX_RSS_BYTES:
            problems.append(f"peak memory {rss / MB:.0f} MB > 1 GB")
        if cpu > MAX_CPU_S:
            problems.append(f"CPU time {cpu:.1f} s > {MAX_CPU_S:.0f} s")
        if any(p.endswith(".part") for p in new):
            problems.append(f"temporary output left behind: {new}")
        elif code == 2 and new:
            problems.append(f"refused but wrote {new}")
        return Outcome(case, code, wall, cpu, rss, stderr.strip()[:300], problems)


def warm_up() -> None:
    """Compile (or load) the numba kernels once, so that no case pays for a cold cache."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    subprocess.run([sys.executable, "-c", "import perception._kernels as k; k.warm_up()"], env=env, check=True)


def run_cases(cases: list[Case], jobs: int = 2, progress: bool = False) -> list[Outcome]:
    """Run ``cases``, ``jobs`` at a time; with ``progress``, one line on stderr per finished case."""
    done = 0

    def one(case: Case) -> Outcome:
        nonlocal done
        outcome = run_case(case)
        done += 1
        if progress:
            mark = "FAIL" if outcome.problems else "ok"
            print(f"[{done}/{len(cases)}] {mark} {case.family}/{case.name} exit {outcome.code} "
                  f"{outcome.wall_s:.1f} s ({outcome.cpu_s:.1f} s CPU) {outcome.rss_bytes / MB:.0f} MB", file=sys.stderr, flush=True)  # fmt: skip
        return outcome

    with ThreadPoolExecutor(max_workers=jobs) as pool:
        return list(pool.map(one, cases))


def all_cases(seed: int, n_pcd: int = 300, n_args: int = 100, n_config: int = 60) -> list[Case]:
    rng = random.Random(seed)
    bases = _bases()
    cases = pcd_cases(rng, bases, n_pcd) + argument_cases(rng, n_args) + config_cases(rng, n_config)
    return cases + malformed_cases(rng)


def summarise(outcomes: list[Outcome], seconds: float) -> tuple[str, int]:
    failing = [o for o in outcomes if o.problems]
    lines = [f"fuzz: {len(outcomes)} cases in {seconds:.0f} s"]
    for family in sorted({o.case.family for o in outcomes}):
        group = [o for o in outcomes if o.case.family == family]
        codes = Counter("hang" if o.code is None else o.code for o in group)
        shown = ", ".join(f"exit {c}: {n}" for c, n in sorted(codes.items(), key=str))
        lines.append(f"  {family:7s} {len(group):4d} cases ({shown})")
    worst_rss = max(outcomes, key=lambda o: o.rss_bytes)
    worst_wall = max(outcomes, key=lambda o: o.wall_s)
    worst_cpu = max(outcomes, key=lambda o: o.cpu_s)
    count = Counter(p.split(" ")[0] for o in failing for p in o.problems)
    lines.append(
        f"  tracebacks {count['traceback']}, hangs {count['killed']}, over 1 GB {count['peak']}, over 10 s CPU "
        f"{count['CPU']}, bad exit codes {count['exit']}, bad stderr {count['stderr'] + count['an']}, "
        f"outputs left by refusals {count['refused'] + count['temporary']}"
    )
    lines.append(f"  worst memory {worst_rss.rss_bytes / MB:.0f} MB ({worst_rss.case.family}/{worst_rss.case.name})")
    lines.append(f"  worst CPU    {worst_cpu.cpu_s:.1f} s ({worst_cpu.case.family}/{worst_cpu.case.name})")
    lines.append(
        f"  worst wall   {worst_wall.wall_s:.1f} s ({worst_wall.case.family}/{worst_wall.case.name}; "
        f"{os.cpu_count()} cores shared, load {os.getloadavg()[0]:.1f})"
    )
    lines.append(f"  failing cases: {len(failing)}")
    return "\n".join(lines), len(failing)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("-j", "--jobs", type=int, default=2, help="cases run at once (default 2)")
    ap.add_argument("--subset", type=int, help="run a seeded sample of this many early-refusal cases")
    ap.add_argument("--family", choices=("pcd", "args", "config", "malformed"), help="only this family")
    ap.add_argument("-k", help="only cases whose name contains this")
    args = ap.parse_args(argv)
    cases = all_cases(args.seed)
    if args.family:
        cases = [c for c in cases if c.family == args.family]
    if args.k:
        cases = [c for c in cases if args.k in c.name]
    if args.subset:
        early = [c for c in cases if c.early]
        cases = random.Random(args.seed).sample(early, min(args.subset, len(early)))
    warm_up()
    t0 = time.perf_counter()
    outcomes = run_cases(cases, args.jobs, progress=True)
    for o in outcomes:
        if o.problems:
            print(f"FAIL {o.case.family}/{o.case.name}: {'; '.join(o.problems)} | {o.stderr[:200]!r}")
    text, n_failing = summarise(outcomes, time.perf_counter() - t0)
    print(text)
    return 1 if n_failing else 0


if __name__ == "__main__":
    sys.exit(main())
