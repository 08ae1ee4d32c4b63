"""The order-2 correction: its constraints, the quadratic patch test on every domain, its
volumes, the convergence orders of the methods on non-oscillating solutions, its errors."""

from __future__ import annotations

import numpy as np
import pytest

import compatcloud as cc
from compatcloud.corrections import order2 as correction2
from compatcloud.corrections.order1 import ORDERS
from compatcloud.corrections.order2 import QuadraticCorrection
from compatcloud.solves.diffusion import manufactured_case

SOLVERS = ("cholesky", "pcg")

PATCH_CLOUDS = {
    "square/halton": lambda: cc.unit_square(n=16),
    "disc/halton": lambda: cc.disc(n=16),
    "l_shape/halton": lambda: cc.l_shape(n=18),
    "disc/random": lambda: cc.disc(n=18, interior="random", seed=1),
    "square/jittered": lambda: cc.unit_square(n=16, interior="jittered", seed=4),
    "cube/halton": lambda: cc.unit_cube(n=6),
    "ball/halton": lambda: cc.ball(n=7),
    "box/jittered": lambda: cc.box(n=6, interior="jittered", seed=5, upper=(1.0, 0.8, 1.2)),
}


@pytest.fixture(scope="module", params=[(c, s) for c in sorted(PATCH_CLOUDS) for s in SOLVERS])
def corrected(request):
    """Every patch cloud corrected by both ways of solving S y = r: its factorisation
    and conjugate gradients preconditioned by one component's row block."""
    name, solver = request.param
    ops = cc.operators(PATCH_CLOUDS[name](), "r1")
    return cc.correct(ops, order=2, solver=solver, return_report=True)


def _monomials(points: np.ndarray):
    """The monomials of degree ≤ 2 at the points and their gradients: (N, m), (N, m, d)."""
    n, d = points.shape
    values = [np.ones(n)] + [points[:, a] for a in range(d)]
    grads = [np.zeros((n, d))] + [np.eye(d)[a] + np.zeros((n, d)) for a in range(d)]
    for a in range(d):
        for b in range(a, d):
            values.append(points[:, a] * points[:, b])
            g = np.zeros((n, d))
            g[:, a] += points[:, b]
            g[:, b] += points[:, a]
            grads.append(g)
    return np.stack(values, axis=1), np.stack(grads, axis=1)


def test_rows_are_exact_for_quadratic_fields(corrected):
    ops, _ = corrected
    values, grads = _monomials(ops.cloud.points - 0.3)
    for c, a in enumerate(ops.A):
        exact = ops.volumes[:, None] * grads[:, :, c]
        rounding = abs(a) @ np.abs(values)  # the size of the sums' terms
        assert np.abs(a @ values - exact).max() <= 1e-9 * rounding.max()


def test_duals_are_exact_for_linear_fields_on_interior_nodes(corrected):
    ops, report = corrected
    cloud = ops.cloud
    inside = cloud.interior
    # rounding: the size of the terms of the column sums, per unit volume
    terms = np.stack([abs(a).T @ np.ones(cloud.n_nodes) for a in ops.A], axis=1)
    tolerance = 1e-10 * (terms / ops.volumes[:, None])[inside]
    assert np.all(np.abs(ops.defect()[inside]) <= tolerance)
    assert report.defect_after < tolerance.max()
    for m in range(cloud.dim):
        dual = ops.dual(cloud.points[:, m] + 0.7)
        expected = np.zeros(cloud.dim)
        expected[m] = 1.0
        assert np.all(np.abs(dual[inside] - expected) <= 2 * tolerance)


def test_volumes_are_positive_and_integrate_one(corrected):
    ops, report = corrected
    assert ops.volume_kind == "given"
    assert np.all(ops.volumes > 0)
    assert ops.volumes.sum() == pytest.approx(ops.cloud.measure, rel=1e-12)
    change = report.volume_change
    assert 0.1 <= change["min_ratio"] <= 1.0 <= change["max_ratio"] < 3.0
    assert report.order == 2 and report.residual < 1e-9


@pytest.mark.parametrize("case", ["quadratic", "x**2 - 3*x*y + 0.5*y**2 - x + 2"])
def test_quadratic_patch_test(corrected, case):
    """K reproduces every quadratic solution: the nodal error is rounding only."""
    ops, _ = corrected
    cloud = ops.cloud
    exact = manufactured_case(case, cloud.dim)
    u = cc.solve_diffusion(ops, exact.source, exact.exact, solver="direct")
    assert np.abs(u - exact.exact(cloud.points)).max() <= 1e-8


