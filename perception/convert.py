"""Ouster packets to organised PCD frames, one per complete frame.

    python -m perception.convert SOURCE --meta META.json --out DIR [--frames N] [--timeout S]

SOURCE is a capture (``.pcap``) or ``udp://HOST:PORT`` (live: listen there, write the first N complete
frames, exit 0). Writes ``DIR/frame_NNNN.pcd`` (N counting the complete frames written: the dataset's
fields ``x y z intensity t reflectivity ring noise range``, HEIGHT = beams, WIDTH = columns, destaggered,
x y z in the sensor frame [m], range [mm], t [ns] since the frame's first column; see
:mod:`perception.ouster.frames`) and ``DIR/frames.csv`` (per file: the sensor's frame id, its first and
last column time stamps [ns, the sensor's clock] and its valid columns). Incomplete frames are skipped and
said so on stdout. Everything is written to a staging folder inside DIR first and moved in at the end:
a refusal (exit 2, one line on stderr: a truncated or corrupt capture, packets of another profile or
sensor, the sensor silent for ``--timeout`` seconds, no complete frame) leaves DIR as it was.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

from perception.errors import PerceptionError
from perception.io import write_pcd
from perception.ouster.frames import ScanTables, frame_scan
from perception.ouster.meta import SensorMeta, load_meta
from perception.ouster.sources import FrameStream, open_packets

MAX_TIMEOUT_S = 3600.0


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m perception.convert", description=__doc__.split("\n\n")[0])
    ap.add_argument("source", help="a capture (.pcap) or udp://HOST:PORT (live)")
    ap.add_argument("--meta", type=Path, required=True, help="the sensor's metadata (JSON)")
    ap.add_argument("--out", type=Path, required=True, help="the folder for frame_NNNN.pcd and frames.csv")
    ap.add_argument("--frames", type=int, help="write at most this many complete frames (live: required, default 1)")
    ap.add_argument("--timeout", type=float, default=1.0, help="live: seconds of silence before refusing (default 1)")
    return ap


def _refuse(message: str) -> int:
    print("error: " + " ".join(message.split()), file=sys.stderr)
    return 2


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.frames is not None and args.frames < 1:
        return _refuse(f"--frames {args.frames} must be at least 1")
    if not 0.0 < args.timeout <= MAX_TIMEOUT_S:
        return _refuse(f"--timeout {args.timeout} must be above 0 and at most {MAX_TIMEOUT_S:g} seconds")
    live = args.source.startswith("udp://")
    limit = args.frames if args.frames is not None else (1 if live else None)
    out: Path = args.out
    if out.exists() and not out.is_dir():
        return _refuse(f"--out {out} is a file, not a folder")
    try:
        meta = load_meta(args.meta)
        out.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(dir=out, prefix=".convert-"))
    except PerceptionError as exc:
        return _refuse(str(exc))
    except OSError as exc:
        return _refuse(f"--out {out} cannot be written ({(exc.strerror or str(exc)).lower()})")
    try:
        written = _convert(args.source, meta, staging, limit, args.timeout)
        for name in sorted(p.name for p in staging.iterdir()):
            os.replace(staging / name, out / name)
    except (PerceptionError, ValueError) as exc:
        return _refuse(str(exc))
    except OSError as exc:
        return _refuse(f"--out {out} could not be written ({(exc.strerror or str(exc)).lower()})")
    except KeyboardInterrupt:
        print("error: interrupted (Ctrl-C): nothing was written", file=sys.stderr)
        return 130
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    print(f"wrote {written} frame(s) to {out}")
    return 0


def _convert(source: str, meta: SensorMeta, staging: Path, limit: int | None, timeout_s: float) -> int:
    """Write the complete frames into ``staging``; returns how many."""
    stream = FrameStream(open_packets(source, meta, timeout_s), meta, source)
    tables = ScanTables.of(meta, "sensor")
    rows = ["file,frame_id,t_first_ns,t_last_ns,valid_columns"]
    for frame in stream:
        if not frame.complete:
            print(f"frame {frame.frame_id}: incomplete, skipped ({'; '.join(frame.problems)})")
            continue
        name = f"frame_{len(rows) - 1:04d}.pcd"
        scan = frame_scan(frame, meta, tables, f"{source}#{frame.frame_id}")
        write_pcd(staging / name, scan)
        first, last = frame.first_last_ns()
        rows.append(f"{name},{frame.frame_id},{first},{last},{frame.valid_columns}")
        if limit is not None and len(rows) - 1 >= limit:
            break
    if len(rows) == 1:
        raise ValueError(f"{source} holds no complete frame ({stream.stats.frames} incomplete)")
    (staging / "frames.csv").write_text("\n".join(rows) + "\n")
    return len(rows) - 1


if __name__ == "__main__":
    sys.exit(main())
