"""The local corrections (a trial and a test gradient, no global system): the conditions
they impose, checked in NumPy; the patch tests on every kind of domain; the spectrum of
the non-symmetric K against the continuous one; convergence on reduced sizes; bad input."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp

import compatcloud as cc
from compatcloud.corrections.local import (
    LOCAL_EXACTNESS,
    LOCAL_STABILISATION,
    local_correction,
    local_residuals,
)
from compatcloud.errors import DegenerateNodesError, InputError
from compatcloud.operators.kernels import kernel
from compatcloud.solves.diffusion import diffusion_matrix, fitted_order, manufactured_case

trimesh = pytest.importorskip("trimesh")


def _capsule_cloud(n: int):
    mesh = trimesh.creation.capsule(height=0.6, radius=0.3, count=[16, 16])
    return cc.surface_cloud((mesh.vertices, mesh.faces), n)


CLOUDS = {
    "square": lambda: cc.unit_square(n=20),
    "disc": lambda: cc.disc(n=20),
    "l_shape": lambda: cc.l_shape(n=20),
    "polygon with holes": lambda: cc.polygon(
        ((0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)),
        24,
        holes=(((0.2, 0.2), (0.45, 0.2), (0.45, 0.45), (0.2, 0.45)),),
        seed=3,
    ),
    "cube": lambda: cc.unit_cube(n=8),
    "ball": lambda: cc.ball(n=10),
    "stl capsule": lambda: _capsule_cloud(10),
}


def _error(ops, case) -> float:
    u = cc.solve_diffusion(ops, case.source, case.exact)
    return float(np.abs(u - case.exact(ops.cloud.points)).max())


@pytest.mark.parametrize("name", CLOUDS)
def test_local2_reproduces_every_quadratic_solution(name):
    cloud = CLOUDS[name]()
    ops = cc.correct(cc.operators(cloud, "r1"), order=2, local=True)
    assert ops.petrov_galerkin and ops.stabilisation > 0.0
    case = manufactured_case("quadratic", cloud.dim)
    assert _error(ops, case) <= 1e-10
    tilted = manufactured_case("x**2 - 3*x*y + 0.5*y**2 + 2*x - y", cloud.dim)
    assert _error(ops, tilted) <= 1e-10


@pytest.mark.parametrize("name", ["square", "disc", "cube"])
@pytest.mark.parametrize("gradient", ["r1", "sph", "mls"])
def test_local1_reproduces_linear_solutions_from_any_family(name, gradient):
    cloud = CLOUDS[name]()
    ops = cc.correct(cc.operators(cloud, gradient), local=True)
    linear = manufactured_case("1 + 2*x - y" + (" + 0.5*z" if cloud.dim == 3 else ""), cloud.dim)
    assert _error(ops, linear) <= 1e-10


@pytest.mark.parametrize("order", [1, 2])
@pytest.mark.parametrize("name", ["disc", "ball"])
def test_the_conditions_hold_when_checked_in_numpy(order, name):
    cloud = CLOUDS[name]()
    ops = cc.operators(cloud, "sph")  # the rows are not exact before: all must change
    corrected, report = cc.correct(ops, order=order, local=True, return_report=True)
    assert report.residual <= 1e-10
    if order == 1:
        assert report.residual == local_residuals(corrected)
    # ∇̂*1 = 0 at interior nodes, and the stored report agrees
    assert np.abs(corrected.defect()[cloud.interior]).max() * cloud.dx <= 1e-10
    assert report.defect_after <= 1e-10 / cloud.dx
    assert report.nnz == 0 and report.solver == "local"


def test_the_row_pass_is_the_least_change_of_each_row():
    """An independent least-norm solve, node by node: min Σ_j ΔA_ij² / ω_ij subject to
    the P1 conditions, ω the kernel weights (SPH rows, which are not exact before)."""
    cloud = cc.disc(n=14)
    ops = cc.operators(cloud, "sph")
    corrected = cc.correct(ops, order=1, local=True)
    nb, h = ops.neighbours, ops.h
    scale = corrected.volumes / ops.volumes
    for i in (0, 17, cloud.n_nodes // 2, cloud.n_nodes - 1):
        row = slice(nb.offsets[i], nb.offsets[i + 1])
        j = nb.indices[row]
        y = (cloud.points[j] - cloud.points[i]) / h
        basis = np.column_stack([np.ones(len(j)), y])
        weights, _ = kernel(ops.kernel, np.linalg.norm(y * h, axis=1), h, 2)
        omega = np.diag(weights / kernel(ops.kernel, np.zeros(1), h, 2)[0][0])
        for d in range(2):
            start = ops.coefficients[row, d] * scale[i]
            target = np.zeros(3)
            target[1 + d] = corrected.volumes[i] / h
            gram = basis.T @ omega @ basis
            expected = start + omega @ basis @ np.linalg.solve(gram, target - basis.T @ start)
            np.testing.assert_allclose(corrected.coefficients[row, d], expected, atol=1e-13)


def test_the_column_pass_is_the_least_change_of_each_column():
    """An independent least-norm solve, column by column: min Σ_i Σ_d ΔÂ^d_ij² / ω_ij
    subject to (K q)_j = −V_j Δq(x_j) for the monomials q of (x − x_j)/h up to the
    column's degree, with the trial gradient of q computed densely."""
    cloud = cc.disc(n=14)
    ops, _ = local_correction(cc.operators(cloud, "r1"), 2)
    nb, h, volumes = ops.neighbours, ops.h, ops.volumes
    trial = [a.toarray() for a in ops.A]
    test = [a.toarray() for a in ops.test_A]
    w0 = kernel(ops.kernel, np.zeros(1), h, 2)[0][0]
    rows = np.repeat(np.arange(cloud.n_nodes), nb.counts())
    at_wall = np.bincount(rows, cloud.boundary[nb.indices], cloud.n_nodes) > 0
    interior = np.flatnonzero(cloud.interior)
    for j in (interior[0], interior[interior.size // 2], interior[-1]):
        degree = LOCAL_EXACTNESS[1] if at_wall[j] else LOCAL_EXACTNESS[0]
        i = nb.indices[nb.offsets[j] : nb.offsets[j + 1]]
        y = (cloud.points - cloud.points[j]) / h
        conditions, targets = [], []
        for p in _powers(2, degree):
            q = np.prod(y ** np.array(p), axis=1)
            conditions.append(np.concatenate([(a @ q)[i] / volumes[i] for a in trial]))
            square = sum(p) == 2 and max(p) == 2
            targets.append(-2.0 * volumes[j] / h**2 if square else 0.0)
        c = np.array(conditions)
        weights, _ = kernel(ops.kernel, np.linalg.norm(y[i] * h, axis=1), h, 2)
        omega = np.tile(weights / w0, 2)
        start = np.concatenate([a[i, j] for a in trial])
        change = omega * (c.T @ np.linalg.solve((c * omega) @ c.T, np.array(targets) - c @ start))
        got = np.concatenate([a[i, j] for a in test])
        np.testing.assert_allclose(got, start + change, atol=1e-11 * np.abs(start).max())


def _smallest_eigenvalues(ops, count: int = 2) -> np.ndarray:
    k = diffusion_matrix(ops).toarray()
    interior = np.flatnonzero(ops.cloud.interior)
    k_ii = k[np.ix_(interior, interior)]
    values = sla.eigvals(k_ii, np.diag(ops.volumes[interior]))
    return values[np.argsort(values.real)][:count]


@pytest.mark.heavy
def test_the_stabilised_spectrum_follows_the_continuous_one():
    """Disc of radius 1/2: the Dirichlet eigenvalues are 23.13 and 58.72 (j_{0,1}², j_{1,1}²
    over r²); the lowest of K_II x = λ V x must be real-ish, positive and close."""
    ops = cc.correct(cc.operators(cc.disc(n=24), "r1"), order=2, local=True)
    values = _smallest_eigenvalues(ops, 3)
    assert np.all(values.real > 0.0)
    assert abs(values[0].imag) <= 1e-6 * values[0].real
    assert values[0].real == pytest.approx(23.13, rel=0.03)
    assert values[1].real == pytest.approx(58.72, rel=0.05)


@pytest.mark.heavy
@pytest.mark.parametrize("domain, expression", [("unit_square", "exp"), ("disc", "cosh")])
def test_local2_is_second_order_on_non_oscillating_solutions(domain, expression):
    ns = (16, 24, 34, 48)
    errors, hs = [], []
    for n in ns:
        cloud = getattr(cc, domain)(n=n)
        case = manufactured_case(expression, 2)
        ops = cc.correct(cc.operators(cloud, "r1"), order=2, local=True)
        u = cc.solve_diffusion(ops, case.source, case.exact)
        errors.append(cc.interior_rms(u - case.exact(cloud.points), ops.volumes, cloud.interior))
        hs.append(ops.h)
    assert fitted_order(hs, errors) >= 1.8, errors
    assert np.all(np.diff(errors) < 0.0), errors


def test_local1_converges_where_it_is_first_order_compatible():
    errors, hs = [], []
    case = manufactured_case("exp", 2)
    for n in (16, 24, 34, 48):
        cloud = cc.unit_square(n=n)
        ops = cc.correct(cc.operators(cloud, "r1"), local=True)
        u = cc.solve_diffusion(ops, case.source, case.exact)
        errors.append(cc.interior_rms(u - case.exact(cloud.points), ops.volumes, cloud.interior))
        hs.append(ops.h)
    assert fitted_order(hs, errors) >= 1.2, errors


def test_the_krylov_solve_agrees_with_the_lu():
    cloud = cc.disc(n=30)
    ops = cc.correct(cc.operators(cloud, "r1"), order=2, local=True)
    case = manufactured_case("exp", 2)
    lu = cc.solve_diffusion(ops, case.source, case.exact, solver="superlu")
    krylov = cc.solve_diffusion(ops, case.source, case.exact, solver="gmres", rtol=1e-12)
    assert np.abs(lu - krylov).max() <= 1e-9


@pytest.mark.parametrize("name", ["square", "disc", "cube", "ball"])
def test_the_compact_laplacian_is_spectrally_close_to_k(name):
    cloud = CLOUDS[name]()
    ops = cc.correct(cc.operators(cloud, "r1"), order=2, local=True)
    lap = cc.compact_laplacian(ops)
    assert abs(lap - lap.T).max() == 0.0
    assert np.abs(lap @ np.ones(cloud.n_nodes)).max() <= 1e-12 * abs(lap).max()
    off_diagonal = lap - sp.diags(lap.diagonal())
    off_diagonal.eliminate_zeros()
    assert off_diagonal.data.max() < 0.0  # L = Σ w_ij (e_i − e_j)(e_i − e_j)ᵀ, w_ij > 0
    # the preconditioned spectrum: L_II⁻¹ K_II has eigenvalues of positive real part
    # within a factor 12–50 of each other and nearly real (measured on these clouds)
    interior = np.flatnonzero(cloud.interior)
    k_ii = diffusion_matrix(ops)[interior][:, interior].toarray()
    lap_ii = lap[interior][:, interior].toarray()
    eigenvalues = sla.eigvals(k_ii, lap_ii)
    assert eigenvalues.real.min() > 0.1
    assert eigenvalues.real.max() / eigenvalues.real.min() <= 60.0
    assert np.abs(eigenvalues.imag).max() <= 0.3


def test_gmres_steps_do_not_grow_with_n_under_the_compact_laplacian():
    """Preconditioned by the multigrid of L_II, GMRES on local2's K_II takes about as many
    steps at N = 10⁴ as at 10³ (classical multigrid of K_II itself: 2–3 times more)."""
    from compatcloud.solves.diffusion import _amg_gmres

    steps = []
    for n in (34, 100):
        cloud = cc.unit_square(n=n)
        ops = cc.correct(cc.operators(cloud, "r1"), order=2, local=True)
        interior = np.flatnonzero(cloud.interior)
        k_ii = diffusion_matrix(ops)[interior][:, interior]
        lap_ii = cc.compact_laplacian(ops)[interior][:, interior]
        rhs = np.random.default_rng(1).random(interior.size)
        x, count = _amg_gmres(k_ii, rhs, 1e-10, None, lap_ii)
        assert np.linalg.norm(k_ii @ x - rhs) <= 1e-10 * np.linalg.norm(rhs) * 1.01
        steps.append(count)
    assert steps[1] <= 1.4 * steps[0] + 5, steps


def test_symmetric_solvers_are_refused_for_a_non_symmetric_k():
    ops = cc.correct(cc.operators(cc.unit_square(n=12), "r1"), order=2, local=True)
    case = manufactured_case("quadratic", 2)
    for solver in ("cholesky", "cg"):
        with pytest.raises(InputError, match="symmetric") as caught:
            cc.solve_diffusion(ops, case.source, case.exact, solver=solver)
        assert caught.value.argument == "solver"


def test_the_operators_carry_the_test_gradient_and_its_dual():
    cloud = cc.disc(n=16)
    ops = cc.operators(cloud, "r1")
    local = cc.correct(ops, order=2, local=True)
    k = diffusion_matrix(local, stabilisation=0.0)
    expected = sum(t.T @ (a / local.volumes[:, None]) for a, t in zip(local.A, local.test_A))
    assert abs(k - expected).max() <= 1e-12 * abs(k).max()
    assert abs(k - k.T).max() > 1e-6 * abs(k).max()  # genuinely non-symmetric
    f = np.sin(cloud.points[:, 0])
    dual = local.dual(f)
    surface = cloud.surface
    by_hand = (
        np.stack([surface[:, d] * f - local.test_A[d].T @ f for d in range(2)], axis=1)
        / local.volumes[:, None]
    )
    np.testing.assert_allclose(dual, by_hand, atol=1e-12)


def test_a_node_without_a_fit_is_named_with_hfac():
    # on a grid, supports of radius 1.2 dx hold a node and its 4 axis neighbours: too few
    # for a quadratic fit (6 monomials), enough for R1
    ops = cc.operators(cc.unit_square(n=10, interior="grid"), "r1", hfac=0.6)
    case = manufactured_case("quadratic", 2)
    with pytest.raises(DegenerateNodesError, match="hfac") as caught:
        local = cc.correct(ops, order=2, local=True)  # the columns' conditions hold
        cc.solve_diffusion(local, case.source, case.exact)  # the stabilisation's fits not
    assert caught.value.argument == "hfac"
    assert len(caught.value.nodes) > 0
    assert f"node {caught.value.nodes[0]}" in str(caught.value)


def test_bad_options_are_input_errors():
    ops = cc.operators(cc.unit_square(n=10), "r1")
    with pytest.raises(InputError) as caught:
        cc.correct(ops, local=True, solver="cholesky")
    assert caught.value.argument == "solver"
    with pytest.raises(InputError) as caught:
        cc.correct(ops, local=True, volume_weight=10.0)
    assert caught.value.argument == "volume_weight"
    with pytest.raises(InputError) as caught:
        cc.correct(ops, local=True, start_volumes="shepard")
    assert caught.value.argument == "start_volumes"
    with pytest.raises(InputError) as caught:
        cc.correct(ops, stabilisation=1.0)
    assert caught.value.argument == "stabilisation"
    with pytest.raises(InputError) as caught:
        cc.correct(ops, local=True, stabilisation=-1.0)
    assert caught.value.argument == "stabilisation"


def test_the_study_runs_the_local_methods():
    from compatcloud.workflow.study import diffusion_run

    for method in ("local1", "local2"):
        record = diffusion_run(12, method=method, case="quadratic")
        assert record["method"] == method
        assert record["stabilisation"] == LOCAL_STABILISATION[int(method[-1])]
        if method == "local2":
            assert record["error"] <= 1e-10


@pytest.mark.parametrize("name", ["disc", "cube"])
def test_the_fit_stabilisation_against_a_dense_construction(name):
    """H_s = Σ_i c_i E_iᵀ (Ω − ΩP (PᵀΩP)⁻¹ PᵀΩ) E_i, built node by node in NumPy, with
    cubic fits at the interior nodes and quadratic ones at the boundary nodes: symmetric
    positive semi-definite, zero on quadratics, and zero on cubics in every row that no
    boundary node's support holds."""
    from compatcloud.solves.diffusion import fit_stabilisation_degrees, fit_stabilisation_matrix

    cloud = {"disc": lambda: cc.disc(n=12), "cube": lambda: cc.unit_cube(n=9)}[name]()
    dim = cloud.dim
    ops = cc.correct(cc.operators(cloud, "r1"), order=2, local=True)
    nb, h, n = ops.neighbours, ops.h, cloud.n_nodes
    w0 = kernel(ops.kernel, np.zeros(1), h, dim)[0][0]
    expected = np.zeros((n, n))
    near_wall = np.zeros(n, dtype=bool)
    for i in range(n):
        j = nb.indices[nb.offsets[i] : nb.offsets[i + 1]]
        degree = 2 if cloud.boundary[i] else 3
        near_wall[j] |= cloud.boundary[i]
        y = (cloud.points[j] - cloud.points[i]) / h
        basis = np.column_stack(
            [np.ones(len(j))] + [np.prod(y**p, axis=1) for p in _powers(dim, degree)]
        )
        w = kernel(ops.kernel, np.linalg.norm(y * h, axis=1), h, dim)[0] / w0
        weighted = basis * w[:, None]
        block = np.diag(w) - weighted @ np.linalg.solve(basis.T @ weighted, weighted.T)
        expected[np.ix_(j, j)] += ops.volumes[i] / (h * h * w.sum()) * block
    np.testing.assert_array_equal(fit_stabilisation_degrees(ops), np.where(cloud.boundary, 2, 3))
    stabilisation = fit_stabilisation_matrix(ops).toarray()
    np.testing.assert_allclose(stabilisation, expected, atol=1e-12 * np.abs(expected).max())
    assert np.linalg.eigvalsh(0.5 * (stabilisation + stabilisation.T)).min() > -1e-12
    scale = np.abs(stabilisation).max()
    x = cloud.points
    quadratic = 1.0 + x[:, 0] ** 2 - x[:, 0] * x[:, 1] + 2 * x[:, 1] - x[:, -1] ** 2
    assert np.abs(stabilisation @ quadratic).max() <= 1e-10 * scale
    cubic = x[:, 0] ** 3 - 2 * x[:, 0] * x[:, 1] ** 2 + x[:, -1] ** 3 + quadratic
    assert near_wall.any() and not near_wall.all()
    assert np.abs((stabilisation @ cubic)[~near_wall]).max() <= 1e-10 * scale
    assert np.abs((stabilisation @ cubic)[near_wall]).max() > 1e-6 * scale


def test_on_an_adapted_square_the_wall_nodes_without_a_fit_add_no_stabilisation_term():
    """Adaptation leaves wall nodes whose supports lie in the wall (collinear): they add
    no stabilisation term (degree 0), every other node does, and the solve still passes
    the quadratic patch test with the default α."""
    from compatcloud.solves.diffusion import fit_stabilisation_degrees

    cloud = cc.adapt(cc.unit_square(n=20), tol=1.0, progress=False).cloud
    ops = cc.correct(cc.operators(cloud, "r1"), order=2, local=True)
    degrees = fit_stabilisation_degrees(ops)
    assert np.any(degrees == 0)
    assert np.all(cloud.boundary[degrees == 0])
    assert np.all(degrees[cloud.interior] == 3)
    case = manufactured_case("quadratic", 2)
    u = cc.solve_diffusion(ops, case.source, case.exact)
    assert np.abs(u - case.exact(cloud.points)).max() <= 1e-10


def _powers(dim: int, degree: int):
    return [p for p in np.ndindex(*(degree + 1,) * dim) if 1 <= sum(p) <= degree]


@pytest.mark.parametrize("name", ["disc", "l_shape", "cube"])
def test_the_rows_of_k_are_exact_where_the_columns_say(name):
    """Order 2: K = Σ_d Â^dᵀ V⁻¹ A^d (assembled here by SciPy, not by the core) reproduces
    −V_j Δq(x_j) at every interior j for every monomial q centred at x_j up to degree 4
    where the support holds no boundary node and 3 where it does (LOCAL_EXACTNESS)."""
    cloud = CLOUDS[name]()
    ops, fields = local_correction(cc.operators(cloud, "r1"), 2)
    assert fields["lowered"] == 0 and fields["residual"] <= 1e-10
    inverse = sp.diags(1.0 / ops.volumes)
    k = sum(t.T @ (inverse @ a) for t, a in zip(ops.test_A, ops.A)).tocsr()
    nb, h, dim = ops.neighbours, ops.h, cloud.dim
    rows = np.repeat(np.arange(cloud.n_nodes), nb.counts())
    at_wall = np.bincount(rows, cloud.boundary[nb.indices], cloud.n_nodes) > 0
    degree = np.where(at_wall, LOCAL_EXACTNESS[1], LOCAL_EXACTNESS[0])
    assert np.count_nonzero(cloud.interior & ~at_wall) > 0
    k = k.tocoo()
    y = (cloud.points[k.col] - cloud.points[k.row]) / h
    for p in _powers(dim, LOCAL_EXACTNESS[0]):
        kq = np.bincount(k.row, k.data * np.prod(y ** np.array(p), axis=1), cloud.n_nodes)
        target = -2.0 * ops.volumes / h**2 if sum(p) == 2 and max(p) == 2 else 0.0
        due = cloud.interior & (degree >= sum(p))
        miss = np.abs(kq - target)[due] / (ops.volumes[due] / h**2)
        assert miss.max() <= 1e-9, (p, miss.max())
        if sum(p) == LOCAL_EXACTNESS[0]:
            # not asked at the wall band, and not met there by chance
            assert np.abs(kq - target)[cloud.interior & at_wall].max() > 1e-6 * h**-2


def test_a_cubic_laplacian_reproduces_cubic_solutions():
    """exactness=(3, 3): without the stabilisation (which vanishes on quadratics only)
    every cubic u is reproduced to rounding."""
    cloud = cc.disc(n=20)
    ops, _ = local_correction(cc.operators(cloud, "r1"), 2, exactness=(3, 3))
    case = manufactured_case("x**3 - 2*x*y**2 + x**2 - y", 2)
    u = cc.solve_diffusion(ops, case.source, case.exact, stabilisation=0.0)
    assert np.abs(u - case.exact(cloud.points)).max() <= 1e-10
    default, _ = local_correction(cc.operators(cloud, "r1"), 2, exactness=(2, 2))
    u = cc.solve_diffusion(default, case.source, case.exact, stabilisation=0.0)
    assert np.abs(u - case.exact(cloud.points)).max() > 1e-6


def test_bad_exactness_is_an_input_error():
    ops = cc.operators(cc.unit_square(n=12), "r1")
    for exactness in ((5, 3), (3, 4), (3, 1), (2.5, 2)):
        with pytest.raises(InputError) as caught:
            local_correction(ops, 2, exactness=exactness)
        assert caught.value.argument == "exactness"
    with pytest.raises(InputError):
        local_correction(ops, 1, exactness=(3, 3))