def test_reach_reports_every_depth_band(corrected):
    ops, report = corrected
    assert sum(band["nodes"] for band in report.reach) == ops.cloud.n_nodes
    assert all(band["max"] >= band["median"] >= 0 for band in report.reach)


def test_the_order1_report_has_its_reach_by_depth():
    ops = cc.operators(cc.unit_square(n=24), "r1")
    _, report = cc.correct(ops, return_report=True)
    assert report.order == 1
    depths = [band["depth"] for band in report.reach]
    assert depths[0] == (0.0, 1.0) and len(depths) >= 3


def test_the_quadratic_stencils_reproduce_quadratic_gradients():
    cloud = cc.disc(n=14, interior="jittered", seed=2)
    ops = cc.operators(cloud, "r1")
    local = QuadraticCorrection(ops)
    stencils = local.blocks.stencils()
    values, grads = _monomials(cloud.points)
    rows = local.rows
    for c in range(cloud.dim):
        got = np.stack(
            [
                np.bincount(rows, stencils[:, c] * values[ops.neighbours.indices, k])
                for k in range(values.shape[1])
            ],
            axis=1,
        )
        assert np.abs(got - grads[:, :, c]).max() < 1e-9


# ---- convergence orders of the methods on solutions that do not oscillate ---------------

ORDER_NS = {2: (17, 24, 34, 48), 3: (8, 10, 12, 14)}
ORDER_CASES = ("exp", "cosh", "quartic", "expsin")
ORDER_BANDS = {
    # fitted order over ORDER_NS (measured, 2D: 0.48–0.89, 1.09–1.98, 1.83–3.02; the
    # order-1 correction is still pre-asymptotic at these sizes, first order beyond
    # n ≈ 100; 3D: 0.8–1.6, 1.5–2.5, 1.8–2.3)
    2: {"uncorrected": (-0.5, 1.2), "corrected": (0.8, 2.3), "corrected2": (1.7, 3.6)},
    3: {"uncorrected": (-0.5, 2.0), "corrected": (1.0, 2.8), "corrected2": (1.7, 3.0)},
}
BELOW_ORDER1 = {2: 0.1, 3: 0.2}
"""The order-2 error at the finest n is below this fraction of the order-1 error."""


@pytest.fixture(scope="module", params=["unit_square", "disc", "l_shape", "unit_cube", "ball"])
def errors_by_method(request):
    """{(method, case): [error at each n of ORDER_NS]} on one domain: the operators of
    each method are built once per n and serve every case (in 3D the order-2 system is
    solved by conjugate gradients, the default there)."""
    from compatcloud.geometry.generators import SHAPES, domain_cloud

    dim = SHAPES[request.param].dim
    errors = {}
    for n in ORDER_NS[dim]:
        cloud = domain_cloud(request.param, n)
        base = cc.operators(cloud, "r1")
        methods = {
            "uncorrected": base,
            "corrected": cc.correct(base),
            "corrected2": cc.correct(base, order=2),
        }
        for method, ops in methods.items():
            for name in ORDER_CASES:
                case = manufactured_case(name, dim)
                u = cc.solve_diffusion(ops, case.source, case.exact, solver="direct")
                error = u - case.exact(cloud.points)
                errors.setdefault((method, name), []).append(
                    cc.interior_rms(error, ops.volumes, cloud.interior)
                )
    return request.param, dim, errors


@pytest.mark.heavy
@pytest.mark.parametrize("case", ORDER_CASES)
def test_order_bands_on_non_oscillating_solutions(errors_by_method, case):
    domain, dim, errors = errors_by_method
    ns = np.array(ORDER_NS[dim])
    for method, (low, high) in ORDER_BANDS[dim].items():
        order = cc.fitted_order(1.0 / ns, errors[(method, case)])
        assert low <= order <= high, (domain, method, order)
    second = errors[("corrected2", case)]
    if dim == 2:  # in 3D the local orders of these sizes scatter (0.6–3.7)
        assert np.log(second[-2] / second[-1]) / np.log(ns[-1] / ns[-2]) >= 2.0
    assert second[-1] < BELOW_ORDER1[dim] * errors[("corrected", case)][-1]


# ---- errors -------------------------------------------------------------------------------


