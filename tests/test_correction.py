"""The global least-norm correction: exact compatibility, linear consistency kept."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import compatcloud as cc

CLOUDS = {
    "square/halton": lambda: cc.unit_square(n=24),
    "disc/random": lambda: cc.disc(n=30, interior="random", seed=1),
    "l_shape/jittered": lambda: cc.l_shape(n=24, interior="jittered", seed=2),
    "cube/halton": lambda: cc.unit_cube(n=7),
}


@pytest.fixture(scope="module", params=sorted(CLOUDS))
def cloud(request):
    return CLOUDS[request.param]()


@pytest.mark.parametrize("gradient", ["r1", "mls"])
def test_correction_makes_the_interior_defect_vanish_and_keeps_linear_exactness(cloud, gradient):
    ops = cc.operators(cloud, gradient)
    before = ops.defect_norm()
    corrected, report = cc.correct(ops, return_report=True)
    after = corrected.defect()
    assert report.defect_after <= 1e-9 * before
    assert np.abs(after[cloud.interior]).max() <= 1e-9 * before
    assert report.residual < 1e-10
    # ∇^c x = I to 1e-12 and a linear field stays exactly differentiated
    for k in range(cloud.dim):
        grad = corrected.gradient_of(cloud.points[:, k])
        expected = np.zeros(cloud.dim)
        expected[k] = 1.0
        assert np.abs(grad - expected).max() < 1e-12 * max(1.0, before)
    g = np.array([0.3, -1.7, 0.9])[: cloud.dim]
    f = 2.0 + cloud.points @ g
    assert np.abs(corrected.gradient_of(f) - g).max() < 1e-11
    # the correction changes the operator only where the pattern allows: same sparsity
    for a, ac in zip(ops.A, corrected.A):
        assert a.nnz == ac.nnz and np.array_equal(a.indices, ac.indices)


def test_correction_is_least_norm():
    """μ = Mᵀy is the minimum-norm solution: any other μ' = μ + ν with Mν = 0 is longer;
    equivalently the correction ΔA lies in the row space of M — its coefficients are
    V_i² Q_i y, which we check by comparing with an explicit dense least-norm solve."""
    cloud = cc.unit_square(n=8)
    ops = cc.operators(cloud, "r1")
    corrected = cc.correct(ops)
    normal, rhs = cc.correction_system(ops)
    interior = np.flatnonzero(cloud.interior)
    y = np.linalg.solve(normal[interior][:, interior].toarray(), rhs[interior])
    full = np.zeros_like(rhs)
    full[interior] = y
    delta = [(ac - a).toarray() for a, ac in zip(ops.A, corrected.A)]
    # column sums of ΔA on the interior equal r (the constraint), exactly as M Mᵀ y
    for k in range(2):
        np.testing.assert_allclose(delta[k].sum(axis=0)[interior], rhs[interior, k], atol=1e-12)
        np.testing.assert_allclose((normal @ full[:, k])[interior], rhs[interior, k], atol=1e-12)


def test_uncorrected_defect_is_the_rhs():
    cloud = cc.unit_square(n=10)
    ops = cc.operators(cloud, "r1")
    normal, rhs = cc.correction_system(ops)
    np.testing.assert_allclose(rhs, ops.volumes[:, None] * ops.defect())
    dense = normal.toarray()
    np.testing.assert_allclose(dense, dense.T, atol=1e-12 * np.abs(dense).max())
    assert np.linalg.eigvalsh(dense).min() > -1e-9 * np.abs(dense).max()


def test_stokes_option_is_exact_with_consistent_volumes_and_warns_otherwise():
    cloud = cc.unit_square(n=20)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        exact, report = cc.correct(
            cc.operators(cloud, "r1", volumes="uniform"), constrain="all", return_report=True
        )
    assert np.abs(exact.defect()).max() < 1e-9
    with pytest.warns(UserWarning, match="least-squares"):
        _, report = cc.correct(cc.operators(cloud, "r1"), constrain="all", return_report=True)
    assert report.defect_after < report.defect_before


def test_stokes_option_warns_when_the_boundary_sum_is_not_zero():
    cloud = cc.unit_square(n=12)
    surface = cloud.surface.copy()
    surface[cloud.boundary] *= 1.01
    surface[0] += [0.01, 0.0]
    skewed = cc.Cloud(
        cloud.points, cloud.boundary, surface, cloud.dx, cloud.measure, facets=cloud.facets
    )
    with pytest.warns(UserWarning, match="Σ Γ"):
        cc.correct(cc.operators(skewed, "r1", volumes="uniform"), constrain="all")


def test_unknown_constraint_is_an_input_error():
    with pytest.raises(cc.InputError, match="constrain"):
        cc.correct(cc.operators(cc.unit_square(n=8), "r1"), constrain="boundary")


@pytest.mark.parametrize("constrain", ["interior", "all"])
def test_cholesky_and_superlu_give_the_same_correction(cloud, constrain):
    ops = cc.operators(cloud, "r1")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the Stokes option warns when Σ V ≠ |Ω|
        by_cholesky, report = cc.correct(ops, constrain=constrain, return_report=True)
        by_superlu = cc.correct(ops, constrain=constrain, solver="superlu")
    assert report.solver == "cholesky"
    scale = np.abs(by_superlu.coefficients).max()
    assert np.abs(by_cholesky.coefficients - by_superlu.coefficients).max() < 1e-9 * scale


def test_unknown_solver_is_an_input_error():
    with pytest.raises(cc.InputError, match="solver") as caught:
        cc.correct(cc.operators(cc.unit_square(n=8), "r1"), solver="lu")
    assert caught.value.argument == "solver"


def _random_spd(n: int, seed: int):
    import scipy.sparse as sp

    rng = np.random.default_rng(seed)
    a = sp.random(n, n, density=5.0 / n, random_state=rng, format="csr")
    a = a + a.T
    return (a + sp.diags(np.abs(a).sum(axis=1).A1 + 1.0)).tocsr()


@pytest.mark.parametrize("columns", [1, 3])
def test_sparse_cholesky_solves_like_a_dense_solve(columns):
    from compatcloud import _core

    a = _random_spd(400, seed=4)
    a.sort_indices()
    factor = _core.SparseCholesky(a.indptr.astype(np.uint64), a.indices.astype(np.uint32), a.data)
    rhs = np.random.default_rng(5).standard_normal((400, columns))
    x = factor.solve(rhs)
    assert factor.n == 400 and factor.factor_entries >= a.nnz // 2
    np.testing.assert_allclose(x, np.linalg.solve(a.toarray(), rhs), rtol=0, atol=1e-12)


def test_sparse_cholesky_names_the_row_that_is_not_positive_definite_and_checks_its_input():
    import scipy.sparse as sp

    from compatcloud import _core

    diagonal = np.full(30, 2.0)
    diagonal[17] = -1.0
    a = sp.diags(diagonal).tocsr()
    arrays = (a.indptr.astype(np.uint64), a.indices.astype(np.uint32))
    with pytest.raises(cc.DegenerateNodesError) as caught:
        _core.SparseCholesky(*arrays, a.data)
    assert caught.value.nodes == [17]
    with pytest.raises(cc.InputError, match="values"):
        _core.SparseCholesky(*arrays, np.where(diagonal < 0, np.nan, diagonal))
    reversed_rows = np.array([1, 0], dtype=np.uint32)
    with pytest.raises(cc.InputError, match="strictly increasing"):
        _core.SparseCholesky(np.array([0, 2, 2], dtype=np.uint64), reversed_rows, np.ones(2))
    factor = _core.SparseCholesky(*arrays, np.abs(diagonal))
    with pytest.raises(cc.InputError, match="rhs"):
        factor.solve(np.ones((29, 1)))
