"""Advection: exact trajectories without correction, the step limits, the γ scaling."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.distance import pdist

import compatcloud as cc
from compatcloud import _core
from compatcloud.errors import InputError
from compatcloud.motion.advect import (
    ScaledGamma,
    advect,
    ale_stiffness,
    rigid_rotation,
    taylor_green,
    taylor_green_3d,
)
from compatcloud.workflow.study import advect_study


@pytest.mark.parametrize("cells", [1, 2, 3])
def test_the_core_taylor_green_fields_are_the_numpy_formulas_to_a_few_ulp(cells):
    """The core's sines and cosines are within 1 ulp of libm's here (|kx| ≤ 12); a
    product of m of them, each rounded in both, within 2m ulp of NumPy's."""
    rng = np.random.default_rng(cells)
    k = cells * np.pi
    p2 = rng.uniform(-0.2, 1.2, (5001, 2))
    x, y = p2[:, 0], p2[:, 1]
    numpy_2d = np.stack([np.sin(k * x) * np.cos(k * y), -np.cos(k * x) * np.sin(k * y)], axis=1)
    np.testing.assert_array_max_ulp(taylor_green(p2, cells=cells), numpy_2d, maxulp=4)
    # a strided view is taken as well
    assert np.array_equal(
        taylor_green(np.asfortranarray(p2), cells=cells), taylor_green(p2, cells=cells)
    )
    p3 = rng.uniform(0.0, 1.0, (3001, 3))
    s, c = np.sin(k * p3), np.cos(k * p3)
    numpy_3d = np.stack(
        [
            s[:, 0] * c[:, 1] * c[:, 2],
            c[:, 0] * s[:, 1] * c[:, 2],
            -2.0 * c[:, 0] * c[:, 1] * s[:, 2],
        ],
        axis=1,
    )
    np.testing.assert_array_max_ulp(taylor_green_3d(p3, cells=cells), numpy_3d, maxulp=6)


@pytest.mark.parametrize("cells", [0, -1, 1.5, "two", True])
def test_taylor_green_refuses_a_cell_count_that_is_not_a_positive_integer(cells):
    with pytest.raises(InputError, match="cells") as caught:
        taylor_green(np.zeros((3, 2)), cells=cells)
    assert caught.value.argument == "cells"


def test_taylor_green_refuses_points_of_the_wrong_shape():
    with pytest.raises(InputError, match=r"\(N, 2\)"):
        taylor_green(np.zeros((3, 3)))
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        taylor_green_3d(np.zeros((3, 2)))


def _inside_unit_square(points):
    return np.all((points > 0.0) & (points < 1.0))


def test_rigid_rotation_of_a_disc_keeps_every_distance():
    cloud = cc.disc(n=16)  # centre (0.5, 0.5)
    result = advect(
        cloud,
        rigid_rotation((0.5, 0.5), 2 * np.pi),
        0.25,
        gamma=0.0,
        integrator="rk4",
        progress=False,
    )
    before = pdist(cloud.points[cloud.interior])
    after = pdist(result.cloud.points[cloud.interior])
    assert np.abs(after - before).max() < 1e-6
    # a quarter turn: x − c rotated by π/2
    r0 = cloud.points[cloud.interior] - 0.5
    expected = 0.5 + np.stack([-r0[:, 1], r0[:, 0]], axis=1)
    assert np.abs(result.cloud.points[cloud.interior] - expected).max() < 1e-6


def _exact_taylor_green(points, t_end):
    def rhs(_, y):
        return taylor_green(y.reshape(-1, 2)).ravel()

    solution = solve_ivp(rhs, (0.0, t_end), points.ravel(), rtol=1e-12, atol=1e-13, method="DOP853")
    return solution.y[:, -1].reshape(-1, 2)


