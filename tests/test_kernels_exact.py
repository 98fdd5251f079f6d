"""The compiled replacements of the per-frame path give what they replaced: scipy's labels, cKDTree's
neighbours and bounds, the connected parts of a template top; and the one-shot path imports neither
meshcat nor scipy.ndimage/scipy.spatial (docs/performance.md)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from perception._kernels import any_within, label8, linked_component_sizes, nearest_within

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("seed", range(5))
def test_label8_numbers_components_as_scipy(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for density in (0.05, 0.3, 0.6):
        img = rng.random((64, 180)) < density
        expected, n = ndimage.label(img, structure=np.ones((3, 3), bool))
        labels, m = label8(img)
        assert m == n and np.array_equal(labels, expected)


def test_nearest_within_is_ckdtrees_answer() -> None:
    rng = np.random.default_rng(1)
    c = np.array([0.1, -0.99, 0.05])
    c /= np.linalg.norm(c)
    p = c + rng.normal(0.0, 0.2, (3000, 3))
    p /= np.linalg.norm(p, axis=1)[:, None]
    q = c + rng.normal(0.0, 0.2, (1500, 3))
    q /= np.linalg.norm(q, axis=1)[:, None]
    e1 = np.cross(c, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    d, j = nearest_within(q, p, 0.01, e1, np.cross(c, e1))
    d_ref, j_ref = cKDTree(p).query(q, k=1, distance_upper_bound=0.01)
    assert np.isfinite(d).sum() > 500
    assert np.array_equal(j, j_ref) and np.array_equal(np.isfinite(d), np.isfinite(d_ref))
    np.testing.assert_allclose(d[np.isfinite(d)], d_ref[np.isfinite(d_ref)], rtol=0, atol=1e-15)


def test_any_within_has_ckdtrees_strict_bound() -> None:
    points = np.zeros((1, 3))
    queries = np.array([[0.02, 0.0, 0.0], [0.0200000001, 0.0, 0.0], [0.0199999999, 0.0, 0.0]])
    d, _ = cKDTree(points).query(queries, k=1, distance_upper_bound=0.02)
    assert any_within(queries, points, 0.02).tolist() == np.isfinite(d).tolist() == [False, False, True]
    rng = np.random.default_rng(2)
    a, b = rng.normal(0, 0.1, (700, 3)), rng.normal(0, 0.1, (300, 3))
    d, _ = cKDTree(b).query(a, k=1, distance_upper_bound=0.03)
    assert np.array_equal(any_within(a, b, 0.03), np.isfinite(d))


def test_linked_components_are_scipys() -> None:
    rng = np.random.default_rng(3)
    p = np.vstack([rng.normal(0, 0.05, (400, 3)), rng.normal(0, 0.05, (300, 3)) + [0.5, 0, 0]])
    pairs = cKDTree(p).query_pairs(0.03, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(p), len(p)))
    _, labels = connected_components(graph, directed=False)
    assert sorted(np.bincount(labels).tolist()) == sorted(linked_component_sizes(p, 0.03).tolist())


def test_the_one_shot_path_imports_no_meshcat_and_no_scipy_ndimage_or_spatial(tmp_path: Path) -> None:
    """With the artefact cache filled (a first run), building the pipeline imports none of them."""
    import os

    from perception._kernels import kernel_cache_dir

    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path), "NUMBA_CACHE_DIR": str(kernel_cache_dir())}
    code = (
        "import sys\n"
        "from mooring.pipeline import MooringPipeline\n"
        "MooringPipeline.from_config(None)\n"
        "bad = [m for m in ('meshcat', 'matplotlib', 'scipy.ndimage', 'scipy.spatial') if m in sys.modules]\n"
        "print(','.join(bad))\n"
    )
    for _ in range(2):  # the first run fills the cache (a lookup table's build imports scipy.ndimage)
        proc = subprocess.run(
            [sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True, timeout=300
        )
        assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == ""


def test_point_grid_has_ckdtrees_strict_bound() -> None:
    from perception._kernels import PointGrid

    rng = np.random.default_rng(9)
    points = rng.normal(0.0, 0.2, (5000, 3))
    queries = rng.normal(0.0, 0.25, (2000, 3))
    for radius, cell in ((0.02, 0.02), (0.03, 0.01), (0.005, 0.004)):
        d, _ = cKDTree(points).query(queries, k=1, distance_upper_bound=radius)
        got = PointGrid(points, cell).any_within(queries, radius)
        assert 0 < got.sum() < len(queries) and np.array_equal(got, np.isfinite(d))
    edge = np.array([[0.02, 0.0, 0.0], [0.0199999999, 0.0, 0.0], [0.0, 0.0200000001, 0.0]])
    d, _ = cKDTree(np.zeros((1, 3))).query(edge, k=1, distance_upper_bound=0.02)
    assert (
        PointGrid(np.zeros((1, 3)), 0.02).any_within(edge, 0.02).tolist()
        == np.isfinite(d).tolist()
        == [
            False,
            True,
            False,
        ]
    )
