"""Pure NumPy/SciPy reference implementation of theory §2–4: the oracle of the tests and the
baseline of the benchmarks.

Everything is vectorised over nodes and pairs (no Python loop over either); the only loops
run over the d (or d + 1) coordinate components. Conventions (theory §2–3):

* pairs are directed, ``|x_i − x_j| < radius`` (strict), self pairs ``(i, i)`` included,
  stored as CSR ``(offsets, indices)`` with each row sorted ascending;
* ``W_ij = W(|x_i − x_j|)`` and ``∇W_ij = ∇W(x_i − x_j) = W'(|r|) r/|r|`` with
  ``r = x_i − x_j`` and ``∇W(0) = 0``;
* a gradient is d sparse matrices ``A^k`` with ``V_i ∇_i f = Σ_j A_ij f_j``;
* the dual gradient of 1 is ``∇*_i 1 = (Γ_i − Σ_j A_ji) / V_i``.

Typical use::

    offsets, indices = pairs(points, 2 * h)
    V = shepard_volumes(points, offsets, indices, "wendland_c2", h)
    A = gradient_matrices(points, offsets, indices, "wendland_c2", h, V, "r1")
    g = defect(A, V, surface)          # (N, d), ∇*1
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from .errors import DegenerateNodesError, InputError

__all__ = [
    "DEFAULT_KERNEL",
    "GRADIENTS",
    "KERNELS",
    "defect",
    "defect_r1_from_positions",
    "defect_sph_shepard_from_positions",
    "gradient_matrices",
    "kernel",
    "pairs",
    "quadratic_correction",
    "renormalisation",
    "shepard_volumes",
]

DEFAULT_KERNEL = "wendland_c2"
GRADIENTS = ("sph", "r0", "r1", "mls", "adami")

KernelFunction = Callable[[np.ndarray, float, int], tuple[np.ndarray, np.ndarray]]


# --------------------------------------------------------------------------------------
# Input checks
# --------------------------------------------------------------------------------------


def _as_points(points: np.ndarray) -> np.ndarray:
    """``points`` as a C-contiguous (N, d) float64 array with d = 2 or 3."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] not in (2, 3):
        raise InputError(
            f"points must have shape (N, 2) or (N, 3), got {points.shape}", argument="points"
        )
    return points


def _check_positive(value: float, argument: str) -> float:
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise InputError(f"{argument} must be positive and finite, got {value}", argument=argument)
    return value


def _check_dim(dim: int) -> int:
    if dim not in (2, 3):
        raise InputError(f"dim must be 2 or 3, got {dim}", argument="dim")
    return int(dim)


# --------------------------------------------------------------------------------------
# Neighbour pairs
# --------------------------------------------------------------------------------------