@pytest.mark.parametrize(("integrator", "order"), [("rk2", 2), ("rk4", 4)])
def test_pure_advection_follows_the_exact_trajectories_at_the_integrators_order(integrator, order):
    cloud = cc.unit_square(n=16)
    sample = np.flatnonzero(cloud.interior)[::9]
    exact = _exact_taylor_green(cloud.points[sample], 0.5)
    errors = []
    for cfl in (0.4, 0.2, 0.1):
        result = advect(
            cloud, taylor_green, 0.5, gamma=0.0, integrator=integrator, cfl=cfl, progress=False
        )
        assert _inside_unit_square(result.cloud.points[cloud.interior])
        errors.append(np.abs(result.cloud.points[sample] - exact).max())
    observed = np.log(errors[0] / errors[-1]) / np.log(4.0)
    assert observed > order - 0.3, (errors, observed)
    assert errors[-1] < (1e-4 if order == 2 else 1e-8)


def test_boundary_nodes_stay_and_interior_nodes_stay_inside_with_shifting():
    cloud = cc.unit_square(n=20)
    for shift, gamma in (("ale", 0.1), ("fickian", 0.0), ("transport", 0.05)):
        result = advect(cloud, taylor_green, 0.5, gamma=gamma, shift=shift, progress=False)
        np.testing.assert_array_equal(
            result.cloud.points[cloud.boundary], cloud.points[cloud.boundary]
        )
        assert _inside_unit_square(result.cloud.points[cloud.interior]), shift
        assert result.defect_norms[-1] < result.defect_norms[0], shift


def test_huge_gamma_runs_and_stays_finite():
    cloud = cc.unit_square(n=12)
    result = advect(cloud, taylor_green, 2e-4, gamma=1e3, progress=False)
    # the step from the measured stiffness: ρh² ≈ 2.6–3.2 for SPH, so 1/(γρ) ≈ 0.3 h²/γ
    h = 1.3 * cloud.dx
    assert 0.2 * h**2 / 1e3 < result.dt < 0.5 * h**2 / 1e3
    assert np.all(np.isfinite(result.cloud.points)) and np.all(np.isfinite(result.defect_norms))
    assert _inside_unit_square(result.cloud.points[cloud.interior])
    assert result.defect_norms[-1] < result.defect_norms[0]


@pytest.mark.parametrize("residual", ["sph", "adami", "r1"])
def test_the_measured_stiffness_is_the_spectral_radius(residual):
    """Power iteration against the eigenvalues of the Jacobian built column by column."""
    cloud = cc.unit_square(n=7, interior="halton")
    h = 1.3 * cloud.dx
    lists = _core.MovingState(
        cloud.surface, _core.Operator("wendland_c2", h, residual, "shepard"), skin=0.4 * h
    )

    def evaluate(x):
        return lists.evaluate(x)[0]

    rho = ale_stiffness(evaluate, cloud.points, cloud.interior, cloud.dx, iterations=200)
    free = np.flatnonzero(np.repeat(cloud.interior, 2))
    base = evaluate(cloud.points).ravel()
    eps = 1e-6 * cloud.dx
    jacobian = np.empty((free.size, free.size))
    for col, k in enumerate(free):
        x = cloud.points.ravel().copy()
        x[k] += eps
        jacobian[:, col] = ((evaluate(x.reshape(-1, 2)).ravel() - base) / eps)[free]
    exact = np.abs(np.linalg.eigvals(jacobian)).max()
    assert abs(rho - exact) < 0.05 * exact, (rho * h * h, exact * h * h)


def test_a_fixed_diffusion_number_sets_the_diffusive_limit():
    cloud = cc.unit_square(n=12)
    result = advect(cloud, taylor_green, 1e-4, gamma=1e3, diffusion_number=0.1, progress=False)
    assert result.dt <= 0.1 * (1.3 * cloud.dx) ** 2 / 1e3 * (1 + 1e-12)
    with pytest.raises(cc.InputError, match="diffusion_number"):
        advect(cloud, taylor_green, 1e-4, gamma=1.0, diffusion_number=-1.0, progress=False)


