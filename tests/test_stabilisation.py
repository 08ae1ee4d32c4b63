"""The pair stabilisation H of the nodal Laplacian: its definition (against a pair-by-pair
sum), the fields it leaves alone, the patch test it keeps, the modes it lifts."""

import warnings

import numpy as np
import pytest
import scipy.linalg as sl

import compatcloud as cc
from compatcloud.operators.kernels import kernel as kernel_values
from compatcloud.solves.diffusion import fitted_order, manufactured_case
from compatcloud.solves.stabilisation import pair_gradients
from compatcloud.workflow import study


def adapted(cloud):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return cc.adapt(cloud, tol=1.0, progress=False).cloud


def pair_sum(ops):
    """H of the definition, pair by pair: Σ_i Σ_{j≠i} c_ij r_ij r_ijᵀ (dense), with
    r_ij u = u_j − u_i − ½ (g_i u + g_j u)·x_ij and c_ij = V_i V_j W / |x_ij|²."""
    cloud = ops.cloud
    n = cloud.n_nodes
    gradients = [g.toarray() for g in pair_gradients(ops)[0]]
    h = np.zeros((n, n))
    for i in range(n):
        for j in ops.neighbours.row(i):
            if j == i:
                continue
            x = cloud.points[j] - cloud.points[i]
            r = np.linalg.norm(x)
            w = kernel_values(ops.kernel, np.array([r]), ops.h, cloud.dim)[0][0]
            c = ops.volumes[i] * ops.volumes[j] * w / r**2
            row = -0.5 * sum(x[d] * (gradients[d][i] + gradients[d][j]) for d in range(cloud.dim))
            row[j] += 1.0
            row[i] -= 1.0
            h += c * np.outer(row, row)
    return h


@pytest.mark.parametrize("make", [lambda: cc.unit_square(9), lambda: cc.unit_cube(5)])
def test_the_assembled_matrix_is_the_pair_sum_of_its_definition(make):
    ops = cc.Operators(make())
    expected = pair_sum(ops)
    got = cc.stabilisation_matrix(ops).toarray()
    assert np.abs(got - expected).max() <= 1e-12 * np.abs(expected).max()


@pytest.mark.parametrize(
    "make", [lambda: cc.unit_square(20), lambda: cc.disc(n=20), lambda: cc.unit_cube(8)]
)
def test_symmetric_semi_definite_and_blind_to_linear_fields(make):
    ops = cc.Operators(adapted(make()))
    h = cc.stabilisation_matrix(ops)
    dense = h.toarray()
    scale = np.abs(dense).max()
    assert np.abs(dense - dense.T).max() <= 1e-13 * scale
    assert np.linalg.eigvalsh(dense)[0] >= -1e-11 * scale
    points = ops.cloud.points
    for field in (np.ones(len(points)), points @ np.arange(1.0, ops.cloud.dim + 1)):
        assert np.abs(h @ field).max() <= 1e-11 * scale * np.abs(field).max()


def test_blind_to_quadratic_fields_where_every_node_has_a_quadratic_fit():
    ops = cc.Operators(cc.unit_square(16))
    _, fitted = pair_gradients(ops)
    assert fitted.all()
    h = cc.stabilisation_matrix(ops)
    p = ops.cloud.points
    for field in (p[:, 0] ** 2, p[:, 0] * p[:, 1], p[:, 1] ** 2 - 3 * p[:, 0]):
        assert np.abs(h @ field).max() <= 1e-10 * abs(h).max()


def test_the_order2_correction_keeps_its_quadratic_patch_test_when_stabilised():
    cloud = cc.unit_square(14)
    ops = cc.correct(cc.Operators(cloud), order=2)
    exact = lambda p: np.sum(p**2, axis=1)  # noqa: E731
    u = cc.solve_diffusion(ops, np.full(cloud.n_nodes, -4.0), exact, stabilisation=1.0)
    assert np.abs(u - exact(cloud.points)).max() <= 1e-8


