"""Geometry the viewer has no primitive for: the rope's eye (a torus) and the message panel's image."""

from __future__ import annotations

import io
import textwrap

import meshcat.geometry as mg
import numpy as np
from PIL import Image, ImageDraw, ImageFont

from mooring.preview.config import MessageStyle

_AXES = {"x": 0, "y": 1, "z": 2}


def torus_mesh(
    major_radius_m: float, minor_radius_m: float, ring_segments: int, tube_segments: int, axis: str = "z"
) -> tuple[np.ndarray, np.ndarray]:
    """A closed torus about the origin whose symmetry axis is ``axis``: ``(vertices (N, 3) [m], faces (M, 3))``.

    The ring (radius ``major_radius_m``) lies in the plane normal to ``axis``; the tube has radius
    ``minor_radius_m``. Faces wind outward.
    """
    u = np.linspace(0.0, 2.0 * np.pi, ring_segments, endpoint=False)  # around the ring
    v = np.linspace(0.0, 2.0 * np.pi, tube_segments, endpoint=False)  # around the tube
    uu, vv = np.meshgrid(u, v, indexing="ij")
    r = major_radius_m + minor_radius_m * np.cos(vv)
    local = np.stack([r * np.cos(uu), r * np.sin(uu), minor_radius_m * np.sin(vv)], axis=-1).reshape(-1, 3)
    # Put the local z (the ring's axis) onto ``axis`` by a cyclic permutation (keeps handedness).
    k = (_AXES[axis] + 1) % 3
    vertices = np.roll(local, k, axis=1)
    i, j = np.meshgrid(np.arange(ring_segments), np.arange(tube_segments), indexing="ij")
    a = i * tube_segments + j
    b = ((i + 1) % ring_segments) * tube_segments + j
    c = ((i + 1) % ring_segments) * tube_segments + (j + 1) % tube_segments
    d = i * tube_segments + (j + 1) % tube_segments
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return vertices, faces


class PlaneGeometry(mg.Geometry):
    """A ``width x height`` [m] rectangle in its xy plane, facing +z, with texture coordinates (three.js's own)."""

    def __init__(self, width: float, height: float) -> None:
        super().__init__()
        self.width = float(width)
        self.height = float(height)

    def lower(self, object_data: dict) -> dict:
        return {"uuid": self.uuid, "type": "PlaneGeometry", "width": self.width, "height": self.height}


def message_png(text: str, style: MessageStyle) -> tuple[bytes, float]:
    """The message as a PNG panel (wrapped lines, light text on a coloured ground) and its aspect (h / w)."""
    lines = textwrap.wrap(text, style.width_chars) or [""]
    font = ImageFont.load_default(size=style.font_px)
    line_px = int(style.font_px * 1.35)
    pad = style.font_px // 2
    width = style.image_width_px
    height = 2 * pad + line_px * len(lines)
    image = Image.new("RGB", (width, height), style.panel_colour)
    draw = ImageDraw.Draw(image)
    for k, line in enumerate(lines):
        draw.text((width / 2, pad + k * line_px + line_px / 2), line, fill=style.text_colour, font=font, anchor="mm")
    buf = io.BytesIO()
    image.save(buf, format="PNG")
    return buf.getvalue(), height / width
