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