def test_a_user_dt_above_a_limit_is_refused():
    cloud = cc.unit_square(n=12)
    with pytest.raises(cc.InputError, match="advective"):
        advect(cloud, taylor_green, 1.0, dt=0.5, progress=False)
    with pytest.raises(cc.InputError, match="diffusive"):
        advect(cloud, taylor_green, 1.0, gamma=10.0, dt=0.01, progress=False)
    ok = advect(cloud, taylor_green, 0.1, dt=0.01, progress=False)
    assert ok.steps == 10 and abs(ok.dt - 0.01) < 1e-15


def test_a_user_dt_at_the_limit_estimated_in_another_node_order_is_taken():
    # ρ estimated on the cloud's order (advect estimates it on its cell order): the two
    # agree to about 1e-9 only, which the refusal tolerates; 1e-5 above is refused
    cloud = cc.unit_square(n=30)
    h = 1.3 * cloud.dx
    lists = _core.MovingState(
        cloud.surface, _core.Operator("wendland_c2", h, "sph", "shepard"), skin=0.4 * h
    )
    rho = ale_stiffness(lambda x: lists.evaluate(x)[0], cloud.points, cloud.interior, cloud.dx)
    limit = 1.0 / (1.0 * rho)
    assert limit < 0.25 * cloud.dx  # the diffusive limit binds
    ok = advect(cloud, taylor_green, 3 * limit, gamma=1.0, dt=limit, progress=False)
    assert ok.steps == 3
    with pytest.raises(cc.InputError, match="diffusive"):
        advect(cloud, taylor_green, 3 * limit, gamma=1.0, dt=limit * (1 + 1e-5), progress=False)


def test_advection_is_reproducible_bit_for_bit():
    cloud = cc.unit_square(n=14, interior="random", seed=5)
    a = advect(cloud, taylor_green, 0.2, gamma=0.02, progress=False)
    b = advect(cloud, taylor_green, 0.2, gamma=0.02, progress=False)
    np.testing.assert_array_equal(a.cloud.points, b.cloud.points)
    np.testing.assert_array_equal(a.defect_norms, b.defect_norms)


def test_bad_arguments():
    cloud = cc.unit_square(n=8)
    with pytest.raises(cc.InputError, match="shape"):
        advect(cloud, lambda x, t: np.zeros((3, 2)), 0.1, progress=False)
    with pytest.raises(cc.InputError, match="shift"):
        advect(cloud, taylor_green, 0.1, shift="xsph", progress=False)
    with pytest.raises(cc.InputError, match="integrator"):
        advect(cloud, taylor_green, 0.1, integrator="euler", progress=False)
    with pytest.raises(cc.InputError, match="t_end"):
        advect(cloud, taylor_green, -1.0, progress=False)
    with pytest.raises(cc.InputError, match="gamma"):
        advect(cloud, taylor_green, 0.1, gamma=-1.0, progress=False)


def test_gamma_scaling_matches_the_talk_on_reduced_sizes():
    study = advect_study(
        [20, 28, 40],
        [0.0, 0.01, 0.03, 0.1],
        scaled=[0.1],
        t_end=1.0,
        diffusion=True,
        progress=False,
    )
    fit = study["fit"]
    assert 0.1 <= fit["defect"]["a"] <= 0.6 and -0.9 <= fit["defect"]["b"] <= -0.4, fit
    assert 0.1 <= fit["c"]["a"] <= 0.6 and 0.1 <= fit["c"]["b"] <= 0.6, fit
    assert study["pure"]["defect_order"] < -0.7  # γ = 0: grows like 1/h
    assert study["scaled"]["0.1"]["defect_spread"] < 1.5  # γ = C√h: bounded
    orders = study["diffusion_orders"]
    assert orders["gamma=0.1*sqrt(h)"] > orders["gamma=0"] + 0.8, orders
    assert ScaledGamma(0.1).value(0.04) == pytest.approx(0.02)


def _renumbered(cloud: cc.Cloud, seed: int) -> tuple[cc.Cloud, np.ndarray]:
    """The same cloud with its nodes in a random order: (cloud, old index of each node)."""
    old = np.random.default_rng(seed).permutation(cloud.n_nodes)
    new_of_old = np.empty_like(old)
    new_of_old[old] = np.arange(cloud.n_nodes)
    renumbered = cc.Cloud(
        points=cloud.points[old],
        boundary=cloud.boundary[old],
        surface=cloud.surface[old],
        dx=cloud.dx,
        measure=cloud.measure,
        name=cloud.name,
        facets=new_of_old[cloud.facets],
    )
    return renumbered, old


