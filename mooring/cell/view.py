"""``python -m mooring.cell.view LOG.json``: a saved closed-loop log animated in the preview, without a re-run.

    python -m mooring.cell.view out/cell.json                      # live on 127.0.0.1 until Ctrl-C
    python -m mooring.cell.view out/cell.json --html out/cell.html # one self-contained page

The log is ``python -m mooring.cell --json``'s; ``--robot``/``--cell``/``--config`` as for the run (a log of
another arm than the configured one is refused). Exit codes: 0 shown, 2 bad input (one sentence on stderr),
1 the preview's server did not start.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from clikit.exits import ExitCode
from clikit.outputs import OutputError, OutputFile, Outputs
from mooring.pipeline import MooringPipeline
from mooring.preview.errors import PreviewError, SceneError

MAX_LOG_BYTES = 1 << 30  # a 30 s run at 4 ms is about 1.5 MB


def read_log(path: Path) -> Any:
    """The JSON document in ``path``; ``ValueError`` (one sentence) if it is not a readable JSON file."""
    from perception.io import read_regular_file

    data = read_regular_file(path, MAX_LOG_BYTES, "log")
    try:
        return json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        where = f" (line {exc.lineno}, column {exc.colno})" if isinstance(exc, json.JSONDecodeError) else ""
        raise ValueError(f"log {path} is not JSON{where}.") from None
    except RecursionError:  # arrays or objects nested thousands deep: the decoder recurses once per level
        raise ValueError(f"log {path} nests its values too deeply to be a mooring.cell log.") from None


def output_path(option: str, text: str | None) -> Path | None:
    """``text`` as an output file's path; ``OutputError`` if it ends in a separator (``Path`` would drop it
    and write a file named after the folder)."""
    if text is None:
        return None
    if text.endswith(("/", "\\")):
        raise OutputError(option, text, "names a folder, not a file")
    return Path(text)


def show(log: Any, app: MooringPipeline, html: OutputFile | None, live: bool) -> None:
    """Check ``log`` against ``app``'s arm, write its page to ``html`` (atomically) and/or serve it ``live``
    on loopback until Ctrl-C. ``LogError`` naming the key if the log cannot be drawn."""
    from mooring.preview.cellrun import check_robot, parse_log
    from mooring.preview.cellscene import build_cell_scene, render_cell_html, status_line
    from mooring.preview.server import LoopbackViewer

    run = parse_log(log)
    check_robot(run, app.robot)
    if run.robot is None:
        print(f"notice: the log names no robot (an older log); drawn as {app.robot.name}", file=sys.stderr)
    cfg = app.config.preview
    print(f"preview  {status_line(run, app.robot, app.cell)}")
    if html is not None:
        page, _ = render_cell_html(run, app.robot, app.cell, cfg, bollard=app.perception.model)
        print(f"preview  written to {html.commit(page)}")
    if live:
        with LoopbackViewer(cfg.server) as viewer:
            build_cell_scene(viewer.vis, run, app.robot, app.cell, cfg, bollard=app.perception.model)
            print(f"preview  {viewer.url}  (Ctrl-C to stop)", flush=True)
            viewer.wait()


def preview_failure(exc: PreviewError) -> int:
    """The exit code of a preview that failed: 2 for a log that cannot be drawn, 1 for the server."""
    return int(ExitCode.BAD_INPUT if isinstance(exc, SceneError) else ExitCode.INTERNAL)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m mooring.cell.view", description=__doc__.split("\n")[0])
    p.add_argument("log", type=Path, help="a log written by python -m mooring.cell --json")
    p.add_argument("--html", help="write one self-contained page (and do not serve it live)")
    p.add_argument("--preview", action="store_true", help="serve it live as well when --html is given")
    p.add_argument("--config", type=Path, default=None, help="site configuration (default config/mooring.toml)")
    p.add_argument("--robot", default=None, help="the arm (default the site's); must be the log's")
    p.add_argument("--cell", default=None, help="the cell (default the arm's own)")
    return p


def main(argv: list[str] | None = None) -> int:
    from mooring.config import ConfigFileError
    from robots.errors import RobotError

    args = _parser().parse_args(argv)
    try:
        inputs = tuple(p for p in (args.log, args.config) if p is not None)
        with Outputs({"--html": output_path("--html", args.html)}, inputs) as outputs:  # checked before the log is read
            log = read_log(args.log)
            from mooring.preview.cellrun import parse_log

            parse_log(log)  # a foreign file is refused before the arm is loaded
            app = MooringPipeline.from_config(args.config, robot=args.robot, cell=args.cell)
            show(log, app, outputs.get("--html"), live=args.html is None or args.preview)
    except PreviewError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return preview_failure(exc)
    except (ConfigFileError, RobotError, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return int(ExitCode.BAD_INPUT)
    except KeyboardInterrupt:
        print("error: interrupted (Ctrl-C)", file=sys.stderr)
        return int(ExitCode.INTERRUPTED)
    return int(ExitCode.OK)


if __name__ == "__main__":
    raise SystemExit(main())
