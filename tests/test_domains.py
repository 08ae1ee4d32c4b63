"""Every job on every domain: disc, L-shape, cube, ball (and the unit square), from
Python, from scenes and from the shortcuts.

Reduced sizes; the orders on meaningful sizes are in docs/orders.md.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from matplotlib.path import Path
from scipy.integrate import solve_ivp

import compatcloud as cc
from compatcloud import _core
from compatcloud.errors import SceneError
from compatcloud.geometry.generators import SHAPES
from compatcloud.motion.advect import (
    TANGENT_SHAPES,
    VELOCITIES,
    advect,
    default_velocity,
    hill_vortex,
    swirl,
    taylor_green,
    taylor_green_3d,
)
from compatcloud.solves.diffusion import cube_case, default_case, sine_case
from compatcloud.workflow import cli
from compatcloud.workflow.cli import main
from compatcloud.workflow.runner import plan_scene
from compatcloud.workflow.scene import scene_from_dict
from compatcloud.workflow.study import DOMAINS, diffusion_study, domain_cloud

SIZES = {"unit_square": 16, "disc": 16, "l_shape": 16, "unit_cube": 7, "ball": 8}
"""Reduced resolutions n per domain (a few hundred nodes each)."""

STUDIED = tuple(SIZES)
"""The distinct domains (the rectangle and the box default to the square and the cube)."""


def _cloud(domain: str) -> cc.Cloud:
    return domain_cloud(domain, SIZES[domain])


def domain_velocity(domain: str):
    """The vortex field an advection on ``domain`` uses by default."""
    return VELOCITIES[default_velocity(domain)]


def test_one_registry_of_domains_and_fields():
    assert set(STUDIED) <= set(DOMAINS) <= set(SHAPES) and "polygon" not in DOMAINS
    assert all(cc.SHAPES[name].generate is getattr(cc, name) for name in SHAPES)
    assert {shape for shapes in TANGENT_SHAPES.values() for shape in shapes} == set(STUDIED)
    assert set(TANGENT_SHAPES) == set(VELOCITIES)
    fields = {d: default_velocity(d) for d in STUDIED}
    assert fields == {
        "unit_square": "taylor_green",
        "disc": "swirl",
        "l_shape": "taylor_green_2x2",
        "unit_cube": "taylor_green_3d",
        "ball": "hill_vortex",
    }
    with pytest.raises(cc.InputError, match="tangent"):
        default_velocity("polygon")
    with pytest.raises(cc.InputError, match="takes no lower"):
        domain_cloud("disc", 8, lower=(0.0, 0.0))
    with pytest.raises(cc.InputError, match="needs its vertices"):
        domain_cloud("polygon", 8)


def _strictly_inside(cloud: cc.Cloud, points: np.ndarray) -> np.ndarray:
    """Whether each point is inside ∂Ω_h, by an oracle independent of the core: the
    polygon's path (2D, convex or not) or every facet's half-space (3D, convex)."""
    facets = cloud.points[cloud.facets]
    if cloud.dim == 2:
        path = Path(np.vstack([facets[:, 0], facets[:1, 0]]), closed=True)
        return path.contains_points(points)
    normal = np.cross(facets[:, 1] - facets[:, 0], facets[:, 2] - facets[:, 0])
    # outward: the centroid of the nodes is inside a convex domain
    inward = np.einsum("fk,fk->f", normal, cloud.points.mean(axis=0) - facets[:, 0]) > 0
    normal[inward] *= -1.0
    height = np.einsum("pk,fk->pf", points, normal) - np.einsum("fk,fk->f", facets[:, 0], normal)
    return np.all(height < 0.0, axis=1)


def _check_moved_inside(before: cc.Cloud, after: cc.Cloud, min_gap: float) -> None:
    """Boundary nodes fixed; interior nodes inside and no nearer to the walls than
    min(min_gap·dx, where they started)."""
    np.testing.assert_array_equal(after.points[after.boundary], before.points[before.boundary])
    inner = before.interior
    assert np.all(_strictly_inside(before, after.points[inner]))
    facets = np.ascontiguousarray(before.points[before.facets])
    start = _core.wall_distances(np.ascontiguousarray(before.points[inner]), facets, 1e9)
    end = _core.wall_distances(np.ascontiguousarray(after.points[inner]), facets, 1e9)
    assert np.all(end >= np.minimum(min_gap * before.dx, start) - 1e-12)


@pytest.mark.parametrize("domain", STUDIED)
def test_correction_makes_the_defect_vanish(domain):
    cloud = _cloud(domain)
    ops = cc.operators(cloud, "r1")
    corrected, report = cc.correct(ops, return_report=True)
    assert report.defect_before > 3.0  # a Halton cloud is far from compatible
    assert report.defect_after < 1e-10 * report.defect_before
    assert corrected.defect_norm() < 1e-10 * report.defect_before
    # the correction keeps the linear consistency ∇x = I
    for k in range(cloud.dim):
        gradient = corrected.gradient_of(cloud.points[:, k])
        expected = np.broadcast_to(np.eye(cloud.dim)[k], gradient.shape)
        np.testing.assert_allclose(gradient, expected, atol=1e-9)


@pytest.mark.parametrize("domain", STUDIED)
def test_adaptation_keeps_the_nodes_inside_and_shrinks_the_defect(domain):
    cloud = _cloud(domain)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the iteration cap is the point here
        result = cc.adapt(cloud, tol=1.0, max_iter=60, progress=False)
    assert result.defect_norm < 0.5 * result.initial_norm
    assert abs(cc.operators(result.cloud, "r1").defect_norm() - result.defect_norm) < 1e-9
    _check_moved_inside(cloud, result.cloud, min_gap=0.25)


@pytest.mark.parametrize("domain", STUDIED)
def test_each_domains_field_is_divergence_free_and_tangent_to_its_walls(domain):
    velocity = domain_velocity(domain)
    cloud = _cloud(domain)
    rng = np.random.default_rng(5)
    # ∇·v by central differences at random interior points (the fields are smooth)
    points = cloud.points[cloud.interior][rng.choice(int(cloud.interior.sum()), 40)]
    step = 1e-5
    divergence = sum(
        (velocity(points + step * e, 0.0)[:, k] - velocity(points - step * e, 0.0)[:, k])
        / (2 * step)
        for k, e in enumerate(np.eye(cloud.dim))
    )
    assert np.abs(divergence).max() < 1e-6
    # v·n on the exact walls of the domain
    wall, normal = _exact_walls(domain, rng)
    assert np.abs(np.einsum("pk,pk->p", velocity(wall, 0.0), normal)).max() < 1e-13
    assert np.abs(velocity(points, 0.0)).max() > 0.1  # and the field is not zero


def _exact_walls(domain: str, rng) -> tuple[np.ndarray, np.ndarray]:
    """Random points on the walls of ``domain`` (the exact domain, not ∂Ω_h) and the
    unit normals there."""
    u = rng.uniform(0.0, 1.0, size=(200, 3))
    if domain in ("disc", "ball"):
        dim = 2 if domain == "disc" else 3
        normal = rng.standard_normal((200, dim))
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        return 0.5 + 0.5 * normal, normal
    dim = 3 if domain == "unit_cube" else 2
    axis = rng.integers(0, dim, size=200)
    side = rng.integers(0, 2, size=200).astype(float)
    if domain == "l_shape":  # the re-entrant edges x = 1/2 (y ≥ 1/2), y = 1/2 (x ≥ 1/2)
        side = np.where(rng.uniform(size=200) < 0.5, side, 0.5)
        u[:, :2] = np.where(side[:, None] == 0.5, 0.5 + 0.5 * u[:, :2], u[:, :2])
    points = u[:, :dim].copy()
    points[np.arange(200), axis] = side
    return points, np.eye(dim)[axis]


def test_the_3d_taylor_green_field_is_the_documented_formula():
    p = np.array([[0.1, 0.2, 0.3], [0.5, 0.25, 0.75]])
    s, c = np.sin(np.pi * p), np.cos(np.pi * p)
    expected = np.stack(
        [
            s[:, 0] * c[:, 1] * c[:, 2],
            c[:, 0] * s[:, 1] * c[:, 2],
            -2 * c[:, 0] * c[:, 1] * s[:, 2],
        ],
        axis=1,
    )
    np.testing.assert_allclose(taylor_green_3d(p), expected, rtol=1e-15)
    # the 2D field is the talk's with cells = 1
    q = p[:, :2]
    np.testing.assert_array_equal(taylor_green(q), taylor_green(q, cells=1))
    assert np.abs(hill_vortex()(np.array([[0.5, 0.5, 0.5]])) - [0, 0, 1.5]).max() < 1e-15
    assert np.abs(swirl()(np.array([[0.5, 0.5]]))).max() == 0.0


@pytest.mark.parametrize("domain", ["unit_cube", "ball", "disc", "l_shape"])
def test_pure_advection_follows_the_field_and_stays_inside(domain):
    cloud = _cloud(domain)
    velocity = domain_velocity(domain)
    t_end = 0.3
    result = advect(cloud, velocity, t_end, gamma=0.0, integrator="rk4", progress=False)
    _check_moved_inside(cloud, result.cloud, min_gap=1e-3)
    start = cloud.points[cloud.interior]
    exact = (
        solve_ivp(
            lambda _, y: velocity(y.reshape(start.shape), 0.0).ravel(),
            (0.0, t_end),
            start.ravel(),
            rtol=1e-10,
            atol=1e-12,
        )
        .y[:, -1]
        .reshape(start.shape)
    )
    moved = result.cloud.points[cloud.interior]
    # the facets of ∂Ω_h cut the round domains' rim: compare the nodes that stay clear
    facets = np.ascontiguousarray(cloud.points[cloud.facets])
    clear = _core.wall_distances(np.ascontiguousarray(exact), facets, 1e9) > 0.5 * cloud.dx
    clear &= _strictly_inside(cloud, exact)
    assert clear.mean() > 0.5
    assert np.abs(moved[clear] - exact[clear]).max() < 1e-5
    assert np.linalg.norm(moved - start, axis=1).mean() > 0.2 * cloud.dx  # it moved


@pytest.mark.parametrize("domain", ["unit_cube", "ball"])
def test_the_3d_advection_with_the_ale_term_keeps_the_nodes_inside(domain):
    cloud = _cloud(domain)
    result = advect(cloud, domain_velocity(domain), 0.5, gamma=0.05, progress=False)
    _check_moved_inside(cloud, result.cloud, min_gap=1e-3)
    assert np.all(np.isfinite(result.defect_norms))


def test_sine_cases_solve_the_poisson_equation():
    rng = np.random.default_rng(7)
    for case, dim in ((cc.talk_case(), 2), (cube_case(), 3), (sine_case((1.5, 0.5)), 2)):
        points = rng.uniform(0.1, 0.9, size=(30, dim))
        step = 1e-4
        laplacian = (
            sum(
                case.exact(points + step * e)
                - 2 * case.exact(points)
                + case.exact(points - step * e)
                for e in np.eye(dim)
            )
            / step**2
        )
        np.testing.assert_allclose(-laplacian, case.source(points), atol=1e-4 * 30 * np.pi**2)
    assert default_case(2).name == "sin(2πx)sin(4πy)" and default_case(3).name == cube_case().name
    with pytest.raises(cc.InputError, match="waves"):
        sine_case((1.0,))
    with pytest.raises(cc.InputError, match="3D"):
        cube_case().exact(np.zeros((2, 2)))


@pytest.mark.heavy
def test_the_3d_case_converges_at_second_order_corrected_and_adapted():
    """Corrected: order ≈ 2 on n = 8, 10, 12 (a broken correction stays near the
    uncorrected ≈ 1). Adapted: on n = 12, 14, 16 (pre-asymptotic, steep) the order is
    ≥ 1.6 and the finest error beats the uncorrected one (no adaptation: order ≈ 0.5)."""

    def cube_study(ns, method):
        methods = ("uncorrected", method)
        return diffusion_study(ns, methods=methods, domain="unit_cube", hfac=1.0, progress=False)

    corrected = cube_study((8, 10, 12), "corrected")
    assert corrected["orders"]["corrected"] >= 1.6, corrected["orders"]
    assert corrected["orders"]["uncorrected"] < 1.3
    adapted = cube_study((12, 14, 16), "adapted")
    assert adapted["orders"]["adapted"] >= 1.6, adapted["orders"]
    finest = {r["method"]: r["error"] for r in adapted["runs"] if r["n"] == 16}
    assert finest["adapted"] < 0.7 * finest["uncorrected"]
    assert all(r["adapt_reason"] == "tolerance" for r in adapted["runs"] if "adapt_reason" in r)


def test_cli_diffusion_on_the_ball_and_unknown_domains(tmp_path, capsys):
    out = tmp_path / "ball.json"
    code = main(
        [
            "diffusion",
            "--domain",
            "ball",
            "--n",
            "6,8",
            "--method",
            "corrected",
            "--quiet",
            "--json",
            str(out),
            "--scheduler",
            "none",
        ]
    )
    assert code == 0
    assert "ball: −Δu = s with u = sin(πx)sin(2πy)sin(πz)" in capsys.readouterr().out
    data = json.loads(out.read_text())
    assert {r["domain"] for r in data["runs"]} == {"ball"}
    assert all(r["defect_norm"] < 1e-10 for r in data["runs"])
    assert data["scene"]["domain"]["shape"] == "ball"
    assert data["scene"]["diffusion"]["case"] == "cube"
    with pytest.raises(cc.InputError, match="domain"):
        diffusion_study((8,), domain="torus", progress=False)
    with pytest.raises(cc.InputError, match="polygon needs its vertices"):
        diffusion_study((8,), domain="polygon", progress=False)
    with pytest.raises(SystemExit):
        main(["diffusion", "--domain", "torus"])


def _shortcut(argv: list[str]):
    args = cli.build_parser().parse_args(argv)
    return scene_from_dict(cli._SHORTCUTS[args.command](args))


def test_the_domain_option_is_a_scene_setting_with_the_defaults_of_its_dimension():
    scene = _shortcut(["diffusion", "--domain", "unit_cube"])
    assert scene.domain.shape == "unit_cube" and scene.ns == (14, 17, 20, 24, 28)
    assert scene.diffusion.case == "cube"
    arguments = plan_scene(scene).arguments
    assert arguments["ns"] == [14, 17, 20, 24, 28] and arguments["case"] == "cube"
    assert arguments["domain"].name == "unit_cube" and arguments["domain"].dim == 3
    assert _shortcut(["diffusion"]).ns == (25, 35, 50, 71, 100, 141, 200)
    assert _shortcut(["tradeoff", "--domain", "ball"]).ns == (14, 17, 20, 24, 28)
    advection = _shortcut(["advect", "--domain", "ball"])
    assert advection.advection.velocity == "hill_vortex" and advection.ns == (10, 14, 20)
    assert _shortcut(["advect", "--domain", "l_shape"]).advection.velocity == "taylor_green_2x2"
    assert _shortcut(["advect"]).advection.velocity == "taylor_green"


@pytest.mark.parametrize(
    ("data", "key", "words"),
    [
        ({"task": "diffusion", "domain": {"shape": "ball"}, "diffusion": {"case": "talk"}},
         "diffusion.case", "is 2D, the domain is 3D"),
        ({"task": "diffusion", "diffusion": {"case": "exp(x"}}, "diffusion.case", "cannot read"),
        ({"task": "tradeoff", "tradeoff": {"case": "x*z"}}, "tradeoff.case",
         "names z"),
        ({"task": "advection", "domain": {"shape": "box"}}, "domain.shape", "no velocity field"),
        ({"task": "advection", "domain": {"shape": "l_shape"},
          "advection": {"velocity": "taylor_green"}}, "advection.velocity", "unit_square only"),
        ({"task": "advection", "domain": {"shape": "disc", "radius": 0.3}}, "domain.radius",
         "default geometry"),
    ],
)  # fmt: skip
def test_cases_and_fields_must_fit_the_domain(data, key, words):
    with pytest.raises(SceneError) as info:
        scene_from_dict(data)
    assert info.value.key == key and words in str(info.value)


def test_a_scene_solves_a_formula_with_the_order2_correction():
    data = {
        "task": "diffusion",
        "domain": {"shape": "disc"},
        "cloud": {"n": [10, 14]},
        "diffusion": {"methods": ["corrected2"], "case": "x**2 - y**2 + 3*x*y", "solver": "direct"},
        "outputs": {"table": False},
    }
    result = cc.run_plan(plan_scene(scene_from_dict(data)), progress=False)
    assert {r["method"] for r in result["runs"]} == {"corrected2"}
    assert max(r["error"] for r in result["runs"]) < 1e-9  # the quadratic patch test


def test_a_3d_advection_scene_runs_its_vortex_and_a_parametrised_domain_its_recipe():
    data = {
        "task": "advection",
        "domain": {"shape": "unit_cube"},
        "cloud": {"n": [6]},
        "advection": {"gammas": [0.05], "scaled": [], "t_end": 0.05},
        "outputs": {"table": False},
    }
    result = cc.run_plan(plan_scene(scene_from_dict(data)), progress=False)
    (run,) = result["runs"]
    assert run["domain"] == "unit_cube" and run["velocity"] == "taylor_green_3d"
    assert np.isfinite(run["defect_norm"]) and run["steps"] >= 1
    data = {
        "task": "correction",
        "domain": {"shape": "disc", "center": [0.0, 0.0], "radius": 2.0},
        "cloud": {"n": [4]},
        "outputs": {"table": False},
    }
    result = cc.run_plan(plan_scene(scene_from_dict(data)), progress=False)
    (run,) = result["runs"]
    expected = cc.disc(center=(0.0, 0.0), radius=2.0, n=4)
    assert run["domain"] == "disc" and run["N"] == expected.n_nodes
    assert run["defect_norm"] < 1e-10 * run["defect_before"]


HOLED = {
    "shape": "polygon",
    "vertices": [[0.0, 0.0], [1.0, 0.0], [1.0, 0.6], [0.0, 0.6]],
    "holes": [[[0.2, 0.2], [0.4, 0.2], [0.3, 0.4]], [[0.6, 0.15], [0.8, 0.15], [0.8, 0.45]]],
}
"""A channel with two triangular obstacles."""


def test_a_polygon_with_holes_corrects_adapts_and_keeps_its_nodes_out_of_the_holes():
    scene = scene_from_dict({"task": "correction", "domain": HOLED, "cloud": {"n": [30]}})
    assert scene.domain.holes == tuple(tuple(map(tuple, h)) for h in HOLED["holes"])
    cloud = scene.recipe()(30, interior="halton", seed=None)
    corrected, report = cc.correct(cc.operators(cloud, "r1"), return_report=True)
    assert report.defect_after < 1e-10 * report.defect_before
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = cc.adapt(cloud, tol=1.0, max_iter=60, progress=False)
    assert result.defect_norm < 0.5 * result.initial_norm
    inner = result.cloud.points[cloud.interior]
    assert Path(HOLED["vertices"]).contains_points(inner).all()
    for hole in HOLED["holes"]:
        assert not Path(hole).contains_points(inner, radius=1e-9).any()
    np.testing.assert_array_equal(result.cloud.points[cloud.boundary], cloud.points[cloud.boundary])
