"""The generated bollard types: meshes against their catalogue dimensions, the bundled files against the
generator, the model built on each, and the configuration that picks one."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from configkit import ConfigError
from perception.bollards import BOLLARD_TYPES, GENERATED_TYPES, mesh_path, type_config
from perception.bollards.shapes import MAKERS, circle, loft, obj_text, rectangle, stadium, straight
from perception.config import BollardConfig, PerceptionConfig
from perception.errors import ModelError
from perception.model import load_bollard_model, read_obj

REPO = Path(__file__).resolve().parents[1]


def volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Signed volume by the divergence theorem: positive for a closed, outward-facing mesh."""
    tri = vertices[faces]
    return float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0)


def polygon_area(p: np.ndarray) -> float:
    return 0.5 * abs(float(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])))


@pytest.mark.parametrize("outline", [circle(100.0), stadium(450.0, 350.0), rectangle(900.0, 360.0)])
def test_a_capped_loft_is_a_closed_outward_prism(outline: np.ndarray) -> None:
    part = loft(outline, straight(40.0, 255.0))
    np.testing.assert_allclose(volume(part.vertices, part.faces), polygon_area(outline) * 215.0, rtol=1e-9)
    # Reversing the outline's direction does not turn the faces inward.
    flipped = loft(outline[::-1], [(0.0, 1.0), (10.0, 1.0)])
    assert volume(flipped.vertices, flipped.faces) > 0.0


def test_a_loft_refuses_outlines_a_fan_cannot_cap() -> None:
    a = np.linspace(0.0, 2 * np.pi, 40, endpoint=False)
    star = np.column_stack([np.cos(a), np.sin(a)]) * (1.0 + 0.6 * np.cos(5 * a))[:, None] + [0.9, 0.0]
    with pytest.raises(ValueError, match="star-shaped"):
        loft(star * 100.0, [(0.0, 1.0), (10.0, 1.0)])
    with pytest.raises(ValueError, match="rise"):
        loft(circle(10.0), [(5.0, 1.0), (5.0, 1.0)])


@pytest.mark.parametrize("kind", GENERATED_TYPES)
def test_bundled_meshes_are_the_generators_output(kind: str) -> None:
    path = REPO / "data" / "bollards" / f"{kind}.obj"
    assert path.read_text() == obj_text(MAKERS[kind](), kind)  # run scripts/make_bollards.py after a change
    assert obj_text(MAKERS[kind](), kind) == obj_text(MAKERS[kind](), kind)


def test_tee_has_the_catalogues_dimensions() -> None:
    """Trelleborg's 30 t tee: C = 350 overall, head D x 2G = 450 x 350 from B = 255, barrel 200, base 450 x 375 x 40."""
    v, _ = read_obj(REPO / "data" / "bollards" / "tee.obj")
    assert v[:, 1].min() == 0.0 and v[:, 1].max() == pytest.approx(350.0)
    head = v[v[:, 1] > 255.5]
    np.testing.assert_allclose(np.ptp(head[:, [0, 2]], axis=0), [450.0, 350.0], atol=1e-3)
    barrel = v[(v[:, 1] > 40.5) & (v[:, 1] < 254.5)]
    np.testing.assert_allclose(np.linalg.norm(barrel[:, [0, 2]], axis=1), 100.0, atol=1e-3)
    base = v[v[:, 1] < 39.5]
    np.testing.assert_allclose(np.ptp(base[:, [0, 2]], axis=0), [450.0, 375.0], atol=1e-3)


@pytest.mark.parametrize(
    "kind, underside_m, post_radius_m",
    [("tee", 0.255, 0.100), ("kidney", 0.255, 0.100), ("double_bitt", 0.320, 0.350)],
)
def test_the_model_is_measured_on_each_generated_mesh(kind: str, underside_m: float, post_radius_m: float) -> None:
    model = load_bollard_model(type_config(kind))
    assert model.scale == 1.0 and model.height_m == pytest.approx(0.350)
    assert model.top_plane_height_m == pytest.approx(0.350, abs=0.003)
    slab = 2 * BollardConfig().sample_spacing_m  # the underside is found in slabs of this height
    assert abs(model.head_underside_m - underside_m) <= slab
    # About the head top's centroid (the axis): the kidney's overhang puts its barrel a little off it.
    assert model.post_radius_m == pytest.approx(post_radius_m, abs=0.012)
    v = model.vertices
    head = v[v[:, 1] >= model.head_underside_m]
    assert model.head_radius_m == pytest.approx(np.linalg.norm(head[:, [0, 2]], axis=1).max(), rel=1e-9)
    assert model.head_radius_m > model.post_radius_m
    np.testing.assert_allclose(model.top_centroid[[0, 2]], 0.0, atol=1e-9)  # the frame's axis
    assert model.top_centroid[1] == pytest.approx(0.350, abs=0.003)


def test_the_dataset_type_keeps_the_cad_model() -> None:
    default = load_bollard_model(BollardConfig())
    typed = load_bollard_model(type_config("tb50"))
    assert default.source == typed.source and default.scale == typed.scale == 0.62
    np.testing.assert_array_equal(default.vertices, typed.vertices)


def test_a_site_picks_its_type_in_the_configuration() -> None:
    cfg = PerceptionConfig.from_dict({"bollard": {"type": "double_bitt", "scale": 1.0}})
    assert mesh_path(cfg.bollard) == REPO / "data" / "bollards" / "double_bitt.obj"
    assert load_bollard_model(cfg.bollard).head_radius_m == pytest.approx(0.40, abs=0.005)
    assert set(BOLLARD_TYPES) == {"tb50", "tee", "kidney", "double_bitt"}


def test_unknown_or_ambiguous_types_are_refused() -> None:
    with pytest.raises(ConfigError, match="type = 'bitt' is not allowed"):  # refused by the config itself
        PerceptionConfig.from_dict({"bollard": {"type": "bitt"}})
    with pytest.raises(ModelError, match="also set"):
        mesh_path(dataclasses.replace(BollardConfig(), type="tee", mesh="data/bollards/kidney.obj"))
    with pytest.raises(ModelError, match="unknown"):
        type_config("horn")


@pytest.mark.parametrize("kind", ["tee", "kidney"])
def test_each_generated_type_is_found_by_its_own_detector(kind: str) -> None:
    """One simulated level view at 1.15 m of each type, detected with that type's CAD template (3DFM)."""
    from perception.study import View, ViewTask, stable_seed

    view = View(kind, 1.15, 64, 1024, 0.0, 0, stable_seed("test_bollards", kind))
    (run,) = ViewTask(view, (kind,), ("3dfm",), 0)()
    assert run.found, run.reason
    assert run.error_m < 0.02  # [m] from the simulator's truth
