"""Rope already on a bollard: the geometry of an eye around the post and the line leading from it.

For test scenes (:mod:`perception.implant`, :mod:`perception.sim`) and as the truth the occupant detector
(:mod:`perception.occupants`) is measured against. Frame ``bollard`` (:mod:`perception.model`'s: metres,
+y up, origin on the base's bottom face on the head's axis, so ``y`` is the height above the quay).

An **eye** is a tube (``tube_diameter_m``) swept along a circle of inner diameter ``inner_diameter_m``
around the post: its *bite* (the point pulled against the post, opposite the line) touches the bollard's
surface at height ``height_m`` (the tube's centre), the loop lies towards ``azimuth_deg`` and is tilted
``tilt_deg`` about the bite (its far side that much higher). A **line** leads from the eye's far point
along ``azimuth_deg``, rising ``rise_deg`` above the horizontal (0: slack, lying at the eye's height;
10-40 deg: taut, towards a ship), ``length_m`` long, with the eye's tube.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import open3d as o3d

from configkit import Checked, setting
from perception.model import BollardModel

_UP = np.array([0.0, 1.0, 0.0])


@dataclass(frozen=True)
class RopeEye(Checked):
    """An eye around the post (frame ``bollard``); see the module's description."""

    height_m: float = setting(0.15, ge=0.0, le=5.0, unit="m")  # the bite's tube centre above the quay [m]
    inner_diameter_m: float = setting(0.40, gt=0.0, le=5.0, unit="m")  # the loop's inner diameter [m]
    tube_diameter_m: float = setting(0.024, gt=0.0, le=0.2, unit="m")  # the rope's diameter [m]
    azimuth_deg: float = setting(0.0, ge=-360.0, le=360.0, unit="deg")  # where the loop and its line lead
    tilt_deg: float = setting(0.0, ge=-60.0, le=60.0, unit="deg")  # the loop's far side up by this [deg]


@dataclass(frozen=True)
class RopeLine(Checked):
    """A line leading away from an eye's far point (frame ``bollard``)."""

    rise_deg: float = setting(0.0, ge=-10.0, le=80.0, unit="deg")  # above the horizontal (0: slack) [deg]
    length_m: float = setting(1.0, gt=0.0, le=20.0, unit="m")  # [m]


def direction(azimuth_deg: float) -> np.ndarray:
    """The horizontal unit vector (bollard frame) ``azimuth_deg`` about +y from +x."""
    a = np.radians(azimuth_deg)
    return np.array([np.cos(a), 0.0, -np.sin(a)])


def line_direction(azimuth_deg: float, rise_deg: float) -> np.ndarray:
    """The unit direction (bollard frame) of a line leading along ``azimuth_deg``, rising ``rise_deg``."""
    r = np.radians(rise_deg)
    return np.cos(r) * direction(azimuth_deg) + np.sin(r) * _UP


def surface_radius_m(model: BollardModel, height_m: float, direction_b: np.ndarray) -> float:
    """How far [m] from the axis the bollard's surface is at ``height_m`` towards ``direction_b``
    (horizontal, bollard frame): a ray from outside towards the axis (0 if it misses the mesh)."""
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor.from_numpy(np.asarray(model.vertices, np.float32)),
        o3d.core.Tensor.from_numpy(np.ascontiguousarray(model.faces, np.uint32)),
    )
    far = 2.0 * float(np.abs(model.vertices).max()) + 1.0
    origin = np.array([0.0, height_m, 0.0]) + far * direction_b
    ray = np.concatenate([origin, -direction_b]).astype(np.float32)[None]
    t = float(scene.cast_rays(o3d.core.Tensor.from_numpy(ray))["t_hit"].numpy()[0])
    return max(0.0, far - t) if np.isfinite(t) else 0.0


def eye_centreline(eye: RopeEye, model: BollardModel, n: int = 96) -> np.ndarray:
    """(n, 3) points [m] of the eye's tube centre, a closed loop (bollard frame)."""
    d = direction(eye.azimuth_deg)
    r_bite = surface_radius_m(model, eye.height_m, -d) + 0.5 * eye.tube_diameter_m
    bite = -r_bite * d + eye.height_m * _UP
    rc = 0.5 * (eye.inner_diameter_m + eye.tube_diameter_m)
    side = np.cross(_UP, d)  # horizontal, across the loop
    tilt = np.radians(eye.tilt_deg)
    along = np.cos(tilt) * d + np.sin(tilt) * _UP  # the loop's plane: along (tilted) and side
    a = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    # a = 0 at the bite, pi at the far point
    return bite + rc * ((1.0 - np.cos(a))[:, None] * along + np.sin(a)[:, None] * side)


def far_point(eye: RopeEye, model: BollardModel) -> np.ndarray:
    """(3,) the eye's far point [m] (tube centre), where its line starts."""
    c = eye_centreline(eye, model, 2)
    return c[1]


def line_centreline(eye: RopeEye, line: RopeLine, model: BollardModel) -> np.ndarray:
    """(2, 3) the line's start (the eye's far point) and end [m] (bollard frame)."""
    p0 = far_point(eye, model)
    return np.array([p0, p0 + line.length_m * line_direction(eye.azimuth_deg, line.rise_deg)])


def tube_mesh(
    centreline: np.ndarray, diameter_m: float, closed: bool, sides: int = 16
) -> tuple[np.ndarray, np.ndarray]:
    """A tube of ``diameter_m`` [m] swept along ``centreline`` (n, 3) [m]: ``(vertices, faces)``; an open
    tube gets flat end caps."""
    c = np.asarray(centreline, float)
    n = len(c)
    if closed:
        tangent = np.roll(c, -1, axis=0) - np.roll(c, 1, axis=0)
    else:
        tangent = np.gradient(c, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    ref = np.where(np.abs(tangent @ _UP)[:, None] < 0.9, _UP, np.array([1.0, 0.0, 0.0]))
    u = np.cross(tangent, ref)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(tangent, u)
    phi = np.linspace(0.0, 2.0 * np.pi, sides, endpoint=False)
    r = 0.5 * diameter_m
    ring = c[:, None, :] + r * (np.cos(phi)[None, :, None] * u[:, None, :] + np.sin(phi)[None, :, None] * v[:, None, :])
    vertices = ring.reshape(-1, 3)
    i = np.arange(n if closed else n - 1)[:, None]
    k = np.arange(sides)[None, :]
    a, b = i * sides + k, i * sides + (k + 1) % sides
    a2, b2 = ((i + 1) % n) * sides + k, ((i + 1) % n) * sides + (k + 1) % sides
    faces = np.concatenate([np.stack([a, b, b2], -1).reshape(-1, 3), np.stack([a, b2, a2], -1).reshape(-1, 3)])
    if not closed:
        centres = len(vertices) + np.arange(2)
        vertices = np.vstack([vertices, c[[0, -1]]])
        k0 = np.arange(sides)
        cap0 = np.column_stack([np.full(sides, centres[0]), (k0 + 1) % sides, k0])
        last = (n - 1) * sides
        cap1 = np.column_stack([np.full(sides, centres[1]), last + k0, last + (k0 + 1) % sides])
        faces = np.vstack([faces, cap0, cap1])
    return vertices, faces.astype(np.int64)


def eye_mesh(eye: RopeEye, model: BollardModel) -> tuple[np.ndarray, np.ndarray]:
    """The eye as a closed tube (bollard frame): ``(vertices [m], faces)``."""
    return tube_mesh(eye_centreline(eye, model), eye.tube_diameter_m, closed=True)


def line_mesh(eye: RopeEye, line: RopeLine, model: BollardModel) -> tuple[np.ndarray, np.ndarray]:
    """The line as a capped tube (bollard frame), sampled every 5 cm: ``(vertices [m], faces)``."""
    ends = line_centreline(eye, line, model)
    n = max(2, int(np.ceil(line.length_m / 0.05)) + 1)
    s = np.linspace(0.0, 1.0, n)[:, None]
    return tube_mesh(ends[0] + s * (ends[1] - ends[0]), eye.tube_diameter_m, closed=False)


@dataclass(frozen=True)
class EyeTruth:
    """What an eye is, as the occupant detector reports it: heights [m] above the quay of its lowest and
    highest point (the tube's surface), its tilt [deg]; the line's unit direction (bollard frame) and rise
    [deg] (None without a line)."""

    low_m: float
    high_m: float
    tilt_deg: float
    line_direction_b: np.ndarray | None
    line_rise_deg: float | None


def eye_truth(eye: RopeEye, line: RopeLine | None, model: BollardModel) -> EyeTruth:
    """The truth of an implanted eye and its line."""
    c = eye_centreline(eye, model, 360)
    r = 0.5 * eye.tube_diameter_m
    d = None if line is None else line_direction(eye.azimuth_deg, line.rise_deg)
    return EyeTruth(
        low_m=float(c[:, 1].min() - r),
        high_m=float(c[:, 1].max() + r),
        tilt_deg=abs(eye.tilt_deg),
        line_direction_b=d,
        line_rise_deg=None if line is None else line.rise_deg,
    )


def plate_top_m(model: BollardModel) -> float:
    """The base plate's top [m] above the quay: the highest vertex beyond the post's radius in the lower
    half of the bollard (where an eye at the foot rests)."""
    v = model.vertices
    r = np.hypot(v[:, 0], v[:, 2])
    low = (v[:, 1] < 0.5 * model.head_underside_m) & (r > model.post_radius_m + 0.02)
    return float(v[low, 1].max()) if low.any() else 0.0


class RopeSpecError(ValueError):
    """A rope specification on a command line is not valid (names the option and the problem)."""


def parse_spec(text: str, option: str) -> dict[str, float]:
    """``"key=value,key=value"`` as a dict of floats; ``RopeSpecError`` naming ``option`` otherwise."""
    out: dict[str, float] = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        key, sep, value = part.partition("=")
        if not sep:
            raise RopeSpecError(f"{option} takes key=value pairs separated by commas, not {part!r}")
        try:
            out[key.strip()] = float(value)
        except ValueError:
            raise RopeSpecError(f"{option} {key.strip()}={value!r} is not a number") from None
    return out


EYE_KEYS = {"height": "height_m", "inner": "inner_diameter_m", "tube": "tube_diameter_m", "azimuth": "azimuth_deg",
            "tilt": "tilt_deg"}  # fmt: skip
LINE_KEYS = {"rise": "rise_deg", "length": "length_m"}


def eye_from_spec(text: str, option: str = "--eye") -> RopeEye:
    """A :class:`RopeEye` from ``height=0.15,inner=0.4,tube=0.024,azimuth=30,tilt=10`` (metres, degrees);
    keys left out keep their defaults. ``RopeSpecError`` / ``configkit.ConfigError`` (a ``ValueError``)
    naming a bad key or value."""
    return _build(RopeEye, parse_spec(text, option), EYE_KEYS, option)


def line_from_spec(text: str, option: str = "--line") -> RopeLine:
    """A :class:`RopeLine` from ``rise=25,length=1.0`` (degrees, metres)."""
    return _build(RopeLine, parse_spec(text, option), LINE_KEYS, option)


def _build(cls: type, values: dict[str, float], keys: dict[str, str], option: str) -> Any:
    from configkit import from_mapping

    unknown = sorted(set(values) - set(keys))
    if unknown:
        raise RopeSpecError(f"{option} has no key {unknown[0]!r}; it takes {', '.join(keys)}")
    return from_mapping(cls, {keys[k]: v for k, v in values.items()}, option, "")


def check_resolution(tube_diameter_m: float, resolution_m: float, option: str = "--eye") -> None:
    """``RopeSpecError`` if the tube is thinner than the sensor's resolution [m] where it is placed."""
    if tube_diameter_m < resolution_m:
        raise RopeSpecError(
            f"{option} tube={tube_diameter_m:g} m is below the sensor's resolution there "
            f"({1e3 * resolution_m:.1f} mm between neighbouring beams): the scan could not show it"
        )
