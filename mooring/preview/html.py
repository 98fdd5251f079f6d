"""The preview as one self-contained HTML page (viewer JS and scene inlined; works offline)."""

from __future__ import annotations

import html as html_text
from pathlib import Path

from mooring.preview.config import PreviewConfig
from mooring.preview.scene import PreviewScene, SceneSummary, build_scene
from mooring.preview.server import LoopbackViewer

_BANNER_STYLE = (
    "position:absolute;left:0;top:0;margin:8px;padding:6px 10px;max-width:60vw;font:14px sans-serif;"
    "color:#fff;background:rgba({r},{g},{b},0.9);border-radius:4px;z-index:10"
)


def decorate(page: str, summary: SceneSummary, config: PreviewConfig) -> str:
    """Meshcat's page with the scene's title, and the operator's message (if any) as a banner too."""
    title = html_text.escape(summary.title)
    page = page.replace("<title>MeshCat</title>", f"<title>{title}</title>", 1)
    if summary.message is not None:
        r, g, b = config.message.panel_colour
        banner = (
            f'<div id="preview-message" style="{_BANNER_STYLE.format(r=r, g=g, b=b)}">'
            f"{html_text.escape(summary.message)}</div>"
        )
        page = page.replace('<div id="meshcat-pane">', banner + '<div id="meshcat-pane">', 1)
    return page


def render_html(scene: PreviewScene, config: PreviewConfig | None = None) -> tuple[str, SceneSummary]:
    """The page's text and what it shows (a loopback meshcat server is run briefly to build it)."""
    cfg = config or PreviewConfig()
    with LoopbackViewer(cfg.server) as viewer:
        summary = build_scene(viewer.vis, scene, cfg, autoplay=cfg.animation.autoplay_html)
        page = viewer.static_html()
    return decorate(page, summary, cfg), summary


def write_html(path: str | Path, scene: PreviewScene, config: PreviewConfig | None = None) -> Path:
    """Write the preview of ``scene`` to ``path`` as one self-contained HTML file; returns the path."""
    out = Path(path)
    page, _ = render_html(scene, config)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(page, encoding="utf-8")
    return out
