"""A live Meshcat viewer on loopback: the server process, its URL and a connected ``meshcat.Visualizer``.

    with LoopbackViewer() as viewer:
        build_scene(viewer.vis, scene)
        print(viewer.url)
        viewer.wait()          # until Ctrl-C

The server is :mod:`mooring.preview.launcher` in a child process of its own session (so the terminal's
Ctrl-C reaches this process, which then stops the server in order). Leaving the context terminates the
server (SIGTERM, then SIGKILL after ``stop_timeout_s``) and waits for it, so no process is left behind and
its ports are free; the server also exits by itself if this process dies first.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import select
import signal
import subprocess
import sys
import tempfile
import threading
import time
from types import TracebackType
from typing import IO

import meshcat
import zmq

from mooring.preview.addresses import is_loopback
from mooring.preview.config import ServerConfig
from mooring.preview.errors import NotLoopbackError, ServerStartError


class LoopbackViewer:
    """Context manager owning a loopback meshcat server process and a visualizer connected to it."""

    def __init__(self, config: ServerConfig | None = None) -> None:
        self.config = config or ServerConfig()
        if not is_loopback(self.config.host):
            raise NotLoopbackError(self.config.host)
        self._proc: subprocess.Popen[bytes] | None = None
        self._log: IO[bytes] | None = None  # the server's stderr
        self._vis: meshcat.Visualizer | None = None
        self.zmq_url: str = ""
        self.url: str = ""

    # -- lifecycle ---------------------------------------------------------------------------------------
    def start(self) -> LoopbackViewer:
        """Start the server and connect; ``ServerStartError`` if it exits or stays silent too long."""
        if self._proc is not None:
            return self
        cfg = self.config
        self._log = tempfile.TemporaryFile()
        cmd = [
            sys.executable, "-u", "-m", "mooring.preview.launcher",
            "--host", cfg.host, "--web-port", str(cfg.web_port), "--zmq-port", str(cfg.zmq_port),
            "--parent-pid", str(os.getpid()), "--parent-poll-s", str(cfg.parent_poll_s),
        ]  # fmt: skip
        self._proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=self._log, stdin=subprocess.DEVNULL, start_new_session=True
        )
        try:
            info = self._read_announcement(cfg.start_timeout_s)
            self.zmq_url, self.url = info["zmq_url"], info["web_url"]
            with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints the URL; callers decide
                self._vis = meshcat.Visualizer(zmq_url=self.zmq_url)
            timeout_ms = int(cfg.request_timeout_s * 1000)
            self._vis.window.zmq_socket.setsockopt(zmq.RCVTIMEO, timeout_ms)
            self._vis.window.zmq_socket.setsockopt(zmq.SNDTIMEO, timeout_ms)
        except BaseException:
            self.close()
            raise
        return self

    def _read_announcement(self, timeout_s: float) -> dict[str, str]:
        assert self._proc is not None and self._proc.stdout is not None
        deadline = time.monotonic() + timeout_s
        fd = self._proc.stdout.fileno()
        buf = b""
        while b"\n" not in buf:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise ServerStartError(f"did not announce its URLs within {timeout_s:g} s", None, self._log_tail())
            ready, _, _ = select.select([fd], [], [], remaining)
            if ready:
                chunk = os.read(fd, 4096)
                if not chunk:
                    code = self._proc.wait(timeout=self.config.stop_timeout_s)
                    raise ServerStartError("exited before announcing its URLs", code, self._log_tail())
                buf += chunk
        return json.loads(buf.split(b"\n", 1)[0])

    def _log_tail(self, n_bytes: int = 2000) -> str:
        if self._log is None:
            return ""
        self._log.flush()
        self._log.seek(0, os.SEEK_END)
        size = self._log.tell()
        self._log.seek(max(0, size - n_bytes))
        return self._log.read().decode("utf-8", "replace")

    def close(self) -> None:
        """Stop the server (SIGTERM, then SIGKILL after the timeout) and wait for it; idempotent."""
        proc, self._proc = self._proc, None
        vis, self._vis = self._vis, None
        if vis is not None:
            vis.window.zmq_socket.close(linger=0)
        if proc is not None:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                try:
                    proc.wait(timeout=self.config.stop_timeout_s)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
            if proc.stdout is not None:
                proc.stdout.close()
        if self._log is not None:
            self._log.close()
            self._log = None

    def __enter__(self) -> LoopbackViewer:
        return self.start()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    # -- use -----------------------------------------------------------------------------------------------
    @property
    def vis(self) -> meshcat.Visualizer:
        """The visualizer connected to this server (only while it runs)."""
        if self._vis is None:
            raise RuntimeError("the loopback viewer is not running; use it as a context manager")
        return self._vis

    @property
    def pid(self) -> int | None:
        """The server process's id while it runs."""
        return None if self._proc is None else self._proc.pid

    def static_html(self) -> str:
        """The current scene as one self-contained HTML page (meshcat's viewer JS inlined)."""
        return self.vis.static_html()

    def wait(self) -> None:
        """Block until Ctrl-C or SIGTERM (both end the wait quietly) or until the server exits.

        SIGTERM is turned into the same orderly return while waiting (main thread only), so that a
        service manager's stop also leaves no server behind once the context exits.
        """
        assert self._proc is not None
        previous = None
        if threading.current_thread() is threading.main_thread():
            previous = signal.signal(signal.SIGTERM, _raise_interrupt)
        try:
            while self._proc.poll() is None:
                time.sleep(0.2)
        except KeyboardInterrupt:
            pass
        finally:
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)


def _raise_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt
