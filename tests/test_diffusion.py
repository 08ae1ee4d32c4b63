"""The diffusion solve: the talk's uncorrected convergence order, solvers, invariants."""

from __future__ import annotations

import math

import numpy as np
import pytest

import compatcloud as cc
from compatcloud.workflow.study import diffusion_study


def test_uncorrected_r1_converges_at_the_talks_order_on_halton_clouds():
    study = diffusion_study([20, 25, 32, 40, 50, 63, 80], progress=False)
    order = study["orders"]["uncorrected"]
    assert 0.3 <= order <= 0.6, order
    errors = [r["error"] for r in study["runs"]]
    assert errors[-1] < errors[0]
    assert -1.25 < study["defect_orders"]["uncorrected"] < -0.75


def test_solvers_agree_and_dirichlet_values_are_kept():
    cloud = cc.unit_square(n=20)
    ops = cc.operators(cloud, "r1")
    case = cc.talk_case()
    direct = cc.solve_diffusion(ops, case.source, case.exact, solver="direct")
    cholesky = cc.solve_diffusion(ops, case.source, case.exact, solver="cholesky")
    superlu = cc.solve_diffusion(ops, case.source, case.exact, solver="superlu")
    cg = cc.solve_diffusion(ops, case.source, case.exact, solver="cg", rtol=1e-12)
    np.testing.assert_array_equal(direct, cholesky)
    np.testing.assert_allclose(superlu, cholesky, rtol=0, atol=1e-12 * np.abs(superlu).max())
    np.testing.assert_allclose(cg, direct, atol=1e-8)
    exact = case.exact(cloud.points)
    np.testing.assert_array_equal(direct[cloud.boundary], exact[cloud.boundary])


def test_auto_solver_factors_up_to_the_limit_of_the_dimension(monkeypatch):
    """auto is the Cholesky up to AUTO_DIRECT_LIMITS[d] unknowns and CG beyond, by the
    dimension of the cloud (the same bits as the solver it picks; the limit lowered in
    its rule, solvers.AUTO)."""
    from compatcloud.solves import diffusion, solvers

    def solve(ops, solver):
        case = diffusion.manufactured_case(None, ops.cloud.dim)
        return cc.solve_diffusion(ops, case.source, case.exact, solver=solver)

    for cloud in (cc.unit_square(n=14), cc.unit_cube(n=6)):
        ops = cc.operators(cloud, "r1")
        interior = int(cloud.interior.sum())
        assert interior <= solvers.AUTO_DIRECT_LIMITS[cloud.dim]
        np.testing.assert_array_equal(solve(ops, "auto"), solve(ops, "cholesky"))
        limits = {**solvers.AUTO_DIRECT_LIMITS, cloud.dim: interior - 1}
        monkeypatch.setitem(solvers.AUTO, "spd", solvers.AutoRule("cholesky", "cg", limits))
        np.testing.assert_array_equal(solve(ops, "auto"), solve(ops, "cg"))
        monkeypatch.undo()
    assert solvers.AUTO_DIRECT_LIMITS[2] > solvers.AUTO_DIRECT_LIMITS[3]


def test_one_factorisation_solves_many_right_hand_sides():
    ops = cc.operators(cc.unit_square(n=16), "r1")
    interior = ops.cloud.interior
    k_ii = cc.diffusion_matrix(ops)[interior][:, interior]
    rhs = np.random.default_rng(3).standard_normal((k_ii.shape[0], 3))
    for method in cc.solves.linalg.FACTORISATIONS:
        solve = cc.solves.linalg.factored(k_ii, method)
        together = solve(rhs)
        for column in range(3):
            np.testing.assert_allclose(solve(rhs[:, column]), together[:, column], atol=1e-13)
        np.testing.assert_allclose(k_ii @ together, rhs, atol=1e-9)
    with pytest.raises(cc.InputError, match="factorisation"):
        cc.solves.linalg.factored(k_ii, "qr")
    with pytest.raises(cc.InputError, match="ordering"):
        cc.solves.linalg.factored(k_ii, "cholesky", "rcm")
    metis = cc.solves.linalg.factored(k_ii, "cholesky", "metis")(rhs)
    np.testing.assert_allclose(metis, cc.solves.linalg.factored(k_ii)(rhs), atol=1e-12)


