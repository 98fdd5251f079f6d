"""The preview as one self-contained HTML page (viewer JS and scene inlined; works offline)."""

from __future__ import annotations

import html as html_text
from pathlib import Path

from mooring.preview.config import PreviewConfig
from mooring.preview.legend import legend_entries, status_line
from mooring.preview.paths import STILL_FRAGMENT
from mooring.preview.scene import PreviewScene, SceneSummary, build_scene
from mooring.preview.server import LoopbackViewer

_BANNER_STYLE = (
    "position:absolute;left:0;top:0;margin:8px;padding:6px 10px;max-width:60vw;font:14px sans-serif;"
    "color:#fff;background:rgba({r},{g},{b},0.9);border-radius:4px;z-index:10"
)


_STATUS_STYLE = (
    "position:absolute;left:0;bottom:0;margin:8px;padding:5px 10px;max-width:80vw;font:13px sans-serif;"
    "color:#fff;background:rgba(30,30,30,0.85);border-radius:4px;z-index:10"
)


def status_panel(scene: PreviewScene, config: PreviewConfig) -> str:
    """The page's status line (what was found, the plan's outcome) with a legend of the colours, folded
    (a ``<details>`` element: a click opens it)."""
    return panel_html(status_line(scene), legend_entries(config))


def panel_html(status: str, legend: list[tuple[str, tuple[float, float, float]]]) -> str:
    """The status panel's HTML: the line ``status`` and the folded legend of ``(label, RGB in [0, 1])``."""
    items = "".join(
        f'<li><span style="display:inline-block;width:10px;height:10px;margin-right:6px;'
        f'background:rgb({int(255 * r)},{int(255 * g)},{int(255 * b)})"></span>{html_text.escape(label)}</li>'
        for label, (r, g, b) in legend
    )
    return (
        f'<div id="preview-status" style="{_STATUS_STYLE}"><div>{html_text.escape(status)}</div>'
        f'<details id="preview-legend"><summary>legend</summary><ul style="list-style:none;margin:4px 0;'
        f'padding:0">{items}</ul></details></div>'
    )


# Plays the placement once the scene's commands (fetched asynchronously) have loaded the animation.
_AUTOPLAY_SCRIPT = """<script id="preview-autoplay">
(function () {
  if (location.hash.indexOf("@STILL@") >= 0) return;
  var tries = 0;
  var timer = setInterval(function () {
    var ready = viewer.animator.actions.length > 0;
    if (ready || ++tries > 200) { clearInterval(timer); if (ready) viewer.animator.play(); }
  }, 50);
})();
</script>""".replace("@STILL@", STILL_FRAGMENT)


def decorate(
    page: str, summary: SceneSummary, config: PreviewConfig, scene: PreviewScene | None = None, panel: str | None = None
) -> str:
    """Meshcat's page with the scene's title, the operator's message (if any) as a banner too, and the status
    panel: ``panel`` (:func:`panel_html`) if given, else (given the scene) its status line with the legend."""
    title = html_text.escape(summary.title)
    page = page.replace("<title>MeshCat</title>", f"<title>{title}</title>", 1)
    if panel is None and scene is not None:
        panel = status_panel(scene, config)
    if panel is not None:
        page = page.replace('<div id="meshcat-pane">', panel + '<div id="meshcat-pane">', 1)
    if summary.n_animation_frames and config.animation.autoplay_html:
        page = page.replace("</body>", _AUTOPLAY_SCRIPT + "\n</body>", 1)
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
        # never played by the scene's own commands: the page's script starts it (unless opened as #still)
        summary = build_scene(viewer.vis, scene, cfg, autoplay=False)
        page = viewer.static_html()
    return decorate(page, summary, cfg, scene), summary


def write_html(path: str | Path, scene: PreviewScene, config: PreviewConfig | None = None) -> Path:
    """Write the preview of ``scene`` to ``path`` as one self-contained HTML file; returns the path."""
    out = Path(path)
    page, _ = render_html(scene, config)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(page, encoding="utf-8")
    return out
