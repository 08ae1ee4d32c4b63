"""Moving the nodes: the defect drops, every node stays inside, extremes stop cleanly."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import compatcloud as cc
from compatcloud.operators.nodal import ADAPTED_STABILISATION


def _inside_distance(cloud: cc.Cloud) -> np.ndarray:
    """Distance of every interior node to the boundary facets (exact, brute force)."""
    points = cloud.points[cloud.interior]
    facets = cloud.points[cloud.facets]
    if cloud.dim == 2:
        a, b = facets[:, 0], facets[:, 1]
        ab = b - a
        t = np.clip(
            np.einsum("pfk,fk->pf", points[:, None] - a, ab) / np.einsum("fk,fk->f", ab, ab), 0, 1
        )
        closest = a + t[..., None] * ab
        return np.linalg.norm(points[:, None] - closest, axis=2).min(axis=1)
    from compatcloud import _core

    return _core.wall_distances(np.ascontiguousarray(points), np.ascontiguousarray(facets), 1e9)


def _check_inside(original: cc.Cloud, result: cc.AdaptResult, min_gap: float = 0.25):
    cloud = result.cloud
    np.testing.assert_array_equal(cloud.points[cloud.boundary], original.points[original.boundary])
    assert np.all(np.isfinite(cloud.points))
    start = _inside_distance(original)
    end = _inside_distance(cloud)
    floor = np.minimum(min_gap * cloud.dx, start)
    assert np.all(end >= floor - 1e-12)


@pytest.mark.parametrize("method", cc.ADAPT_METHODS)
def test_adaptation_reaches_the_talks_target_on_halton(method):
    cloud = cc.unit_square(n=40)
    result = cc.adapt(cloud, tol=1.0, method=method, progress=False)
    assert result.reason == "tolerance"
    assert result.initial_norm > 20 and result.defect_norm <= 1.0
    # the returned cloud has that defect
    assert abs(cc.operators(result.cloud, "r1").defect_norm() - result.defect_norm) < 1e-9
    _check_inside(cloud, result)
    hist = result.history
    assert hist and {"iteration", "defect_norm", "max_move", "dt", "accepted"} <= set(hist[0])
    assert all(h["max_move"] <= 0.2 * 1.5 for h in hist)  # capped (local spacing ~ dx)


@pytest.mark.parametrize("gradient", ["sph", "r0", "mls", "adami"])
def test_every_residual_family_reduces_its_own_defect(gradient):
    cloud = cc.unit_square(n=30)
    before = cc.operators(cloud, gradient).defect_norm()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = cc.adapt(cloud, gradient=gradient, tol=0.05 * before, max_iter=150, progress=False)
    assert result.defect_norm < 0.5 * before
    _check_inside(cloud, result)


@pytest.mark.parametrize("method", cc.ADAPT_METHODS)
def test_a_step_a_thousand_times_too_large_stops_cleanly(method):
    cloud = cc.unit_square(n=30)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        huge = cc.adapt(cloud, gamma=1000.0, dt=1000.0, method=method, max_iter=200, progress=False)
    assert np.isfinite(huge.defect_norm) and huge.defect_norm < huge.initial_norm
    assert huge.reason in ("tolerance", "stagnation", "iterations")
    _check_inside(cloud, huge)


def test_near_coincident_nodes_are_separated_and_the_run_is_clean():
    cloud = cc.unit_square(n=24)
    points = cloud.points.copy()
    points[-1] = points[-2] + np.array([1e-6, 0.0]) * cloud.dx  # a pair 10⁻⁶ dx apart
    twin = cloud.with_points(points)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = cc.adapt(twin, tol=1.0, progress=False)
    assert np.isfinite(result.defect_norm) and result.defect_norm < result.initial_norm
    gap = np.linalg.norm(result.cloud.points[-1] - result.cloud.points[-2])
    assert gap > 0.1 * cloud.dx
    _check_inside(twin, result)


def test_an_adapted_cloud_solves_with_the_pair_stabilisation_by_default():
    """cc.operators of an adapted cloud carries α = ADAPTED_STABILISATION: its plain solve
    is the stabilised one (the same bits), and the plain nodal Laplacian's is far worse."""
    cloud = cc.unit_cube(n=8)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        adapted = cc.adapt(cloud, tol=1.0, progress=False).cloud
    assert adapted.adapted and not cloud.adapted
    ops = cc.operators(adapted, "r1")
    assert ops.stabilisation == ADAPTED_STABILISATION
    assert cc.operators(cloud, "r1").stabilisation == 0.0
    case = cc.cube_case()
    exact = case.exact(adapted.points)

    def error(**options):
        u = cc.solve_diffusion(ops, case.source, case.exact, **options)
        return u, cc.interior_rms(u - exact, ops.volumes, adapted.interior)

    default, e_default = error()
    stabilised, _ = error(stabilisation=ADAPTED_STABILISATION)
    _, e_plain = error(stabilisation=0.0)
    np.testing.assert_array_equal(default, stabilised)
    assert e_default < 0.3 * e_plain
    moved = adapted.with_points(adapted.points)
    assert moved.adapted and not adapted.with_points(adapted.points, adapted=False).adapted


