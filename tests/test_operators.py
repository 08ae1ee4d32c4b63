"""Gradients, duals and the defect: exactness, integration by parts, agreement with the
NumPy reference, laziness."""

from __future__ import annotations

import numpy as np
import pytest

import compatcloud as cc
from compatcloud import reference

CLOUDS = {
    "square/halton": lambda: cc.unit_square(n=20),
    "disc/random": lambda: cc.disc(n=30, interior="random", seed=2),
    "l_shape/jittered": lambda: cc.l_shape(n=24, interior="jittered", seed=1),
    "cube/halton": lambda: cc.unit_cube(n=7),
    "ball/jittered": lambda: cc.ball(n=12, interior="jittered", seed=4),
}


@pytest.fixture(scope="module", params=sorted(CLOUDS))
def cloud(request):
    return CLOUDS[request.param]()


def _linear_field(cloud):
    g = np.array([0.7, -1.3, 2.1])[: cloud.dim]
    return 0.4 + cloud.points @ g, g


@pytest.mark.parametrize("gradient", ["r1", "mls"])
@pytest.mark.parametrize("volumes", ["shepard", "uniform"])
def test_r1_and_mls_differentiate_linear_fields_exactly(cloud, gradient, volumes):
    f, g = _linear_field(cloud)
    ops = cc.operators(cloud, gradient, volumes=volumes)
    grad = ops.gradient_of(f)
    assert np.abs(grad - g).max() <= 1e-12 * np.abs(g).max()
    np.testing.assert_allclose(ops.divergence(cloud.points), cloud.dim, atol=1e-12 * cloud.dim)


@pytest.mark.parametrize("gradient", ["sph", "r0", "adami"])
def test_sph_and_r0_are_not_linearly_exact(cloud, gradient):
    f, g = _linear_field(cloud)
    ops = cc.operators(cloud, gradient)
    assert np.abs(ops.gradient_of(f)[cloud.interior] - g).max() > 1e-2


def test_r0_differentiates_constants_exactly_sph_does_not(cloud):
    ones = np.ones(cloud.n_nodes)
    assert np.abs(cc.operators(cloud, "r0").gradient_of(ones)).max() < 1e-10
    assert np.abs(cc.operators(cloud, "sph").gradient_of(ones)).max() > 1e-1


def _reference_matrices(ops):
    """The NumPy reference's A^k of ``ops``'s cloud, neighbours, kernel and volumes."""
    nb = ops.neighbours
    return reference.gradient_matrices(
        ops.cloud.points,
        nb.offsets.astype(np.int64),
        nb.indices.astype(np.int64),
        ops.kernel,
        ops.h,
        ops.volumes,
        ops.gradient,
    )


def _perturbed(cloud, seed=5):
    """The cloud with its interior nodes moved by up to 0.2 dx in each coordinate (they
    start at least dx/2 inside, so they stay inside)."""
    import dataclasses

    rng = np.random.default_rng(seed)
    points = cloud.points.copy()
    move = rng.uniform(-0.2, 0.2, size=points.shape) * cloud.dx
    points[cloud.interior] += move[cloud.interior]
    return dataclasses.replace(cloud, points=points)


@pytest.mark.parametrize("gradient", ["r0", "r1", "mls"])
def test_volume_weighted_matrix_free_defect_sums_to_the_boundary_sum(cloud, gradient):
    """Σ_i V_i ∇*_i 1 = Σ_i Γ_i over all nodes for gradients whose rows sum to zero, with
    ∇*1 from the core's matrix-free kernel (which never forms A or its row sums), on a
    perturbed cloud; and that kernel equals the dual of 1 of the assembled matrices."""
    ops = cc.operators(_perturbed(cloud), gradient)
    free = ops.defect()
    total = (ops.volumes[:, None] * free).sum(axis=0)
    scale = np.abs(ops.volumes[:, None] * free).sum()
    np.testing.assert_allclose(total, ops.cloud.surface.sum(axis=0), atol=1e-12 * scale)
    assembled = ops.dual(np.ones(ops.cloud.n_nodes))
    np.testing.assert_allclose(free, assembled, atol=1e-11 * np.abs(free).max())


@pytest.mark.parametrize("gradient", cc.GRADIENTS)
def test_the_core_divergence_and_the_reference_dual_integrate_by_parts(cloud, gradient, rng):
    """∮ f ∇·v + v·∇*f = ∮_∂ f v for arbitrary nodal f and v on a perturbed cloud, with
    ∇· the core's and ∇*f computed independently from the NumPy reference's own pair
    loop, (Γ_j f_j − Σ_i A^ref_ij f_i) / V_j: it fails unless the core's coefficients are
    the reference's and the core's dual is their transpose."""
    ops = cc.operators(_perturbed(cloud), gradient)
    c = ops.cloud
    a_ref = _reference_matrices(ops)
    f = rng.standard_normal(c.n_nodes)
    v = rng.standard_normal((c.n_nodes, c.dim))
    dual_ref = np.stack([c.surface[:, k] * f - a.T @ f for k, a in enumerate(a_ref)], axis=1)
    dual_ref /= ops.volumes[:, None]
    np.testing.assert_allclose(ops.dual(f), dual_ref, atol=1e-11 * np.abs(dual_ref).max())
    lhs = np.dot(ops.volumes, f * ops.divergence(v) + np.einsum("ij,ij->i", v, dual_ref))
    rhs = np.einsum("i,ij,ij->", f, c.surface, v)
    assert abs(lhs - rhs) <= 1e-10 * (1 + np.abs(ops.volumes * f * ops.divergence(v)).sum())


