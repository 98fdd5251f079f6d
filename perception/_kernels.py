"""Compiled inner loops of the per-frame path (numba): point-to-plane ICP against a voxel lookup table.

Kept tiny and free of policy: :mod:`perception.icp` owns the data structures and the meaning.

Each public kernel is a thin Python entry that converts its arguments to the one set of types it is
compiled for (coordinates float32 or float64, indices int64, scalars float/int), so no input (a PCD
with integer or double x/y/z, an integer in a configuration) makes numba compile and cache a new
specialisation. The compiled code is cached outside the package tree, in :func:`kernel_cache_dir`.
"""

from __future__ import annotations

import numpy as np

from perception._compile import kernel, kernel_cache_dir

__all__ = ["LUT_DTYPE", "kernel_cache_dir"]  # numba's cache folder (tests and tools read it here)

# The ICP's voxel lookup tables hold template row indices as 16-bit unsigned integers: a table of the CAD
# head (about a million cells) is 1.7 MB, not 3.4 MB, and a frame's first registrations, which find it
# out of the cache, wait on half as much memory (6-7 % of a frame). Templates are limited to 65,534
# points (:class:`perception.icp.TemplateMatcher` refuses more); the bundled ones have 669 and 3,745.
LUT_DTYPE = np.uint16


@kernel()
def _rodrigues(x: np.ndarray, T: np.ndarray, K: np.ndarray) -> None:
    """``T`` (4x4, written) the transform of the small motion ``x = (rx, ry, rz, tx, ty, tz)`` (exact
    rotation, Rodrigues), written out by elements: no BLAS, so the kernels compile ahead of time without
    scipy. ``K`` (3x3) is scratch: the ICP's iterations reuse their buffers (an array made in a compiled
    loop is an allocation, several a Gauss-Newton step: about half of its fixed cost)."""
    th = np.sqrt(x[0] ** 2 + x[1] ** 2 + x[2] ** 2)
    K[0, 0], K[0, 1], K[0, 2] = 0.0, -x[2], x[1]
    K[1, 0], K[1, 1], K[1, 2] = x[2], 0.0, -x[0]
    K[2, 0], K[2, 1], K[2, 2] = -x[1], x[0], 0.0
    a = 1.0 if th < 1e-12 else np.sin(th) / th
    b = 0.0 if th < 1e-12 else (1.0 - np.cos(th)) / th**2
    for i in range(3):
        for j in range(3):
            kk = K[i, 0] * K[0, j] + K[i, 1] * K[1, j] + K[i, 2] * K[2, j]
            T[i, j] = (1.0 if i == j else 0.0) + a * K[i, j] + b * kk
        T[i, 3] = x[3 + i]
    T[3, 0], T[3, 1], T[3, 2], T[3, 3] = 0.0, 0.0, 0.0, 1.0


