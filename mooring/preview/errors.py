"""The preview's errors. Each message is one sentence naming the address, process, path or joint at fault."""

from __future__ import annotations


class PreviewError(Exception):
    """Base class of the preview's errors."""


class NotLoopbackError(PreviewError):
    """A server address that is not a loopback address was asked for."""

    def __init__(self, host: str) -> None:
        self.host = host
        super().__init__(f"the preview server binds to IPv4 loopback only, and {host!r} is not such an address")


class ServerStartError(PreviewError):
    """The meshcat server process did not come up (it exited, or did not announce its URLs in time)."""

    def __init__(self, reason: str, exit_code: int | None = None, stderr_tail: str = "") -> None:
        self.reason = reason
        self.exit_code = exit_code
        self.stderr_tail = stderr_tail
        code = "" if exit_code is None else f" (exit code {exit_code})"
        tail = f": {stderr_tail.strip().splitlines()[-1]}" if stderr_tail.strip() else ""
        super().__init__(f"the meshcat server {reason}{code}{tail}")


class SceneError(PreviewError):
    """The inputs of a scene do not fit together (e.g. a trajectory for another robot's joints)."""

    def __init__(self, what: str, message: str) -> None:
        self.what = what
        super().__init__(f"{what}: {message}")


class SnapshotError(PreviewError):
    """The browser could not render the page into an image."""

    def __init__(self, page: str, reason: str, stderr_tail: str = "") -> None:
        self.page = page
        self.stderr_tail = stderr_tail
        super().__init__(f"cannot render {page} to an image: {reason}")