def test_it_lifts_the_near_zero_modes_of_an_adapted_cube_to_the_continuum():
    """The lowest eigenvalue of K_II x = λ V x on the adapted cube (3π² ≈ 29.6 in the
    continuum) and the error of the solve, plain and stabilised (α = 1)."""
    cloud = adapted(cc.unit_cube(10))
    ops = cc.Operators(cloud)
    interior = cloud.interior
    case = manufactured_case(None, 3)
    lowest, errors = [], []
    for alpha in (0.0, 1.0):
        k = cc.diffusion_matrix(ops, alpha)[interior][:, interior].toarray()
        metric = np.diag(ops.volumes[interior])
        lowest.append(sl.eigh(k, metric, eigvals_only=True, subset_by_index=[0, 0])[0])
        u = cc.solve_diffusion(ops, case.source, case.exact, stabilisation=alpha)
        errors.append(cc.interior_rms(u - case.exact(cloud.points), ops.volumes, interior))
    assert lowest[0] < 1.0
    assert 0.8 * 3 * np.pi**2 < lowest[1] < 1.1 * 3 * np.pi**2
    assert errors[1] < errors[0] / 10


@pytest.mark.heavy
def test_stabilised_adaptation_converges_in_3d_at_the_standard_h():
    """Adapted cube at h = 1.3 dx, the cube case: the stabilised solve converges fast
    over n = 8 … 14 (plain: error about 2 at every n)."""
    case = manufactured_case(None, 3)
    ns, errors = (8, 11, 14), []
    for n in ns:
        cloud = adapted(cc.unit_cube(n))
        ops = cc.Operators(cloud)
        u = cc.solve_diffusion(ops, case.source, case.exact, stabilisation=1.0)
        errors.append(cc.interior_rms(u - case.exact(cloud.points), ops.volumes, cloud.interior))
    assert errors[-1] < 0.05
    assert fitted_order([1 / (n - 1) for n in ns], errors) >= 1.6


def test_stabilisation_is_checked():
    ops = cc.Operators(cc.unit_square(6))
    for bad in (-1.0, float("nan"), "a lot"):
        with pytest.raises(cc.InputError, match="stabilisation"):
            cc.diffusion_matrix(ops, bad)
    zero = np.zeros(ops.cloud.n_nodes)
    k = cc.diffusion_matrix(ops)
    with pytest.raises(cc.InputError, match="not both"):
        cc.solve_diffusion(ops, zero, zero, matrix=k, stabilisation=1.0)


def test_the_adapted_method_is_stabilised_by_default_and_others_are_not():
    adapted_run = study.diffusion_run(8, method="adapted")
    plain_run = study.diffusion_run(8, method="adapted", stabilisation=0.0)
    corrected_run = study.diffusion_run(8, method="corrected")
    assert adapted_run["stabilisation"] == 1.0
    assert plain_run["stabilisation"] == 0.0 and corrected_run["stabilisation"] == 0.0
    assert adapted_run["error"] != plain_run["error"]


def test_the_cli_and_scenes_set_it(tmp_path):
    scene = tmp_path / "s.toml"
    scene.write_text(
        'task = "diffusion"\n[domain]\nshape = "unit_square"\n[cloud]\nn = [8]\n'
        '[diffusion]\nmethods = ["corrected"]\nstabilisation = 0.5\n'
        '[outputs]\ntable = false\njson = "runs.json"\n'
    )
    plan = cc.plan_scene(cc.load_scene(scene, out_dir=tmp_path))
    assert any(stage.name == "stabilisation" for stage in plan.stages)
    result = cc.run_plan(plan, progress=False, echo=lambda *a: None)
    assert result["runs"][0]["stabilisation"] == 0.5
    scene.write_text(scene.read_text().replace("0.5", "-1"))
    with pytest.raises(cc.SceneError, match="stabilisation"):
        cc.load_scene(scene)
