"""Compile the per-frame kernels ahead of time into the artefact cache (:mod:`perception._compile`).

    python -m perception.aot            # build it if this source has none (make setup runs this)
    python -m perception.aot --force    # build it again
    python -m perception.aot --status   # where it is, and whether the kernels use it

The kernels are compiled just in time once (numba), run on the shapes and types the per-frame path gives
them (:func:`perception._kernels.warm_up`, :func:`perception.thin.warm_up` and both methods on a bundled
scan), and every signature seen is exported into one module (numba.pycc, for this machine's CPU). Takes
one to three minutes; a one-shot run then loads it in milliseconds and never imports numba.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

from clikit.exits import ExitCode

SCAN = Path(__file__).resolve().parents[1] / "data" / "scans" / "point_cloud_54.pcd"
CALIBRATION = Path(__file__).resolve().parents[1] / "data" / "templates" / "calibration_99.npz"


def signatures() -> dict[tuple[str, str], list[Any]]:
    """Every kernel's numba signatures after the per-frame path ran once (just in time)."""
    from perception import _compile, _kernels, thin

    _kernels.warm_up()
    thin.warm_up()
    if SCAN.is_file() and CALIBRATION.is_file():
        from perception.io import read_pcd
        from perception.pipeline import BollardPerception

        bp = BollardPerception.from_config(None, calibration=CALIBRATION)
        scan = read_pcd(SCAN)
        for method in ("mfcm", "3dfm"):
            bp.detect(scan, method)
    out: dict[tuple[str, str], list[Any]] = {}
    for module, name, _fn, options in _compile.REGISTRY:
        if options.get("inline") == "always":
            continue  # compiled into its callers
        sigs = list(getattr(sys.modules[module], name).nopython_signatures)
        if sigs:
            out[(module, name)] = sigs
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m perception.aot", description=__doc__.split("\n")[0])
    ap.add_argument("--force", action="store_true", help="build again even if this source has a module")
    ap.add_argument("--status", action="store_true", help="say where the module is and whether it is used")
    args = ap.parse_args(argv)
    os.environ["MOORING_KERNELS"] = "jit"  # the build compiles from numba's own functions
    from perception import _compile

    folder = _compile.aot_folder()
    built = (folder / ".complete").is_file() and _compile._find(folder) is not None
    if args.status:
        print(f"kernels module: {folder} ({'built' if built else 'not built'})")
        return int(ExitCode.OK)
    if built and not args.force:
        print(f"kernels already compiled ahead of time: {folder}")
        return int(ExitCode.OK)
    t0 = time.perf_counter()
    sigs = signatures()
    many = [f"{m}.{n}" for (m, n), s in sigs.items() if len(s) > 1]
    if many:  # each kernel is called with one set of types (the entries convert): anything else is a bug
        print(f"error: {', '.join(many)} ran with more than one signature; nothing compiled", file=sys.stderr)
        return int(ExitCode.INTERNAL)
    try:
        path = _compile.build(folder, sigs)
    except Exception as exc:  # noqa: BLE001 (any compiler failure: the kernels stay just in time)
        print(
            f"error: the kernels could not be compiled ahead of time ({exc}); numba compiles them on first use",
            file=sys.stderr,
        )
        return int(ExitCode.INTERNAL)
    print(f"{len(sigs)} kernels compiled ahead of time in {time.perf_counter() - t0:.0f} s: {path}")
    return int(ExitCode.OK)


if __name__ == "__main__":
    sys.exit(main())
