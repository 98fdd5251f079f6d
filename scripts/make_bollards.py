"""Write the generated bollard meshes ``data/bollards/<type>.obj`` (tee, kidney, double bitt).

    .venv/bin/python scripts/make_bollards.py [--out DIR] [--check]

The shapes and the sources of their dimensions are in ``perception/bollards/shapes.py``. The output is
deterministic; ``--check`` exits 1 if a bundled file differs from what the script would write.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from perception.bollards.shapes import MAKERS, obj_text, write_obj  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=REPO / "data" / "bollards", help="output directory")
    ap.add_argument("--check", action="store_true", help="compare with the files in --out instead of writing")
    args = ap.parse_args(argv)
    stale = []
    for name, make in MAKERS.items():
        path = args.out / f"{name}.obj"
        part = make()
        if args.check:
            if not path.is_file() or path.read_text() != obj_text(part, name):
                stale.append(path)
            continue
        write_obj(path, part, name)
        print(f"wrote {path}: {len(part.vertices)} vertices, {len(part.faces)} triangles")
    for path in stale:
        print(f"stale: {path} differs from scripts/make_bollards.py's output", file=sys.stderr)
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