def test_bad_orders_and_options_are_refused():
    ops = cc.operators(cc.unit_square(n=10), "r1")
    assert ORDERS == (1, 2)
    with pytest.raises(cc.InputError, match="order"):
        cc.correct(ops, order=3)
    with pytest.raises(cc.InputError, match="interior nodes only"):
        cc.correct(ops, order=2, constrain="all")
    with pytest.raises(cc.InputError, match="volume_weight"):
        cc.correct(ops, order=2, volume_weight=-1.0)
    with pytest.raises(cc.InputError, match="order=2 only"):
        cc.correct(ops, volume_weight=10.0)
    with pytest.raises(cc.InputError, match="start_volumes"):
        cc.correct(ops, order=2, start_volumes="delaunay")
    with pytest.raises(cc.InputError, match="solver"):
        cc.correct(ops, order=2, solver="qr")
    with pytest.raises(cc.InputError, match="pcg.*order=2 only"):
        cc.correct(ops, solver="pcg")


def test_too_few_neighbours_name_the_nodes():
    ops = cc.operators(cc.unit_square(n=12), "r1", hfac=0.6)
    with pytest.raises(cc.DegenerateNodesError, match="quadratic fit.*hfac") as raised:
        cc.correct(ops, order=2)
    assert raised.value.nodes and raised.value.argument == "hfac"


def test_start_volumes_can_be_the_operators_or_given():
    cloud = cc.unit_square(n=14)
    ops = cc.operators(cloud, "r1", volumes="uniform")
    a = cc.correct(ops, order=2, start_volumes="operators")
    b = cc.correct(ops, order=2, start_volumes=cc.uniform_volumes(cloud))
    c = cc.correct(ops, order=2, start_volumes="uniform")
    assert np.array_equal(a.volumes, b.volumes) and np.array_equal(a.volumes, c.volumes)
    assert np.array_equal(a.coefficients, c.coefficients)
    default, report = cc.correct(ops, order=2, return_report=True)
    voronoi = cc.correct(ops, order=2, start_volumes=cc.voronoi_volumes(cloud))
    assert report.volume_change["start"] == "voronoi"
    assert np.array_equal(default.volumes, voronoi.volumes)


def test_voronoi_volumes_are_the_cells_and_the_trapezoidal_boundary_share():
    """On a lattice with boundary nodes on the walls: interior cells dx², the rest of
    |Ω| shared by |Γ_i| (the edge nodes all alike); on any cloud Σ V = |Ω|."""
    cloud = cc.unit_square(n=10, interior="grid")
    volumes = cc.voronoi_volumes(cloud)
    assert np.allclose(volumes[cloud.interior], cloud.dx**2, rtol=1e-12)
    size = np.linalg.norm(cloud.surface, axis=1)
    edge = cloud.boundary & np.isclose(size, cloud.dx)
    assert np.ptp(volumes[edge]) < 1e-12 and volumes.sum() == pytest.approx(1.0)
    assert volumes[edge][0] == pytest.approx(0.5 * cloud.dx**2, rel=0.05)
    for made in (cc.disc(n=12, interior="random", seed=3), cc.ball(n=6)):
        volumes = cc.voronoi_volumes(made)
        assert np.all(volumes > 0) and volumes.sum() == pytest.approx(made.measure)


def test_volume_weight_is_raised_until_the_volumes_stay_positive():
    """A uniformly random cloud needs κ above the default: it is raised tenfold."""
    ops = cc.operators(cc.disc(n=18, interior="random", seed=1), "r1")
    corrected, report = cc.correct(ops, order=2, return_report=True)
    weights = report.volume_change["volume_weights"]
    assert weights[0] == 1e3 and len(weights) >= 2
    assert report.volume_change["min_ratio"] >= 0.1
    exact = manufactured_case("quadratic", 2)
    u = cc.solve_diffusion(corrected, exact.source, exact.exact, solver="direct")
    assert np.abs(u - exact.exact(ops.cloud.points)).max() <= 1e-8


# ---- the two solvers ----------------------------------------------------------------------


