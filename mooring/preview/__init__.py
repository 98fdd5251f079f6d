"""The Meshcat preview: the scan, the detection, the arm and the animated placement.

Live in a browser, from a meshcat server bound to loopback only (:class:`LoopbackViewer`), or as one
self-contained HTML page (:func:`write_html`). :func:`build_scene` draws a :class:`PreviewScene` into any
``meshcat.Visualizer``.

The names below load their module on first use (PEP 562): ``mooring.preview.config``, which the site
configuration reads, then costs nothing of meshcat, matplotlib or IPython (about 1.5 s of imports on the
one-shot ``mooring.plan`` without ``--html``/``--preview``, see docs/performance.md).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from mooring.preview.config import PreviewConfig, ServerConfig
from mooring.preview.errors import NotLoopbackError, PreviewError, SceneError, ServerStartError

if TYPE_CHECKING:
    from mooring.preview.html import render_html, write_html
    from mooring.preview.scene import PreviewScene, SceneSummary, build_scene
    from mooring.preview.server import LoopbackViewer

_LAZY = {
    "render_html": "mooring.preview.html",
    "write_html": "mooring.preview.html",
    "PreviewScene": "mooring.preview.scene",
    "SceneSummary": "mooring.preview.scene",
    "build_scene": "mooring.preview.scene",
    "LoopbackViewer": "mooring.preview.server",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "LoopbackViewer",
    "NotLoopbackError",
    "PreviewConfig",
    "PreviewError",
    "PreviewScene",
    "SceneError",
    "SceneSummary",
    "ServerConfig",
    "ServerStartError",
    "build_scene",
    "render_html",
    "write_html",
]