def test_cholesky_orderings_solve_the_same_system():
    """AMD, METIS's nested dissection and a given order factor the same K_II."""
    from compatcloud import _core

    ops = cc.operators(cc.unit_square(n=24), "r1")
    interior = ops.cloud.interior
    k_ii = cc.diffusion_matrix(ops)[interior][:, interior].tocsc()
    k_ii.sort_indices()
    arrays = (k_ii.indptr.astype(np.uint64), k_ii.indices.astype(np.uint32), k_ii.data)
    rhs = np.random.default_rng(5).standard_normal((k_ii.shape[0], 1))
    amd = _core.SparseCholesky(*arrays).solve(rhs)
    reversed_order = np.arange(k_ii.shape[0], dtype=np.uint64)[::-1].copy()
    for ordering in ("amd", "metis", reversed_order):
        x = _core.SparseCholesky(*arrays, ordering).solve(rhs)
        np.testing.assert_allclose(x, amd, rtol=0, atol=1e-12 * np.abs(amd).max())
    for bad in ("colamd", reversed_order[1:]):
        with pytest.raises(cc.InputError, match="ordering"):
            _core.SparseCholesky(*arrays, bad)


def test_diffusion_matrix_is_symmetric_positive_semidefinite():
    ops = cc.operators(cc.unit_square(n=12), "r1")
    k = cc.diffusion_matrix(ops).toarray()
    np.testing.assert_allclose(k, k.T, atol=1e-10 * np.abs(k).max())
    eig = np.linalg.eigvalsh(k)
    assert eig.min() > -1e-9 * eig.max()
    # constants are in the kernel of K (R1 differentiates them to zero)
    assert np.abs(k @ np.ones(k.shape[0])).max() < 1e-9 * np.abs(k).max()


def test_linear_solution_is_exact_when_the_cloud_is_compatible():
    """u = a + g·x solves −Δu = 0; on a regular grid with R1, the interior rows of K
    annihilate linear fields only where ∇*1 = 0, so compare with the compatible case:
    with s = 0 and linear Dirichlet data the residual is the defect's footprint."""
    cloud = cc.unit_square(n=16, interior="grid")
    ops = cc.operators(cloud, "r1")
    u_lin = 0.3 + cloud.points @ np.array([1.0, -2.0])
    k = cc.diffusion_matrix(ops)
    residual = (k @ u_lin)[cloud.interior]
    # K u = A^T V^-1 A u = A^T g = -V ∇*·(g) = -(V ∇*1)·g per node
    expected = -(ops.volumes[:, None] * ops.defect() @ np.array([1.0, -2.0]))[cloud.interior]
    np.testing.assert_allclose(residual, expected, atol=1e-10)


def test_bad_solver_and_fields_are_input_errors():
    ops = cc.operators(cc.unit_square(n=8), "r1")
    case = cc.talk_case()
    with pytest.raises(cc.InputError, match="solver"):
        cc.solve_diffusion(ops, case.source, case.exact, solver="magic")
    with pytest.raises(cc.InputError, match="source"):
        cc.solve_diffusion(ops, np.ones(3), case.exact)
    bad = case.exact(ops.cloud.points)
    bad[5] = np.nan
    with pytest.raises(cc.InputError, match=r"dirichlet\[5\]"):
        cc.solve_diffusion(ops, case.source, bad)


def test_cg_that_cannot_converge_raises_convergence_error():
    ops = cc.operators(cc.unit_square(n=16), "r1")
    k = cc.diffusion_matrix(ops)
    interior = np.flatnonzero(ops.cloud.interior)
    with pytest.raises(cc.ConvergenceError) as info:
        from compatcloud.solves.diffusion import _amg_cg

        _amg_cg(k[interior][:, interior], np.ones(interior.size), rtol=1e-30, maxiter=2)
    assert info.value.residual > 0


@pytest.mark.heavy
def test_corrected_and_adapted_recover_almost_second_order():
    study = diffusion_study(
        [20, 25, 32, 40, 50, 63], methods=["corrected", "adapted"], tol=1.0, progress=False
    )
    assert study["orders"]["corrected"] >= 1.6, study["orders"]
    assert study["orders"]["adapted"] >= 1.6, study["orders"]
    for run in study["runs"]:
        if run["method"] == "corrected":
            assert run["defect_norm"] < 1e-9 * run["defect_before"]
            assert "correction" in run["seconds"]
        else:
            assert run["defect_norm"] <= 1.0 and run["adapt_reason"] == "tolerance"
            assert "adaptation" in run["seconds"]