def _squared_distances(points: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """d2 = Σ_k (x_i,k − x_j,k)², summed in the order k = 0 .. d−1."""
    diff = points[i, 0] - points[j, 0]
    d2 = diff * diff
    for k in range(1, points.shape[1]):
        diff = points[i, k] - points[j, k]
        d2 += diff * diff
    return d2


def _half_pairs(points: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """The undirected pairs i < j with |x_i − x_j| < radius (strict), as two int64 arrays.

    ``cKDTree.query_pairs`` keeps ``|r| <= radius``; the strict test is recomputed as
    Σ_k (x_i,k − x_j,k)² < radius².
    """
    half = cKDTree(points).query_pairs(radius, output_type="ndarray")
    i = np.ascontiguousarray(half[:, 0], dtype=np.int64)
    j = np.ascontiguousarray(half[:, 1], dtype=np.int64)
    keep = _squared_distances(points, i, j) < radius * radius
    return i[keep], j[keep]


def pairs(points: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """All directed pairs (i, j) with |x_i − x_j| < radius, self pairs included, as CSR.

    Returns ``(offsets, indices)``: int64 arrays of shapes (N+1,) and (nnz,); the
    neighbours of node i are ``indices[offsets[i]:offsets[i+1]]``, sorted ascending.
    """
    points = _as_points(points)
    radius = _check_positive(radius, "radius")
    n = points.shape[0]
    i, j = _half_pairs(points, radius)
    nodes = np.arange(n, dtype=np.int64)
    # Row-major keys row·N + col: sorting them sorts rows and, within a row, columns.
    keys = np.concatenate([i * n + j, j * n + i, nodes * (n + 1)])
    keys.sort()
    rows, indices = np.divmod(keys, n) if n else (keys, keys)
    offsets = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=n), out=offsets[1:])
    return offsets, indices


def _pair_rows(offsets: np.ndarray, indices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The CSR expanded to pair arrays (i, j), one entry per stored pair."""
    offsets = np.asarray(offsets, dtype=np.int64)
    indices = np.asarray(indices, dtype=np.int64)
    n = offsets.shape[0] - 1
    if n < 0 or offsets[0] != 0 or offsets[-1] != indices.shape[0] or np.any(np.diff(offsets) < 0):
        raise InputError("offsets is not a valid CSR offset array", argument="offsets")
    rows = np.repeat(np.arange(n, dtype=np.int64), np.diff(offsets))
    return rows, indices


# --------------------------------------------------------------------------------------
# Kernels (theory §2): support 2h, q = r/h ∈ [0, 2], ∫W = 1 in dimension d
# --------------------------------------------------------------------------------------


def _wendland_c2(r: np.ndarray, h: float, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """W = σ (1 − q/2)^4 (2q + 1),  dW/dr = −5 σ q (1 − q/2)^3 / h;
    σ_2D = 7/(4π h²), σ_3D = 21/(16π h³) (Wendland 1995; Dehnen & Aly 2012)."""
    sigma = 7.0 / (4.0 * math.pi * h**2) if dim == 2 else 21.0 / (16.0 * math.pi * h**3)
    q = r / h
    t = np.maximum(1.0 - 0.5 * q, 0.0)
    t3 = t * t * t
    w = sigma * (t3 * t) * (2.0 * q + 1.0)
    dw = (-5.0 * sigma / h) * q * t3
    return w, dw


def _wendland_c4(r: np.ndarray, h: float, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """W = σ (1 − q/2)^6 (35q²/12 + 3q + 1),  dW/dr = −(14/3) σ q (1 + 5q/2)(1 − q/2)^5 / h;
    σ_2D = 9/(4π h²), σ_3D = 495/(256π h³)."""
    sigma = 9.0 / (4.0 * math.pi * h**2) if dim == 2 else 495.0 / (256.0 * math.pi * h**3)
    q = r / h
    t = np.maximum(1.0 - 0.5 * q, 0.0)
    t5 = t**5
    w = sigma * (t5 * t) * ((35.0 / 12.0) * q * q + 3.0 * q + 1.0)
    dw = (-(14.0 / 3.0) * sigma / h) * q * (1.0 + 2.5 * q) * t5
    return w, dw


def _cubic_spline(r: np.ndarray, h: float, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """W = σ (1 − 1.5q² + 0.75q³) for q < 1, σ (2 − q)³/4 for 1 ≤ q < 2, 0 beyond;
    σ_2D = 10/(7π h²), σ_3D = 1/(π h³) (Monaghan & Lattanzio 1985)."""
    sigma = 10.0 / (7.0 * math.pi * h**2) if dim == 2 else 1.0 / (math.pi * h**3)
    q = r / h
    t = np.maximum(2.0 - q, 0.0)
    inner = q < 1.0
    w = np.where(inner, 1.0 - 1.5 * q * q + 0.75 * q**3, 0.25 * t**3) * sigma
    dw = np.where(inner, -3.0 * q + 2.25 * q * q, -0.75 * t * t) * (sigma / h)
    return w, dw


def _quintic_spline(r: np.ndarray, h: float, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Morris (1996) quintic in s = 1.5q = r/h', h' = 2h/3 (support 3h' = 2h):
    W = σ [(3 − s)^5 − 6(2 − s)^5 + 15(1 − s)^5], each term only where positive;
    σ_2D = 7/(478π h'²), σ_3D = 1/(120π h'³)."""
    hp = 2.0 * h / 3.0
    sigma = 7.0 / (478.0 * math.pi * hp**2) if dim == 2 else 1.0 / (120.0 * math.pi * hp**3)
    s = r / hp
    t3 = np.maximum(3.0 - s, 0.0)
    t2 = np.maximum(2.0 - s, 0.0)
    t1 = np.maximum(1.0 - s, 0.0)
    t3_4, t2_4, t1_4 = t3**4, t2**4, t1**4
    w = sigma * (t3_4 * t3 - 6.0 * t2_4 * t2 + 15.0 * t1_4 * t1)
    dw = (-5.0 * sigma / hp) * (t3_4 - 6.0 * t2_4 + 15.0 * t1_4)
    return w, dw


_KERNELS: dict[str, KernelFunction] = {
    "wendland_c2": _wendland_c2,
    "wendland_c4": _wendland_c4,
    "cubic_spline": _cubic_spline,
    "quintic_spline": _quintic_spline,
}
KERNELS = tuple(_KERNELS)


def _kernel_function(name: str) -> KernelFunction:
    try:
        return _KERNELS[name]
    except (KeyError, TypeError):
        raise InputError(
            f"unknown kernel {name!r}; expected one of {', '.join(KERNELS)}", argument="kernel"
        ) from None


def kernel(name: str, r: np.ndarray, h: float, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """(W(r), dW/dr) of kernel ``name`` at distances ``r >= 0`` with smoothing length h.

    Support radius 2h (W = dW/dr = 0 for q = r/h >= 2), normalised to ∫W = 1 in
    dimension ``dim`` (2 or 3). ``name`` is one of :data:`KERNELS`.
    """
    function = _kernel_function(name)
    h = _check_positive(h, "h")
    dim = _check_dim(dim)
    return function(np.asarray(r, dtype=np.float64), h, dim)


def _pair_kernel(
    points: np.ndarray, rows: np.ndarray, cols: np.ndarray, name: str, h: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per pair: r = x_i − x_j (npairs, d), W_ij and ∇W_ij = W'(|r|) r/|r| (0 at r = 0)."""
    function = _kernel_function(name)
    h = _check_positive(h, "h")
    r = points[rows] - points[cols]
    dist = np.sqrt(_squared_distances(points, rows, cols))
    w, dw = function(dist, h, points.shape[1])
    factor = np.divide(dw, dist, out=np.zeros_like(dw), where=dist > 0.0)
    return r, w, factor[:, None] * r


# --------------------------------------------------------------------------------------
# Volumes, renormalisation, gradient matrices, dual gradient (theory §1, §3, §4)
# --------------------------------------------------------------------------------------


def shepard_volumes(
    points: np.ndarray, offsets: np.ndarray, indices: np.ndarray, kernel: str, h: float
) -> np.ndarray:
    """V_i = 1 / Σ_j W(x_i − x_j), j over all neighbours of i including i itself."""
    points = _as_points(points)
    rows, cols = _pair_rows(offsets, indices)
    _, w, _ = _pair_kernel(points, rows, cols, kernel, h)
    return 1.0 / np.bincount(rows, weights=w, minlength=points.shape[0])


def _inverse(matrices: np.ndarray, what: str) -> np.ndarray:
    """np.linalg.inv on a (N, m, m) stack; singular members raise DegenerateNodesError."""
    try:
        return np.linalg.inv(matrices)
    except np.linalg.LinAlgError:
        rank = np.linalg.matrix_rank(matrices)
        nodes = np.flatnonzero(rank < matrices.shape[-1])
        raise DegenerateNodesError(
            f"singular {what} at {nodes.size} nodes (first: node {nodes[:1].tolist()}): "
            "too few or collinear neighbours",
            nodes=nodes.tolist(),
        ) from None


def renormalisation(
    points: np.ndarray,
    offsets: np.ndarray,
    indices: np.ndarray,
    kernel: str,
    h: float,
    volumes: np.ndarray,
) -> np.ndarray:
    """B (N, d, d) of the R1 gradient: B_i^{-1} = Σ_j V_j ∇W_ij ⊗ (x_j − x_i),
    entry [a, b] = Σ_j V_j ∇W_ij[a] (x_j − x_i)[b]."""
    points = _as_points(points)
    rows, cols = _pair_rows(offsets, indices)
    r, _, grad = _pair_kernel(points, rows, cols, kernel, h)
    return _renormalisation_from_pairs(rows, cols, r, grad, np.asarray(volumes), len(points))


def _renormalisation_from_pairs(
    rows: np.ndarray, cols: np.ndarray, r: np.ndarray, grad: np.ndarray, V: np.ndarray, n: int
) -> np.ndarray:
    d = r.shape[1]
    weighted = V[cols][:, None] * grad
    binv = np.empty((n, d, d))
    for a in range(d):
        for b in range(d):
            # (x_j − x_i)[b] = −r[b]
            binv[:, a, b] = -np.bincount(rows, weights=weighted[:, a] * r[:, b], minlength=n)
    return _inverse(binv, "renormalisation matrix B_i^{-1}")


def _mls_coefficients(
    rows: np.ndarray, r: np.ndarray, w: np.ndarray, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per pair (npairs, d) the gradient rows W_ij (M_i^{-1} P_j)[1:], P_j = [1, x_j − x_i],
    M_i = Σ_j W_ij P_j P_jᵀ; and the moment matrices M (N, d+1, d+1)."""
    d = r.shape[1]
    basis = np.empty((r.shape[0], d + 1))
    basis[:, 0] = 1.0
    basis[:, 1:] = -r
    moments = np.empty((n, d + 1, d + 1))
    for a in range(d + 1):
        for b in range(a, d + 1):
            moments[:, a, b] = np.bincount(rows, weights=w * basis[:, a] * basis[:, b], minlength=n)
            moments[:, b, a] = moments[:, a, b]
    minv = _inverse(moments, "MLS moment matrix M_i")
    coefficients = np.einsum("pab,pb->pa", minv[rows, 1:, :], basis)
    return w[:, None] * coefficients, moments


def gradient_matrices(
    points: np.ndarray,
    offsets: np.ndarray,
    indices: np.ndarray,
    kernel: str,
    h: float,
    volumes: np.ndarray,
    gradient: str,
) -> list[sp.csr_matrix]:
    """The d sparse N×N matrices A^k of V_i ∇_i f = Σ_j A_ij f_j (theory §3), CSR with the
    pattern of (offsets, indices) (diagonal stored explicitly):

    * ``sph``:   A_ij = V_i V_j ∇W_ij
    * ``r0``:    A_ij = V_i V_j ∇W_ij (j ≠ i),      A_ii = −Σ_{j≠i} A_ij
    * ``r1``:    A_ij = V_i V_j B_i ∇W_ij (j ≠ i),  A_ii = −Σ_{j≠i} A_ij
    * ``mls``:   A_ij = V_i W_ij (M_i^{-1} P_j)[1:], P_j = [1, x_j − x_i],
      M_i = Σ_j W_ij P_j P_jᵀ (linear "diffuse derivative")
    * ``adami``: A_ij = (V_i² + V_j²) ∇W_ij
    """
    points = _as_points(points)
    n = points.shape[0]
    V = np.asarray(volumes, dtype=np.float64)
    if V.shape != (n,):
        raise InputError(f"volumes must have shape ({n},), got {V.shape}", argument="volumes")
    rows, cols = _pair_rows(offsets, indices)
    r, w, grad = _pair_kernel(points, rows, cols, kernel, h)
    if gradient == "sph":
        data = (V[rows] * V[cols])[:, None] * grad
    elif gradient == "r0":
        data = _with_diagonal((V[rows] * V[cols])[:, None] * grad, rows, cols, n)
    elif gradient == "r1":
        B = _renormalisation_from_pairs(rows, cols, r, grad, V, n)
        corrected = np.einsum("pab,pb->pa", B[rows], grad)
        data = _with_diagonal((V[rows] * V[cols])[:, None] * corrected, rows, cols, n)
    elif gradient == "mls":
        coefficients, _ = _mls_coefficients(rows, r, w, n)
        data = V[rows][:, None] * coefficients
    elif gradient == "adami":
        data = (V[rows] ** 2 + V[cols] ** 2)[:, None] * grad
    else:
        raise InputError(
            f"unknown gradient {gradient!r}; expected one of {', '.join(GRADIENTS)}",
            argument="gradient",
        )
    offsets = np.asarray(offsets, dtype=np.int64)
    return [
        sp.csr_matrix((np.ascontiguousarray(data[:, k]), cols, offsets), shape=(n, n))
        for k in range(points.shape[1])
    ]


def _with_diagonal(data: np.ndarray, rows: np.ndarray, cols: np.ndarray, n: int) -> np.ndarray:
    """Set the diagonal entries to A_ii = −Σ_{j≠i} A_ij (every row must store its diagonal)."""
    data = data.copy()
    diagonal = rows == cols
    if np.count_nonzero(diagonal) != n:
        raise InputError(
            "the neighbour lists must contain every self pair (i, i)", argument="indices"
        )
    data[diagonal] = 0.0
    for k in range(data.shape[1]):
        data[diagonal, k] = -np.bincount(rows, weights=data[:, k], minlength=n)
    return data


def defect(A: list[sp.spmatrix], volumes: np.ndarray, surface: np.ndarray) -> np.ndarray:
    """∇*1 (N, d): ∇*_i 1 = (Γ_i − Σ_j A_ji) / V_i (column sums of each A^k)."""
    V = np.asarray(volumes, dtype=np.float64)
    gamma = np.asarray(surface, dtype=np.float64)
    columns = np.stack([np.asarray(a.sum(axis=0)).ravel() for a in A], axis=1)
    return (gamma - columns) / V[:, None]


# --------------------------------------------------------------------------------------
# Fast defects from positions (the benchmark baselines)
# --------------------------------------------------------------------------------------


def _shepard_half(
    points: np.ndarray, h: float, name: str
) -> tuple[np.ndarray, np.ndarray, list[np.ndarray], np.ndarray, np.ndarray]:
    """From undirected pairs i < j: (i, j, r = x_i − x_j by component, F = W'(|r|)/|r|,
    V Shepard).

    ∇W_ij = F r and ∇W_ji = −F r. Pairs at |r| = 0 (duplicate nodes) get F = 0; no strict
    radius filter is needed here since W and W' vanish at q = 2.
    """
    function = _kernel_function(name)
    h = _check_positive(h, "h")
    n, dim = points.shape
    half = cKDTree(points).query_pairs(2.0 * h, output_type="ndarray")
    i = np.ascontiguousarray(half[:, 0])
    j = np.ascontiguousarray(half[:, 1])
    del half
    columns = [np.ascontiguousarray(points[:, k]) for k in range(dim)]
    r = [x[i] - x[j] for x in columns]
    d2 = r[0] * r[0]
    for k in range(1, dim):
        d2 += r[k] * r[k]
    dist = np.sqrt(d2, out=d2)
    w, dw = function(dist, h, dim)
    F = np.divide(dw, dist, out=np.zeros_like(dw), where=dist > 0.0)
    w0 = function(np.zeros(1), h, dim)[0][0]
    sums = np.bincount(i, weights=w, minlength=n)
    sums += np.bincount(j, weights=w, minlength=n)
    sums += w0
    return i, j, r, F, 1.0 / sums


def _antisymmetric_sum(
    i: np.ndarray, j: np.ndarray, to_i: np.ndarray, to_j: np.ndarray, n: int
) -> np.ndarray:
    """s_i = Σ_{pairs (i, j)} to_i − Σ_{pairs (j, i)} to_j, by np.bincount."""
    return np.bincount(i, weights=to_i, minlength=n) - np.bincount(j, weights=to_j, minlength=n)


def _check_surface(surface: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    surface = np.asarray(surface, dtype=np.float64)
    if surface.shape != shape:
        raise InputError(
            f"surface must have shape {shape}, got {surface.shape}", argument="surface"
        )
    return surface


def defect_sph_shepard_from_positions(
    points: np.ndarray, surface: np.ndarray, h: float, kernel: str = DEFAULT_KERNEL
) -> np.ndarray:
    """SPH ∇*1 with Shepard volumes from positions: ∇*_i 1 = Γ_i/V_i + Σ_j V_j ∇W_ij.

    (From the column sums of A_ij = V_i V_j ∇W_ij and ∇W_ji = −∇W_ij.)
    """
    return sph_shepard_state(points, surface, h, kernel)[0]


def sph_shepard_state(
    points: np.ndarray, surface: np.ndarray, h: float, kernel: str = DEFAULT_KERNEL
) -> tuple[np.ndarray, np.ndarray]:
    """(∇*1 of SPH with Shepard volumes (N, d), the Shepard volumes V (N,)): what one
    adaptation iteration with the SPH residual needs, the NumPy way."""
    points = _as_points(points)
    n, dim = points.shape
    surface = _check_surface(surface, (n, dim))
    i, j, r, F, V = _shepard_half(points, h, kernel)
    out = surface / V[:, None]
    fi, fj = V[j] * F, V[i] * F
    for a in range(dim):
        out[:, a] += _antisymmetric_sum(i, j, fi * r[a], fj * r[a], n)
    return out, V


def _symmetric_inverse(binv: list[list[np.ndarray]]) -> list[list[np.ndarray]]:
    """Closed-form inverse of a stack of symmetric 2×2 or 3×3 matrices given by components;
    singular members raise DegenerateNodesError."""
    d = len(binv)
    if d == 2:
        (a, b), (_, c) = binv
        det = a * c - b * b
        cof = [[c, -b], [-b, a]]
    else:
        (a, b, c), (_, e, f), (_, _, k) = binv
        c00, c01, c02 = e * k - f * f, c * f - b * k, b * f - c * e
        c11, c12, c22 = a * k - c * c, b * c - a * f, a * e - b * b
        det = a * c00 + b * c01 + c * c02
        cof = [[c00, c01, c02], [c01, c11, c12], [c02, c12, c22]]
    bad = ~(np.abs(det) > 0.0)
    if bad.any():
        nodes = np.flatnonzero(bad)
        raise DegenerateNodesError(
            f"singular renormalisation matrix B_i^{{-1}} at {nodes.size} nodes "
            f"(first: node {nodes[0]}): too few or collinear neighbours",
            nodes=nodes.tolist(),
        )
    inv_det = 1.0 / det
    return [[cof[a][b] * inv_det for b in range(d)] for a in range(d)]


def defect_r1_from_positions(
    points: np.ndarray, surface: np.ndarray, h: float, kernel: str = DEFAULT_KERNEL
) -> np.ndarray:
    """R1 ∇*1 with Shepard volumes from positions, without sparse matrices:

        ∇*_i 1 = Γ_i/V_i + Σ_j V_j (B_i + B_j) ∇W_ij
               = Γ_i/V_i + B_i g_i + Σ_j V_j B_j ∇W_ij,   g_i = Σ_j V_j ∇W_ij.

    Derivation: with A_ij = V_i V_j B_i ∇W_ij (j ≠ i), A_ii = −Σ_{j≠i} A_ij and
    ∇W_ji = −∇W_ij, the column sum is Σ_j A_ji = −V_i Σ_j V_j (B_i + B_j) ∇W_ij.
    Here ∇W_ij = F_ij r_ij (r_ij = x_i − x_j), so B_i^{-1} = −Σ_j V_j F_ij r_ij ⊗ r_ij is
    symmetric and is inverted in closed form.
    """
    points = _as_points(points)
    n, dim = points.shape
    surface = _check_surface(surface, (n, dim))
    i, j, r, F, V = _shepard_half(points, h, kernel)
    fi, fj = V[j] * F, V[i] * F  # pair weights seen from i and from j
    del F
    # V_j ∇W_ij (to i) and V_i ∇W_ij (to j), by component
    wi = [fi * x for x in r]
    wj = [fj * x for x in r]
    del fi, fj
    # B^{-1}[a][b] = −Σ_j V_j ∇W_ij[a] r_ij[b] (symmetric: the upper triangle only)
    binv: list[list[np.ndarray]] = [[None] * dim for _ in range(dim)]  # type: ignore[list-item]
    for a in range(dim):
        for b in range(a, dim):
            binv[a][b] = -(
                np.bincount(i, weights=wi[a] * r[b], minlength=n)
                + np.bincount(j, weights=wj[a] * r[b], minlength=n)
            )
            binv[b][a] = binv[a][b]
    del r
    B = _symmetric_inverse(binv)
    del binv
    # B_i g_i, g_i = Σ_j V_j ∇W_ij
    g = [_antisymmetric_sum(i, j, wi[b], wj[b], n) for b in range(dim)]
    out = surface / V[:, None]
    for a in range(dim):
        out[:, a] += sum(B[a][b] * g[b] for b in range(dim))
    for a in range(dim):
        # Σ_j V_j B_j ∇W_ij: pair (i, j) gives B_j (V_j ∇W_ij) to i and −B_i (V_i ∇W_ij) to j
        to_i = B[a][0][j] * wi[0]
        to_j = B[a][0][i] * wj[0]
        for b in range(1, dim):
            to_i += B[a][b][j] * wi[b]
            to_j += B[a][b][i] * wj[b]
        out[:, a] += _antisymmetric_sum(i, j, to_i, to_j, n)
    return out


# --------------------------------------------------------------------------------------
# The order-2 correction (quadratic rows, linear duals, corrected volumes), by brute force
# --------------------------------------------------------------------------------------


def _quadratic_basis(y: np.ndarray) -> np.ndarray:
    """Per pair (npairs, m): the monomials [1, y_1..y_d, y_a y_b (a ≤ b)] of y (npairs, d);
    m = 6 in 2D, 10 in 3D."""
    d = y.shape[1]
    columns = [np.ones(y.shape[0])] + [y[:, a] for a in range(d)]
    columns += [y[:, a] * y[:, b] for a in range(d) for b in range(a, d)]
    return np.stack(columns, axis=1)


def _min_norm_solve(M: sp.csr_matrix, r: np.ndarray, method: str) -> np.ndarray:
    """The minimum-norm u of the consistent (possibly rank-deficient) system M u = r.

    * ``lstsq``: scipy.linalg.lstsq (SVD, gelsd) of the dense M, singular values below
      1e-10 of the largest treated as zero (slow: seconds already at 2000 × 4000);
    * ``normal``: u = Mᵀ y with (M Mᵀ) y = r, by a Cholesky factorisation of the dense
      G = M Mᵀ + δ I (δ = 1e-12 of its largest diagonal entry) and iterative refinement
      (iterated Tikhonov): every iterate lies in range(Mᵀ), so the limit is the
      minimum-norm solution, and the dependent rows only add the null space of M Mᵀ;
    * ``sparse``: the same with a SuperLU factorisation of the sparse G (minimum degree
      ordering, no pivoting: G is symmetric positive definite).
    """
    import scipy.linalg as la

    if method == "lstsq":
        u, *_ = la.lstsq(M.toarray(), r, cond=1e-10, lapack_driver="gelsd")
        return u
    G = (M @ M.T).tocsc()
    delta = 1e-12 * float(G.diagonal().max())
    if method == "normal":
        dense = G.toarray()
        dense[np.diag_indices_from(dense)] += delta
        factor = la.cho_factor(dense, lower=True, overwrite_a=True, check_finite=False)

        def solve(b):
            return la.cho_solve(factor, b, check_finite=False)

    elif method == "sparse":
        from scipy.sparse.linalg import splu

        lu = splu(
            (G + delta * sp.identity(G.shape[0], format="csc")).tocsc(),
            permc_spec="MMD_AT_PLUS_A",
            diag_pivot_thresh=0.0,
            options={"SymmetricMode": True},
        )
        solve = lu.solve
    else:
        raise InputError(
            f"unknown method {method!r}; expected normal, sparse or lstsq", argument="method"
        )
    MT = M.T.tocsr()
    u = np.zeros(M.shape[1])
    scale = float(np.max(np.abs(r))) or 1.0
    for _ in range(50):
        residual = r - M @ u
        if np.max(np.abs(residual)) <= 1e-15 * scale:
            break
        u += MT @ solve(residual)
    return u


def quadratic_correction(
    points: np.ndarray,
    offsets: np.ndarray,
    indices: np.ndarray,
    boundary: np.ndarray,
    surface: np.ndarray,
    measure: float,
    kernel: str,
    h: float,
    volume_weight: float = 100.0,
    method: str = "normal",
    tolerance: float = 1e-10,
) -> tuple[np.ndarray, np.ndarray]:
    """The order-2 correction by one global equality-constrained least-norm solve.

    Unknowns: every coefficient A^c_ij of the pattern (offsets, indices) with ω_ij > 0
    (the others stay at their start) and every volume V_i. With ω_ij = W(|x_j − x_i|)/W(0),
    local monomials P_i = [1, y, y_a y_b (a ≤ b)] of y = (x_j − x_i)/h over j ∈ N(i) and
    c_c = e_{1+c}/h (their x_c-derivatives at x_i):

    * start: g^c_i = Ω_i P_i (P_iᵀ Ω_i P_i)⁻¹ c_c, V⁰ = |Ω| w_i / Σ w (w = 1 interior,
      1/2 boundary), A⁰^c_ij = V⁰_i g^c_ij;
    * rows (every i, c, monomial p of P_i): Σ_j A^c_ij p(x_j) = V_i ∂_c p(x_i);
    * duals (interior j, every c, p ∈ {1, (x − x_j)_m/h}):
      Σ_i A^c_ij p(x_i) + V_j ∂_c p(x_j) = Γ_jc p(x_j) (= 0: Γ_j = 0 on interior nodes);
    * minimise Σ_i [Σ_c Σ_j (A^c_ij − A⁰^c_ij)²/ω_ij + κ ‖g_i‖² (V_i − V⁰_i)²],
      ‖g_i‖² = Σ_c Σ_j (g^c_ij)²/ω_ij, κ = ``volume_weight``;
    * then (A, V) is scaled by |Ω| / Σ V.

    Solved over all unknowns at once: with u = W^{1/2}(z − z⁰), the minimum-norm solution
    of the (row-equilibrated) C W^{-1/2} u = −C z⁰; the constraints may be dependent (one
    rotation on a disc, three on a ball). ``method``: "normal" (Cholesky of the dense
    C W⁻¹ Cᵀ with refinement; default), "sparse" (the same, sparse LU) or "lstsq" (dense
    SVD of C W^{-1/2}); dense: small clouds only (a few hundred nodes).

    Returns (coefficients (nnz, d) aligned with the CSR, volumes (N,)). Raises
    ConvergenceError if a constraint is violated by more than ``tolerance`` relative to
    Σ_k |C_rk| ẑ_k of its row (ẑ = max |A| on the coefficients, max |V| on the volumes).
    """
    from .errors import ConvergenceError

    points = _as_points(points)
    n, d = points.shape
    h = _check_positive(h, "h")
    rows, cols = _pair_rows(offsets, indices)
    nnz = rows.shape[0]
    boundary = np.asarray(boundary, dtype=bool)
    surface = _check_surface(surface, (n, d))
    interior = ~boundary
    if np.any(surface[interior] != 0.0):
        raise InputError("surface must vanish on interior nodes", argument="surface")

    # kernel metric, local monomials, MLS gradient stencil g (npairs, d)
    function = _kernel_function(kernel)
    w, _ = function(np.sqrt(_squared_distances(points, rows, cols)), h, d)
    omega = w / function(np.zeros(1), h, d)[0][0]
    y = (points[cols] - points[rows]) / h
    Q = _quadratic_basis(y)
    m = Q.shape[1]
    moments = np.empty((n, m, m))
    for a in range(m):
        for b in range(a, m):
            moments[:, a, b] = np.bincount(rows, weights=omega * Q[:, a] * Q[:, b], minlength=n)
            moments[:, b, a] = moments[:, a, b]
    minv = _inverse(moments, "quadratic MLS moment matrix")
    g = omega[:, None] * np.einsum("pa,pac->pc", Q, minv[rows][:, :, 1 : d + 1]) / h
    free = omega > 0.0
    inv_omega = np.divide(1.0, omega, out=np.zeros_like(omega), where=free)
    gnorm2 = np.bincount(rows, weights=(g * g).sum(axis=1) * inv_omega, minlength=n)
    weights_n = np.where(boundary, 0.5, 1.0)
    V0 = float(measure) * weights_n / weights_n.sum()
    A0 = V0[rows][:, None] * g

    # unknowns z = [A^1 (nnz), …, A^d (nnz), V (N)]; constraints C z = 0
    n_unknowns = d * nnz + n
    pair_ids = np.arange(nnz)
    entries_r, entries_c, entries_v = [], [], []

    def add(r_index, c_index, values):
        entries_r.append(np.asarray(r_index, dtype=np.int64).ravel())
        entries_c.append(np.asarray(c_index, dtype=np.int64).ravel())
        entries_v.append(np.asarray(values, dtype=np.float64).ravel())

    nodes = np.arange(n)
    for c in range(d):
        for a in range(m):  # rows: Σ_j A^c_ij p_a(x_j) − V_i ∂_c p_a(x_i) = 0
            add((rows * d + c) * m + a, c * nnz + pair_ids, Q[:, a])
        add((nodes * d + c) * m + 1 + c, d * nnz + nodes, np.full(n, -1.0 / h))
    n_rows = n * d * m
    dual_index = np.full(n, -1, dtype=np.int64)
    dual_index[interior] = np.arange(np.count_nonzero(interior))
    in_dual = interior[cols]
    k_dual, j_dual = pair_ids[in_dual], dual_index[cols[in_dual]]
    inner = np.flatnonzero(interior)
    for c in range(d):
        base = n_rows + (j_dual * d + c) * (d + 1)
        add(base, c * nnz + k_dual, np.ones(k_dual.size))  # p = 1
        for a in range(d):  # p = (x − x_j)_a / h at x_i: −y_a of pair (i, j)
            add(base + 1 + a, c * nnz + k_dual, -y[k_dual, a])
        add(
            n_rows + (dual_index[inner] * d + c) * (d + 1) + 1 + c,
            d * nnz + inner,
            np.full(inner.size, 1.0 / h),
        )
    n_constraints = n_rows + inner.size * d * (d + 1)
    C = sp.csr_matrix(
        (np.concatenate(entries_v), (np.concatenate(entries_r), np.concatenate(entries_c))),
        shape=(n_constraints, n_unknowns),
    )

    z0 = np.concatenate([A0.T.ravel(), V0])
    weight = np.concatenate([np.tile(inv_omega, d), volume_weight * gnorm2])
    unknown = np.concatenate([np.tile(free, d), np.ones(n, dtype=bool)])
    columns = np.flatnonzero(unknown)
    M = C[:, columns] @ sp.diags(1.0 / np.sqrt(weight[columns]))
    rhs = -(C @ z0)
    norms = np.sqrt(np.asarray(M.multiply(M).sum(axis=1)).ravel())
    M = (sp.diags(1.0 / norms) @ M).tocsr()
    rhs /= norms
    u = _min_norm_solve(M, rhs, method)
    z = z0.copy()
    z[columns] += u / np.sqrt(weight[columns])

    # each row relative to Σ_k |C_rk| ẑ_k, ẑ = max |A| on coefficients, max |V| on volumes
    typical = np.concatenate(
        [np.full(d * nnz, np.max(np.abs(z[: d * nnz]))), np.full(n, z[-n:].max())]
    )
    residual = np.abs(C @ z)
    scale = abs(C) @ typical
    worst = int(np.argmax(residual / scale))
    if not residual[worst] <= tolerance * scale[worst]:
        raise ConvergenceError(
            f"constraint {worst} of {n_constraints} violated: |C z| = {residual[worst]:.3e}, "
            f"Σ|C||z| = {scale[worst]:.3e}",
            residual=float(residual[worst] / scale[worst]),
        )
    z *= float(measure) / z[d * nnz :].sum()
    return np.ascontiguousarray(z[: d * nnz].reshape(d, nnz).T), z[d * nnz :].copy()