@kernel()
def _compose(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> None:
    """``C = A @ B`` of two 4x4 transforms, by elements (no BLAS); ``C`` is neither of them."""
    for i in range(4):
        for j in range(4):
            C[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j] + A[i, 3] * B[3, j]


@kernel()
def _solve_spd(H: np.ndarray, g: np.ndarray, L: np.ndarray, y: np.ndarray, x: np.ndarray) -> None:
    """``x = H^-1 g`` (written) for a symmetric positive definite ``H`` (Cholesky, by elements: no LAPACK).
    ``L`` (n x n) and ``y`` (n) are scratch; every entry of ``L`` read is written first (its lower triangle,
    row by row)."""
    n = g.shape[0]
    for i in range(n):
        for j in range(i + 1):
            s = H[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = np.sqrt(max(s, 1e-300)) if i == j else s / L[j, j]
    for i in range(n):
        s = g[i]
        for k in range(i):
            s -= L[i, k] * y[k]
        y[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]


@kernel()
def _jacobi3(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigen-decomposition of a symmetric 3x3 ``A`` by cyclic Jacobi rotations to machine precision, by
    elements (no LAPACK): ``(eigenvalues (3,), eigenvectors as the columns of V (3, 3))``, unsorted."""
    a = A.copy()
    V = np.eye(3)
    for _ in range(50):
        off = a[0, 1] ** 2 + a[0, 2] ** 2 + a[1, 2] ** 2
        if off <= 1e-30 * (a[0, 0] ** 2 + a[1, 1] ** 2 + a[2, 2] ** 2) or off == 0.0:
            break
        for p in range(2):
            for q in range(p + 1, 3):
                if a[p, q] == 0.0:
                    continue
                theta = (a[q, q] - a[p, p]) / (2.0 * a[p, q])
                t = (1.0 if theta >= 0.0 else -1.0) / (abs(theta) + np.sqrt(theta * theta + 1.0))
                c = 1.0 / np.sqrt(t * t + 1.0)
                s = t * c
                for k in range(3):  # columns p, q of a
                    akp, akq = a[k, p], a[k, q]
                    a[k, p], a[k, q] = c * akp - s * akq, s * akp + c * akq
                for k in range(3):  # rows p, q
                    apk, aqk = a[p, k], a[q, k]
                    a[p, k], a[q, k] = c * apk - s * aqk, s * apk + c * aqk
                for k in range(3):
                    vkp, vkq = V[k, p], V[k, q]
                    V[k, p], V[k, q] = c * vkp - s * vkq, s * vkp + c * vkq
    w = np.empty(3)
    for k in range(3):
        w[k] = a[k, k]
    return w, V


@kernel()
def _smallest_eigenvector(A: np.ndarray) -> np.ndarray:
    """Unit eigenvector of the smallest eigenvalue of a symmetric 3x3 ``A`` (:func:`_jacobi3`)."""
    w, V = _jacobi3(A)
    i = 0
    for k in range(1, 3):
        if w[k] < w[i]:
            i = k
    v = V[:, i].copy()
    return v / np.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)


@kernel()
def _scatter_eigen(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The scatter matrix ``d^T d`` of the (centred) rows ``d`` (n, 3) [m], decomposed (:func:`_jacobi3`):
    ``(eigenvalues ascending [m^2], unit eigenvectors as the columns of V in that order)``. Its eigenvalues
    are the squared singular values of ``d``, its eigenvectors ``d``'s right singular vectors (up to sign):
    what ``np.linalg.svd(d)`` gives, without LAPACK's set-up (100-150 us a call in a frame)."""
    S = np.zeros((3, 3))
    for i in range(d.shape[0]):
        x, y, z = d[i, 0], d[i, 1], d[i, 2]
        S[0, 0] += x * x
        S[0, 1] += x * y
        S[0, 2] += x * z
        S[1, 1] += y * y
        S[1, 2] += y * z
        S[2, 2] += z * z
    S[1, 0], S[2, 0], S[2, 1] = S[0, 1], S[0, 2], S[1, 2]
    w, V = _jacobi3(S)
    order = np.argsort(w)
    w_sorted = np.empty(3)
    V_sorted = np.empty((3, 3))
    for k in range(3):
        w_sorted[k] = w[order[k]]
        v = V[:, order[k]]
        norm = np.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)
        for j in range(3):
            V_sorted[j, k] = v[j] / norm
    return w_sorted, V_sorted


def scatter_eigen(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """See :func:`_scatter_eigen` (``d`` (n, 3) as float64)."""
    return _scatter_eigen(_f64(d))


@kernel()
def _median_chord(
    ids: np.ndarray, points: np.ndarray, rows: np.ndarray, cols: np.ndarray, d_row: int, d_col: int, max_pairs: int
) -> tuple[float, int]:
    """``(the median, how many)`` of :func:`_neighbour_angles`'s chords (0 with none): ``np.median``'s, the
    middle value or the mean of the two middle ones."""
    chords = np.sort(_neighbour_angles(ids, points, rows, cols, d_row, d_col, max_pairs))
    n = len(chords)
    m = n // 2
    if n == 0:
        return 0.0, 0
    if n % 2:
        return chords[m], n
    return (chords[m - 1] + chords[m]) / 2.0, n


@kernel()
def _beam_medians(
    points: np.ndarray, rows: np.ndarray, cols: np.ndarray, h: int, w: int, max_pairs: int
) -> tuple[float, int, float, int]:
    """The median chord between the unit directions of neighbouring returns (:func:`_median_chord`) of the
    returns ``points`` [m] at pixels ``rows``, ``cols`` of an ``h x w`` crop: ``(ring median, ring pairs,
    column median, column pairs)``. The pairs are walked from the returns (an ROI holds a third to two
    thirds of its crop's pixels), in raster order of their pixels: an ROI's own order, sorted when not."""
    n = points.shape[0]
    ids = np.full((h, w), -1, dtype=np.int32)  # 4 bytes a pixel: half the lines a cold call fetches
    for i in range(n):
        ids[rows[i], cols[i]] = i
    raster = True  # strictly increasing pixels: the returns' own order is the image's
    for i in range(1, n):
        if rows[i] * w + cols[i] <= rows[i - 1] * w + cols[i - 1]:
            raster = False
            break
    if not raster:  # each pixel once (its return the last one written there), in raster order
        order = np.argsort(rows * w + cols, kind="mergesort")
        m = 0
        for i in order:
            if ids[rows[i], cols[i]] == i:
                order[m] = i
                m += 1
        order = order[:m]
        points, rows, cols = points[order], rows[order], cols[order]
        for i in range(m):
            ids[rows[i], cols[i]] = i
    medians = np.zeros(2)
    pairs = np.zeros(2, dtype=np.int64)
    for k in range(2):  # ring neighbours (one row on), then column neighbours (one column on)
        medians[k], pairs[k] = _median_chord(ids, points, rows, cols, 1 - k, k, max_pairs)
    return medians[0], pairs[0], medians[1], pairs[1]


def beam_medians(
    points: np.ndarray, rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int], max_pairs: int
) -> tuple[float, int, float, int]:
    """See :func:`_beam_medians` (points [m] as float64, pixels as int64 on a ``shape`` crop)."""
    return _beam_medians(_f64(points), _i64(rows), _i64(cols), int(shape[0]), int(shape[1]), int(max_pairs))


# The ICP kernels may reassociate and contract floating-point sums (so the normal equations' 27 sums
# vectorise), never assume away NaN or infinity: results differ from strict order in the last bits only.
_SUMS = {"reassoc", "contract", "nsz", "arcp"}


@kernel(fastmath=_SUMS)
def _move_and_look_up(
    src: np.ndarray,
    T: np.ndarray,
    lut: np.ndarray,
    origin: np.ndarray,
    inv_cell: float,
    dims: np.ndarray,
    strides: np.ndarray,
    moved: np.ndarray,
    owner: np.ndarray,
) -> None:
    """``moved[a] = T @ src[a]`` [m] and ``owner[a]`` (uint32) its cell's template row in the lookup table
    (the far sentinel off the grid). A pass of independent loads on its own: the memory system fetches many
    table entries at once, where a loop that waits for each before its arithmetic fetches one at a time.
    The cell's index is unsigned arithmetic (the clamped cell is never negative), and so is ``owner``: an
    index numba cannot know is non-negative keeps Python's negative-index wrap on every table and row
    read (a compare and a select per lane; the alignments 0.75-0.90 of their time without it)."""
    ox, oy, oz = origin[0], origin[1], origin[2]
    d0, d1, d2 = dims[0] - 1, dims[1] - 1, dims[2] - 1
    s0, s1, s2 = np.uint64(strides[0]), np.uint64(strides[1]), np.uint64(strides[2])
    r00, r01, r02, t0 = T[0, 0], T[0, 1], T[0, 2], T[0, 3]
    r10, r11, r12, t1 = T[1, 0], T[1, 1], T[1, 2], T[1, 3]
    r20, r21, r22, t2 = T[2, 0], T[2, 1], T[2, 2], T[2, 3]
    for a in range(src.shape[0]):
        sx, sy, sz = src[a, 0], src[a, 1], src[a, 2]
        px = r00 * sx + r01 * sy + r02 * sz + t0
        py = r10 * sx + r11 * sy + r12 * sz + t1
        pz = r20 * sx + r21 * sy + r22 * sz + t2
        i = min(max(int((px - ox) * inv_cell), 0), d0)
        j = min(max(int((py - oy) * inv_cell), 0), d1)
        k = min(max(int((pz - oz) * inv_cell), 0), d2)
        owner[a] = lut[np.uint64(i) * s0 + np.uint64(j) * s1 + np.uint64(k) * s2]
        moved[a, 0], moved[a, 1], moved[a, 2] = px, py, pz


@kernel(fastmath=_SUMS)
def _icp_packed(
    src: np.ndarray,
    T0: np.ndarray,
    packed: np.ndarray,
    lut: np.ndarray,
    origin: np.ndarray,
    inv_cell: float,
    dims: np.ndarray,
    strides: np.ndarray,
    max_dist: float,
    iterations: int,
    huber: float,
    convergence: float,
) -> tuple[np.ndarray, int, int, float]:
    """Gauss-Newton point-to-plane ICP with a Huber kernel [m], then its score at the result, in one call.

    The nearest template point of a moved source point is the voxel lookup table's entry for its cell;
    pairs farther than ``max_dist`` [m] are left out. The template is one ``(N + 1, 8)`` array of rows
    ``x y z nx ny nz`` and two of padding, aligned (a looked-up neighbour is one cache line, not two), and
    the normal equations are summed in scalars (registers), not a 6x6 array. Each iteration first moves every source point and
    looks its neighbour up (:func:`_move_and_look_up`), then sums: about twice as fast as one loop doing
    both. The sums have no branch: a pair beyond ``max_dist`` adds with weight 0 (adding zeros leaves each
    sum as it was), so the sums do not stall on the mispredicted tests that a loop skipping the far pairs
    pays in a frame's first (cold) registration, about a fifth of the kernel's time. Returns ``(T, iterations done, inliers, sum of squared point-to-plane residuals of the inliers
    [m^2])``."""
    T = T0.copy()
    n_src = src.shape[0]
    max2 = max_dist * max_dist
    it = 0
    H = np.zeros((6, 6))
    g = np.zeros(6)
    L, y, step, x = np.empty((6, 6)), np.empty(6), np.empty(6), np.empty(6)  # the step's buffers, reused
    step_T, scratch = np.empty((4, 4)), np.empty((3, 3))
    T_next = np.empty((4, 4))
    moved = np.empty((n_src, 3))
    owner = np.empty(n_src, dtype=np.uint32)  # unsigned: each row read without the negative-index wrap
    for it in range(1, iterations + 1):  # noqa: B007 (returned: the iterations done)
        _move_and_look_up(src, T, lut, origin, inv_cell, dims, strides, moved, owner)
        h00 = h01 = h02 = h03 = h04 = h05 = 0.0
        h11 = h12 = h13 = h14 = h15 = 0.0
        h22 = h23 = h24 = h25 = 0.0
        h33 = h34 = h35 = 0.0
        h44 = h45 = 0.0
        h55 = 0.0
        g0 = g1 = g2 = g3 = g4 = g5 = 0.0
        count = 0
        for a in range(n_src):
            b = owner[a]
            px, py, pz = moved[a, 0], moved[a, 1], moved[a, 2]
            dx, dy, dz = px - packed[b, 0], py - packed[b, 1], pz - packed[b, 2]
            ok = dx * dx + dy * dy + dz * dz <= max2  # a pair farther apart weighs 0 (no branch)
            nx, ny, nz = packed[b, 3], packed[b, 4], packed[b, 5]
            r = dx * nx + dy * ny + dz * nz
            w = min(1.0, huber / max(abs(r), 1e-300))  # Huber: 1 within huber, huber / |r| beyond
            w = w if ok else 0.0
            j0 = py * nz - pz * ny
            j1 = pz * nx - px * nz
            j2 = px * ny - py * nx
            w0, w1, w2, w3, w4, w5 = w * j0, w * j1, w * j2, w * nx, w * ny, w * nz
            g0 += w0 * r
            g1 += w1 * r
            g2 += w2 * r
            g3 += w3 * r
            g4 += w4 * r
            g5 += w5 * r
            h00 += w0 * j0
            h01 += w0 * j1
            h02 += w0 * j2
            h03 += w0 * nx
            h04 += w0 * ny
            h05 += w0 * nz
            h11 += w1 * j1
            h12 += w1 * j2
            h13 += w1 * nx
            h14 += w1 * ny
            h15 += w1 * nz
            h22 += w2 * j2
            h23 += w2 * nx
            h24 += w2 * ny
            h25 += w2 * nz
            h33 += w3 * nx
            h34 += w3 * ny
            h35 += w3 * nz
            h44 += w4 * ny
            h45 += w4 * nz
            h55 += w5 * nz
            count += ok
        if count < 6:
            break
        H[0, 0], H[0, 1], H[0, 2], H[0, 3], H[0, 4], H[0, 5] = h00, h01, h02, h03, h04, h05
        H[1, 1], H[1, 2], H[1, 3], H[1, 4], H[1, 5] = h11, h12, h13, h14, h15
        H[2, 2], H[2, 3], H[2, 4], H[2, 5] = h22, h23, h24, h25
        H[3, 3], H[3, 4], H[3, 5] = h33, h34, h35
        H[4, 4], H[4, 5] = h44, h45
        H[5, 5] = h55
        g[0], g[1], g[2], g[3], g[4], g[5] = g0, g1, g2, g3, g4, g5
        for u in range(6):
            H[u, u] += 1e-9
            for v in range(u):
                H[u, v] = H[v, u]
        _solve_spd(H, g, L, y, step)
        for u in range(6):
            x[u] = -step[u]
        _rodrigues(x, step_T, scratch)
        _compose(step_T, T, T_next)
        T, T_next = T_next, T
        if max(abs(x[3]), abs(x[4]), abs(x[5])) < convergence and max(abs(x[0]), abs(x[1]), abs(x[2])) < convergence:
            break
    _move_and_look_up(src, T, lut, origin, inv_cell, dims, strides, moved, owner)
    n_in = 0
    ss = 0.0
    for a in range(n_src):
        b = owner[a]
        dx, dy, dz = moved[a, 0] - packed[b, 0], moved[a, 1] - packed[b, 1], moved[a, 2] - packed[b, 2]
        ok = dx * dx + dy * dy + dz * dz <= max2
        r = dx * packed[b, 3] + dy * packed[b, 4] + dz * packed[b, 5]
        ss += r * r if ok else 0.0
        n_in += ok
    return T, it, n_in, ss


@kernel()
def _icp_packed_many(
    src: np.ndarray,
    T0s: np.ndarray,
    packed: np.ndarray,
    lut: np.ndarray,
    origin: np.ndarray,
    inv_cell: float,
    dims: np.ndarray,
    strides: np.ndarray,
    max_dist: float,
    iterations: int,
    huber: float,
    convergence: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_icp_packed` from each start ``T0s[k]`` (one call for a yaw search): ``(Ts, iterations,
    inliers, sums of squared residuals)``, one row per start."""
    k = T0s.shape[0]
    Ts = np.empty((k, 4, 4))
    its = np.zeros(k, dtype=np.int64)
    n_in = np.zeros(k, dtype=np.int64)
    ss = np.zeros(k)
    for m in range(k):
        T, it, n, s2 = _icp_packed(
            src, T0s[m], packed, lut, origin, inv_cell, dims, strides, max_dist, iterations, huber, convergence
        )
        Ts[m] = T
        its[m], n_in[m], ss[m] = it, n, s2
    return Ts, its, n_in, ss


@kernel()
def _roi_mask(
    x_flat: np.ndarray,
    y_flat: np.ndarray,
    z_flat: np.ndarray,
    h: int,
    w: int,
    column_major: bool,
    shift: np.ndarray,
    p0: np.ndarray,
    r_max: float,
    min_range: float,
) -> np.ndarray:
    """Destaggered ``(H, W)`` mask of returns below the lidar (y < 0) within ``r_max`` of ``p0``.

    Reads the scan's flat coordinate fields in file order (``column_major``: point ``c * h + r`` is ring
    ``r`` of column ``c``; else ``r * w + c``); pixel ``[r, c]`` of the result is raw ``[r, (c - shift[r]) % w]``.
    No-returns (``0 0 0``) and non-finite points are left out. The fields are walked in their own order.
    """
    r2max, m2 = r_max * r_max, min_range * min_range
    px, py, pz = p0[0], p0[1], p0[2]
    keep = np.empty(h * w, dtype=np.bool_)
    for k in range(h * w):  # branch-free, so it vectorises; NaN and inf fail a comparison
        x, y, z = float(x_flat[k]), float(y_flat[k]), float(z_flat[k])
        dx, dy, dz = x - px, y - py, z - pz
        keep[k] = (y < 0.0) & (x * x + y * y + z * z >= m2) & (dx * dx + dy * dy + dz * dz <= r2max)
    out = np.zeros((h, w), dtype=np.bool_)
    sh = np.empty(h, dtype=np.int64)  # each ring's shift in [0, w): a destaggered column is one compare away
    for r in range(h):
        sh[r] = shift[r] % w
    for cr in range(w):
        for r in range(h):
            if keep[cr * h + r if column_major else r * w + cr]:
                c = cr + sh[r]
                out[r, c - w if c >= w else c] = True
    return out


@kernel()
def _strided_rows(points: np.ndarray, n: int) -> np.ndarray:
    """``n`` (2 or more, fewer than the rows) rows of ``points`` (m, 3) evenly strided through them, the
    last one last: the rows ``np.linspace(0, m - 1, n).astype(np.int64)`` picks, by its arithmetic (index
    times step, truncated; the end exact)."""
    m = points.shape[0]
    step = (m - 1) / (n - 1)
    out = np.empty((n, 3))
    for i in range(n):
        j = int(float(i) * step) if i < n - 1 else m - 1
        out[i, 0], out[i, 1], out[i, 2] = points[j, 0], points[j, 1], points[j, 2]
    return out


def strided_rows(points: np.ndarray, n: int) -> np.ndarray:
    """See :func:`_strided_rows` (points (m, 3) [m] as float64, 2 <= n < m)."""
    return _strided_rows(_f64(points), int(n))


@kernel()
def _column_span(mask: np.ndarray) -> tuple[int, int]:
    """The shortest circular run of columns of ``mask`` (H, W) holding every column with a set pixel:
    ``(first column, number of columns)``, ``(0, 0)`` with none. The run leaves out the widest gap between
    consecutive such columns (across column 0 too); of equally wide gaps the first, in column order, the
    gap across column 0 last."""
    h, w = mask.shape
    seen = np.zeros(w, dtype=np.bool_)
    for r in range(h):
        for c in range(w):
            if mask[r, c]:
                seen[c] = True
    first = -1
    last = -1
    best_gap = -1
    start = 0
    for c in range(w):
        if not seen[c]:
            continue
        if first < 0:
            first = c
        elif c - last > best_gap:
            best_gap, start = c - last, c
        last = c
    if first < 0:
        return 0, 0
    if first + w - last > best_gap:  # the gap across column 0
        best_gap, start = first + w - last, first
    return start, w - best_gap + 1


def column_span(mask: np.ndarray) -> tuple[int, int]:
    """See :func:`_column_span` (``mask`` as a boolean array)."""
    start, span = _column_span(np.ascontiguousarray(mask, dtype=np.bool_))
    return int(start), int(span)


@kernel()
def _roi_gather(
    mask: np.ndarray,
    x_flat: np.ndarray,
    y_flat: np.ndarray,
    z_flat: np.ndarray,
    column_major: bool,
    shift: np.ndarray,
    col_start: int,
    span: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The masked pixels of the ``span`` columns from ``col_start`` (wrapping) in raster order of the crop:
    ``(points (N, 3) [m] float64, rows, crop columns)``."""
    h, w = mask.shape
    start = col_start % w
    cd_of = np.empty(span, dtype=np.int64)  # the crop's columns in the destaggered image (wrapping)
    for c in range(span):
        cd = start + c % w
        cd_of[c] = cd - w if cd >= w else cd
    n = 0
    for r in range(h):
        for c in range(span):
            n += mask[r, cd_of[c]]
    points = np.empty((n, 3))
    rows = np.empty(n, dtype=np.int64)
    cols = np.empty(n, dtype=np.int64)
    i = 0
    for r in range(h):
        sh = shift[r] % w
        for c in range(span):
            cd = cd_of[c]
            if not mask[r, cd]:
                continue
            raw_c = cd - sh
            if raw_c < 0:
                raw_c += w
            k = raw_c * h + r if column_major else r * w + raw_c
            points[i, 0], points[i, 1], points[i, 2] = float(x_flat[k]), float(y_flat[k]), float(z_flat[k])
            rows[i], cols[i] = r, c
            i += 1
    return points, rows, cols


@kernel()
def _neighbour_count(
    points: np.ndarray, rows: np.ndarray, cols: np.ndarray, h: int, w: int, reach: float
) -> np.ndarray:
    """For each of ``points`` [m] at grid pixel ``(rows[a], cols[a])`` of an ``h x w`` image, how many of
    its 8 grid neighbours hold a point within ``reach`` [m] of it.

    The coordinates are laid out as three planes ``x``, ``y``, ``z`` of the image with a one-pixel border,
    and a plane saying which pixels hold a point; every pixel's 8 neighbours are then counted for the
    whole image, ring by ring, as passes over contiguous runs (slices: they vectorise), and each point
    reads its pixel's count. A pixel with no point is never counted (its coordinates are whatever the
    allocator left there: the plane of points masks them) and never read."""
    wp = w + 2
    size = (h + 2) * wp
    xs, ys, zs = np.empty(size), np.empty(size), np.empty(size)
    held = np.zeros(size, np.bool_)
    for a in range(points.shape[0]):
        i = (rows[a] + 1) * wp + cols[a] + 1
        xs[i], ys[i], zs[i] = points[a, 0], points[a, 1], points[a, 2]
        held[i] = True
    r2 = reach * reach
    counts = np.zeros((h, w), np.int8)
    for r in range(h):
        base = (r + 1) * wp + 1
        x0, y0, z0 = xs[base : base + w], ys[base : base + w], zs[base : base + w]
        row = counts[r]
        for di in range(-1, 2):
            for dj in range(-1, 2):
                if di == 0 and dj == 0:
                    continue
                o = base + di * wp + dj
                x1, y1, z1, there = xs[o : o + w], ys[o : o + w], zs[o : o + w], held[o : o + w]
                for c in range(w):
                    dx, dy, dz = x1[c] - x0[c], y1[c] - y0[c], z1[c] - z0[c]
                    row[c] += np.int8(there[c] and dx * dx + dy * dy + dz * dz <= r2)
    out = np.empty(points.shape[0], dtype=np.int64)
    for a in range(points.shape[0]):
        out[a] = counts[rows[a], cols[a]]
    return out


@kernel()
def _row_norms(points: np.ndarray) -> np.ndarray:
    """``|points[a]|`` [m] of each row of an (N, 3) array: ``sqrt((x * x + y * y) + z * z)``, numpy's
    ``np.linalg.norm(points, axis=1)`` to the bit, without its temporaries."""
    out = np.empty(points.shape[0])
    for a in range(points.shape[0]):
        x, y, z = points[a, 0], points[a, 1], points[a, 2]
        out[a] = np.sqrt(x * x + y * y + z * z)
    return out


def row_norms(points: np.ndarray) -> np.ndarray:
    """See :func:`_row_norms` (``points`` as float64)."""
    return _row_norms(_f64(points))


@kernel()
def _select_pixels(
    points: np.ndarray, rows: np.ndarray, cols: np.ndarray, keep: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(points[keep], rows[keep], cols[keep])`` in one pass (numpy's boolean indexing takes one per array)."""
    n = 0
    for a in range(keep.shape[0]):
        n += keep[a]
    p = np.empty((n, 3))
    r = np.empty(n, dtype=np.int64)
    c = np.empty(n, dtype=np.int64)
    m = 0
    for a in range(keep.shape[0]):
        if keep[a]:
            p[m, 0], p[m, 1], p[m, 2] = points[a, 0], points[a, 1], points[a, 2]
            r[m], c[m] = rows[a], cols[a]
            m += 1
    return p, r, c


def select_pixels(
    points: np.ndarray, rows: np.ndarray, cols: np.ndarray, keep: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """See :func:`_select_pixels` (points [m] as float64, pixels as int64)."""
    if len(keep) != len(points) or len(rows) != len(points) or len(cols) != len(points):
        raise ValueError(f"{len(points)} points, {len(rows)} rows, {len(cols)} columns and {len(keep)} flags")
    return _select_pixels(_f64(points), _i64(rows), _i64(cols), np.ascontiguousarray(keep, dtype=np.bool_))


@kernel()
def _free_space_counts(
    points: np.ndarray,
    skip: np.ndarray,
    T: np.ndarray,
    cx: float,
    cz: float,
    head_r: float,
    above_y: float,
    underside_y: float,
    band_y: float,
    ring_lo: float,
    ring_hi: float,
) -> tuple[int, int]:
    """``(above, ring)``: how many of ``points`` (lidar frame [m]; not those flagged in ``skip``), moved by
    ``T`` into the bollard frame, lie above ``above_y`` within ``head_r`` of the axis through ``(cx, cz)``,
    and how many lie between ``underside_y`` and ``band_y`` (included) at a distance from the axis
    between ``ring_lo`` and ``ring_hi`` (excluded) [m]. One pass, no copy of the points."""
    r00, r01, r02, t0 = T[0, 0], T[0, 1], T[0, 2], T[0, 3]
    r10, r11, r12, t1 = T[1, 0], T[1, 1], T[1, 2], T[1, 3]
    r20, r21, r22, t2 = T[2, 0], T[2, 1], T[2, 2], T[2, 3]
    above = 0
    ring = 0
    for a in range(points.shape[0]):
        if skip[a]:
            continue
        x, y, z = points[a, 0], points[a, 1], points[a, 2]
        bx = r00 * x + r01 * y + r02 * z + t0
        by = r10 * x + r11 * y + r12 * z + t1
        bz = r20 * x + r21 * y + r22 * z + t2
        dx, dz = bx - cx, bz - cz
        r = np.sqrt(dx * dx + dz * dz)
        above += by > above_y and r < head_r
        ring += by > underside_y and by <= band_y and r > ring_lo and r < ring_hi
    return above, ring


def free_space_counts(
    points: np.ndarray,
    skip: np.ndarray,
    T: np.ndarray,
    axis_xz: tuple[float, float],
    head_r: float,
    above_y: float,
    underside_y: float,
    band_y: float,
    ring_m: tuple[float, float],
) -> tuple[int, int]:
    """See :func:`_free_space_counts` (``axis_xz``: the axis' bollard-frame x and z [m]; ``ring_m``: the
    ring's inner and outer distance from it [m])."""
    if len(skip) != len(points):
        raise ValueError(f"{len(points)} points but {len(skip)} flags of which to skip")
    above, ring = _free_space_counts(
        _f64(points), np.ascontiguousarray(skip, dtype=np.bool_), _f64(T), float(axis_xz[0]), float(axis_xz[1]),
        float(head_r), float(above_y), float(underside_y), float(band_y), float(ring_m[0]), float(ring_m[1]),
    )  # fmt: skip
    return int(above), int(ring)


@kernel()
def _yaw_starts(
    up: np.ndarray, ref_axis: np.ndarray, side: np.ndarray, c_tpl: np.ndarray, c_scan: np.ndarray, k: int
) -> np.ndarray:
    """``(k, 4, 4)`` starts ``T_bollard_lidar`` of a yaw search: for the yaws ``2 pi m / k`` about the unit
    ``up``, the rotation whose y column (up) is ``up`` and whose x column is the yaw's direction
    ``cos(yaw) ref_axis + sin(yaw) side`` made normal to it, inverted, and the translation that puts
    ``c_scan`` (lidar frame [m]) on ``c_tpl`` (bollard frame [m])."""
    out = np.zeros((k, 4, 4))
    step = 2.0 * np.pi / k
    for m in range(k):
        yaw = m * step
        cy, sy = np.cos(yaw), np.sin(yaw)
        a0 = cy * ref_axis[0] + sy * side[0]
        a1 = cy * ref_axis[1] + sy * side[1]
        a2 = cy * ref_axis[2] + sy * side[2]
        d = a0 * up[0] + a1 * up[1] + a2 * up[2]
        x0, x1, x2 = a0 - d * up[0], a1 - d * up[1], a2 - d * up[2]
        nx = np.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
        x0, x1, x2 = x0 / nx, x1 / nx, x2 / nx
        z0 = x1 * up[2] - x2 * up[1]
        z1 = x2 * up[0] - x0 * up[2]
        z2 = x0 * up[1] - x1 * up[0]
        # R_lidar_bollard = [x | up | z] (columns); T_bollard_lidar's rotation is its transpose.
        out[m, 0, 0], out[m, 0, 1], out[m, 0, 2] = x0, x1, x2
        out[m, 1, 0], out[m, 1, 1], out[m, 1, 2] = up[0], up[1], up[2]
        out[m, 2, 0], out[m, 2, 1], out[m, 2, 2] = z0, z1, z2
        for i in range(3):
            rc = out[m, i, 0] * c_scan[0] + out[m, i, 1] * c_scan[1] + out[m, i, 2] * c_scan[2]
            out[m, i, 3] = c_tpl[i] - rc
        out[m, 3, 3] = 1.0
    return out


def yaw_starts(
    up: np.ndarray, ref_axis: np.ndarray, side: np.ndarray, c_tpl: np.ndarray, c_scan: np.ndarray, k: int
) -> np.ndarray:
    """See :func:`_yaw_starts` (vectors as float64 3-vectors, ``k`` >= 1 starts)."""
    if k < 1:
        raise ValueError(f"a yaw search needs at least one start, not {k}")
    return _yaw_starts(_f64(up), _f64(ref_axis), _f64(side), _f64(c_tpl), _f64(c_scan), int(k))


@kernel()
def _distinct_poses(Ts: np.ndarray, move_m: float, turn: float) -> np.ndarray:
    """Indices (in order) of the 4x4 poses ``Ts`` that differ from every earlier kept one: translations
    more than ``move_m`` [m] apart or a rotation entry more than ``turn`` apart."""
    k = Ts.shape[0]
    kept = np.empty(k, np.int64)
    n = 0
    for i in range(k):
        new = True
        for q in range(n):
            j = kept[q]
            dx = Ts[i, 0, 3] - Ts[j, 0, 3]
            dy = Ts[i, 1, 3] - Ts[j, 1, 3]
            dz = Ts[i, 2, 3] - Ts[j, 2, 3]
            if np.sqrt(dx * dx + dy * dy + dz * dz) > move_m:
                continue
            far = False
            for u in range(3):
                for v in range(3):
                    if abs(Ts[i, u, v] - Ts[j, u, v]) > turn:
                        far = True
            if not far:
                new = False
                break
        if new:
            kept[n] = i
            n += 1
    return kept[:n].copy()


def distinct_poses(Ts: np.ndarray, move_m: float, turn: float) -> np.ndarray:
    """See :func:`_distinct_poses` (``Ts`` as ``(k, 4, 4)`` float64, ``move_m`` [m])."""
    return _distinct_poses(_f64(Ts), float(move_m), float(turn))


@kernel()
def _plane_hypotheses(tri: np.ndarray, min_up: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(normals, anchors, offsets)`` of RANSAC's plane hypotheses: for each triple of points ``tri[m]``
    (``(m, 3, 3)`` [m]) not collinear (the normal ``(b - a) x (c - a)`` longer than 1e-9), its unit normal
    turned towards +y, kept where its y component is at least ``min_up``; the anchor ``a`` and the
    offset ``normal . a`` [m]. In the order of the triples."""
    m = tri.shape[0]
    normals = np.empty((m, 3))
    anchors = np.empty((m, 3))
    offsets = np.empty(m)
    k = 0
    for q in range(m):
        ax, ay, az = tri[q, 1, 0] - tri[q, 0, 0], tri[q, 1, 1] - tri[q, 0, 1], tri[q, 1, 2] - tri[q, 0, 2]
        bx, by, bz = tri[q, 2, 0] - tri[q, 0, 0], tri[q, 2, 1] - tri[q, 0, 1], tri[q, 2, 2] - tri[q, 0, 2]
        nx = ay * bz - az * by
        ny = az * bx - ax * bz
        nz = ax * by - ay * bx
        norm = np.sqrt(nx * nx + ny * ny + nz * nz)
        if not norm > 1e-9:
            continue
        nx, ny, nz = nx / norm, ny / norm, nz / norm
        if ny < 0.0:
            nx, ny, nz = -nx, -ny, -nz
        if not ny >= min_up:
            continue
        normals[k, 0], normals[k, 1], normals[k, 2] = nx, ny, nz
        anchors[k, 0], anchors[k, 1], anchors[k, 2] = tri[q, 0, 0], tri[q, 0, 1], tri[q, 0, 2]
        offsets[k] = nx * tri[q, 0, 0] + ny * tri[q, 0, 1] + nz * tri[q, 0, 2]
        k += 1
    return normals[:k].copy(), anchors[:k].copy(), offsets[:k].copy()


def plane_hypotheses(tri: np.ndarray, min_up: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """See :func:`_plane_hypotheses` (``tri`` as ``(m, 3, 3)`` float64, ``min_up`` the cosine of the largest
    tilt from +y)."""
    return _plane_hypotheses(_f64(tri), float(min_up))


def _f32(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float32)


def _f64(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def _i64(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.int64)


def roi_mask(
    x_flat: np.ndarray,
    y_flat: np.ndarray,
    z_flat: np.ndarray,
    h: int,
    w: int,
    column_major: bool,
    shift: np.ndarray,
    p0: np.ndarray,
    r_max: float,
    min_range: float,
) -> np.ndarray:
    """See :func:`_roi_mask`; the scan's coordinate fields [m] (any PCD type) are converted to float32
    (an integer field means its value in metres, as the PCD says; doubles are rounded)."""
    return _roi_mask(
        _f32(x_flat), _f32(y_flat), _f32(z_flat), int(h), int(w), bool(column_major), _i64(shift), _f64(p0),
        float(r_max), float(min_range),
    )  # fmt: skip


def roi_gather(
    mask: np.ndarray,
    x_flat: np.ndarray,
    y_flat: np.ndarray,
    z_flat: np.ndarray,
    column_major: bool,
    shift: np.ndarray,
    col_start: int,
    span: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """See :func:`_roi_gather` (the fields as :func:`roi_mask` takes them)."""
    return _roi_gather(
        np.ascontiguousarray(mask, dtype=np.bool_), _f32(x_flat), _f32(y_flat), _f32(z_flat), bool(column_major),
        _i64(shift), int(col_start), int(span),
    )  # fmt: skip


def neighbour_count(
    points: np.ndarray, rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int], reach: float
) -> np.ndarray:
    """See :func:`_neighbour_count` (points [m] as float64, pixels as int64, ``reach`` [m])."""
    return _neighbour_count(_f64(points), _i64(rows), _i64(cols), int(shape[0]), int(shape[1]), float(reach))


def ransac_plane_counts(
    points: np.ndarray, index: np.ndarray, normals: np.ndarray, anchors: np.ndarray, threshold: float
) -> np.ndarray:
    """See :func:`_ransac_plane_counts` (points [m] as float64, the sample's indices as int64 in range,
    ``threshold`` [m])."""
    index = _i64(index)
    if len(index) and (int(index.min()) < 0 or int(index.max()) >= len(points)):
        raise IndexError(f"a RANSAC sample index outside the {len(points)} points")
    return _ransac_plane_counts(_f64(points), index, _f64(normals), _f64(anchors), float(threshold))


def icp_align_many(
    src: np.ndarray,
    T0s: np.ndarray,
    packed: np.ndarray,
    lut: np.ndarray,
    origin: np.ndarray,
    inv_cell: float,
    dims: np.ndarray,
    strides: np.ndarray,
    max_dist: float,
    iterations: int,
    huber: float,
    convergence: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """See :func:`_icp_packed_many` (``T0s`` as ``(k, 4, 4)`` float64, otherwise as :func:`icp_align`)."""
    return _icp_packed_many(
        _f64(src), _f64(T0s), _f64(packed), np.ascontiguousarray(lut, dtype=LUT_DTYPE), _f64(origin), float(inv_cell),
        _i64(dims), _i64(strides), float(max_dist), int(iterations), float(huber), float(convergence),
    )  # fmt: skip


def icp_align(
    src: np.ndarray,
    T0: np.ndarray,
    packed: np.ndarray,
    lut: np.ndarray,
    origin: np.ndarray,
    inv_cell: float,
    dims: np.ndarray,
    strides: np.ndarray,
    max_dist: float,
    iterations: int,
    huber: float,
    convergence: float,
) -> tuple[np.ndarray, int, int, float]:
    """See :func:`_icp_packed` (coordinates [m] as float64, the template as ``(N + 1, 8)`` rows, the
    lookup table as :data:`LUT_DTYPE`)."""
    return _icp_packed(
        _f64(src), _f64(T0), _f64(packed), np.ascontiguousarray(lut, dtype=LUT_DTYPE), _f64(origin), float(inv_cell),
        _i64(dims), _i64(strides), float(max_dist), int(iterations), float(huber), float(convergence),
    )  # fmt: skip


def warm_up() -> None:
    """Load (or compile) every kernel now, so the first frame does not pay for it (~0.3 s from cache)."""
    flat = np.zeros(4, np.float32)
    roi_mask(flat, flat, flat, 2, 2, True, np.zeros(2, np.int64), np.zeros(3), 1.0, 0.1)
    roi_gather(np.ones((2, 2), np.bool_), flat, flat, flat, True, np.zeros(2, np.int64), 0, 2)
    column_span(np.ones((2, 2), np.bool_))
    strided_rows(np.zeros((3, 3)), 2)
    neighbour_count(np.zeros((1, 3)), np.zeros(1, np.int64), np.zeros(1, np.int64), (1, 1), 0.1)
    row_norms(np.zeros((1, 3)))
    free_space_counts(np.zeros((1, 3)), np.zeros(1, np.bool_), np.eye(4), (0.0, 0.0), 0.1, 0.1, 0.0, 0.1, (0.1, 0.2))
    select_pixels(np.zeros((1, 3)), np.zeros(1, np.int64), np.zeros(1, np.int64), np.ones(1, np.bool_))
    e = np.eye(3)
    plane_hypotheses(np.array([e]), 0.5)
    yaw_starts(e[1], e[0], e[2], e[0], e[0], 2)
    distinct_poses(np.eye(4)[None], 0.01, 0.05)
    pts = np.zeros((2, 3))
    lut = np.zeros(1, LUT_DTYPE)
    dims, strides = np.ones(3, np.int64), np.ones(3, np.int64)
    icp_align(pts, np.eye(4), np.zeros((2, 6)), lut, np.zeros(3), 1.0, dims, strides, 0.1, 1, 0.01, 1e-4)
    icp_align_many(pts, np.eye(4)[None], np.zeros((2, 6)), lut, np.zeros(3), 1.0, dims, strides, 0.1, 1, 0.01, 1e-4)
    template_residuals(pts, np.eye(4), np.zeros((2, 6)), lut, np.zeros(3), 1.0, dims, strides, 0.1)
    any_within(pts, pts, 0.1)
    label8(np.ones((2, 2), np.bool_))
    index, part, _ = band_labels(np.zeros(2), np.zeros(2, np.int64), np.arange(2), (1, 2), -1.0, 1.0)
    part_below_top(np.zeros(2), index, part, 1, 0.1)
    nearest_within(pts, pts, 0.1, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    PointGrid(np.zeros((2, 3)), 0.01).any_within(pts, 0.01)
    view_counts(np.ones((2, 3)), np.ones((2, 3)), np.eye(4), np.ones((2, 3)), 0.01, 0.3, 0.01, 0.1)
    cylinder_mask(pts, np.eye(4), 0.1, 0.0, 1.0)
    beam_medians(np.ones((2, 3)), np.zeros(2, np.int64), np.arange(2), (1, 2), 10)
    scatter_eigen(np.ones((3, 3)))
    ransac_plane_counts(pts, np.arange(2), pts, pts, 0.1)
    plane_band_moments(pts, np.array([0.0, 1.0, 0.0]), 0.0, 0.1)
    plane_refit(np.eye(3), np.array([0.0, 1.0, 0.0]), 0.0, 0.1, 2)
    line_counts(pts, np.zeros(1, np.int64), np.ones(1, np.int64), 0.01)
    plane_sector_counts(pts, np.zeros(2), pts, np.zeros(2, np.int64), 0.01, 16)
    sector_medians(np.zeros(2, np.int64), np.zeros(2), 16)
    longest_runs(np.ones((1, 16), np.bool_))
    loop_sector_counts(pts, pts, np.ones(2), pts, pts, pts, 0.01, 16)
    loop_circles(pts, np.zeros((1, 3), np.int64), 0.5, 0.1, 0.5)
    line_fit(pts, np.zeros(1, np.int64), np.ones(1, np.int64), 0.01)
    smooth_run(np.zeros(16), 0.1)


@kernel(fastmath=_SUMS)
def _ransac_plane_counts(
    points: np.ndarray, index: np.ndarray, normals: np.ndarray, anchors: np.ndarray, threshold: float
) -> np.ndarray:
    """For each hypothesis (unit ``normals[k]`` through ``anchors[k]``), how many of the sample
    ``points[index]`` lie within ``threshold``.

    The sample is gathered into three contiguous coordinate arrays, so the count over them vectorises."""
    m = index.shape[0]
    xs, ys, zs = np.empty(m), np.empty(m), np.empty(m)
    for i in range(m):
        j = index[i]
        xs[i], ys[i], zs[i] = points[j, 0], points[j, 1], points[j, 2]
    out = np.zeros(normals.shape[0], dtype=np.int64)
    for k in range(normals.shape[0]):
        nx, ny, nz = normals[k, 0], normals[k, 1], normals[k, 2]
        d0 = nx * anchors[k, 0] + ny * anchors[k, 1] + nz * anchors[k, 2]
        n = 0
        for i in range(xs.shape[0]):
            n += 1 if abs(nx * xs[i] + ny * ys[i] + nz * zs[i] - d0) <= threshold else 0
        out[k] = n
    return out


@kernel(fastmath=_SUMS)
def plane_band_moments(pts: np.ndarray, normal: np.ndarray, offset: float, threshold: float) -> tuple[int, np.ndarray]:
    """Count, sum and sum of outer products of the ``pts`` within ``threshold`` of the plane
    ``normal . p = offset``: ``(n, m)`` with ``m[0]`` the sum (3,) and ``m[1:]`` the 3x3 second moments.
    Summed in scalars, branch-free (a point off the band adds zeros), so the pass vectorises."""
    n = 0
    sx = sy = sz = sxx = sxy = sxz = syy = syz = szz = 0.0
    nx, ny, nz = normal[0], normal[1], normal[2]
    for i in range(pts.shape[0]):
        x, y, z = pts[i, 0], pts[i, 1], pts[i, 2]
        inside = abs(nx * x + ny * y + nz * z - offset) <= threshold
        k = 1.0 if inside else 0.0
        n += 1 if inside else 0
        x, y, z = k * x, k * y, k * z
        sx += x
        sy += y
        sz += z
        sxx += x * x
        sxy += x * y
        sxz += x * z
        syy += y * y
        syz += y * z
        szz += z * z
    m = np.empty((4, 3))
    m[0, 0], m[0, 1], m[0, 2] = sx, sy, sz
    m[1, 0], m[1, 1], m[1, 2] = sxx, sxy, sxz
    m[2, 0], m[2, 1], m[2, 2] = sxy, syy, syz
    m[3, 0], m[3, 1], m[3, 2] = sxz, syz, szz
    return n, m


@kernel()
def plane_refit(
    pts: np.ndarray, normal: np.ndarray, offset: float, threshold: float, rounds: int
) -> tuple[np.ndarray, np.ndarray, int]:
    """Least-squares refit of the plane ``normal . p = offset`` on the ``pts`` within ``threshold`` of it,
    repeated until the inlier count stops changing (at most ``rounds`` times): ``(normal, centroid, count)``,
    the normal with a non-negative y."""
    n, m = plane_band_moments(pts, normal, offset, threshold)
    c = normal * offset
    for _ in range(rounds):
        if n < 3:
            break
        c = m[0] / n
        cov = m[1:] / n - np.outer(c, c)
        normal = _smallest_eigenvector(cov)
        if normal[1] < 0.0:
            normal = -normal
        again, m = plane_band_moments(pts, normal, normal[0] * c[0] + normal[1] * c[1] + normal[2] * c[2], threshold)
        if again == n:
            break
        n = again
    return normal, c, n


@kernel(fastmath=_SUMS)
def _template_residuals(
    src: np.ndarray,
    T: np.ndarray,
    packed: np.ndarray,
    lut: np.ndarray,
    origin: np.ndarray,
    inv_cell: float,
    dims: np.ndarray,
    strides: np.ndarray,
    max_dist: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each source point moved by ``T``: the distance [m] to its looked-up template point (inf beyond
    ``max_dist`` or off the grid), the point-to-plane residual [m] and the template index (the sentinel
    row, off the grid, clamped to the last real point), as :meth:`perception.icp.TemplateMatcher.residuals`."""
    n = src.shape[0]
    last = packed.shape[0] - 2  # the last real template point (the final row is the far sentinel)
    moved = np.empty((n, 3))
    owner = np.empty(n, dtype=np.uint32)
    _move_and_look_up(src, T, lut, origin, inv_cell, dims, strides, moved, owner)
    idx = np.empty(n, dtype=np.int64)
    d = np.empty(n)
    r = np.empty(n)
    for a in range(n):
        b = owner[a]
        px, py, pz = moved[a, 0], moved[a, 1], moved[a, 2]
        dx, dy, dz = px - packed[b, 0], py - packed[b, 1], pz - packed[b, 2]
        dist = np.sqrt(dx * dx + dy * dy + dz * dz)
        d[a] = dist if dist <= max_dist else np.inf
        t = min(np.int64(b), last)  # the sentinel clamped to the last real point
        idx[a] = t
        r[a] = (
            (px - packed[t, 0]) * packed[t, 3] + (py - packed[t, 1]) * packed[t, 4] + (pz - packed[t, 2]) * packed[t, 5]
        )
    return d, r, idx


def template_residuals(
    src: np.ndarray,
    T: np.ndarray,
    packed: np.ndarray,
    lut: np.ndarray,
    origin: np.ndarray,
    inv_cell: float,
    dims: np.ndarray,
    strides: np.ndarray,
    max_dist: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """See :func:`_template_residuals` (the same argument types as :func:`icp_align`)."""
    return _template_residuals(
        _f64(src), _f64(T), _f64(packed), np.ascontiguousarray(lut, dtype=LUT_DTYPE), _f64(origin), float(inv_cell),
        _i64(dims), _i64(strides), float(max_dist),
    )  # fmt: skip


@kernel()
def _any_within(queries: np.ndarray, points: np.ndarray, radius: float) -> np.ndarray:
    """For each query, whether a point lies closer than ``radius`` (strictly, as ``cKDTree.query``'s
    ``distance_upper_bound``). The points are binned (a counting sort) on a grid of the two coordinates
    they spread the most along, cells at least ``radius`` wide (at most 64 across their extent, a spare one
    beyond it): a point closer
    than ``radius`` lies in the query's cell or one of the 8 around it (a projection never lengthens a
    distance); the distances compared are the full 3-D ones. Points with a non-finite coordinate are
    never near."""
    n_q, n = queries.shape[0], points.shape[0]
    out = np.zeros(n_q, dtype=np.bool_)
    r2 = radius * radius
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    finite = np.zeros(n, dtype=np.bool_)
    for a in range(n):
        x, y, z = points[a, 0], points[a, 1], points[a, 2]
        if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(z)):
            continue
        finite[a] = True
        lo[0], hi[0] = min(lo[0], x), max(hi[0], x)
        lo[1], hi[1] = min(lo[1], y), max(hi[1], y)
        lo[2], hi[2] = min(lo[2], z), max(hi[2], z)
    if not lo[0] <= hi[0] or not radius > 0.0:  # no finite point, or nothing is closer than 0
        return out
    flat = 0  # the coordinate left out: the one the points spread the least along
    for k in range(1, 3):
        if hi[k] - lo[k] < hi[flat] - lo[flat]:
            flat = k
    e1, e2 = (1, 2) if flat == 0 else ((0, 2) if flat == 1 else (0, 1))
    cell = max(radius, max(hi[e1] - lo[e1], hi[e2] - lo[e2]) / 64.0)
    n1 = int((hi[e1] - lo[e1]) / cell) + 2  # a spare cell each way for the division's rounding
    n2 = int((hi[e2] - lo[e2]) / cell) + 2
    start = np.zeros(n1 * n2 + 1, dtype=np.int64)
    cell_of = np.empty(n, dtype=np.int64)
    for a in range(n):
        if finite[a]:
            c = int((points[a, e1] - lo[e1]) / cell) * n2 + int((points[a, e2] - lo[e2]) / cell)
            cell_of[a] = c
            start[c + 1] += 1
    for c in range(n1 * n2):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    ps = np.empty((start[-1], 3))  # the points in cell order (each cell's run contiguous)
    for a in range(n):
        if finite[a]:
            c = cell_of[a]
            ps[fill[c], 0], ps[fill[c], 1], ps[fill[c], 2] = points[a, 0], points[a, 1], points[a, 2]
            fill[c] += 1
    for q in range(n_q):
        qx, qy, qz = queries[q, 0], queries[q, 1], queries[q, 2]
        f1, f2 = (queries[q, e1] - lo[e1]) / cell, (queries[q, e2] - lo[e2]) / cell
        if not (f1 > -2.0 and f1 < n1 + 1.0 and f2 > -2.0 and f2 < n2 + 1.0):  # far off the grid (or NaN)
            continue
        i0, j0 = int(np.floor(f1)), int(np.floor(f2))
        hit = False
        for i in range(max(i0 - 1, 0), min(i0 + 2, n1)):
            for j in range(max(j0 - 1, 0), min(j0 + 2, n2)):
                c = i * n2 + j
                for b in range(start[c], start[c + 1]):
                    dx, dy, dz = qx - ps[b, 0], qy - ps[b, 1], qz - ps[b, 2]
                    if dx * dx + dy * dy + dz * dz < r2:
                        hit = True
                        break
                if hit:
                    break
            if hit:
                break
        out[q] = hit
    return out


def any_within(queries: np.ndarray, points: np.ndarray, radius: float) -> np.ndarray:
    """See :func:`_any_within` (coordinates [m] as float64, ``radius`` [m]): for the few hundred to few
    thousand points of a head top (no tree to build)."""
    return _any_within(_f64(queries), _f64(points), float(radius))


@kernel()
def _cylinder_mask(points: np.ndarray, T: np.ndarray, radius: float, y_low: float, y_high: float) -> np.ndarray:
    """Which ``points`` moved by ``T`` lie within ``radius`` of the y axis and at heights ``y_low..y_high``."""
    out = np.zeros(points.shape[0], dtype=np.bool_)
    for a in range(points.shape[0]):
        sx, sy, sz = points[a, 0], points[a, 1], points[a, 2]
        py = T[1, 0] * sx + T[1, 1] * sy + T[1, 2] * sz + T[1, 3]
        if py < y_low or py > y_high:
            continue
        px = T[0, 0] * sx + T[0, 1] * sy + T[0, 2] * sz + T[0, 3]
        pz = T[2, 0] * sx + T[2, 1] * sy + T[2, 2] * sz + T[2, 3]
        out[a] = np.sqrt(px * px + pz * pz) <= radius
    return out


def cylinder_mask(points: np.ndarray, T: np.ndarray, radius: float, y_low: float, y_high: float) -> np.ndarray:
    """See :func:`_cylinder_mask` (points [m] as float64, ``T`` 4x4, lengths [m])."""
    return _cylinder_mask(_f64(points), _f64(T), float(radius), float(y_low), float(y_high))


@kernel()
def _neighbour_angles(
    ids: np.ndarray, points: np.ndarray, rows: np.ndarray, cols: np.ndarray, d_row: int, d_col: int, max_pairs: int
) -> np.ndarray:
    """Angles' chord lengths between the unit directions of neighbouring returns: pixel ``[r, c]`` and
    ``[r + d_row, c + d_col]`` of the ``ids`` image (point index, -1 for none), in row-major order of
    ``[r, c]``, at most ``max_pairs`` evenly strided pairs. The returns ``points`` lie at pixels ``rows``,
    ``cols``, one per pixel, in raster order. Two walks over them: the pairs counted, then the strided
    ones measured as they come (no list of every pair)."""
    h, w = ids.shape
    n = 0
    for b in range(len(rows)):
        r, c = rows[b], cols[b]
        if r + d_row < h and c + d_col < w:
            n += ids[r + d_row, c + d_col] >= 0
    if n > max_pairs:  # strictly increasing: the strides are longer than one pair
        pick = np.linspace(0, n - 1, max_pairs).astype(np.int64)
    else:
        pick = np.arange(n)
    out = np.empty(len(pick))
    k = 0  # the pair's number in row-major order
    m = 0  # the next pick
    for b in range(len(rows)):
        if m == len(pick):
            break
        r, c = rows[b], cols[b]
        if r + d_row >= h or c + d_col >= w:
            continue
        a = ids[r + d_row, c + d_col]
        if a < 0:
            continue
        if k == pick[m]:
            px, py, pz = points[a, 0], points[a, 1], points[a, 2]
            qx, qy, qz = points[b, 0], points[b, 1], points[b, 2]
            np_ = np.sqrt(px * px + py * py + pz * pz)
            nq = np.sqrt(qx * qx + qy * qy + qz * qz)
            ux, uy, uz = px / np_ - qx / nq, py / np_ - qy / nq, pz / np_ - qz / nq
            out[m] = np.sqrt(ux * ux + uy * uy + uz * uz)
            m += 1
        k += 1
    return out


@kernel()
def _nearest_within(
    queries: np.ndarray, points: np.ndarray, radius: float, e1: np.ndarray, e2: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The nearest of ``points`` to each query closer than ``radius`` (strictly): ``(distance, index)``,
    ``(inf, len(points))`` when none is, as ``cKDTree.query(k=1, distance_upper_bound=radius)``. The points
    are binned on a 2-D grid of their coordinates along ``e1`` and ``e2`` (a projection: it never lengthens
    a distance), cells at least ``radius`` wide, so every point within ``radius`` of a query lies in the
    query's cell or one of its 8 neighbours; the distances compared are the full 3-D ones."""
    n = points.shape[0]
    m = queries.shape[0]
    dist = np.full(m, np.inf)
    index = np.full(m, n, dtype=np.int64)
    if n == 0 or m == 0:
        return dist, index
    a = points[:, 0] * e1[0] + points[:, 1] * e1[1] + points[:, 2] * e1[2]
    b = points[:, 0] * e2[0] + points[:, 1] * e2[1] + points[:, 2] * e2[2]
    a0, b0 = a.min(), b.min()
    extent = max(a.max() - a0, b.max() - b0)
    cell = max(radius, extent / 1000.0, 1e-12)
    na = int((a.max() - a0) / cell) + 1
    nb = int((b.max() - b0) / cell) + 1
    head = np.full(na * nb, -1, dtype=np.int64)
    nxt = np.empty(n, dtype=np.int64)
    for i in range(n):
        c = int((a[i] - a0) / cell) * nb + int((b[i] - b0) / cell)
        nxt[i] = head[c]
        head[c] = i
    r2 = radius * radius
    for q in range(m):
        qx, qy, qz = queries[q, 0], queries[q, 1], queries[q, 2]
        qa = qx * e1[0] + qy * e1[1] + qz * e1[2]
        qb = qx * e2[0] + qy * e2[1] + qz * e2[2]
        ia = int(np.floor((qa - a0) / cell))
        ib = int(np.floor((qb - b0) / cell))
        best, best_j = np.inf, n
        for da in range(-1, 2):
            x = ia + da
            if x < 0 or x >= na:
                continue
            for db in range(-1, 2):
                y = ib + db
                if y < 0 or y >= nb:
                    continue
                j = head[x * nb + y]
                while j >= 0:
                    dx, dy, dz = qx - points[j, 0], qy - points[j, 1], qz - points[j, 2]
                    d2 = dx * dx + dy * dy + dz * dz
                    if d2 < best or (d2 == best and j < best_j):
                        best, best_j = d2, j
                    j = nxt[j]
        if best < r2:
            dist[q] = np.sqrt(best)
            index[q] = best_j
    return dist, index


@kernel()
def _view_counts(
    model_b: np.ndarray,
    normals_b: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    roi: np.ndarray,
    tol: float,
    min_facing_cos: float,
    inlier_m: float,
    underside_m: float,
) -> tuple[int, int, int]:
    """The counts of :func:`perception.detect.view_check`: ``(paired, confirmed, seen past)``.

    ``model_b``, ``normals_b``: the model's points [m] and normals in the bollard frame; ``R``, ``t``:
    ``T_bollard_lidar``; ``roi``: the scan's returns [m] (lidar frame); ``tol``: the pairing angle [rad];
    a return seen past must lie below ``underside_m`` [m] (bollard frame)."""
    m = model_b.shape[0]
    u = np.empty((m, 3))
    rng_l = np.empty(m)
    cos_inc = np.empty(m)
    facing = np.zeros(m, dtype=np.bool_)
    n_facing = 0
    cx = cy = cz = 0.0
    for i in range(m):
        qx, qy, qz = model_b[i, 0] - t[0], model_b[i, 1] - t[1], model_b[i, 2] - t[2]
        px = qx * R[0, 0] + qy * R[1, 0] + qz * R[2, 0]
        py = qx * R[0, 1] + qy * R[1, 1] + qz * R[2, 1]
        pz = qx * R[0, 2] + qy * R[1, 2] + qz * R[2, 2]
        nx, ny, nz = normals_b[i, 0], normals_b[i, 1], normals_b[i, 2]
        lx = nx * R[0, 0] + ny * R[1, 0] + nz * R[2, 0]
        ly = nx * R[0, 1] + ny * R[1, 1] + nz * R[2, 1]
        lz = nx * R[0, 2] + ny * R[1, 2] + nz * R[2, 2]
        r = np.sqrt(px * px + py * py + pz * pz)
        u[i, 0], u[i, 1], u[i, 2] = px / r, py / r, pz / r
        rng_l[i] = r
        cos_inc[i] = -(lx * u[i, 0] + ly * u[i, 1] + lz * u[i, 2])
        if cos_inc[i] >= min_facing_cos:
            facing[i] = True
            n_facing += 1
            cx += u[i, 0]
            cy += u[i, 1]
            cz += u[i, 2]
    n_roi = roi.shape[0]
    if n_facing == 0 or n_roi == 0:
        return 0, 0, 0
    cn = np.sqrt(cx * cx + cy * cy + cz * cz)
    cx, cy, cz = cx / cn, cy / cn, cz / cn
    lowest = 1.0
    for i in range(m):
        if facing[i]:
            lowest = min(lowest, u[i, 0] * cx + u[i, 1] * cy + u[i, 2] * cz)
    cos_half = np.cos(np.arccos(min(max(lowest, -1.0), 1.0)) + 2.0 * tol)
    near = np.empty(n_roi, dtype=np.int64)
    n_near = 0
    for a in range(n_roi):
        r = np.sqrt(roi[a, 0] ** 2 + roi[a, 1] ** 2 + roi[a, 2] ** 2)
        if (roi[a, 0] * cx + roi[a, 1] * cy + roi[a, 2] * cz) / r >= cos_half:
            near[n_near] = a
            n_near += 1
    if n_near == 0:
        return 0, 0, 0
    u_near = np.empty((n_near, 3))
    r_near = np.empty(n_near)
    for b in range(n_near):
        a = near[b]
        r = np.sqrt(roi[a, 0] ** 2 + roi[a, 1] ** 2 + roi[a, 2] ** 2)
        r_near[b] = r
        u_near[b, 0], u_near[b, 1], u_near[b, 2] = roi[a, 0] / r, roi[a, 1] / r, roi[a, 2] / r
    u_facing = np.empty((n_facing, 3))
    which = np.empty(n_facing, dtype=np.int64)
    f = 0
    for i in range(m):
        if facing[i]:
            u_facing[f] = u[i]
            which[f] = i
            f += 1
    c = np.array([cx, cy, cz])
    ref = np.array([1.0, 0.0, 0.0]) if abs(cx) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.array([c[1] * ref[2] - c[2] * ref[1], c[2] * ref[0] - c[0] * ref[2], c[0] * ref[1] - c[1] * ref[0]])
    e1 /= np.sqrt((e1 * e1).sum())
    e2 = np.array([c[1] * e1[2] - c[2] * e1[1], c[2] * e1[0] - c[0] * e1[2], c[0] * e1[1] - c[1] * e1[0]])
    d, j = _nearest_within(u_facing, u_near, tol, e1, e2)
    n_on = 0
    n_beyond = 0
    for f in range(n_facing):
        if not np.isfinite(d[f]):
            continue
        i = which[f]
        rf, cf = rng_l[i], cos_inc[i]
        diff = r_near[j[f]] - rf
        allow = inlier_m + rf * d[f] * (np.sqrt(max(1.0 - cf * cf, 0.0)) / cf)
        a = near[j[f]]
        ret_y = R[1, 0] * roi[a, 0] + R[1, 1] * roi[a, 1] + R[1, 2] * roi[a, 2] + t[1]
        if diff > allow and ret_y < underside_m:
            n_beyond += 1
        elif abs(diff) <= allow:
            n_on += 1
    return n_on + n_beyond, n_on, n_beyond


def view_counts(
    model_b: np.ndarray,
    normals_b: np.ndarray,
    T_bollard_lidar: np.ndarray,
    roi: np.ndarray,
    tol: float,
    min_facing_cos: float,
    inlier_m: float,
    underside_m: float,
) -> tuple[int, int, int]:
    """See :func:`_view_counts` (coordinates [m] as float64, angles [rad])."""
    T = _f64(T_bollard_lidar)
    return _view_counts(
        _f64(model_b), _f64(normals_b), np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]), _f64(roi),
        float(tol), float(min_facing_cos), float(inlier_m), float(underside_m),
    )  # fmt: skip


class PointGrid:
    """Points [m] binned on a cubic grid of ``cell_m``, sorted by cell, for "is a point nearer than r" of
    many queries (:func:`_grid_any_within`): built once (numpy), queried per frame (compiled)."""

    def __init__(self, points: np.ndarray, cell_m: float) -> None:
        p = np.ascontiguousarray(points, np.float64)
        self.cell_m = float(cell_m)
        self.origin = p.min(axis=0) - self.cell_m
        ijk = np.floor((p - self.origin) / self.cell_m).astype(np.int64)
        self.dims = ijk.max(axis=0) + 2
        keys = (ijk[:, 0] * self.dims[1] + ijk[:, 1]) * self.dims[2] + ijk[:, 2]
        order = np.argsort(keys, kind="stable")
        self.keys = np.ascontiguousarray(keys[order])
        self.points = np.ascontiguousarray(p[order])

    def any_within(self, queries: np.ndarray, radius_m: float) -> np.ndarray:
        """For each query [m], whether a point lies closer than ``radius_m`` (strictly, as
        ``cKDTree.query``'s ``distance_upper_bound``)."""
        reach = int(np.ceil(float(radius_m) / self.cell_m))
        return _grid_any_within(
            _f64(queries), self.points, self.keys, _f64(self.origin), self.cell_m, _i64(self.dims), reach,
            float(radius_m),
        )  # fmt: skip


@kernel()
def _grid_any_within(
    queries: np.ndarray,
    points: np.ndarray,
    keys: np.ndarray,
    origin: np.ndarray,
    cell: float,
    dims: np.ndarray,
    reach: int,
    radius: float,
) -> np.ndarray:
    """:meth:`PointGrid.any_within`: the cells within ``reach`` of each query's, each a run of the
    sorted ``keys`` found by bisection."""
    r2 = radius * radius
    out = np.zeros(queries.shape[0], dtype=np.bool_)
    for q in range(queries.shape[0]):
        qx, qy, qz = queries[q, 0], queries[q, 1], queries[q, 2]
        ci = int(np.floor((qx - origin[0]) / cell))
        cj = int(np.floor((qy - origin[1]) / cell))
        ck = int(np.floor((qz - origin[2]) / cell))
        hit = False
        for i in range(ci - reach, ci + reach + 1):
            if hit or i < 0 or i >= dims[0]:
                continue
            for j in range(cj - reach, cj + reach + 1):
                if hit or j < 0 or j >= dims[1]:
                    continue
                for k in range(ck - reach, ck + reach + 1):
                    if hit or k < 0 or k >= dims[2]:
                        continue
                    key = (i * dims[1] + j) * dims[2] + k
                    a = np.searchsorted(keys, key)
                    while a < keys.shape[0] and keys[a] == key:
                        dx, dy, dz = qx - points[a, 0], qy - points[a, 1], qz - points[a, 2]
                        if dx * dx + dy * dy + dz * dz < r2:
                            hit = True
                            break
                        a += 1
        out[q] = hit
    return out


def nearest_within(
    queries: np.ndarray, points: np.ndarray, radius: float, e1: np.ndarray, e2: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """See :func:`_nearest_within` (coordinates as float64; ``e1``, ``e2`` orthonormal)."""
    return _nearest_within(_f64(queries), _f64(points), float(radius), _f64(e1), _f64(e2))


@kernel()
def _label8(img: np.ndarray) -> tuple[np.ndarray, int]:
    """8-connected components of a boolean image: ``(labels, count)``, 0 for background, components
    numbered 1.. in the raster order of their first pixel (``scipy.ndimage.label`` with a 3x3 structure)."""
    h, w = img.shape
    labels = np.zeros((h, w), dtype=np.int32)
    stack = np.empty(h * w, dtype=np.int64)
    n = 0
    for i0 in range(h):
        for j0 in range(w):
            if not img[i0, j0] or labels[i0, j0] != 0:
                continue
            n += 1
            labels[i0, j0] = n
            top = 0
            stack[0] = i0 * w + j0
            while top >= 0:
                pix = stack[top]
                top -= 1
                i, j = pix // w, pix % w
                for a in range(max(i - 1, 0), min(i + 2, h)):
                    for b in range(max(j - 1, 0), min(j + 2, w)):
                        if img[a, b] and labels[a, b] == 0:
                            labels[a, b] = n
                            top += 1
                            stack[top] = a * w + b
    return labels, n


@kernel()
def _band_labels(
    height: np.ndarray, rows: np.ndarray, cols: np.ndarray, h: int, w: int, low: float, high: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The returns whose ``height`` [m] is within ``[low, high]`` and their 8-connected parts on the
    ``h x w`` grid (pixels ``rows``, ``cols``; :func:`_label8`'s numbering): ``(their indices, their part
    (1..), each part's size (index 0 unused))``."""
    img = np.zeros((h, w), dtype=np.bool_)
    n_band = 0
    for i in range(height.shape[0]):
        if height[i] >= low and height[i] <= high:
            img[rows[i], cols[i]] = True
            n_band += 1
    labels, n = _label8(img)
    index = np.empty(n_band, dtype=np.int64)
    part = np.empty(n_band, dtype=np.int64)
    sizes = np.zeros(n + 1, dtype=np.int64)
    m = 0
    for i in range(height.shape[0]):
        if height[i] >= low and height[i] <= high:
            k = labels[rows[i], cols[i]]
            index[m], part[m] = i, k
            sizes[k] += 1
            m += 1
    return index, part, sizes


def band_labels(
    height: np.ndarray, rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int], low: float, high: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """See :func:`_band_labels` (heights [m] as float64, pixels as int64)."""
    return _band_labels(_f64(height), _i64(rows), _i64(cols), int(shape[0]), int(shape[1]), float(low), float(high))


@kernel()
def _part_below_top(height: np.ndarray, index: np.ndarray, part: np.ndarray, k: int, depth: float) -> np.ndarray:
    """The returns ``index`` of part ``k`` (``part``) whose ``height`` [m] is at least the part's 95th
    percentile (``np.percentile``'s linear one) less ``depth`` [m], in their order."""
    n_k = 0
    for m in range(part.shape[0]):
        n_k += part[m] == k
    hk = np.empty(n_k)
    j = 0
    for m in range(part.shape[0]):
        if part[m] == k:
            hk[j] = height[index[m]]
            j += 1
    virtual = (n_k - 1) * (95.0 / 100.0)
    if virtual >= n_k - 1:
        top = hk.max()
    else:
        s = np.sort(hk)
        i = int(np.floor(virtual))
        lo, hi = s[i], s[i + 1]
        t = virtual - i
        diff = hi - lo
        top = hi - diff * (1.0 - t) if t >= 0.5 else lo + diff * t
    limit = top - depth
    out = np.empty(n_k, dtype=np.int64)
    j = 0
    for m in range(part.shape[0]):
        if part[m] == k and height[index[m]] >= limit:
            out[j] = index[m]
            j += 1
    return out[:j]


def part_below_top(height: np.ndarray, index: np.ndarray, part: np.ndarray, k: int, depth: float) -> np.ndarray:
    """See :func:`_part_below_top` (heights [m] as float64, indices as int64)."""
    return _part_below_top(_f64(height), _i64(index), _i64(part), int(k), float(depth))


def label8(img: np.ndarray) -> tuple[np.ndarray, int]:
    """See :func:`_label8` (``img`` as a boolean array)."""
    labels, n = _label8(np.ascontiguousarray(img, dtype=np.bool_))
    return labels, int(n)


@kernel()
def _linked_components(points: np.ndarray, gap: float) -> np.ndarray:
    """Component sizes of the graph linking points at most ``gap`` apart (``cKDTree.query_pairs``'s
    inclusive bound), by union-find over every pair: for the few thousand points of a template's top."""
    n = points.shape[0]
    parent = np.arange(n)
    g2 = gap * gap
    for a in range(n):
        for b in range(a + 1, n):
            dx, dy, dz = points[a, 0] - points[b, 0], points[a, 1] - points[b, 1], points[a, 2] - points[b, 2]
            if dx * dx + dy * dy + dz * dz <= g2:
                ra, rb = a, b
                while parent[ra] != ra:
                    ra = parent[ra]
                while parent[rb] != rb:
                    rb = parent[rb]
                if ra != rb:
                    parent[max(ra, rb)] = min(ra, rb)
    sizes = np.zeros(n, dtype=np.int64)
    for a in range(n):
        r = a
        while parent[r] != r:
            r = parent[r]
        sizes[r] += 1
    return sizes[sizes > 0]


def linked_component_sizes(points: np.ndarray, gap: float) -> np.ndarray:
    """See :func:`_linked_components` (points [m] as float64, ``gap`` [m])."""
    return _linked_components(_f64(points), float(gap))


@kernel(inline="always")
def _off_line(p: np.ndarray, i: int, ox: float, oy: float, oz: float, ux: float, uy: float, uz: float) -> float:
    """The distance [m] of ``p[i]`` from the line through ``(ox, oy, oz)`` [m] along the unit ``(ux, uy, uz)``."""
    rx, ry, rz = p[i, 0] - ox, p[i, 1] - oy, p[i, 2] - oz
    along = rx * ux + ry * uy + rz * uz
    dx, dy, dz = rx - along * ux, ry - along * uy, rz - along * uz
    return np.sqrt(dx * dx + dy * dy + dz * dz)


@kernel()
def _line_counts(p: np.ndarray, a_idx: np.ndarray, b_idx: np.ndarray, width: float) -> np.ndarray:
    """(H,) how many of ``p`` (n, 3) [m] lie within ``width`` [m] of the line through ``p[a_idx[h]]`` and
    ``p[b_idx[h]]`` (direction normalised, at least 1e-12 long): a RANSAC's hypothesis counts in one pass."""
    n_h = a_idx.shape[0]
    counts = np.zeros(n_h, dtype=np.int64)
    for h in range(n_h):
        a, b = a_idx[h], b_idx[h]
        ux, uy, uz = p[b, 0] - p[a, 0], p[b, 1] - p[a, 1], p[b, 2] - p[a, 2]
        norm = max(np.sqrt(ux * ux + uy * uy + uz * uz), 1e-12)
        ux, uy, uz = ux / norm, uy / norm, uz / norm
        c = 0
        for i in range(p.shape[0]):
            if _off_line(p, i, p[a, 0], p[a, 1], p[a, 2], ux, uy, uz) <= width:
                c += 1
        counts[h] = c
    return counts


def line_counts(p: np.ndarray, a_idx: np.ndarray, b_idx: np.ndarray, width: float) -> np.ndarray:
    """See :func:`_line_counts` (coordinates [m] as float64, indices int64)."""
    return _line_counts(_f64(p), _i64(a_idx), _i64(b_idx), float(width))


@kernel()
def _plane_sector_counts(
    normals: np.ndarray, offsets: np.ndarray, p: np.ndarray, sectors: np.ndarray, half_band: float, n_sectors: int
) -> np.ndarray:
    """(H, n_sectors) how many of ``p`` (n, 3) [m] lie within ``half_band`` [m] of plane ``h``
    (``normals[h] . x = offsets[h]``), by each point's sector ``sectors`` (0..n_sectors-1)."""
    n_h = normals.shape[0]
    counts = np.zeros((n_h, n_sectors), dtype=np.int64)
    for h in range(n_h):
        nx, ny, nz, d = normals[h, 0], normals[h, 1], normals[h, 2], offsets[h]
        for i in range(p.shape[0]):
            if abs(nx * p[i, 0] + ny * p[i, 1] + nz * p[i, 2] - d) <= half_band:
                counts[h, sectors[i]] += 1
    return counts


def plane_sector_counts(
    normals: np.ndarray, offsets: np.ndarray, p: np.ndarray, sectors: np.ndarray, half_band: float, n_sectors: int
) -> np.ndarray:
    """See :func:`_plane_sector_counts` (coordinates [m] as float64, sectors int64)."""
    return _plane_sector_counts(_f64(normals), _f64(offsets), _f64(p), _i64(sectors), float(half_band), int(n_sectors))


@kernel()
def _sector_medians(sectors: np.ndarray, values: np.ndarray, n_sectors: int) -> np.ndarray:
    """(n_sectors,) the median of ``values`` in each sector (``sectors``: 0..n_sectors-1 per value); NaN
    where a sector has none."""
    out = np.full(n_sectors, np.nan)
    for k in range(n_sectors):
        m = 0
        for i in range(sectors.shape[0]):
            if sectors[i] == k:
                m += 1
        if m == 0:
            continue
        v = np.empty(m)
        m = 0
        for i in range(sectors.shape[0]):
            if sectors[i] == k:
                v[m] = values[i]
                m += 1
        out[k] = np.median(v)
    return out


def sector_medians(sectors: np.ndarray, values: np.ndarray, n_sectors: int) -> np.ndarray:
    """See :func:`_sector_medians` (sectors int64, values float64)."""
    return _sector_medians(_i64(sectors), _f64(values), int(n_sectors))


@kernel()
def _longest_runs(covered: np.ndarray) -> np.ndarray:
    """(H,) the longest circular run of True in each row of ``covered`` (H, K), a single False between two
    True bridged (the run counts it), at most K."""
    n_h, k = covered.shape
    out = np.zeros(n_h, dtype=np.int64)
    for h in range(n_h):
        best = 0
        run = 0
        for j in range(2 * k):  # twice round: runs across sector 0
            c = j % k
            on = covered[h, c] or (covered[h, (c - 1) % k] and covered[h, (c + 1) % k])
            run = run + 1 if on else 0
            best = max(best, run)
        out[h] = min(best, k)
    return out


def longest_runs(covered: np.ndarray) -> np.ndarray:
    """See :func:`_longest_runs` (``covered`` as a boolean array)."""
    return _longest_runs(np.ascontiguousarray(covered, dtype=np.bool_))


@kernel()
def _loop_sector_counts(
    p: np.ndarray,
    centre: np.ndarray,
    radius: np.ndarray,
    normal: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    half_band: float,
    n_sectors: int,
) -> np.ndarray:
    """(H, n_sectors) how many of ``p`` (n, 3) [m] lie within ``half_band`` [m] of circle ``h`` (``centre``,
    ``radius`` [m], plane ``normal``; the tube's distance ``hypot(in-plane distance - radius, height)``), by
    their sector about the circle's centre (the angle of ``atan2(. v, . u)`` in its plane)."""
    n_h = centre.shape[0]
    counts = np.zeros((n_h, n_sectors), dtype=np.int64)
    two_pi = 2.0 * np.pi
    for h in range(n_h):
        cx, cy, cz = centre[h, 0], centre[h, 1], centre[h, 2]
        nx, ny, nz = normal[h, 0], normal[h, 1], normal[h, 2]
        for i in range(p.shape[0]):
            rx, ry, rz = p[i, 0] - cx, p[i, 1] - cy, p[i, 2] - cz
            hh = rx * nx + ry * ny + rz * nz
            fx, fy, fz = rx - hh * nx, ry - hh * ny, rz - hh * nz
            ring = np.sqrt(fx * fx + fy * fy + fz * fz)
            if np.hypot(ring - radius[h], hh) > half_band:
                continue
            ang = np.arctan2(fx * v[h, 0] + fy * v[h, 1] + fz * v[h, 2], fx * u[h, 0] + fy * u[h, 1] + fz * u[h, 2])
            k = int(np.floor((ang + np.pi) / two_pi * n_sectors)) % n_sectors
            counts[h, k] += 1
    return counts


def loop_sector_counts(
    p: np.ndarray,
    centre: np.ndarray,
    radius: np.ndarray,
    normal: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    half_band: float,
    n_sectors: int,
) -> np.ndarray:
    """See :func:`_loop_sector_counts` (coordinates [m] as float64)."""
    return _loop_sector_counts(
        _f64(p), _f64(centre), _f64(radius), _f64(normal), _f64(u), _f64(v), float(half_band), int(n_sectors)
    )


@kernel()
def _loop_circles(
    p: np.ndarray, tri: np.ndarray, min_up: float, min_radius: float, max_radius: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The circles through the triples of returns ``p[tri[h]]`` (n, 3) [m] (bollard frame) that may be a
    loop round the post: their plane's normal towards +y with ``y >= min_up``, their radius in
    ``(min_radius, max_radius]`` [m], the axis (x = z = 0) inside them; a triple on a line left out.
    ``(centre (H, 3), radius (H,), normal (H, 3), u (H, 3), v (H, 3))`` in the triples' order, ``u``, ``v``
    the unit in-plane axes its sectors are measured from (``normal x z``, ``normal x u``). The arithmetic
    of the numpy expressions it replaced (:func:`perception.occupants.find_loop`), term for term."""
    n_h = tri.shape[0]
    centre = np.empty((n_h, 3))
    radius = np.empty(n_h)
    normal = np.empty((n_h, 3))
    u = np.empty((n_h, 3))
    v = np.empty((n_h, 3))
    m = 0
    for h in range(n_h):
        i, j, k = tri[h, 0], tri[h, 1], tri[h, 2]
        p0x, p0y, p0z = p[i, 0], p[i, 1], p[i, 2]
        ax, ay, az = p[j, 0] - p0x, p[j, 1] - p0y, p[j, 2] - p0z
        bx, by, bz = p[k, 0] - p0x, p[k, 1] - p0y, p[k, 2] - p0z
        cx, cy, cz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx  # a x b
        norm = np.sqrt(cx * cx + cy * cy + cz * cz)
        if not norm > 1e-9:
            continue
        nx, ny, nz = cx / norm, cy / norm, cz / norm
        sign = -1.0 if ny < 0.0 else 1.0
        nx, ny, nz = nx * sign, ny * sign, nz * sign
        # the circumcentre: p0 + ((a.a) b - (b.b) a) x (a x b) / (2 |a x b|^2)
        aa = (ax * ax + az * az) + ay * ay  # np.einsum's order of the three terms (to the bit)
        bb = (bx * bx + bz * bz) + by * by
        wx, wy, wz = aa * bx - bb * ax, aa * by - bb * ay, aa * bz - bb * az
        den = 2.0 * norm**2
        ox = p0x + (wy * cz - wz * cy) / den
        oy = p0y + (wz * cx - wx * cz) / den
        oz = p0z + (wx * cy - wy * cx) / den
        dx, dy, dz = ox - p0x, oy - p0y, oz - p0z
        r = np.sqrt(dx * dx + dy * dy + dz * dz)
        if not (ny >= min_up and r > min_radius and r <= max_radius and np.hypot(ox, oz) < r):
            continue
        ux, uy, uz = ny * 1.0 - nz * 0.0, nz * 0.0 - nx * 1.0, nx * 0.0 - ny * 0.0  # normal x (0, 0, 1)
        un = max(np.sqrt(ux * ux + uy * uy + uz * uz), 1e-12)
        ux, uy, uz = ux / un, uy / un, uz / un
        centre[m, 0], centre[m, 1], centre[m, 2] = ox, oy, oz
        radius[m] = r
        normal[m, 0], normal[m, 1], normal[m, 2] = nx, ny, nz
        u[m, 0], u[m, 1], u[m, 2] = ux, uy, uz
        v[m, 0], v[m, 1], v[m, 2] = ny * uz - nz * uy, nz * ux - nx * uz, nx * uy - ny * ux
        m += 1
    return centre[:m], radius[:m], normal[:m], u[:m], v[:m]


def loop_circles(
    p: np.ndarray, tri: np.ndarray, min_up: float, min_radius: float, max_radius: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """See :func:`_loop_circles` (coordinates [m] as float64, the triples' indices int64)."""
    return _loop_circles(_f64(p), _i64(tri), float(min_up), float(min_radius), float(max_radius))


@kernel()
def _line_fit(p: np.ndarray, a_idx: np.ndarray, b_idx: np.ndarray, width: float) -> np.ndarray:
    """(n,) bool: the returns ``p`` (n, 3) [m] within ``width`` [m] of the best RANSAC line through them,
    refitted: of the hypotheses through ``p[a_idx[h]]`` and ``p[b_idx[h]]`` (two distinct returns) the
    first with the most returns within ``width`` (:func:`_line_counts`), then the line through those
    returns' centroid along their principal axis (:func:`_scatter_eigen`)."""
    counts = _line_counts(p, a_idx, b_idx, width)
    best = 0
    for h in range(1, counts.shape[0]):
        if counts[h] > counts[best]:
            best = h
    n = p.shape[0]
    a, b = a_idx[best], b_idx[best]
    ux, uy, uz = p[b, 0] - p[a, 0], p[b, 1] - p[a, 1], p[b, 2] - p[a, 2]
    norm = max(np.sqrt(ux * ux + uy * uy + uz * uz), 1e-12)
    ux, uy, uz = ux / norm, uy / norm, uz / norm
    inl = np.empty(n, dtype=np.bool_)
    m = 0
    sx = sy = sz = 0.0
    for i in range(n):
        inl[i] = _off_line(p, i, p[a, 0], p[a, 1], p[a, 2], ux, uy, uz) <= width
        if inl[i]:
            sx, sy, sz = sx + p[i, 0], sy + p[i, 1], sz + p[i, 2]
            m += 1
    cx, cy, cz = sx / m, sy / m, sz / m  # the inliers' centroid (the hypothesis' two returns are among them)
    d = np.empty((m, 3))
    k = 0
    for i in range(n):
        if inl[i]:
            d[k, 0], d[k, 1], d[k, 2] = p[i, 0] - cx, p[i, 1] - cy, p[i, 2] - cz
            k += 1
    V = _scatter_eigen(d)[1]
    ex, ey, ez = V[0, 2], V[1, 2], V[2, 2]
    out = np.empty(n, dtype=np.bool_)
    for i in range(n):
        out[i] = _off_line(p, i, cx, cy, cz, ex, ey, ez) <= width
    return out


def line_fit(p: np.ndarray, a_idx: np.ndarray, b_idx: np.ndarray, width: float) -> np.ndarray:
    """See :func:`_line_fit` (coordinates [m] as float64, indices int64; at least one hypothesis)."""
    return _line_fit(_f64(p), _i64(a_idx), _i64(b_idx), float(width))


@kernel()
def _smooth_run(med: np.ndarray, max_jump: float) -> tuple[int, np.ndarray]:
    """The longest circular run of sectors with a value (``med``: NaN for none), one empty sector bridged,
    whose value changes by at most ``max_jump`` per sector step (twice that across a bridged one): ``(its
    length in sectors, at most K; which sectors with a value it holds)``; every one with a value when the run
    goes round."""
    k_all = med.shape[0]
    best = 0
    run = 0
    start = 0
    best_start = 0
    best_end = -1
    last = 0.0
    have_last = False
    gap = 0
    for j in range(2 * k_all):  # twice round: runs across sector 0
        k = j % k_all
        if np.isnan(med[k]):
            gap += 1
            if gap > 1:
                run = 0
                have_last = False
            continue
        if have_last and abs(med[k] - last) <= max_jump * (gap + 1):
            run += gap + 1
        else:
            run = 1
            start = j
        gap = 0
        last = med[k]
        have_last = True
        if run > best:
            best, best_start, best_end = run, start, j
    held = np.zeros(k_all, dtype=np.bool_)
    for j in range(best_start, best_end + 1):
        if not np.isnan(med[j % k_all]):
            held[j % k_all] = True
    if best >= k_all:
        for k in range(k_all):
            held[k] = not np.isnan(med[k])
    return min(best, k_all), held


def smooth_run(med: np.ndarray, max_jump: float) -> tuple[int, np.ndarray]:
    """See :func:`_smooth_run` (``med`` as float64)."""
    n, held = _smooth_run(_f64(med), float(max_jump))
    return int(n), held