@pytest.mark.parametrize("gradient", cc.GRADIENTS)
def test_matrix_free_defect_equals_the_dual_of_one_and_the_reference(cloud, gradient):
    ops = cc.operators(cloud, gradient)
    free = ops.defect()
    assert "assembly" not in ops.timings  # matrix-free: nothing assembled
    ones = np.ones(cloud.n_nodes)
    scale = np.abs(free).max()
    np.testing.assert_allclose(ops.dual(ones), free, atol=1e-11 * scale)
    from_positions = cc.defect(cloud, gradient)
    np.testing.assert_allclose(from_positions, free, atol=1e-11 * scale)
    a_ref = _reference_matrices(ops)
    for a, b in zip(ops.A, a_ref):
        assert abs(a - b).max() <= 1e-11 * abs(b).max()
    np.testing.assert_allclose(
        reference.defect(a_ref, ops.volumes, cloud.surface), free, atol=1e-11 * scale
    )


def test_r1_renormalisation_matches_the_reference(cloud):
    ops = cc.operators(cloud, "r1")
    nb = ops.neighbours
    b_ref = reference.renormalisation(
        cloud.points,
        nb.offsets.astype(np.int64),
        nb.indices.astype(np.int64),
        ops.kernel,
        ops.h,
        ops.volumes,
    )
    np.testing.assert_allclose(ops.B, b_ref, rtol=1e-10, atol=1e-12)


def test_shepard_volumes_match_the_reference(cloud):
    ops = cc.operators(cloud, "sph")
    nb = ops.neighbours
    v_ref = reference.shepard_volumes(
        cloud.points, nb.offsets.astype(np.int64), nb.indices.astype(np.int64), ops.kernel, ops.h
    )
    np.testing.assert_allclose(ops.volumes, v_ref, rtol=1e-13)


def test_uniform_volumes_sum_to_the_measure(cloud):
    v = cc.uniform_volumes(cloud)
    assert abs(v.sum() - cloud.measure) < 1e-12 * cloud.measure
    assert np.all(v[cloud.boundary] == 0.5 * v[cloud.interior][0])


def test_each_stage_is_computed_once_and_only_when_needed():
    cloud = cc.unit_square(n=16)
    ops = cc.operators(cloud, "sph")
    ops.defect_norm()
    assert set(ops.timings) == {"neighbours", "volumes", "defect"}  # no B, no matrix
    assert ops.node_matrices is None
    ops = cc.operators(cloud, "r1")
    ops.defect()
    first = dict(ops.timings)
    assert set(first) == {"neighbours", "volumes", "node_matrices", "defect"}
    _ = ops.A
    ops.defect()
    ops.gradient_of(np.ones(cloud.n_nodes))
    assert ops.timings["node_matrices"] == first["node_matrices"]  # B_i reused, not redone
    assert set(ops.timings) == set(first) | {"coefficients", "assembly"}
    ops = cc.operators(cloud, "r1", volumes="uniform")
    _ = ops.A
    ops.defect()  # the matrices exist now: the defect is their column sums
    assert ops.defect().shape == (cloud.n_nodes, 2)


def test_r1_defect_grows_like_one_over_h_on_halton_clouds():
    ns = [16, 23, 32, 45, 64]
    norms = [cc.operators(cc.unit_square(n=n), "r1").defect_norm() for n in ns]
    order = cc.fitted_order([1.0 / n for n in ns], norms)
    assert -1.25 < order < -0.75, order
    assert 30 < norms[-1] < 45  # the talk: about 36 at n = 64


def test_on_a_grid_the_r1_defect_is_a_boundary_effect():
    """∇^{R1*}1 vanishes to rounding two supports away from the boundary; the boundary
    layer alone makes the norm grow like h^(−1/2)."""
    ns = [16, 32, 64, 128]
    norms = []
    for n in ns:
        cloud = cc.unit_square(n=n, interior="grid")
        ops = cc.operators(cloud, "r1")
        g = ops.defect()
        p = cloud.points
        distance = np.minimum.reduce([p[:, 0], p[:, 1], 1 - p[:, 0], 1 - p[:, 1]])
        far = distance > 2 * (2 * ops.h) + 1e-12
        assert far.sum() > 0
        assert np.abs(g[far]).max() < 1e-12 * np.abs(g).max()
        assert np.abs(g[~far & cloud.interior]).max() > 1.0
        norms.append(ops.defect_norm())
    order = cc.fitted_order([1.0 / n for n in ns], norms)
    assert -0.6 < order < -0.4, order
    # on Halton clouds the defect is in the interior too
    cloud = cc.unit_square(n=64)
    g = cc.operators(cloud, "r1").defect()
    p = cloud.points
    distance = np.minimum.reduce([p[:, 0], p[:, 1], 1 - p[:, 0], 1 - p[:, 1]])
    assert np.median(np.linalg.norm(g[distance > 0.25], axis=1)) > 10.0