def test_advection_does_not_depend_on_the_numbering_of_the_nodes():
    """The stage loop runs in its own (spatial) order: renumbering the cloud's nodes
    renumbers the result and changes nothing else beyond rounding."""
    cloud = cc.unit_square(n=24)
    kwargs = dict(gamma=ScaledGamma(0.1), samples=4, snapshots=True, progress=False)
    first = advect(cloud, taylor_green, 0.2, **kwargs)
    renumbered, old = _renumbered(cloud, 3)
    second = advect(renumbered, taylor_green, 0.2, **kwargs)
    assert first.steps == second.steps and first.dt == second.dt
    assert np.abs(second.cloud.points - first.cloud.points[old]).max() < 1e-12
    for a, b in zip(first.snapshots, second.snapshots, strict=True):
        assert np.abs(b - a[old]).max() < 1e-12
    assert np.allclose(first.defect_norms, second.defect_norms, rtol=1e-10)
    # the boundary nodes stay where they were, in the cloud's own order
    assert np.array_equal(
        second.cloud.points[renumbered.boundary], renumbered.points[renumbered.boundary]
    )


def test_a_velocity_that_is_not_finite_is_named_by_the_clouds_node():
    cloud = cc.unit_square(n=16)
    node = int(np.flatnonzero(cloud.interior)[7])
    target = cloud.points[node]

    def velocity(points, t):
        v = taylor_green(points)
        v[np.all(points == target, axis=1)] = np.nan
        return v

    with pytest.raises(InputError, match=f"node {node}") as caught:
        advect(cloud, velocity, 0.1, progress=False)
    assert caught.value.node == node


@pytest.mark.parametrize(
    "options",
    [
        dict(gamma=ScaledGamma(0.1)),
        dict(gamma=0.0),
        dict(shift="fickian"),
        dict(shift="transport", gamma=0.01),
        dict(residual="r1", gamma=0.005),
        dict(gamma=0.01, integrator="rk4"),
    ],
    ids=["ale", "no-ale", "fickian", "transport", "r1", "rk4"],
)
def test_the_fused_taylor_green_stages_give_the_bits_of_the_numpy_stages(options):
    """advect evaluates its own Taylor–Green field inside the core's stages; any other
    callable (here the same field behind a lambda) goes through the NumPy stages, which
    must give the same positions and histories bit for bit."""
    cloud = cc.unit_square(n=18, interior="random", seed=2)
    kwargs = dict(samples=5, snapshots=True, progress=False, **options)
    fused = advect(cloud, taylor_green, 0.15, **kwargs)
    numpy = advect(cloud, lambda p, t: taylor_green(p), 0.15, **kwargs)
    assert fused.steps == numpy.steps > 5
    np.testing.assert_array_equal(fused.cloud.points, numpy.cloud.points)
    np.testing.assert_array_equal(fused.defect_norms, numpy.defect_norms)
    np.testing.assert_array_equal(fused.c_norms, numpy.c_norms)
    for a, b in zip(fused.snapshots, numpy.snapshots, strict=True):
        np.testing.assert_array_equal(a, b)
    assert np.abs(fused.cloud.points - cloud.points).max() > 0.05


