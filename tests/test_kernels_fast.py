"""The per-frame path's faster compiled loops give what the plain numpy they replaced gave: the region of
interest's mask and crop, the denoising neighbour counts, RANSAC's counts, the thin test, the view check's
counts and the ICP's normal equations (docs/performance.md). Each reference below is the straightforward
numpy (or Python) form of the same definition."""

from __future__ import annotations

import numpy as np
import pytest

from perception import _kernels as K
from perception import thin
from perception.detect import PreparedTemplate, _distinct, _subsample
from perception.icp import TemplateMatcher, _small_motion
from perception.pipeline import BollardPerception


@pytest.fixture(scope="module")
def bollard_perception() -> BollardPerception:
    return BollardPerception.from_config(None)


def _scan_fields(rng: np.random.Generator, h: int, w: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    xyz = rng.normal(0.0, 1.0, (3, h * w)).astype(np.float32)
    xyz[1] -= 1.0
    xyz[:, rng.random(h * w) < 0.1] = 0.0  # no returns
    xyz[0, rng.random(h * w) < 0.01] = np.nan
    xyz[2, rng.random(h * w) < 0.01] = np.inf
    return xyz[0], xyz[1], xyz[2]


@pytest.mark.parametrize("column_major", [True, False])
@pytest.mark.parametrize("seed", range(3))
def test_roi_mask_and_crop_are_the_numpy_ones(column_major: bool, seed: int) -> None:
    rng = np.random.default_rng(seed)
    h, w = 16, 64
    x, y, z = _scan_fields(rng, h, w)
    shift = rng.integers(0, 20 if seed < 2 else 200, h).astype(np.int64)  # beyond the width too (wraps)
    p0, r_max, min_range = np.array([0.2, -1.0, -0.1]), 0.9, 0.3
    # reference: pixel [r, c] is raw [r, (c - shift[r]) % w]
    raw_c = (np.arange(w)[None, :] - shift[:, None]) % w
    k = raw_c * h + np.arange(h)[:, None] if column_major else np.arange(h)[:, None] * w + raw_c
    px, py, pz = (a.astype(np.float64)[k] for a in (x, y, z))
    with np.errstate(invalid="ignore"):
        rr = px**2 + py**2 + pz**2
        d2 = (px - p0[0]) ** 2 + (py - p0[1]) ** 2 + (pz - p0[2]) ** 2
        expected = (py < 0) & np.isfinite(rr) & (rr >= min_range**2) & (d2 <= r_max**2)
    mask = K.roi_mask(x, y, z, h, w, column_major, shift, p0, r_max, min_range)
    assert expected.any() and np.array_equal(mask, expected)
    start, span = 50, 30  # wraps round column 0
    cols = (start + np.arange(span)) % w
    r_ref, c_ref = np.nonzero(expected[:, cols])
    points, rows, crop_cols = K.roi_gather(mask, x, y, z, column_major, shift, start, span)
    assert np.array_equal(rows, r_ref) and np.array_equal(crop_cols, c_ref)
    kk = k[:, cols][r_ref, c_ref]
    np.testing.assert_array_equal(points, np.column_stack([x[kk], y[kk], z[kk]]).astype(np.float64))


def test_neighbour_count_is_the_image_count() -> None:
    rng = np.random.default_rng(4)
    h, w = 20, 40
    filled = rng.random((h, w)) < 0.7
    rows, cols = np.nonzero(filled)
    points = rng.normal(0.0, 0.05, (len(rows), 3))
    img = np.zeros((h, w, 3))
    img[rows, cols] = points
    expected = np.zeros(len(rows), int)
    for a, (i, j) in enumerate(zip(rows, cols)):
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                u, v = i + di, j + dj
                if (di or dj) and 0 <= u < h and 0 <= v < w and filled[u, v]:
                    expected[a] += np.sum((img[u, v] - img[i, j]) ** 2) <= 0.06**2
    assert 0 < expected.sum() < 8 * len(rows)
    assert np.array_equal(K.neighbour_count(points, rows, cols, (h, w), 0.06), expected)


def test_ransac_counts_are_numpys() -> None:
    rng = np.random.default_rng(5)
    pts = rng.normal(0.0, 1.0, (1500, 3))
    normals = rng.normal(0.0, 1.0, (100, 3))
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    anchors = pts[:100]
    d = np.abs(pts @ normals.T - np.einsum("ij,ij->i", normals, anchors)[None, :])
    expected = (d <= 0.2).sum(axis=0)
    got = K.ransac_plane_counts(pts, np.arange(len(pts)), normals, anchors, 0.2)
    # the compiled sum may round the last bit otherwise: only a point on the band's edge could differ
    edge = (np.abs(d - 0.2) < 1e-12).sum(axis=0)
    assert np.all(np.abs(got - expected) <= edge) and expected.min() > 0
    # on a sample of the points (their indices, repeats allowed): the counts of the gathered sample
    pick = rng.choice(len(pts), 700, replace=False)
    np.testing.assert_array_equal(
        K.ransac_plane_counts(pts, pick, normals, anchors, 0.2),
        K.ransac_plane_counts(pts[pick], np.arange(700), normals, anchors, 0.2),
    )
    with pytest.raises(IndexError, match="outside the 1500 points"):
        K.ransac_plane_counts(pts, np.array([0, 1500]), normals, anchors, 0.2)


def _at(img: np.ndarray, r: int, c: int) -> float:
    h, w = img.shape
    return img[r, c] if 0 <= r < h and 0 <= c < w else -np.inf


def _across(img: np.ndarray, r0: int, c0: int, d: tuple[int, int], k: int, limit: float, open_edge: bool) -> bool:
    """Two or more returns beyond ``limit`` within ``k`` pixels along ``d`` (an open edge counting as one)."""
    h, w = img.shape
    hits = 0
    for j in range(1, k + 1):
        r, c = r0 + j * d[0], c0 + j * d[1]
        hits += _at(img, r, c) > limit or (open_edge and 0 <= c < w and not 0 <= r < h)
    return hits >= 2


def _goes_on(img: np.ndarray, r0: int, c0: int, e: tuple[int, int], d: tuple[int, int], aside: int, tol: float) -> bool:
    """A return within ``tol`` of the pixel's range one or two pixels along ``e``, up to ``aside`` along ``d``."""
    v = img[r0, c0]
    return any(
        abs(_at(img, r0 + j * e[0] + o * d[0], c0 + j * e[1] + o * d[1]) - v) <= tol
        for j in (1, 2)
        for o in range(-aside, aside + 1)
    )


def _thin_reference(
    img: np.ndarray, rows: np.ndarray, cols: np.ndarray, k_ring: int, k_col: int, step: float, tol: float
) -> np.ndarray:
    """(N, 3): the strict test, with the continuation one pixel aside, and that with the image's first and
    last ring open (perception.thin's definitions), pixel by pixel."""
    out = np.zeros((len(rows), 3), bool)
    for i, (r0, c0) in enumerate(zip(rows, cols)):
        limit = img[r0, c0] + step
        for dr, dc, er, ec in thin._DIRS:
            k = k_ring if dc == 0 else (k_col if dr == 0 else min(k_ring, k_col))
            d, back, e, e_back = (dr, dc), (-dr, -dc), (er, ec), (-er, -ec)
            strict = _across(img, r0, c0, d, k, limit, False) and _across(img, r0, c0, back, k, limit, False)
            edge_open = _across(img, r0, c0, d, k, limit, True) and _across(img, r0, c0, back, k, limit, True)
            straight = _goes_on(img, r0, c0, e, d, 0, tol) and _goes_on(img, r0, c0, e_back, d, 0, tol)
            slanted = _goes_on(img, r0, c0, e, d, 1, tol) and _goes_on(img, r0, c0, e_back, d, 1, tol)
            out[i, 0] |= strict and straight
            out[i, 1] |= strict and slanted
            out[i, 2] |= edge_open and slanted
    return out


@pytest.mark.parametrize(("seed", "k_ring", "k_col"), [(0, 4, 5), (1, 4, 5), (2, 4, 5), (3, 9, 11), (4, 3, 3)])
def test_thin_returns_are_the_definitions(seed: int, k_ring: int, k_col: int) -> None:
    """The compiled test (farther returns counted image-wide, the continuation looked for per return)
    against the definitions pixel by pixel; windows narrower and wider than the ropes, and reaching past
    the image's first and last rings."""
    rng = np.random.default_rng(seed)
    h, w = 24, 60
    img = 3.0 + rng.normal(0.0, 0.01, (h, w))
    img[rng.random((h, w)) < 0.05] = -np.inf
    img[:, 20:23] -= 0.5  # a vertical rope, three pixels wide, in front
    img[10:12, :] -= 0.4  # a horizontal one
    for r in range(h):  # a slanted one: a staircase on the grid
        img[r, 40 + r // 3 : 42 + r // 3] -= 0.6
    img[rng.random((h, w)) < 0.03] += 1.0  # far speckle
    rows, cols = np.nonzero(np.isfinite(img))
    got = thin._thin_returns(img, rows, cols, k_ring, k_col, 0.05, 0.035, 2, 2, 1)
    expected = _thin_reference(img, rows, cols, k_ring, k_col, 0.05, 0.035)
    assert expected[:, 0].sum() > 20 and (expected[:, 1] & ~expected[:, 0]).any()
    assert (expected[:, 2] & ~expected[:, 1]).any()
    np.testing.assert_array_equal(got, expected)


@pytest.mark.parametrize(("k_ring", "k_col"), [(2, 3), (3, 4), (4, 6), (6, 5)])
def test_thin_returns_at_the_rings_edges(k_ring: int, k_col: int) -> None:
    """A short rope across the columns on every ring, each in its own columns: near the first and the last
    ring the looks across the rings run off the image, where the edge-open test counts the steps beyond it
    as behind the return and the strict test does not (each ring's distance to the edge, both edges)."""
    h, w = 12, 12 * 8
    img = np.full((h, w), 3.0)
    for r in range(h):
        img[r, 8 * r + 1 : 8 * r + 7] = 2.4  # six pixels of rope on ring r, nearer than the background
    rows, cols = np.nonzero(np.isfinite(img))
    got = thin._thin_returns(img, rows, cols, k_ring, k_col, 0.05, 0.035, 2, 2, 1)
    expected = _thin_reference(img, rows, cols, k_ring, k_col, 0.05, 0.035)
    rope = img[rows, cols] < 3.0
    inner = rope & (cols % 8 >= 2) & (cols % 8 <= 5)  # it goes on both ways along it (not its ends)
    edge_rings = (rows < k_ring) | (rows >= h - k_ring)
    assert expected[inner & ~edge_rings, 0].all()  # away from the edges: thin
    assert (expected[:, 2] & ~expected[:, 1] & rope & edge_rings).any()  # at the edges: only open
    np.testing.assert_array_equal(got, expected)


def _view_reference(
    points_b: np.ndarray,
    normals_b: np.ndarray,
    T: np.ndarray,
    roi: np.ndarray,
    tol: float,
    facing_cos: float,
    inlier: float,
    underside: float,
) -> tuple[int, int, int]:
    R, t = T[:3, :3], T[:3, 3]
    p_l, n_l = (points_b - t) @ R, normals_b @ R
    rng_l = np.linalg.norm(p_l, axis=1)
    u = p_l / rng_l[:, None]
    cos_inc = -np.einsum("ij,ij->i", n_l, u)
    facing = cos_inc >= facing_cos
    r_roi = np.linalg.norm(roi, axis=1)
    u_roi = roi / r_roi[:, None]
    c = u[facing].mean(axis=0)
    c /= np.linalg.norm(c)
    half = np.arccos(np.clip((u[facing] @ c).min(), -1, 1)) + 2 * tol
    near = u_roi @ c >= np.cos(half)
    e1 = np.cross(c, [1.0, 0.0, 0.0] if abs(c[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    d, j = K.nearest_within(u[facing], u_roi[near], tol, e1, np.cross(c, e1))
    has = np.isfinite(d)
    rf, cf = rng_l[facing][has], cos_inc[facing][has]
    diff = r_roi[near][j[has]] - rf
    allow = inlier + rf * d[has] * np.sqrt(np.maximum(1 - cf**2, 0)) / cf
    below = (roi[near][j[has]] @ R.T + t)[:, 1] < underside
    beyond, on = (diff > allow) & below, np.abs(diff) <= allow
    return int(beyond.sum() + on.sum()), int(on.sum()), int(beyond.sum())


def test_view_counts_are_the_numpy_counts(bollard_perception: BollardPerception) -> None:
    prepared: PreparedTemplate = bollard_perception.cad
    points_b, normals_b = prepared.view_model(4000)
    pick = _subsample(prepared.view_index, 4000)
    assert np.array_equal(points_b, prepared.template.points[pick])
    rng = np.random.default_rng(6)
    T = np.eye(4)
    T[:3, 3] = [0.0, 1.4, 0.0]  # the bollard 1.4 m below the lidar
    # returns: the model's own surface seen from the lidar, some beyond it, some clutter
    p_l = points_b - T[:3, 3]
    roi = np.vstack([p_l[::3] * (1 + rng.normal(0, 0.004, (len(p_l[::3]), 1))), p_l[1::7] * 1.2])
    for tol in (0.002, 0.01):
        got = K.view_counts(points_b, normals_b, T, roi, tol, 0.3, 0.01, 0.05)
        expected = _view_reference(points_b, normals_b, T, roi, tol, 0.3, 0.01, 0.05)
        assert expected[1] > 50 and expected[2] > 0
        assert got == expected


def _icp_reference(
    matcher: TemplateMatcher, src: np.ndarray, T0: np.ndarray, max_dist: float, iters: int
) -> np.ndarray:
    T = T0.copy()
    for _ in range(iters):
        p = src @ T[:3, :3].T + T[:3, 3]
        b = matcher.lookup(p)
        q, n = matcher.points_s[b], matcher.normals_s[b]
        ok = np.sum((p - q) ** 2, axis=1) <= max_dist**2
        p, q, n = p[ok], q[ok], n[ok]
        r = np.einsum("ij,ij->i", p - q, n)
        w = np.where(np.abs(r) <= 0.01, 1.0, 0.01 / np.maximum(np.abs(r), 1e-300))
        J = np.hstack([np.cross(p, n), n])
        H = (J * w[:, None]).T @ J + 1e-9 * np.eye(6)
        x = -np.linalg.solve(H, (J * w[:, None]).T @ r)
        T = _small_motion(x) @ T
    return T


def test_icp_steps_are_the_normal_equations(bollard_perception: BollardPerception) -> None:
    matcher = bollard_perception.cad.matcher
    rng = np.random.default_rng(7)
    src = matcher.points[rng.choice(len(matcher.points), 400, replace=False)] + rng.normal(0, 0.002, (400, 3))
    T0 = np.eye(4)
    T0[:3, 3] = [0.01, -0.008, 0.012]
    for iters in (1, 3, 6):
        got = matcher.align(src, T0, 0.05, iters, convergence_m=1e-12)
        np.testing.assert_allclose(got.T, _icp_reference(matcher, src, T0, 0.05, iters), rtol=0, atol=1e-9)
    assert np.linalg.norm(matcher.align(src, T0, 0.05, 15).T[:3, 3]) < 0.003  # and it converges


def test_plane_band_moments_are_numpys() -> None:
    rng = np.random.default_rng(8)
    pts = rng.normal(0.0, 0.5, (3000, 3))
    normal = np.array([0.1, 0.98, -0.05])
    normal /= np.linalg.norm(normal)
    band = np.abs(pts @ normal - 0.1) <= 0.2
    n, m = K.plane_band_moments(pts, normal, 0.1, 0.2)
    q = pts[band]
    assert n == band.sum() > 100
    np.testing.assert_allclose(m[0], q.sum(axis=0), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(m[1:], q.T @ q, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_occupant_line_counts_are_the_distances(seed: int) -> None:
    """RANSAC line hypotheses' inlier counts: points within the width of the line through two of them."""
    rng = np.random.default_rng(seed)
    p = rng.normal(0.0, 0.2, (80, 3))
    p[:30] = np.outer(np.linspace(0, 1, 30), [0.6, 0.2, 0.77]) + rng.normal(0, 0.004, (30, 3))  # a line
    ij = rng.integers(0, len(p), (100, 2))
    ij = ij[ij[:, 0] != ij[:, 1]]
    a, b = p[ij[:, 0]], p[ij[:, 1]]
    u = (b - a) / np.linalg.norm(b - a, axis=1, keepdims=True)
    rel = p[None] - a[:, None]
    dist = np.linalg.norm(rel - np.einsum("hnk,hk->hn", rel, u)[..., None] * u[:, None], axis=2)
    expected = (dist <= 0.01).sum(axis=1)
    counts = K.line_counts(p, ij[:, 0], ij[:, 1], 0.01)
    assert expected.max() >= 25 and np.array_equal(counts, expected)


def test_occupant_plane_sector_counts_and_medians_are_numpys() -> None:
    rng = np.random.default_rng(5)
    p = rng.normal(0.0, 0.2, (120, 3))
    n = rng.normal(0.0, 1.0, (40, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    offsets = rng.normal(0.0, 0.05, 40)
    sectors = rng.integers(0, 16, len(p))
    inl = np.abs(n @ p.T - offsets[:, None]) <= 0.03
    expected = np.zeros((40, 16), np.int64)
    h_idx, pt_idx = np.nonzero(inl)
    np.add.at(expected, (h_idx, sectors[pt_idx]), 1)
    counts = K.plane_sector_counts(n, offsets, p, sectors, 0.03, 16)
    assert expected.sum() > 100 and np.array_equal(counts, expected)
    sectors[sectors == 3] = 4  # an empty sector: NaN
    values = rng.random(len(p))
    med = K.sector_medians(sectors, values, 16)
    ref = [np.median(values[sectors == k]) if (sectors == k).any() else np.nan for k in range(16)]
    np.testing.assert_array_equal(med, ref)


def test_longest_runs_bridge_one_gap_and_wrap_round() -> None:
    rng = np.random.default_rng(6)
    covered = rng.random((300, 16)) < 0.6
    covered[0] = True  # all of it
    covered[1:3] = False
    covered[2, [14, 15, 0, 1, 3]] = True  # across sector 0, bridged at 2: 6
    bridged = covered | (np.roll(covered, 1, axis=1) & np.roll(covered, -1, axis=1))
    ref = []
    for row in bridged:
        best = run = 0
        for c in np.concatenate([row, row]):
            run = run + 1 if c else 0
            best = max(best, run)
        ref.append(min(best, 16))
    runs = K.longest_runs(covered)
    assert runs[:3].tolist() == [16, 0, 6] and np.array_equal(runs, ref)


def test_loop_sector_counts_are_the_tube_distances() -> None:
    rng = np.random.default_rng(7)
    t = np.linspace(0, 2 * np.pi, 90, endpoint=False)
    p = np.column_stack([0.2 * np.cos(t) + 0.05, 0.1 + 0.01 * np.sin(t), 0.2 * np.sin(t)]) + rng.normal(
        0, 0.003, (90, 3)
    )
    p = np.vstack([p, rng.normal(0.0, 0.2, (40, 3))])
    centre = rng.normal(0.0, 0.05, (30, 3))
    centre[0] = [0.05, 0.1, 0.0]
    radius = rng.uniform(0.1, 0.3, 30)
    radius[0] = 0.2
    normal = rng.normal(0.0, 0.2, (30, 3)) + [0.0, 1.0, 0.0]
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    normal[0] = [0.0, 1.0, 0.0]
    u = np.cross(normal, [0.0, 0.0, 1.0])
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(normal, u)
    rel = p[None] - centre[:, None]
    h = np.einsum("hnk,hk->hn", rel, normal)
    flat = rel - h[..., None] * normal[:, None]
    inl = np.hypot(np.linalg.norm(flat, axis=2) - radius[:, None], h) <= 0.01
    ang = np.arctan2(np.einsum("hnk,hk->hn", flat, v), np.einsum("hnk,hk->hn", flat, u))
    sec = np.floor((ang + np.pi) / (2 * np.pi) * 16).astype(np.int64) % 16
    expected = np.zeros((30, 16), np.int64)
    h_idx, pt_idx = np.nonzero(inl)
    np.add.at(expected, (h_idx, sec[h_idx, pt_idx]), 1)
    counts = K.loop_sector_counts(p, centre, radius, normal, u, v, 0.01, 16)
    assert (expected[0] > 0).sum() == 16 and np.array_equal(counts, expected)


def _loop_circles_numpy(
    p: np.ndarray, tri: np.ndarray, min_up: float, min_radius: float, max_radius: float
) -> tuple[np.ndarray, ...]:
    """``perception.occupants.find_loop``'s circles as it had them in numpy (before they were compiled)."""
    from perception.occupants import _cross

    t = p[tri]
    a, b = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    normal = _cross(a, b)
    norm = np.linalg.norm(normal, axis=1)
    ok = norm > 1e-9
    t, a, b, normal, norm = t[ok], a[ok], b[ok], normal[ok], norm[ok]
    normal = normal / norm[:, None]
    normal *= np.where(normal[:, 1] < 0.0, -1.0, 1.0)[:, None]
    w = np.einsum("hk,hk->h", a, a)[:, None] * b - np.einsum("hk,hk->h", b, b)[:, None] * a
    centre = t[:, 0] + _cross(w, _cross(a, b)) / (2.0 * norm**2)[:, None]
    radius = np.linalg.norm(centre - t[:, 0], axis=1)
    keep = (
        (normal[:, 1] >= min_up)
        & (radius > min_radius)
        & (radius <= max_radius)
        & (np.hypot(centre[:, 0], centre[:, 2]) < radius)
    )
    centre, radius, normal = centre[keep], radius[keep], normal[keep]
    u = _cross(normal, np.array([0.0, 0.0, 1.0]))
    u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-12)
    return centre, radius, normal, u, _cross(normal, u)


@pytest.mark.parametrize("seed", range(4))
def test_loop_circles_are_the_numpy_circles_to_the_bit(seed: int) -> None:
    """The round-loop search's circles through three returns: the numpy expressions' values to the last
    bit (the occupied study's eyes unchanged), triples on a line and circles off the post left out."""
    rng = np.random.default_rng(seed)
    kept = 0
    for trial in range(40):
        n = int(rng.integers(3, 300))
        ang, r = rng.uniform(0.0, 2 * np.pi, n), rng.uniform(0.05, 0.4, n)
        p = np.column_stack([r * np.cos(ang), rng.uniform(0.0, 0.3, n), r * np.sin(ang)])
        p += rng.normal(0.0, 0.01, (n, 3))
        if trial % 5 == 0:
            p[: n // 2] = p[0]  # triples through one return twice: no circle
        tri = rng.integers(0, n, (400, 3))
        args = (np.cos(np.radians(30.0)), 0.06, 0.45)
        got, ref = K.loop_circles(p, tri, *args), _loop_circles_numpy(p, tri, *args)
        kept += len(ref[1])
        for g, e in zip(got, ref):
            np.testing.assert_array_equal(g, e)
    assert kept > 1000  # circles that hold the post were made and compared


@pytest.mark.parametrize("seed", range(3))
def test_line_fit_is_the_best_hypothesis_refitted(seed: int) -> None:
    """The lines' RANSAC in one call: the first hypothesis with the most returns within the width, its
    inliers' principal axis through their centroid, the returns within the width of that."""
    rng = np.random.default_rng(seed)
    for _ in range(20):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        k = int(rng.integers(2, 120))
        p = np.vstack(
            [rng.uniform(-0.5, 0.5, (k, 1)) * d + rng.normal(0, 0.004, (k, 3)), rng.uniform(-0.5, 0.5, (60, 3))]
        )
        ij = rng.integers(0, len(p), (200, 2))
        ij = ij[ij[:, 0] != ij[:, 1]]
        width = 0.02
        counts = K.line_counts(p, ij[:, 0], ij[:, 1], width)
        a, b = p[ij[int(np.argmax(counts)), 0]], p[ij[int(np.argmax(counts)), 1]]
        u = (b - a) / np.linalg.norm(b - a)
        first = np.linalg.norm((p - a) - np.outer((p - a) @ u, u), axis=1) <= width
        c = p[first].mean(axis=0)
        axis = np.linalg.svd(p[first] - c)[2][0]
        expected = np.linalg.norm((p - c) - np.outer((p - c) @ axis, axis), axis=1) <= width
        got = K.line_fit(p, ij[:, 0], ij[:, 1], width)
        assert got.sum() >= 2 and np.array_equal(got, expected)


def _smooth_run_reference(med: np.ndarray, max_jump: float) -> tuple[int, np.ndarray]:
    """The run's definition as the occupant step had it in Python (before it was compiled)."""
    k_all = len(med)
    best = run = 0
    members: list[int] = []
    best_members: list[int] = []
    last, gap = np.nan, 0
    for k in list(range(k_all)) * 2:
        if np.isnan(med[k]):
            gap += 1
            if gap > 1:
                run, last, members = 0, np.nan, []
            continue
        if not np.isnan(last) and abs(med[k] - last) <= max_jump * (gap + 1):
            run += gap + 1
            members.append(k)
        else:
            run, members = 1, [k]
        gap, last = 0, med[k]
        if run > best:
            best, best_members = run, list(members)
    held = np.zeros(k_all, bool)
    held[best_members] = True
    if best >= k_all:
        held = ~np.isnan(med)
    return min(best, k_all), held


def test_smooth_run_is_the_python_definition() -> None:
    rng = np.random.default_rng(8)
    cases = [np.full(16, np.nan), np.full(16, 0.2), np.where(np.arange(16) == 5, np.nan, 0.2)]
    for _ in range(300):
        med = rng.uniform(0.15, 0.3, 16)
        med[rng.random(16) < rng.uniform(0.0, 0.6)] = np.nan
        cases.append(med)
    lengths = set()
    for med in cases:
        n, held = K.smooth_run(med, 0.03)
        n_ref, held_ref = _smooth_run_reference(med, 0.03)
        assert n == n_ref and np.array_equal(held, held_ref)
        lengths.add(n)
    assert {0, 16} <= lengths and len(lengths) > 5


def _long_parts_reference(
    tests: np.ndarray, rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int], points: np.ndarray, k: int, e: float
) -> np.ndarray:
    """Each test's returns kept where their 8-connected part holds ``k`` returns over ``e`` [m] (scipy's labels)."""
    from scipy import ndimage

    out = np.zeros(tests.shape, bool)
    for t in range(tests.shape[1]):
        img = np.zeros(shape, bool)
        img[rows[tests[:, t]], cols[tests[:, t]]] = True
        lab, n = ndimage.label(img, structure=np.ones((3, 3)))
        for part in range(1, n + 1):
            mine = tests[:, t] & (lab[rows, cols] == part)
            extent = float(np.linalg.norm(np.ptp(points[mine], axis=0)))
            out[mine, t] = mine.sum() >= k and extent >= e
    return out


@pytest.mark.parametrize("seed", range(3))
def test_long_parts_each_are_the_definition(seed: int) -> None:
    """The thin test's long parts, per test column, also where a column repeats the one before (reused)."""
    rng = np.random.default_rng(seed)
    h, w = 20, 40
    rows, cols = np.nonzero(rng.random((h, w)) < 0.6)
    points = np.column_stack([cols * 0.01, rows * 0.01, rng.normal(2.0, 0.01, len(rows))])
    first = rng.random(len(rows)) < 0.5
    tests = np.column_stack([first, first, first | (rng.random(len(rows)) < 0.3)])  # column 1 repeats column 0
    got = thin._long_parts_each(tests, rows, cols, h, w, points, 6, 0.05)
    expected = _long_parts_reference(tests, rows, cols, (h, w), points, 6, 0.05)
    assert expected[:, 0].any() and not expected[:, 0].all() and (expected[:, 2] & ~expected[:, 0]).any()
    np.testing.assert_array_equal(got, expected)


def test_row_norms_are_numpys_to_the_bit() -> None:
    p = np.random.default_rng(7).normal(0.0, 2.0, (5000, 3))
    p[::97] = 0.0
    np.testing.assert_array_equal(K.row_norms(p), np.linalg.norm(p, axis=1))


def test_select_pixels_is_boolean_indexing() -> None:
    rng = np.random.default_rng(8)
    points, rows, cols = rng.normal(size=(300, 3)), rng.integers(0, 64, 300), rng.integers(0, 200, 300)
    keep = rng.random(300) < 0.4
    got = K.select_pixels(points, rows, cols, keep)
    for a, b in zip(got, (points[keep], rows[keep], cols[keep])):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="300 points, 300 rows, 300 columns and 299 flags"):
        K.select_pixels(points, rows, cols, keep[:-1])


def test_free_space_counts_are_the_definition() -> None:
    """Above the head within its radius, and in the ring around it between the underside and the band's top."""
    rng = np.random.default_rng(9)
    points = rng.uniform(-0.6, 0.6, (4000, 3))
    skip = rng.random(4000) < 0.2
    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    T[:3, 3] = (0.05, 0.1, -0.02)
    p_b = points[~skip] @ T[:3, :3].T + T[:3, 3]
    r = np.hypot(p_b[:, 0] - 0.01, p_b[:, 2] + 0.02)
    above = int(((p_b[:, 1] > 0.3) & (r < 0.15)).sum())
    ring = int(((p_b[:, 1] > 0.1) & (p_b[:, 1] <= 0.25) & (r > 0.2) & (r < 0.35)).sum())
    assert above > 10 and ring > 10
    assert K.free_space_counts(points, skip, T, (0.01, -0.02), 0.15, 0.3, 0.1, 0.25, (0.2, 0.35)) == (above, ring)
    with pytest.raises(ValueError, match="4000 points but 3999 flags"):
        K.free_space_counts(points, skip[1:], T, (0.01, -0.02), 0.15, 0.3, 0.1, 0.25, (0.2, 0.35))


def test_the_median_and_the_trims_percentile_are_numpys_to_the_bit() -> None:
    from perception.quantiles import median

    rng = np.random.default_rng(10)
    for n in (1, 2, 3, 20, 21, 999, 4000):
        for a in (rng.normal(0.0, 0.3, n), np.round(rng.normal(0.0, 0.3, n), 2)):  # ties too
            assert median(a) == np.median(a), n
            # the head candidates' trim (compiled): a part's returns at least its 95th percentile less a depth
            part = rng.integers(1, 4, n)
            index = rng.permutation(n)
            h = np.zeros(n)
            h[index] = a
            for k in (1, 2, 3):
                if (part == k).any():
                    limit = np.percentile(a[part == k], 95.0) - 0.1
                    want = index[(part == k) & (a >= limit)]
                    np.testing.assert_array_equal(K.part_below_top(h, index, part, k, 0.1), want)
    with pytest.raises(ValueError, match="one or more"):
        median(np.zeros(0))
    with pytest.raises(ValueError, match="one or more"):
        median(np.zeros((2, 2)))


@pytest.mark.parametrize("column_major", [True, False])
def test_crop_ranges_are_the_numpy_ones(column_major: bool) -> None:
    """The thin test's range image: pixel [r, c] of the crop is raw [r, (start + c - shift[r]) % w], -inf if empty."""
    rng = np.random.default_rng(11)
    h, w = 16, 64
    x, y, z = _scan_fields(rng, h, w)
    x, z = np.nan_to_num(x), np.nan_to_num(z, posinf=0.0)
    shift = rng.integers(0, 200, h).astype(np.int64)
    start, span = 50, 30
    raw_c = (start + np.arange(span)[None, :] - shift[:, None]) % w
    k = raw_c * h + np.arange(h)[:, None] if column_major else np.arange(h)[:, None] * w + raw_c
    xk, yk, zk = x[k], y[k], z[k]
    r = np.sqrt(xk * xk + yk * yk + zk * zk).astype(np.float64)  # in the fields' float32, as compiled
    expected = np.where(r > 0.0, r, -np.inf)
    assert np.isinf(expected).any()
    np.testing.assert_array_equal(thin._crop_ranges(x, y, z, h, w, column_major, shift, start, span), expected)


def test_occupants_cross_is_numpys() -> None:
    """Row-wise, one side a single 3-vector, or both: ``np.cross`` to the bit."""
    from perception.occupants import _cross

    rng = np.random.default_rng(12)
    a, b, v = rng.normal(size=(50, 3)), rng.normal(size=(50, 3)), np.array([0.0, 0.0, 1.0])
    for x, y in ((a, b), (a, v), (v, a), (v, 2.0 * v + 1.0)):
        got = _cross(x, y)
        assert got.shape == np.cross(x, y).shape
        np.testing.assert_array_equal(got, np.cross(x, y))


@pytest.mark.parametrize("seed", range(3))
def test_yaw_starts_are_the_per_yaw_frames(seed: int) -> None:
    # reference: the yaw search's starts as they were built, one numpy frame per yaw
    rng = np.random.default_rng(seed)
    up = rng.normal(size=3)
    up[1] = abs(up[1]) + 2.0
    up /= np.linalg.norm(up)
    ref_axis = np.cross(up, [0.0, 0.0, 1.0])
    ref_axis /= np.linalg.norm(ref_axis)
    side = np.cross(up, ref_axis)
    c_tpl, c_scan = rng.normal(size=3), rng.normal(size=3)
    k = 8
    got = K.yaw_starts(up, ref_axis, side, c_tpl, c_scan, k)
    assert got.shape == (k, 4, 4)
    for m, yaw in enumerate(np.linspace(0.0, 2 * np.pi, k, endpoint=False)):
        a = np.cos(yaw) * ref_axis + np.sin(yaw) * side
        x = a - (a @ up) * up
        x /= np.linalg.norm(x)
        R_lidar_bollard = np.column_stack([x, up, np.cross(x, up)])
        T0 = np.eye(4)
        T0[:3, :3] = R_lidar_bollard.T
        T0[:3, 3] = c_tpl - R_lidar_bollard.T @ c_scan
        np.testing.assert_allclose(got[m], T0, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="at least one start"):
        K.yaw_starts(up, ref_axis, side, c_tpl, c_scan, 0)


def test_distinct_poses_are_the_pairwise_definition() -> None:
    rng = np.random.default_rng(4)
    base = [_small_motion(rng.normal(0.0, 0.3, 6)) for _ in range(4)]
    Ts = np.array([b @ _small_motion(rng.normal(0.0, 0.004, 6)) for b in base for _ in range(3)])
    Ts = Ts[rng.permutation(len(Ts))]
    t, R = Ts[:, :3, 3], Ts[:, :3, :3].reshape(len(Ts), 9)
    same = (np.linalg.norm(t[:, None] - t[None], axis=-1) <= 0.01) & (np.abs(R[:, None] - R[None]).max(-1) <= 0.05)
    kept: list[int] = []
    for i in range(len(Ts)):
        if not any(same[i, k] for k in kept):
            kept.append(i)
    assert 4 <= len(kept) < len(Ts)  # near poses are merged, far ones kept
    assert K.distinct_poses(Ts, 0.01, 0.05).tolist() == kept
    assert K.distinct_poses(Ts[:0], 0.01, 0.05).tolist() == []
    assert _distinct([]) == []


@pytest.mark.parametrize("n_points", [1, 2, 3, 199, 200, 201, 600, 1999, 12345])
def test_subsample_is_linspaces_pick(n_points: int) -> None:
    points = np.random.default_rng(n_points).normal(size=(n_points, 3))  # rows of coordinates: compiled
    ids = np.arange(n_points) * 7  # any other array: numpy
    for n in (0, 1, 2, 3, 150, 200, 600):
        for a in (points, ids):
            want = a if n_points <= n else a[np.linspace(0, n_points - 1, n).astype(np.int64)]
            np.testing.assert_array_equal(_subsample(a, n), want)


@pytest.mark.parametrize("seed", [0, 1, 7, 2**40])
def test_seeded_generator_is_default_rngs_stream(seed: int) -> None:
    from perception.seeded import generator

    a, b = generator(seed), np.random.default_rng(seed)
    np.testing.assert_array_equal(a.integers(0, 1000, 50), b.integers(0, 1000, 50))
    np.testing.assert_array_equal(a.choice(5000, 300, replace=False), b.choice(5000, 300, replace=False))
    np.testing.assert_array_equal(generator(seed).random(5), np.random.default_rng(seed).random(5))  # fresh each call


def test_plane_hypotheses_are_the_numpy_normals() -> None:
    # reference: the RANSAC hypotheses' normals as numpy made them (cross product, unit, towards +y, tilt gate)
    rng = np.random.default_rng(5)
    tri = rng.normal(size=(400, 3, 3))
    tri[:5, 2] = tri[:5, 1]  # collinear triples: no normal
    tri[5:10, :, 1] = 0.0  # horizontal planes: normal along y exactly
    min_up = np.cos(np.radians(30.0))
    a, b = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    n = np.cross(a, b)
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-9
    n = n[ok] / norm[ok, None]
    n *= np.sign(n[:, 1])[:, None] + (n[:, 1] == 0)[:, None]
    up = n[:, 1] >= min_up
    n, p0 = n[up], tri[ok][up, 0]
    got_n, got_p0, got_offsets = K.plane_hypotheses(tri, min_up)
    assert 10 < len(n) < 400
    np.testing.assert_array_equal(got_n, n)
    np.testing.assert_array_equal(got_p0, p0)
    np.testing.assert_allclose(got_offsets, np.einsum("ij,ij->i", n, p0), rtol=0, atol=1e-15)


def test_a_template_too_big_for_the_lookup_table_is_refused() -> None:
    from perception.errors import TemplateError
    from perception.icp import MAX_TEMPLATE_POINTS

    assert MAX_TEMPLATE_POINTS == 65_534
    points = np.zeros((MAX_TEMPLATE_POINTS + 1, 3))
    with pytest.raises(TemplateError, match="65535 points is more than the ICP's lookup table indexes"):
        TemplateMatcher(points, np.tile([0.0, 1.0, 0.0], (len(points), 1)))


def test_rigid_inverse_is_linalgs_for_a_rotation() -> None:
    from scipy.spatial.transform import Rotation

    from perception.rigid import inverse

    for k in range(20):
        T = np.eye(4)
        T[:3, :3] = Rotation.random(random_state=k).as_matrix()
        T[:3, 3] = np.random.default_rng(k).uniform(-3.0, 3.0, 3)
        T_inv = inverse(T)
        np.testing.assert_allclose(T_inv, np.linalg.inv(T), rtol=0, atol=1e-14)
        np.testing.assert_allclose(T_inv @ T, np.eye(4), rtol=0, atol=1e-14)
        assert T_inv[3].tolist() == [0.0, 0.0, 0.0, 1.0]
    T_before = T.copy()
    inverse(T)[:3, 3] = 99.0  # the result is a new array: the input is untouched
    np.testing.assert_array_equal(T, T_before)


def test_mean_rows_and_share_are_numpys_to_the_bit() -> None:
    from perception.quantiles import mean_rows, share

    rng = np.random.default_rng(3)
    for n in (1, 2, 3, 7, 150, 601, 4097):
        a = rng.normal(size=(n, 3)) * 10.0 ** rng.integers(-3, 3)
        np.testing.assert_array_equal(mean_rows(a), a.mean(axis=0))
        r = rng.normal(size=n)
        assert mean_rows(r**2) == np.mean(r**2)
        mask = rng.random(n) < 0.37
        assert share(mask) == float(mask.mean())
    assert np.isnan(share(np.zeros(0, bool)))
    with pytest.raises(ValueError, match="no values"):
        mean_rows(np.zeros((0, 3)))


@pytest.mark.parametrize("shift", [(18, 12, 6, 0), (0,), (3, 1, 4, 1, 5)])
def test_ring_shifts_cycle_as_numpys_resize(shift: tuple[int, ...]) -> None:
    from perception.scan import ring_shifts

    for h in (1, 16, 64, 128):
        got = ring_shifts(shift, h)
        np.testing.assert_array_equal(got, np.resize(np.asarray(shift, np.int64), h))
        assert got.dtype == np.int64 and got.flags.writeable
        got[:] = -1  # a copy: the next call is not changed
        assert ring_shifts(shift, h).min() >= 0


def test_scatter_eigen_is_the_svd_of_the_centred_points() -> None:
    from perception._kernels import scatter_eigen

    rng = np.random.default_rng(11)
    for n, spread in (
        (3, (1.0, 1.0, 1.0)),
        (50, (0.3, 0.05, 0.001)),
        (700, (0.2, 0.2, 0.002)),
        (90, (1.0, 0.01, 0.01)),
    ):
        q = rng.normal(size=(n, 3)) * spread @ np.linalg.qr(rng.normal(size=(3, 3)))[0]
        d = q - q.mean(axis=0)
        w, V = scatter_eigen(d)
        s, vt = np.linalg.svd(d, full_matrices=False)[1:]
        np.testing.assert_allclose(np.sqrt(np.maximum(w, 0.0)), s[::-1], rtol=1e-9, atol=1e-12)
        assert (np.diff(w) >= 0.0).all()
        for k in range(3):  # each eigenvector is the singular vector, up to its sign
            np.testing.assert_allclose(abs(V[:, k] @ vt[2 - k]), 1.0, atol=1e-9)
        np.testing.assert_allclose(V.T @ V, np.eye(3), atol=1e-12)


def test_beam_medians_are_the_median_chords_of_the_neighbour_pairs() -> None:
    from perception._kernels import beam_medians

    rng = np.random.default_rng(4)
    h, w = 12, 40
    for fill in (0.0, 0.05, 0.6, 1.0):
        keep = rng.random((h, w)) < fill
        rows, cols = np.nonzero(keep)  # raster order, as an ROI
        points = rng.normal(size=(len(rows), 3)) + np.array([0.0, -1.4, 0.0])
        ids = np.full((h, w), -1)
        ids[rows, cols] = np.arange(len(rows))
        for max_pairs in (7, 500):
            got = beam_medians(points, rows, cols, (h, w), max_pairs)
            # the returns in another order, or a pixel held twice (its last return counts, as the image
            # keeps it): the same pairs, walked in raster order all the same
            shuffled = rng.permutation(len(rows))
            assert beam_medians(points[shuffled], rows[shuffled], cols[shuffled], (h, w), max_pairs) == got
            if len(rows):
                twice = np.concatenate([[len(rows) // 2], np.arange(len(rows))])  # the first one is overwritten
                decoy = points[twice].copy()
                decoy[0] = -decoy[0]  # a direction of its own: counted, it would move the medians
                assert beam_medians(decoy, rows[twice], cols[twice], (h, w), max_pairs) == got
            for k, (d_row, d_col) in enumerate(((1, 0), (0, 1))):
                a, b = ids[d_row:, d_col:], ids[: h - d_row, : w - d_col]
                both = (a >= 0) & (b >= 0)
                pa, pb = a[both], b[both]  # row-major order of the pairs
                if len(pa) > max_pairs:
                    pick = np.linspace(0, len(pa) - 1, max_pairs).astype(np.int64)
                    pa, pb = pa[pick], pb[pick]
                u = points / np.linalg.norm(points, axis=1, keepdims=True)
                chords = np.linalg.norm(u[pa] - u[pb], axis=1)
                assert got[2 * k + 1] == len(chords)
                if len(chords):
                    np.testing.assert_allclose(got[2 * k], np.median(chords), rtol=1e-15)
                else:
                    assert got[2 * k] == 0.0


def test_column_span_is_the_numpy_one() -> None:
    from perception._kernels import column_span

    def reference(mask: np.ndarray) -> tuple[int, int]:
        cols = np.flatnonzero(mask.any(axis=0))
        if len(cols) == 0:
            return 0, 0
        gaps = np.diff(np.concatenate([cols, [cols[0] + mask.shape[1]]]))
        return int(cols[(np.argmax(gaps) + 1) % len(cols)]), mask.shape[1] - int(gaps.max()) + 1

    rng = np.random.default_rng(8)
    w = 64
    cases = [np.zeros((4, w), bool)]
    for cols in ([0], [w - 1], [0, w - 1], [3, 10, 40], [5, 6, 7, 37, 38, 39], list(range(w)), [0, 32]):
        m = np.zeros((4, w), bool)
        m[rng.integers(0, 4, len(cols)), cols] = True
        cases.append(m)
    cases += [rng.random((4, w)) < p for p in (0.01, 0.03, 0.1, 0.5) for _ in range(20)]
    for m in cases:
        assert column_span(m) == reference(m), np.flatnonzero(m.any(axis=0))


def _head_candidates_numpy(roi, plane, prepared, config) -> list[np.ndarray]:  # noqa: ANN001 (the reference)
    """``perception.detect.head_candidates`` as numpy (and the image labelling) wrote it (one part heads)."""
    from scipy import ndimage

    tol = config.segment.height_tolerance_m
    h = roi.points @ plane.normal - plane.offset
    band = (h >= prepared.band_low - tol) & (h <= prepared.band_high + tol)
    if not band.any():
        return []
    img = np.zeros(roi.shape, bool)
    img[roi.rows[band], roi.cols[band]] = True
    labels, n = ndimage.label(img, structure=np.ones((3, 3)))
    lab = labels[roi.rows[band], roi.cols[band]]
    pts, hb = roi.points[band], h[band]
    sizes = np.bincount(lab, minlength=n + 1)
    out = []
    for k in np.argsort(sizes[1:])[::-1] + 1:
        if sizes[k] < config.segment.min_points:
            break
        hk = hb[lab == k]
        keep = hk >= np.percentile(hk, 95.0) - (prepared.band_high - prepared.band_low)
        if keep.sum() >= config.segment.min_points:
            out.append(pts[lab == k][keep])
    return out


@pytest.mark.parametrize("scan_name", ["point_cloud_0", "point_cloud_54", "point_cloud_99"])
def test_head_candidates_are_the_numpy_ones(bollard_perception: BollardPerception, scan_name: str) -> None:
    import dataclasses
    from pathlib import Path

    from perception.detect import Plane, denoise, head_candidates, iter_support_planes, region_of_interest
    from perception.io import read_pcd

    data = Path(__file__).resolve().parents[1] / "data"
    bp = BollardPerception.from_config(bollard_perception.config, calibration=data / "templates" / "calibration_99.npz")
    config = bp.config
    scan = read_pcd(data / "scans" / f"{scan_name}.pcd")
    roi = denoise(region_of_interest(scan, config), config)
    planes = list(iter_support_planes(roi.points, config, np.random.default_rng(0), 3))
    rng = np.random.default_rng(1)
    for _ in range(6):  # tilted and shifted planes too: other bands, other parts
        tilt = planes[0].normal + rng.normal(0.0, 0.05, 3)
        planes.append(Plane(tilt / np.linalg.norm(tilt), planes[0].offset + rng.normal(0.0, 0.05), 0.0))
    assert bp.calibration is not None
    for prepared in (bp.cad, bp.calibration):
        for plane in planes:
            for min_points in (config.segment.min_points, 5):
                cfg = dataclasses.replace(config, segment=dataclasses.replace(config.segment, min_points=min_points))
                got, want = (
                    head_candidates(roi, plane, prepared, cfg),
                    _head_candidates_numpy(roi, plane, prepared, cfg),
                )
                assert len(got) == len(want)
                for a, b in zip(got, want):
                    np.testing.assert_array_equal(a, b)


def test_the_template_rows_are_cache_lines_and_align_alike() -> None:
    from perception.icp import _cache_line_rows

    rng = np.random.default_rng(2)
    rows = rng.normal(size=(1001, 6))
    packed = _cache_line_rows(rows)
    assert packed.shape == (1001, 8) and packed.flags.c_contiguous and packed.ctypes.data % 64 == 0
    np.testing.assert_array_equal(packed[:, :6], rows)
    assert not packed[:, 6:].any()
    # the ICP on the padded rows is the ICP on the plain ones, to the bit
    pts = rng.normal(size=(400, 3)) * [0.1, 0.01, 0.1]
    normals = np.tile([0.0, 1.0, 0.0], (400, 1))
    matcher = TemplateMatcher(pts, normals)
    src = pts[::3] + [0.003, 0.002, -0.004]
    T0 = np.eye(4)
    plain = np.ascontiguousarray(matcher.packed[:, :6])
    args = (matcher.lut, matcher.origin, 1.0 / matcher.cell_m, matcher.dims, matcher.strides, 0.03, 10, 0.01, 1e-4)
    a = K.icp_align(src, T0, matcher.packed, *args)
    b = K.icp_align(src, T0, plain, *args)
    np.testing.assert_array_equal(a[0], b[0])
    assert a[1:] == b[1:]


def test_the_compiled_lookup_is_the_matchers_numpy_one() -> None:
    # every point's cell as numpy finds it (truncate, clamp to the grid), on and far off the grid
    rng = np.random.default_rng(6)
    pts = rng.normal(size=(300, 3)) * [0.1, 0.02, 0.1]
    matcher = TemplateMatcher(pts, np.tile([0.0, 1.0, 0.0], (300, 1)))
    lo, hi = matcher.origin, matcher.origin + matcher.dims * matcher.cell_m
    queries = np.vstack(
        [
            rng.uniform(lo - 0.05, hi + 0.05, (4000, 3)),  # inside, beside and beyond every face
            rng.uniform(-50.0, 50.0, (500, 3)),  # far away
            lo + rng.integers(-3, 4, (500, 3)) * matcher.cell_m,  # on cell boundaries near the corner
            pts[:200],
        ]
    )
    _, _, idx = matcher.residuals(queries, np.eye(4), 10.0)
    want = np.minimum(matcher.lookup(queries), len(pts) - 1)  # the residuals clamp the sentinel the same way
    np.testing.assert_array_equal(idx, want)
