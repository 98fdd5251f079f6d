"""The meshcat server process, bound to a loopback address: ``python -m mooring.preview.launcher``.

meshcat 0.3.2's own server (``meshcat.servers.zmqserver``) listens for HTTP/websocket on all interfaces
(tornado's ``listen(port)`` with no address). This launcher runs the same bridge with both of its sockets
bound to one loopback address, on the ports given (0: the OS picks free ones), and announces the real
URLs as one JSON line on stdout. It stops on SIGTERM/SIGINT, or when its parent process is gone.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
from collections.abc import Callable

import tornado.httpserver
import tornado.ioloop
import tornado.netutil
import tornado.websocket
import zmq
from meshcat.servers.tree import SceneTree
from meshcat.servers.zmqserver import ZMQWebSocketBridge
from tornado.platform.asyncio import BaseAsyncIOLoop

from mooring.preview.addresses import is_loopback


class LoopbackBridge(ZMQWebSocketBridge):
    """meshcat's ZMQ-to-websocket bridge with its web and ZMQ sockets on ``host`` only.

    The parent's ``__init__`` is replaced because it binds the web server to every interface; the rest
    (handlers, scene tree, static HTML) is meshcat's own.
    """

    def __init__(self, host: str, web_port: int, zmq_port: int) -> None:  # noqa: D107 (see class)
        if not is_loopback(host):
            raise ValueError(f"{host!r} is not a loopback address")
        self.host = host
        self.websocket_pool: set[tornado.websocket.WebSocketHandler] = set()  # meshcat's handlers add themselves
        self.app = self.make_app()
        self.ioloop = tornado.ioloop.IOLoop.current()
        zmq_endpoint = f"tcp://{host}:{zmq_port if zmq_port else '*'}"
        self.zmq_socket, self.zmq_stream, _ = self.setup_zmq(zmq_endpoint)
        self.zmq_url = self.zmq_socket.getsockopt_string(zmq.LAST_ENDPOINT)
        sockets = tornado.netutil.bind_sockets(web_port, address=host)
        self.http_server = tornado.httpserver.HTTPServer(self.app)
        self.http_server.add_sockets(sockets)
        self.fileserver_port = int(sockets[0].getsockname()[1])
        self.web_url = f"http://{host}:{self.fileserver_port}/static/"
        self.tree = SceneTree()

    def close(self) -> None:
        """Close the web server and the ZMQ socket (the ports are free once this returns)."""
        self.http_server.stop()
        for ws in list(self.websocket_pool):
            ws.close()
        self.zmq_stream.close()
        self.zmq_socket.close(linger=0)


def _watch_parent(parent_pid: int, poll_s: float, stop: Callable[[], None]) -> tornado.ioloop.PeriodicCallback:
    """Call ``stop`` once this process has been re-parented (its parent ``parent_pid`` exited)."""

    def check() -> None:
        if os.getppid() != parent_pid:
            stop()

    cb = tornado.ioloop.PeriodicCallback(check, poll_s * 1000.0)
    cb.start()
    return cb


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--web-port", type=int, default=0)
    parser.add_argument("--zmq-port", type=int, default=0)
    parser.add_argument("--parent-pid", type=int, default=None, help="exit when this process is gone")
    parser.add_argument("--parent-poll-s", type=float, default=1.0)
    args = parser.parse_args(argv)

    bridge = LoopbackBridge(args.host, args.web_port, args.zmq_port)
    loop = tornado.ioloop.IOLoop.current()
    if not isinstance(loop, BaseAsyncIOLoop):  # tornado >= 5 always runs on asyncio
        raise RuntimeError(f"tornado's IOLoop is a {type(loop).__name__}, not an asyncio loop")
    for signum in (signal.SIGTERM, signal.SIGINT):
        loop.asyncio_loop.add_signal_handler(signum, loop.stop)
    if args.parent_pid is not None:
        _watch_parent(args.parent_pid, args.parent_poll_s, loop.stop)

    print(json.dumps({"zmq_url": bridge.zmq_url, "web_url": bridge.web_url, "pid": os.getpid()}), flush=True)
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())  # later chatter (meshcat prints) goes to the log
    try:
        loop.start()
    finally:
        bridge.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
