"""A PNG of a static preview page, rendered by headless chromium: ``python -m mooring.preview.snapshot``.

Chromium renders WebGL through SwiftShader with ``--disable-gpu``; ``--virtual-time-budget`` lets the
page's scripts (the inlined scene) run before the shot. The flags keep it off the network and out of the
user's profile (a fresh temporary one).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from clikit.exits import ExitCode
from clikit.outputs import OutputFile
from clikit.quote import os_error
from mooring.preview.config import SnapshotConfig
from mooring.preview.errors import SnapshotError
from mooring.preview.paths import STILL_FRAGMENT

HEADLESS_FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
)  # fmt: skip


def screenshot(html: str | Path, png: str | Path, config: SnapshotConfig | None = None, still: bool = True) -> Path:
    """Render the page ``html`` into ``png`` (``width_px x height_px``); ``SnapshotError`` if it cannot.

    ``still``: the first frame (``page.html#still``); else the page as it plays for the virtual time budget
    (an animation that ended shows its last frame)."""
    cfg = config or SnapshotConfig()
    page, out = Path(html).resolve(), Path(png).resolve()
    browser = shutil.which(cfg.browser)
    if browser is None:
        raise SnapshotError(str(page), f"no browser {cfg.browser!r} (scripts/setup_browser.sh installs chromium)")
    if not page.is_file():
        raise SnapshotError(str(page), "the page does not exist")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.unlink(missing_ok=True)
    with tempfile.TemporaryDirectory() as profile:
        cmd = [
            browser, *HEADLESS_FLAGS, f"--user-data-dir={profile}",
            f"--window-size={cfg.width_px},{cfg.height_px}",
            f"--virtual-time-budget={cfg.virtual_time_budget_ms}", f"--screenshot={out}",
            page.as_uri() + (f"#{STILL_FRAGMENT}" if still else ""),
        ]  # fmt: skip
        try:
            run = subprocess.run(cmd, capture_output=True, text=True, timeout=cfg.timeout_s)
        except subprocess.TimeoutExpired:
            raise SnapshotError(str(page), f"the browser took longer than {cfg.timeout_s:g} s") from None
    if run.returncode != 0 or not out.is_file():
        raise SnapshotError(str(page), f"the browser exited with code {run.returncode}", run.stderr[-2000:])
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("html", type=Path, help="a page written by write_html (or --html)")
    parser.add_argument("png", type=Path, help="the image to write")
    parser.add_argument("--size", default="1280x800", help="WIDTHxHEIGHT in pixels")
    parser.add_argument(
        "--played-ms", type=int, default=None, help="let the animation play this long [ms] (default: the first frame)"
    )
    args = parser.parse_args(argv)
    try:  # the arguments and the image's path, before the browser starts
        width, height = (int(v) for v in args.size.lower().split("x"))
        budget = {} if args.played_ms is None else {"virtual_time_budget_ms": args.played_ms}
        cfg = SnapshotConfig(width_px=width, height_px=height, **budget)
        OutputFile("png", args.png).discard()  # checked only: the browser writes the image itself
        Path(args.html).resolve(strict=True)
    except OSError as exc:
        print(f"error: {os_error(exc)}.", file=sys.stderr)
        return int(ExitCode.BAD_INPUT)
    except (ValueError, RuntimeError) as exc:  # --size, ConfigError, OutputError; RuntimeError: a symlink loop
        print(f"error: {str(exc).rstrip('.')}.", file=sys.stderr)
        return int(ExitCode.BAD_INPUT)
    try:
        print(screenshot(args.html, args.png, cfg, still=args.played_ms is None))
    except SnapshotError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