@pytest.mark.parametrize("name", sorted(cc.solves.diffusion.EXPRESSION_CASES))
@pytest.mark.parametrize("dim", [2, 3])
def test_expression_cases_have_the_source_minus_the_laplacian(name, dim):
    """s = −Δu, checked against a fourth-order central difference of u."""
    case = cc.solves.diffusion.manufactured_case(name, dim)
    points = np.random.default_rng(5).uniform(0.1, 0.9, (7, dim))
    step = 1e-3
    laplacian = np.zeros(len(points))
    for k in range(dim):
        e = np.zeros(dim)
        e[k] = step
        f = [case.exact(points + m * e) for m in (-2, -1, 0, 1, 2)]
        laplacian += (-f[0] + 16 * f[1] - 30 * f[2] + 16 * f[3] - f[4]) / (12 * step**2)
    assert np.allclose(case.source(points), -laplacian, rtol=1e-6, atol=1e-6)
    assert case.dim == dim


def test_a_formula_is_a_case_and_a_bad_one_says_why():
    case = cc.solves.diffusion.manufactured_case("x*exp(y) - 3", 2)
    points = np.array([[0.5, 0.25], [1.0, 0.0]])
    assert np.allclose(case.exact(points), points[:, 0] * np.exp(points[:, 1]) - 3)
    assert np.allclose(case.source(points), -points[:, 0] * np.exp(points[:, 1]))
    assert np.allclose(cc.solves.diffusion.manufactured_case("2", 3).exact(points), 2.0)
    bad_cases = [
        ("exp(x", "cannot read"),
        ("a*x", "names a"),
        ("x < 1", "not a formula"),
        ("foo(x) + bar(y)", "calls bar, foo"),
    ]
    for bad, words in bad_cases:
        with pytest.raises(cc.InputError, match=words):
            cc.solves.diffusion.manufactured_case(bad, 2)
    with pytest.raises(cc.InputError, match="names z, the cloud is 2D"):
        cc.solves.diffusion.manufactured_case("x*z", 2)


def test_no_defect_order_is_fitted_to_a_defect_zero_to_rounding():
    study = diffusion_study([10, 14], methods=["uncorrected", "corrected"], scheduler=None)
    assert set(study["defect_orders"]) == {"uncorrected"}
    from compatcloud.workflow.report import format_table

    table = format_table(study)
    assert "fitted order (corrected): error ∝ h^" in table
    assert "‖∇*1‖ ∝" not in table.split("fitted order (corrected)")[1]


def test_no_order_is_fitted_to_errors_at_rounding_level(tmp_path):
    """corrected2 reproduces u = |x|²: its errors are rounding (≤ ERROR_ROUNDING × the
    solution's RMS) and neither the table, the JSON orders nor the plot give them a
    slope; corrected's errors on the same runs are fitted."""
    from compatcloud.workflow.plots import convergence_plot
    from compatcloud.workflow.report import format_table
    from compatcloud.workflow.study import ERROR_ROUNDING, noise_floor

    study = diffusion_study(
        [10, 14, 18], methods=["corrected", "corrected2"], case="quadratic", scheduler=None
    )
    exact = [r for r in study["runs"] if r["method"] == "corrected2"]
    assert all(0 < r["error"] <= noise_floor(r, "error") for r in exact)
    assert all(r["solution_rms"] * ERROR_ROUNDING == noise_floor(r, "error") for r in exact)
    assert math.isnan(study["orders"]["corrected2"]) and study["orders"]["corrected"] > 0.5
    table = format_table(study)
    assert "fitted order (corrected2): error at rounding level (no order)" in table
    assert "fitted order (corrected): error ∝ h^" in table
    convergence_plot(study, str(tmp_path / "orders.png"))  # draws the rounding as points


def test_fitted_order_drops_the_values_below_their_floor():
    h = np.array([0.1, 0.05, 0.025, 0.0125])
    values = h**2
    values[-1] = 1e-15  # rounding at the finest h
    assert cc.fitted_order(h, values) > 5  # fitted through the rounding: nonsense
    assert cc.fitted_order(h, values, floor=1e-12) == pytest.approx(2.0)
    assert math.isnan(cc.fitted_order(h, values, floor=np.array([1, 1, 1, 0.0])))
