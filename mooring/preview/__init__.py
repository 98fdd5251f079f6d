"""The Meshcat preview: the scan, the detection, the arm and the animated placement.

Live in a browser, from a meshcat server bound to loopback only (:class:`LoopbackViewer`), or as one
self-contained HTML page (:func:`write_html`). :func:`build_scene` draws a :class:`PreviewScene` into any
``meshcat.Visualizer``.
"""

from mooring.preview.config import PreviewConfig, ServerConfig
from mooring.preview.errors import NotLoopbackError, PreviewError, SceneError, ServerStartError
from mooring.preview.html import render_html, write_html
from mooring.preview.scene import PreviewScene, SceneSummary, build_scene
from mooring.preview.server import LoopbackViewer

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