def _system_parts(cloud):
    ops = cc.operators(cloud, "r1")
    local = QuadraticCorrection(ops)
    index = correction2._constraint_index(cloud)
    size = int(np.count_nonzero(cloud.interior)) * cloud.dim * (cloud.dim + 1)
    rows_only = correction2._csr(local.blocks.system(index, np.full(cloud.n_nodes, 1e300)), size)
    block = correction2._csr(local.blocks.row_system(index), size // cloud.dim)
    return rows_only.toarray(), block.toarray(), cloud.dim


@pytest.mark.parametrize("cloud", [lambda: cc.disc(n=10), lambda: cc.ball(n=5)])
def test_the_row_block_is_every_components_block_of_the_rows_part(cloud):
    """Without the volumes' term (ω → ∞) S is I_d ⊗ T: T on the diagonal for every
    component, nothing between two components."""
    rows_only, block, d = _system_parts(cloud())
    m = block.shape[0] // (d + 1)
    component = (np.arange(rows_only.shape[0]) // (d + 1)) % d
    scale = np.abs(block).max()
    for a in range(d):
        for b in range(d):
            part = rows_only[np.ix_(component == a, component == b)]
            expected = block if a == b else np.zeros_like(block)
            assert np.abs(part - expected).max() <= 1e-13 * scale
    assert block.shape == (m * (d + 1),) * 2
    assert np.abs(block - block.T).max() <= 1e-14 * scale


def _single_precision_sphere():
    """A sphere's cloud from vertices rounded to float32, as an STL file stores them:
    S's rotations are null only nearly (a residual of 10⁻⁹ stays along them, where the
    range's converges to 10⁻¹³), so the least change is not unique to rounding."""
    trimesh = pytest.importorskip("trimesh")
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.5)
    vertices = (sphere.vertices + 0.5).astype(np.float32).astype(np.float64)
    return cc.surface_cloud((vertices, sphere.faces), 10, seed=0)


@pytest.mark.parametrize(
    "cloud", [lambda: cc.disc(n=14), lambda: cc.unit_cube(n=6), lambda: cc.ball(n=7)]
)
def test_conjugate_gradients_give_the_factorisations_correction(cloud):
    """Both solvers find the same (A, V): the least change is unique (S's null space,
    the rotations of a disc or a ball, changes neither)."""
    ops = cc.operators(cloud(), "r1")
    direct, by_factor = cc.correct(ops, order=2, solver="cholesky", return_report=True)
    iterative, by_cg = cc.correct(ops, order=2, solver="pcg", return_report=True)
    scale = np.abs(direct.coefficients).max()
    assert np.abs(iterative.coefficients - direct.coefficients).max() <= 1e-9 * scale
    assert np.abs(iterative.volumes - direct.volumes).max() <= 1e-9 * direct.volumes.max()
    assert by_cg.solver == "pcg" and 0 < by_cg.iterations < correction2.PCG_MAXITER
    assert by_cg.residual <= correction2.PCG_ACCEPT
    d = ops.cloud.dim
    assert by_cg.nnz * d * d == by_factor.nnz  # T, not S: d times fewer unknowns a node


def test_conjugate_gradients_converge_where_the_rotations_are_nearly_null():
    """On the single-precision sphere both solvers give a correction that is compatible
    and exact for quadratic fields (they differ along the nearly null rotations)."""
    cloud = _single_precision_sphere()
    ops = cc.operators(cloud, "r1")
    x = cloud.points
    quadratic = x[:, 0] ** 2 + x[:, 1] * x[:, 2]
    gradient = np.stack([2 * x[:, 0], x[:, 2], x[:, 1]], axis=1)
    for solver in ("pcg", "cholesky"):
        corrected, report = cc.correct(ops, order=2, solver=solver, return_report=True)
        assert report.residual <= correction2.PCG_ACCEPT
        assert corrected.defect_norm() < 1e-6 * ops.defect_norm()
        rows = corrected.gradient_of(quadratic)[cloud.interior] - gradient[cloud.interior]
        assert np.abs(rows).max() < 1e-7
        assert corrected.volumes.min() > 0.0


def test_auto_factors_in_2d_and_iterates_in_3d():
    _, flat = cc.correct(cc.operators(cc.unit_square(n=10), "r1"), order=2, return_report=True)
    _, solid = cc.correct(cc.operators(cc.unit_cube(n=5), "r1"), order=2, return_report=True)
    _, first = cc.correct(cc.operators(cc.unit_cube(n=5), "r1"), return_report=True)
    assert (flat.solver, solid.solver, first.solver) == ("cholesky", "pcg", "cholesky")


def test_conjugate_gradients_that_do_not_converge_say_so(monkeypatch):
    monkeypatch.setattr(correction2, "PCG_MAXITER", 1)
    ops = cc.operators(cc.unit_cube(n=6), "r1")
    with pytest.raises(cc.ConvergenceError, match="conjugate gradients stopped.*cholesky"):
        cc.correct(ops, order=2, solver="pcg")
