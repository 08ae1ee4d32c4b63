"""The order-2 correction of the library against the brute-force NumPy/SciPy reference
(compatcloud.reference.quadratic_correction: one global equality-constrained least-norm
solve over all coefficients and volumes, which checks its own constraints to 1e-10)."""

from __future__ import annotations

import functools

import numpy as np
import pytest
import scipy.linalg as la

import compatcloud as cc
from compatcloud import reference as ref

pytestmark = pytest.mark.heavy

VOLUME_WEIGHT = 100.0

CLOUDS = {
    "unit_square": lambda: cc.unit_square(n=10),
    "disc": lambda: cc.disc(n=10),
    "l_shape": lambda: cc.l_shape(n=12),
    "unit_cube": lambda: cc.unit_cube(n=5),
    "ball": lambda: cc.ball(n=6),
}


def _reference(cloud: cc.Cloud, ops: cc.Operators, method: str = "normal"):
    nbrs = ops.neighbours
    return ref.quadratic_correction(
        cloud.points,
        nbrs.offsets,
        nbrs.indices,
        cloud.boundary,
        cloud.surface,
        cloud.measure,
        ops.kernel,
        ops.h,
        volume_weight=VOLUME_WEIGHT,
        method=method,
    )


@functools.cache
def _case(name: str):
    """(cloud, ops, library's corrected ops, reference (A, V)), computed once per cloud."""
    cloud = CLOUDS[name]()
    ops = cc.operators(cloud, "r1")
    corrected = cc.correct(ops, order=2, volume_weight=VOLUME_WEIGHT, start_volumes="uniform")
    return cloud, ops, corrected, _reference(cloud, ops)


def _relative(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def _matrices(ops: cc.Operators, A: np.ndarray) -> list[np.ndarray]:
    """The d dense N×N matrices A^c of the coefficients (nnz, d) on the ops' pattern."""
    n = ops.cloud.n_nodes
    offsets = ops.neighbours.offsets.astype(np.int64)
    rows = np.repeat(np.arange(n), np.diff(offsets))
    cols = ops.neighbours.indices.astype(np.int64)
    out = []
    for c in range(A.shape[1]):
        dense = np.zeros((n, n))
        dense[rows, cols] = A[:, c]
        out.append(dense)
    return out


def _random_quadratic(dim: int, seed: int):
    """(u, ∇u, Δu) of u = α + b·x + xᵀ S x with random coefficients."""
    rng = np.random.default_rng(seed)
    alpha, b = rng.standard_normal(), rng.standard_normal(dim)
    S = rng.standard_normal((dim, dim))
    S = S + S.T

    def u(x):
        return alpha + x @ b + np.einsum("na,ab,nb->n", x, S, x)

    def grad(x):
        return b + 2.0 * x @ S

    return u, grad, 2.0 * np.trace(S)


@pytest.mark.parametrize("name", list(CLOUDS))
def test_library_matches_reference(name: str) -> None:
    cloud, _, corrected, (A, V) = _case(name)
    assert A.shape == corrected.coefficients.shape
    assert _relative(corrected.coefficients, A) <= 1e-8
    assert _relative(corrected.volumes, V) <= 1e-8


@pytest.mark.parametrize("name", list(CLOUDS))
def test_reference_is_exact_on_its_constraints(name: str) -> None:
    """The reference's output, checked from the definitions (not from its constraint
    matrix): rows exact on a random quadratic, duals of interior nodes exact on linear
    fields, Σ V = |Ω|, positive volumes."""
    cloud, ops, _, (A, V) = _case(name)
    x, d = cloud.points, cloud.dim
    assert np.all(V > 0.0)
    assert V.sum() == pytest.approx(cloud.measure, rel=1e-12)
    mats = _matrices(ops, A)
    scale = np.max(np.abs(A))
    u, grad, _ = _random_quadratic(d, seed=7)
    f, df = u(x), grad(x)
    spread = np.max(np.abs(f))
    for c in range(d):
        # rows: Σ_j A^c_ij u_j = V_i ∂_c u(x_i)
        assert np.max(np.abs(mats[c] @ f - V * df[:, c])) <= 1e-9 * scale * spread
    interior = cloud.interior
    rng = np.random.default_rng(11)
    b, alpha = rng.standard_normal(d), rng.standard_normal()
    g = alpha + x @ b
    for c in range(d):
        # duals: Γ_jc g_j − Σ_i A^c_ij g_i = V_j ∂_c g at interior j (Γ_j = 0 there)
        dual = cloud.surface[:, c] * g - mats[c].T @ g
        assert np.max(np.abs(dual - V * b[c])[interior]) <= 1e-9 * scale * np.max(np.abs(g))


@pytest.mark.parametrize("name", ["disc", "unit_square"])
def test_reference_solvers_agree(name: str) -> None:
    """Dense SVD (lstsq), dense Cholesky (normal) and sparse LU of the same problem, on a
    small disc (one dependent constraint: the rotation) and a square (none)."""
    cloud = getattr(cc, name)(n=6)
    ops = cc.operators(cloud, "r1")
    A, V = _reference(cloud, ops, "normal")
    for method in ("lstsq", "sparse"):
        A_m, V_m = _reference(cloud, ops, method)
        assert _relative(A_m, A) <= 1e-11
        assert _relative(V_m, V) <= 1e-11


@pytest.mark.parametrize("name", ["disc", "l_shape", "ball"])
def test_reference_quadratic_patch_test(name: str) -> None:
    """With K = Σ_c A_cᵀ diag(1/V) A_c and s = −Δu, the interior equations
    K_II u_I = V_I s_I − K_IB u_B give back a quadratic u (|x|² and a random one)."""
    cloud, ops, _, (A, V) = _case(name)
    x, d = cloud.points, cloud.dim
    mats = _matrices(ops, A)
    K = sum(a.T @ (a / V[:, None]) for a in mats)
    inner, outer = cloud.interior, cloud.boundary
    random_u, _, random_laplacian = _random_quadratic(d, seed=3)
    fields = [(np.sum(x * x, axis=1), 2.0 * d), (random_u(x), random_laplacian)]
    for u, laplacian in fields:
        rhs = V[inner] * (-laplacian) - K[np.ix_(inner, outer)] @ u[outer]
        solved = la.solve(K[np.ix_(inner, inner)], rhs, assume_a="sym")
        assert np.max(np.abs(solved - u[inner])) <= 1e-9 * np.max(np.abs(u))
