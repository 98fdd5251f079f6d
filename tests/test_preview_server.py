"""The live server: bound to loopback only, serving meshcat's page, gone (with its ports) after the context.

Listening sockets are read from /proc (the kernel's view), not from the server's own report.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
import urllib.request
from pathlib import Path

import meshcat
import pytest

from mooring.preview import LoopbackViewer, NotLoopbackError, ServerConfig, ServerStartError

REPO = Path(__file__).resolve().parents[1]
EXIT_WAIT_S = 15.0  # how long a process is given to go away (an event awaited, not a speed asserted)

pytestmark = pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="needs Linux /proc/net/tcp")


def _hex_addr(text: str) -> tuple[str, int]:
    addr, port = text.split(":")
    raw = bytes.fromhex(addr)
    if len(raw) == 4:
        host = socket.inet_ntop(socket.AF_INET, raw[::-1])
    else:  # /proc prints IPv6 as four little-endian 32-bit words
        host = socket.inet_ntop(socket.AF_INET6, b"".join(raw[i : i + 4][::-1] for i in range(0, 16, 4)))
    return host, int(port, 16)


def listening(pid: int | None = None) -> set[tuple[str, int]]:
    """``(address, port)`` of TCP sockets in LISTEN state, of process ``pid`` or of everyone."""
    inodes = None
    if pid is not None:
        inodes = set()
        for fd in Path(f"/proc/{pid}/fd").iterdir():
            try:
                target = os.readlink(fd)
            except OSError:
                continue
            if target.startswith("socket:["):
                inodes.add(target[8:-1])
    out = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not Path(table).exists():
            continue
        for line in Path(table).read_text().splitlines()[1:]:
            cols = line.split()
            if cols[3] == "0A" and (inodes is None or cols[9] in inodes):
                out.add(_hex_addr(cols[1]))
    return out


def alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def wait_gone(pid: int) -> bool:
    deadline = time.monotonic() + EXIT_WAIT_S
    while alive(pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    return not alive(pid)


def _port(url: str) -> int:
    return int(url.rsplit(":", 1)[1].split("/")[0])


def test_server_listens_on_loopback_only_and_serves_the_viewer():
    with LoopbackViewer() as viewer:
        pid = viewer.pid
        sockets = listening(pid)
        web, zmq = _port(viewer.url), _port(viewer.zmq_url)
        assert sockets == {("127.0.0.1", web), ("127.0.0.1", zmq)}, sockets
        assert not any(host in ("0.0.0.0", "::") for host, _ in sockets)
        assert viewer.url.startswith("http://127.0.0.1:") and viewer.zmq_url.startswith("tcp://127.0.0.1:")
        with urllib.request.urlopen(viewer.url, timeout=10) as resp:
            page = resp.read().decode()
        assert "MeshCat.Viewer" in page
        before = viewer.static_html().count("handle_command_bytearray")
        viewer.vis["probe"].set_object(meshcat.geometry.Box([0.1, 0.1, 0.1]))
        assert viewer.static_html().count("handle_command_bytearray") == before + 1
    assert not alive(pid), "the server process must be gone when the context exits"
    assert not {p for _, p in listening()} & {web, zmq}, "its ports must be free"
    for host in ("127.0.0.1", "0.0.0.0"):  # a new server (SO_REUSEADDR, as tornado's) can listen there
        with socket.socket() as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind((host, web))
            s.listen()


def test_two_viewers_get_their_own_ports():
    with LoopbackViewer() as a, LoopbackViewer() as b:
        assert {_port(a.url), _port(a.zmq_url)}.isdisjoint({_port(b.url), _port(b.zmq_url)})


def test_non_loopback_addresses_are_refused():
    for host in ("0.0.0.0", "192.168.1.10", "localhost", "::", "::1"):
        with pytest.raises(NotLoopbackError, match=repr(host)):
            LoopbackViewer(ServerConfig(host=host))


def test_a_busy_fixed_port_is_reported_with_the_servers_error():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        busy = s.getsockname()[1]
        with pytest.raises(ServerStartError, match="exited before announcing") as err:
            LoopbackViewer(ServerConfig(web_port=busy)).start()
        assert "Address already in use" in err.value.stderr_tail


def _child(code: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(code)], cwd=REPO, stdout=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )  # fmt: skip


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_a_stop_signal_in_wait_shuts_the_server_down(signum):
    child = _child(
        """
        from mooring.preview import LoopbackViewer
        with LoopbackViewer() as v:
            print(v.pid, v.url, flush=True)
            v.wait()
        print("closed", flush=True)
        """
    )
    pid_text, url = child.stdout.readline().split()
    server = int(pid_text)
    assert alive(server) and listening(server)
    time.sleep(0.5)  # let the child get from its print into wait(): the interrupt is meant to land there
    child.send_signal(signum)
    assert child.stdout.readline().strip() == "closed"
    assert child.wait(timeout=EXIT_WAIT_S) == 0
    assert not alive(server)
    assert _port(url) not in {p for _, p in listening()}


def test_the_server_exits_when_its_parent_is_killed():
    child = _child(
        """
        import time
        from mooring.preview import LoopbackViewer, ServerConfig
        v = LoopbackViewer(ServerConfig(parent_poll_s=0.2)).start()
        print(v.pid, flush=True)
        time.sleep(600)
        """
    )
    server = int(child.stdout.readline())
    assert alive(server)
    child.kill()  # no context exit, no atexit: only the server's own watch can end it
    child.wait(timeout=EXIT_WAIT_S)
    assert wait_gone(server), "an orphaned server must notice and exit"


def test_another_loopback_address_is_honoured():
    with LoopbackViewer(ServerConfig(host="127.0.0.2")) as viewer:
        assert {host for host, _ in listening(viewer.pid)} == {"127.0.0.2"}
        assert viewer.url.startswith("http://127.0.0.2:")