def test_the_fused_stages_take_the_taylor_green_field_objects_only():
    from functools import partial

    from compatcloud.motion.advect import TaylorGreen, _core_field

    cube = cc.unit_cube(n=7)
    kwargs = dict(gamma=0.01, samples=2, progress=False)
    fused = advect(cube, taylor_green_3d, 0.1, **kwargs)
    numpy = advect(cube, lambda p, t: taylor_green_3d(p), 0.1, **kwargs)
    np.testing.assert_array_equal(fused.cloud.points, numpy.cloud.points)
    np.testing.assert_array_equal(fused.c_norms, numpy.c_norms)
    two = TaylorGreen(cells=2)
    square = cc.unit_square(n=12)
    fused = advect(square, two, 0.1, gamma=0.01, progress=False)
    numpy = advect(square, lambda p, t: two(p), 0.1, gamma=0.01, progress=False)
    np.testing.assert_array_equal(fused.cloud.points, numpy.cloud.points)
    np.testing.assert_array_equal(two(square.points), taylor_green(square.points, cells=2))
    # which callables go to the core: a TaylorGreen object of the cloud's dimension
    assert _core_field(taylor_green, 2) == 1 and _core_field(two, 2) == 2
    assert _core_field(taylor_green, 3) is None and _core_field(taylor_green_3d, 2) is None
    assert _core_field(partial(taylor_green, cells=2), 2) is None  # a callable like any
    assert _core_field(rigid_rotation(), 2) is None
    with pytest.raises(cc.InputError, match="cells must be a positive integer"):
        TaylorGreen(cells=0)
    with pytest.raises(cc.InputError, match="dim must be 2 or 3"):
        TaylorGreen(dim=4)


def test_the_core_rate_checks_its_arguments():
    cloud = cc.unit_square(n=8)
    h = 1.3 * cloud.dx
    lists = _core.MovingState(cloud.surface, _core.Operator("wendland_c2", h, "sph"))
    x, movable = cloud.points, cloud.interior

    def rate_of(
        x,
        movable,
        field="taylor_green",
        cells=1,
        scale=0.0,
        offset=None,
        dt=0.0,
        heun=None,
        parts=False,
    ):
        advection = (movable, (field, cells), (scale, False))
        stage = None if offset is None else (offset, dt, heun)
        return (lists.rate_parts if parts else lists.rate)(x, advection, stage)

    rate = rate_of(x, movable, scale=0.01)
    g, _, _ = lists.evaluate(x)
    want = np.where(movable[:, None], taylor_green(x) - 0.01 * g, 0.0)
    np.testing.assert_array_equal(rate, want)
    # y = x + dt·offset
    offset = np.ones_like(x)
    moved = rate_of(x, movable, scale=0.01, offset=offset, dt=1e-3)
    g, vol, _ = lists.evaluate(x + 1e-3 * offset)
    want = np.where(movable[:, None], taylor_green(x + 1e-3 * offset) - 0.01 * g, 0.0)
    np.testing.assert_array_equal(moved, want)
    k, defect, volumes, c = rate_of(x, movable, scale=0.01, offset=offset, dt=1e-3, parts=True)
    np.testing.assert_array_equal(k, want)
    np.testing.assert_array_equal(defect, g)
    np.testing.assert_array_equal(volumes, vol)
    np.testing.assert_array_equal(c, 0.01 * g)
    # the Heun increment w·(offset + rate), bit for bit as NumPy writes it
    w = 0.5e-3
    increment = rate_of(x, movable, scale=0.01, offset=offset, dt=1e-3, heun=w)
    np.testing.assert_array_equal(increment, w * (offset + want))
    for kwargs, argument in [
        (dict(offset=offset, heun=np.nan), "heun"),
        (dict(field="swirl"), "field"),
        (dict(cells=0), "cells"),
        (dict(scale=np.nan), "scale"),
        (dict(offset=offset, dt=np.inf), "dt"),
        (dict(offset=np.ones((3, 2))), "offset"),
        (dict(offset=np.full_like(x, np.nan), dt=0.1), "offset"),
    ]:
        with pytest.raises(InputError) as caught:
            rate_of(x, movable, **kwargs)
        assert caught.value.argument == argument, kwargs
    with pytest.raises(InputError) as caught:
        rate_of(x, movable[:-1])
    assert caught.value.argument == "movable"
    # (also without the ALE term, where no ∇*1 is evaluated)
    with pytest.raises(InputError) as caught:
        rate_of(x[:-1], movable)
    assert caught.value.argument == "points"
    with pytest.raises(InputError, match="points") as caught:
        rate_of(x, movable, offset=np.full_like(x, 1e300), dt=1e300)