def test_the_progress_bar_ends_done_when_the_tolerance_is_reached_early(capsys):
    result = cc.adapt(cc.unit_square(n=12), tol=1.0, max_iter=500, progress=True)
    assert result.reason == "tolerance" and result.iterations < 500
    last = capsys.readouterr().err.replace("\r", "\n").strip().splitlines()[-1]
    assert "100%" in last and f"{result.iterations}/{result.iterations}" in last
    assert "(tolerance)" in last


def test_several_kernels_are_driven_together_and_the_norm_is_the_largest():
    """With ``also``, ‖∇*1‖ is the largest of the kernels' (each computed afresh by
    Operators) and both fall well below the start's."""
    cloud = cc.geometry.generators.domain_cloud("disc", dx=0.04, interior="grid", margin=1.0)
    kernels = [("wendland_c2", 1.3), ("quintic_spline", 1.8)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = cc.adapt(cloud, gradient="sph", also=kernels[1:], tol=0.0, patience=30,
                          progress=False)  # fmt: skip
    before = [cc.operators(cloud, "sph", kernel=k, hfac=f).defect_norm() for k, f in kernels]
    after = [cc.operators(result.cloud, "sph", kernel=k, hfac=f).defect_norm() for k, f in kernels]
    assert result.initial_norm == pytest.approx(max(before), rel=1e-12)
    assert result.defect_norm == pytest.approx(max(after), rel=1e-12)
    assert all(a < 0.3 * b for a, b in zip(after, before))
    _check_inside(cloud, result)


@pytest.mark.parametrize("also", [["quintic_spline"], [("quintic", 1.8)], [("cubic_spline", -1)]])
def test_a_bad_companion_kernel_is_named(also):
    with pytest.raises(cc.InputError, match=r"also\[0\]") as caught:
        cc.adapt(cc.unit_square(n=8), also=also)
    assert caught.value.argument == "also"


def test_the_pair_floor_gives_way_to_boundary_nodes_closer_than_it():
    """Boundary nodes 0.6 dx apart: no pair with an interior node comes closer than the
    closest two boundary nodes (below pair_gap·dx), and the defect still falls to tol."""
    dx = 0.05
    count = 33  # 1/33 = 0.606 dx along each side
    t = np.arange(count) / count
    square = np.concatenate(
        [np.c_[t, 0 * t], np.c_[1 + 0 * t, t], np.c_[1 - t, 1 + 0 * t], np.c_[0 * t, 1 - t]]
    )
    cloud = cc.polygon(square, dx=dx, interior="grid", margin=1.0)
    ring = cloud.points[cloud.boundary]
    fixed = np.linalg.norm(ring[:, None] - ring[None], axis=2)
    closest_fixed = fixed[fixed > 0].min()
    assert closest_fixed < 0.85 * dx
    result = cc.adapt(cloud, gradient="sph", tol=0.3, pair_gap=0.85, progress=False)
    assert result.reason == "tolerance"
    points = result.cloud.points
    gaps = np.linalg.norm(points[cloud.interior][:, None] - points[None], axis=2)
    assert np.sort(gaps, axis=1)[:, 1].min() >= closest_fixed * (1 - 1e-12)
