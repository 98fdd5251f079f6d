"""Quay bollard meshes from a few catalogue dimensions: lofted outlines (numpy only), written as OBJ.

Every mesh is in **millimetres**, +y up, origin on the bottom of the base plate under the barrel's axis
(:func:`perception.model.load_bollard_model` re-centres it under the head top's centroid). A part is a
*loft*: one star-shaped plan outline (x, z) [mm] swept through heights ``y`` with a scale per height (a
rounded rim is a few levels whose scale shrinks towards the top), capped where it is not buried in
another part. Parts are concatenated, not merged: a barrel has no caps, so no hidden face sits inside the
base plate or the head (the CAD mesh of the dataset is not watertight either; the ray caster and the
model builder only need outward faces).

Dimensions (the tee from a published table; the rest marked where they are our assumptions):

- **tee** (30 t): Trelleborg Marine Systems, *Bollards*, section 10, ref. M1100-S10-V1.1-EN (2007), the
  tee bollard table, 30 t column: A = 40 (base plate thickness), B = 255 (base to the head's
  underside), C = 350 (overall height), D = 450 (head length), G = 175 (half the head's width), ØI = 200
  (barrel), J = 225 and E = 375 (read as the base plate's half-length and width). Our reading of the
  drawing's letters; the head is a stadium D x 2G with a 12 mm rounded rim.
- **kidney** (30 t): the same catalogue's kidney bollard, a bean-shaped head overhanging one side.
  The kidney table was not legible in the copy we consulted, so its base plate, barrel and heights are
  taken equal to the 30 t tee's (the catalogue lists both in the same capacity steps); the bean (a
  30° arc of 300 mm radius, 260 mm thick) is our assumption sized to overhang the barrel like the
  drawing's.
- **double_bitt** (30 t): Trelleborg, *Bollards* brochure v3, double bitt bollard (base plate
  thickness A = 20 mm at 15 and 30 t). Two barrels of the tee's 200 mm at 500 mm centres with 300 mm caps
  30 mm thick, 350 mm overall and a 900 x 360 mm base plate are our assumptions (typical proportions).

``python scripts/make_bollards.py`` writes ``data/bollards/<type>.obj`` from :data:`MAKERS`; the output
is byte-for-byte deterministic (fixed vertex order, fixed formatting).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class Part:
    """A triangle mesh [mm]: ``vertices`` (V, 3), ``faces`` (F, 3) indices, outward-facing."""

    vertices: np.ndarray
    faces: np.ndarray


def circle(radius: float, n: int = 64) -> np.ndarray:
    """``(n, 2)`` plan outline (x, z) [mm] of a circle about the origin, counter-clockwise in (x, z)."""
    a = 2.0 * np.pi * np.arange(n) / n
    return radius * np.column_stack([np.cos(a), np.sin(a)])


def stadium(length: float, width: float, n_end: int = 24) -> np.ndarray:
    """Plan outline of a stadium ``length`` along x by ``width`` along z [mm], centred on the origin."""
    r = 0.5 * width
    h = 0.5 * length - r
    a1 = np.linspace(-0.5 * np.pi, 0.5 * np.pi, n_end + 1)
    a2 = a1 + np.pi
    right = np.column_stack([h + r * np.cos(a1), r * np.sin(a1)])
    left = np.column_stack([-h + r * np.cos(a2), r * np.sin(a2)])
    return np.vstack([right, left])


def rectangle(length: float, width: float) -> np.ndarray:
    """Plan outline of a ``length`` (x) by ``width`` (z) rectangle [mm] centred on the origin."""
    hx, hz = 0.5 * length, 0.5 * width
    return np.array([[hx, -hz], [hx, hz], [-hx, hz], [-hx, -hz]])


def bean(arc_radius: float, half_angle_deg: float, half_width: float, n: int = 24) -> np.ndarray:
    """Plan outline of a kidney: the band ``arc_radius ± half_width`` [mm] over ``±half_angle_deg`` about
    the point ``(-arc_radius, 0)``, with round ends; the middle of the band is at the origin."""
    t = np.radians(half_angle_deg)
    cx = -arc_radius
    outer_a = np.linspace(-t, t, n)
    outer = np.column_stack(
        [cx + (arc_radius + half_width) * np.cos(outer_a), (arc_radius + half_width) * np.sin(outer_a)]
    )
    inner = np.column_stack(
        [cx + (arc_radius - half_width) * np.cos(outer_a[::-1]), (arc_radius - half_width) * np.sin(outer_a[::-1])]
    )

    def end(angle: float, start: float) -> np.ndarray:
        """Half circle about the band's end at ``angle``, from direction ``start`` on, counter-clockwise."""
        c = np.array([cx + arc_radius * np.cos(angle), arc_radius * np.sin(angle)])
        a = start + np.linspace(0.0, np.pi, n // 2 + 1)[1:-1]
        return c + half_width * np.column_stack([np.cos(a), np.sin(a)])

    return np.vstack([outer, end(t, t), inner, end(-t, np.pi - t)])


def _signed_area(outline: np.ndarray) -> float:
    x, z = outline[:, 0], outline[:, 1]
    return 0.5 * float(np.sum(x * np.roll(z, -1) - np.roll(x, -1) * z))


def loft(
    outline: np.ndarray,
    levels: Sequence[tuple[float, float]],
    offset_xz: tuple[float, float] = (0.0, 0.0),
    cap_bottom: bool = True,
    cap_top: bool = True,
) -> Part:
    """Sweep a plan ``outline`` (x, z) [mm], star-shaped about the origin, through ``levels`` of ``(y [mm],
    scale)`` (increasing y), moved by ``offset_xz`` [mm]; caps are fans from the outline's origin.

    Refuses (``ValueError``) an outline that is not star-shaped about its origin (a fan would fold).
    """
    outline = np.asarray(outline, float)
    if _signed_area(outline) < 0.0:
        outline = outline[::-1]
    # Star-shaped about the origin: every fan triangle (origin, p_i, p_i+1) turns the same way.
    turn = outline[:, 0] * np.roll(outline[:, 1], -1) - np.roll(outline[:, 0], -1) * outline[:, 1]
    if (turn <= 0.0).any():
        raise ValueError("the outline is not star-shaped about its origin; a cap fan would fold over")
    ys = np.array([y for y, _ in levels], float)
    if (np.diff(ys) <= 0.0).any():
        raise ValueError(f"loft levels must rise strictly, got heights {ys.tolist()}")
    n = len(outline)
    rings = [
        np.column_stack([s * outline[:, 0] + offset_xz[0], np.full(n, y), s * outline[:, 1] + offset_xz[1]])
        for y, s in levels
    ]
    verts = list(rings)
    faces = []
    i = np.arange(n)
    j = (i + 1) % n
    for k in range(len(levels) - 1):
        a, b = k * n, (k + 1) * n
        # With the outline counter-clockwise in (x, z) seen with y up, (a_i, b_i, a_j) faces outward.
        faces.append(np.column_stack([a + i, b + i, a + j]))
        faces.append(np.column_stack([a + j, b + i, b + j]))
    base = len(levels) * n
    if cap_bottom:
        verts.append(np.array([[offset_xz[0], ys[0], offset_xz[1]]]))
        faces.append(np.column_stack([np.full(n, base), i, j]))
        base += 1
    if cap_top:
        verts.append(np.array([[offset_xz[0], ys[-1], offset_xz[1]]]))
        top = (len(levels) - 1) * n
        faces.append(np.column_stack([np.full(n, base), top + j, top + i]))
    return Part(np.vstack(verts), np.vstack(faces).astype(np.int64))


def straight(y0: float, y1: float, step: float = 25.0) -> list[tuple[float, float]]:
    """Levels of an unscaled prism from ``y0`` to ``y1`` [mm], about ``step`` [mm] apart (vertices along the
    barrel let the model builder measure its radius on the mesh's vertices)."""
    n = max(1, int(np.ceil((y1 - y0) / step)))
    return [(float(y), 1.0) for y in np.linspace(y0, y1, n + 1)]


def combine(parts: Sequence[Part]) -> Part:
    """The parts as one mesh (vertex indices shifted; nothing merged)."""
    verts, faces, base = [], [], 0
    for p in parts:
        verts.append(p.vertices)
        faces.append(p.faces + base)
        base += len(p.vertices)
    return Part(np.vstack(verts), np.vstack(faces))


def rounded_top(y0: float, y1: float, rim: float, radius: float, steps: int = 4) -> list[tuple[float, float]]:
    """Levels from ``y0`` to ``y1`` [mm] whose last ``rim`` [mm] round off an outline of about ``radius``
    [mm] (a quarter circle: the scale falls so the edge pulls in by ``rim``)."""
    a = np.linspace(0.0, 0.5 * np.pi, steps + 1)[1:]
    rim_levels = [(y1 - rim + rim * float(np.sin(t)), 1.0 - rim * (1.0 - float(np.cos(t))) / radius) for t in a]
    return [(y0, 1.0), (y1 - rim, 1.0)] + rim_levels


def tee() -> Part:
    """30 t tee bollard (Trelleborg M1100-S10-V1.1-EN, tee table): base 2J x E x A, barrel ØI (``dI``) to B, a
    D x 2G stadium head from B to C with a rounded rim."""
    A, B, C, D, E, G, dI, J = 40.0, 255.0, 350.0, 450.0, 375.0, 175.0, 200.0, 225.0
    base = loft(rectangle(2 * J, E), [(0.0, 1.0), (A, 1.0)])
    barrel = loft(circle(0.5 * dI), straight(A, B), cap_bottom=False, cap_top=False)
    head = loft(stadium(D, 2 * G), rounded_top(B, C, 12.0, G))
    return combine([base, barrel, head])


def kidney() -> Part:
    """30 t kidney bollard: the tee's base, barrel and heights under a bean-shaped head (see the module
    docstring for which numbers are assumed)."""
    A, B, C, E, dI, J = 40.0, 255.0, 350.0, 375.0, 200.0, 225.0
    base = loft(rectangle(2 * J, E), [(0.0, 1.0), (A, 1.0)])
    barrel = loft(circle(0.5 * dI), straight(A, B), cap_bottom=False, cap_top=False)
    # The bean's middle over the barrel, its convex side overhanging by 30 mm more than its concave side.
    head = loft(bean(300.0, 30.0, 130.0), rounded_top(B, C, 12.0, 130.0), offset_xz=(15.0, 0.0))
    return combine([base, barrel, head])


def double_bitt() -> Part:
    """30 t double bitt: two 200 mm barrels at 500 mm centres with 300 mm caps on a 900 x 360 x 20 mm
    plate (plate thickness from the Trelleborg v3 brochure; the rest assumed, see the module docstring)."""
    A, H, cap_t, pitch, d_post, d_cap = 20.0, 350.0, 30.0, 500.0, 200.0, 300.0
    parts = [loft(rectangle(900.0, 360.0), [(0.0, 1.0), (A, 1.0)])]
    for x in (-0.5 * pitch, 0.5 * pitch):
        parts.append(loft(circle(0.5 * d_post), straight(A, H - cap_t), (x, 0.0), False, False))
        parts.append(loft(circle(0.5 * d_cap), rounded_top(H - cap_t, H, 8.0, 0.5 * d_cap), (x, 0.0)))
    return combine(parts)


MAKERS: dict[str, Callable[[], Part]] = {"tee": tee, "kidney": kidney, "double_bitt": double_bitt}


def obj_text(part: Part, name: str) -> str:
    """The mesh as Wavefront OBJ text (millimetres, 3 decimals), deterministic."""
    lines = [f"# {name}: generated by scripts/make_bollards.py (perception/bollards/shapes.py); millimetres, +y up"]
    lines += [f"v {x:.3f} {y:.3f} {z:.3f}" for x, y, z in part.vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in part.faces]
    return "\n".join(lines) + "\n"


def write_obj(path: Path, part: Part, name: str) -> Path:
    """Write ``part`` to ``path`` as OBJ (see :func:`obj_text`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(obj_text(part, name))
    return path
