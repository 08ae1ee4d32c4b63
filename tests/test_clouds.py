"""Cloud generators, domains and samplers (theory §1), without the Rust extension."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import ConvexHull

import compatcloud as cc
from compatcloud.errors import InputError
from compatcloud.geometry import sampling
from compatcloud.geometry.cloud import Cloud
from compatcloud.geometry.domains import Ball, Box, Disc, Polygon, Rectangle
from compatcloud.geometry.generators import (
    INTERIOR_KINDS,
    ball,
    box,
    disc,
    from_arrays,
    l_shape,
    polygon,
    rectangle,
    unit_cube,
    unit_square,
)

ARROW = ((0.0, 0.0), (1.0, 0.3), (0.4, 0.45), (0.9, 1.0), (0.1, 0.8))
"""A nonconvex pentagon, counterclockwise."""


def _box_oracle(lower, upper):
    lower, upper = np.asarray(lower), np.asarray(upper)
    return lambda cloud, points: np.minimum(points - lower, upper - points).min(axis=1)


def _polygon_oracle(cloud, points):
    """Signed distance to the polygon through the cloud's own boundary nodes."""
    return Polygon(cloud.points[cloud.boundary]).distance_to_boundary(points)


def _hull_oracle(cloud, points):
    """−max over the hull planes of the boundary nodes: the distance inside a convex body."""
    equations = ConvexHull(cloud.points[cloud.boundary]).equations
    return -(points @ equations[:, :-1].T + equations[:, -1]).max(axis=1)


# name: (generator taking n and keywords, dimension, |Ω| of the continuous domain,
#        distance to the discretised boundary computed independently of the domain class)
GENERATORS = {
    "unit_square": (unit_square, 2, 1.0, _box_oracle((0, 0), (1, 1))),
    "rectangle": (
        lambda n, **kw: rectangle((10.0, -3.0), (12.5, -1.0), n, **kw),
        2,
        5.0,
        _box_oracle((10.0, -3.0), (12.5, -1.0)),
    ),
    "disc": (lambda n, **kw: disc(n=n, **kw), 2, np.pi / 4, _polygon_oracle),
    "polygon": (lambda n, **kw: polygon(ARROW, n, **kw), 2, None, _polygon_oracle),
    "l_shape": (l_shape, 2, 0.75, _polygon_oracle),
    "unit_cube": (unit_cube, 3, 1.0, _box_oracle((0, 0, 0), (1, 1, 1))),
    "box": (
        lambda n, **kw: box((0.0, -1.0, 2.0), (1.5, 0.0, 2.75), n, **kw),
        3,
        1.125,
        _box_oracle((0.0, -1.0, 2.0), (1.5, 0.0, 2.75)),
    ),
    "ball": (lambda n, **kw: ball(n=n, **kw), 3, np.pi / 6, _hull_oracle),
}
RESOLUTION = {2: 24, 3: 10}


def _make(name: str, interior: str, **keywords) -> Cloud:
    generator, dim, _, _ = GENERATORS[name]
    return generator(RESOLUTION[dim], interior=interior, **keywords)


@pytest.fixture(params=sorted(GENERATORS), scope="module")
def generator_name(request):
    return request.param


@pytest.fixture(params=INTERIOR_KINDS, scope="module")
def cloud_case(request, generator_name):
    return generator_name, _make(generator_name, request.param)


# --- every generator, every interior kind ----------------------------------------------


def test_dimension_and_types(cloud_case):
    name, cloud = cloud_case
    assert cloud.dim == GENERATORS[name][1]
    assert cloud.points.dtype == np.float64 and cloud.surface.dtype == np.float64
    assert cloud.boundary.dtype == np.bool_
    assert cloud.dx == pytest.approx(1.0 / RESOLUTION[cloud.dim], rel=1e-15)


def test_boundary_quadrature_is_exact_for_linear_fields(cloud_case):
    _, cloud = cloud_case
    gamma, x = cloud.surface, cloud.points
    total_length = np.linalg.norm(gamma, axis=1).sum()
    assert np.abs(gamma.sum(axis=0)).max() <= 1e-12 * total_length
    moment = gamma.T @ x
    assert np.abs(moment - cloud.measure * np.eye(cloud.dim)).max() <= 1e-12 * cloud.measure


def test_gamma_lives_on_the_boundary_nodes_which_come_first(cloud_case):
    _, cloud = cloud_case
    magnitude = np.linalg.norm(cloud.surface, axis=1)
    assert np.all(magnitude[cloud.boundary] > 0.0)
    assert np.all(magnitude[cloud.interior] == 0.0)
    boundary_count = int(cloud.boundary.sum())
    assert cloud.boundary[:boundary_count].all() and not cloud.boundary[boundary_count:].any()
    assert cloud.interior.sum() > 0


def test_interior_nodes_keep_the_margin(cloud_case):
    name, cloud = cloud_case
    oracle = GENERATORS[name][3]
    distance = oracle(cloud, cloud.points[cloud.interior])
    assert distance.min() >= 0.5 * cloud.dx - 1e-12


def test_measure_is_close_to_the_domain_and_consistent_with_gamma(cloud_case):
    name, cloud = cloud_case
    exact = GENERATORS[name][2]
    if exact is None:
        exact = Polygon(ARROW).area
    assert cloud.measure == pytest.approx(exact, rel=0.02)
    from_gamma = np.einsum("ij,ij->", cloud.surface, cloud.points) / cloud.dim
    assert cloud.measure == pytest.approx(from_gamma, rel=1e-12)


def test_interior_nodes_fill_the_domain_at_the_nominal_density(cloud_case):
    name, cloud = cloud_case
    shell_free = cloud.measure / cloud.dx**cloud.dim
    assert 0.5 * shell_free < cloud.interior.sum() < 1.1 * shell_free


def test_no_two_nodes_coincide(cloud_case):
    _, cloud = cloud_case
    assert len(np.unique(cloud.points, axis=0)) == cloud.n_nodes


# --- the talk's reference cloud and the structured counts -----------------------------


@pytest.mark.parametrize("n", [2, 3, 7, 16, 33, 64, 100])
def test_unit_square_has_4n_boundary_and_n_minus_1_squared_interior_nodes(n):
    cloud = unit_square(n)
    assert cloud.boundary.sum() == 4 * n
    assert cloud.interior.sum() == (n - 1) ** 2
    assert cloud.name == f"unit_square/halton n={n}"
    assert cloud.measure == 1.0
    inner = cloud.points[cloud.interior]
    distance = np.minimum(inner, 1.0 - inner).min(axis=1)
    assert distance.min() >= 0.5 / n - 1e-12


@pytest.mark.parametrize("n", [16, 64])
@pytest.mark.parametrize("interior", ["halton", "grid", "jittered"])
def test_unit_square_counts_for_every_structured_sampler(n, interior):
    cloud = unit_square(n, interior=interior, seed=None if interior == "halton" else 4)
    assert (cloud.boundary.sum(), cloud.interior.sum()) == (4 * n, (n - 1) ** 2)
    scrambled = unit_square(n, seed=9)
    assert scrambled.interior.sum() == (n - 1) ** 2
    assert unit_square(dx=1.0 / n).interior.sum() == (n - 1) ** 2


def test_unit_square_boundary_nodes_are_evenly_spaced_counterclockwise():
    n = 16
    cloud = unit_square(n)
    nodes = cloud.points[cloud.boundary]
    steps = np.roll(nodes, -1, axis=0) - nodes
    np.testing.assert_allclose(np.linalg.norm(steps, axis=1), 1.0 / n, rtol=1e-14)
    np.testing.assert_array_equal(nodes[0], [0.0, 0.0])
    np.testing.assert_allclose(nodes[n], [1.0, 0.0])
    np.testing.assert_allclose(cloud.surface[0], [-0.5 / n, -0.5 / n])
    np.testing.assert_allclose(cloud.surface[1], [0.0, -1.0 / n])


def test_unit_square_reference_cloud_starts_with_the_halton_sequence():
    cloud = unit_square(4)
    np.testing.assert_allclose(cloud.points[16], [0.125 + 0.75 * 0.5, 0.125 + 0.75 / 3])


@pytest.mark.parametrize("n", [4, 10])
def test_unit_cube_counts(n):
    for interior in ("halton", "grid"):
        cloud = unit_cube(n, interior=interior)
        assert cloud.boundary.sum() == 6 * n * n + 2
        assert cloud.interior.sum() == (n - 1) ** 3
        assert cloud.measure == 1.0


def test_box_gamma_is_the_trapezoidal_rule_on_the_faces():
    n = 4
    cloud = unit_cube(n)
    nodes, gamma = cloud.points[cloud.boundary], cloud.surface[cloud.boundary]
    corner = np.flatnonzero((nodes == 0.0).all(axis=1))
    np.testing.assert_allclose(gamma[corner[0]], -np.full(3, 0.25 / n**2))
    face_centre = np.flatnonzero(np.all(np.isclose(nodes, [1.0, 0.5, 0.5]), axis=1))
    np.testing.assert_allclose(gamma[face_centre[0]], [1.0 / n**2, 0.0, 0.0])
    np.testing.assert_allclose(np.abs(gamma).sum(), 6.0)


def test_l_shape_boundary():
    cloud = l_shape(16)
    assert cloud.boundary.sum() == 64
    assert cloud.measure == pytest.approx(0.75, rel=1e-14)
    inner = cloud.points[cloud.interior]
    assert not np.any((inner[:, 0] > 0.5) & (inner[:, 1] > 0.5))


def test_disc_and_ball_measures_converge_to_pi_over_4_and_pi_over_6():
    for n in (8, 16, 32):
        assert disc(n=n).measure == pytest.approx(np.pi / 4, rel=0.02)
        assert disc(n=n).measure < np.pi / 4
    errors = [abs(ball(n=n).measure - np.pi / 6) for n in (6, 12)]
    assert errors[1] < errors[0] / 3.0
    assert ball(n=12).measure == pytest.approx(np.pi / 6, rel=0.02)


@pytest.mark.parametrize("margin", [0.0, 0.25, 1.0, 1.5])
def test_other_margins_are_kept(margin):
    for cloud, oracle in (
        (unit_square(20, margin=margin, interior="random"), _box_oracle((0, 0), (1, 1))),
        (disc(n=20, margin=margin, interior="jittered"), _polygon_oracle),
        (ball(n=8, margin=margin), _hull_oracle),
    ):
        distance = oracle(cloud, cloud.points[cloud.interior])
        assert distance.min() >= margin * cloud.dx - 1e-12
        assert distance.min() > 0.0


def test_names_say_what_the_cloud_is():
    assert unit_square(64).name == "unit_square/halton n=64"
    assert unit_square(dx=0.05, interior="grid").name == "unit_square/grid dx=0.05"
    assert disc(n=8, interior="jittered", seed=3).name == "disc/jittered n=8 seed=3"
    assert ball(n=4, interior="random").name == "ball/random n=4 seed=0"
    assert l_shape(8, seed=2, margin=0.25).name == "l_shape/halton n=8 seed=2 margin=0.25"


# --- reproducibility ---------------------------------------------------------------------


@pytest.mark.parametrize("make", [unit_square, unit_cube])
@pytest.mark.parametrize(
    ("interior", "seeds"), [("halton", (1, 2)), ("jittered", (1, 2)), ("random", (1, 2))]
)
def test_seeded_generators_are_reproducible_and_seeds_differ(make, interior, seeds):
    n = 12 if make is unit_square else 6
    first = make(n, interior=interior, seed=seeds[0])
    again = make(n, interior=interior, seed=seeds[0])
    other = make(n, interior=interior, seed=seeds[1])
    np.testing.assert_array_equal(first.points, again.points)
    np.testing.assert_array_equal(first.surface, again.surface)
    assert not np.array_equal(first.points, other.points)
    np.testing.assert_array_equal(first.points[first.boundary], other.points[other.boundary])


def test_default_seeds():
    np.testing.assert_array_equal(unit_square(12).points, unit_square(12).points)
    assert not np.array_equal(unit_square(12).points, unit_square(12, seed=0).points)
    np.testing.assert_array_equal(
        unit_square(12, interior="random").points, unit_square(12, interior="random", seed=0).points
    )
    np.testing.assert_array_equal(
        unit_square(12, interior="grid", seed=5).points, unit_square(12, interior="grid").points
    )


# --- bad input ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("call", "argument"),
    [
        (lambda: unit_square(0), "n"),
        (lambda: unit_square(-4), "n"),
        (lambda: unit_square(float("nan")), "n"),
        (lambda: unit_square(float("inf")), "n"),
        (lambda: unit_square("many"), "n"),
        (lambda: unit_square(1), "n"),
        (lambda: unit_square(dx=0.0), "dx"),
        (lambda: unit_square(dx=-0.1), "dx"),
        (lambda: unit_square(dx=float("inf")), "dx"),
        (lambda: unit_square(), "n"),
        (lambda: unit_square(8, dx=0.125), "n"),
        (lambda: unit_square(8, interior="sobol"), "interior"),
        (lambda: unit_square(8, margin=-0.5), "margin"),
        (lambda: unit_square(8, margin=float("nan")), "margin"),
        (lambda: unit_square(8, interior="jittered", jitter=0.7), "jitter"),
        (lambda: unit_square(8, interior="random", seed=-1), "seed"),
        (lambda: unit_square(8, seed=1.5), "seed"),
        (lambda: rectangle((0, 0), (1, 0), 8), "upper"),
        (lambda: rectangle((0, 0), (1, 1, 1), 8), "upper"),
        (lambda: rectangle((0, np.nan), (1, 1), 8), "lower"),
        (lambda: box((0, 0, 0), (1, 1, 0), 8), "upper"),
        (lambda: box((0, 0), (1, 1), 8), "lower"),
        (lambda: disc(radius=0.0, n=8), "radius"),
        (lambda: disc(radius=-1.0, n=8), "radius"),
        (lambda: disc(64), "center"),
        (lambda: disc(n=1), "n"),
        (lambda: ball(radius=0.0, n=8), "radius"),
        (lambda: ball(radius=float("inf"), n=8), "radius"),
        (lambda: ball((0.0, 0.0), n=8), "center"),
        (lambda: polygon([(0, 0), (1, 0)], 8), "vertices"),
        (lambda: polygon([(0, 0), (1, 0), (2, 0)], 8), "vertices"),
        (lambda: polygon([(0, 0), (1, 1), (1, 0), (0, 1)], 8), "vertices"),
        (lambda: polygon([(0, 0), (1, 0), (1, 0), (0, 1)], 8), "vertices"),
        (lambda: polygon([(0, 0), (1, 0), (0.5, 0), (0.5, 1)], 8), "vertices"),
        (lambda: polygon(np.zeros((4, 3)), 8), "vertices"),
    ],
)
def test_bad_input_raises_input_error_naming_the_argument(call, argument):
    with pytest.raises(InputError) as caught:
        call()
    assert caught.value.argument == argument
    assert isinstance(caught.value, ValueError)


def test_unknown_interior_lists_the_valid_names():
    with pytest.raises(InputError, match="halton, grid, jittered, random"):
        unit_square(8, interior="sobol")


def test_neither_or_both_resolutions_name_n_and_dx():
    for call in (lambda: unit_square(), lambda: unit_square(8, dx=0.1)):
        with pytest.raises(InputError, match=r"exactly one of n .* and dx"):
            call()


# --- user arrays -------------------------------------------------------------------------


def test_from_arrays_infers_dx_and_measure():
    reference = unit_square(16, interior="grid")
    cloud = from_arrays(reference.points, reference.boundary, reference.surface)
    # (|Ω| / (N_interior + N_boundary / 2))^(1/d): 15² interior and 64 boundary nodes
    assert cloud.dx == pytest.approx((15**2 + 32) ** -0.5, rel=1e-12)
    assert cloud.dx == pytest.approx(1.0 / 16, rel=0.003)
    assert cloud.measure == pytest.approx(1.0, rel=1e-12)
    assert cloud.name == "user"
    given = from_arrays(reference.points, reference.boundary, reference.surface, 0.1, 2.0, "mine")
    assert (given.dx, given.measure, given.name) == (0.1, 2.0, "mine")


def test_from_arrays_rejects_bad_arrays():
    reference = unit_square(8)
    as_numbers = from_arrays(reference.points, reference.boundary.astype(int), reference.surface)
    np.testing.assert_array_equal(as_numbers.boundary, reference.boundary)
    flags = np.where(reference.boundary, 2, 0)
    with pytest.raises(InputError, match="must be 0 or 1") as caught:
        from_arrays(reference.points, flags, reference.surface)
    assert caught.value.argument == "boundary" and caught.value.node == 0
    with pytest.raises(InputError) as caught:
        from_arrays(np.zeros((1, 2)), [True], np.ones((1, 2)))
    assert caught.value.argument == "measure"  # Σ Γ·x / d = 0: neither |Ω| nor dx
    with pytest.raises(InputError) as caught:
        from_arrays(reference.points, reference.boundary, np.zeros_like(reference.surface))
    assert caught.value.argument == "surface"


# --- domains -----------------------------------------------------------------------------


def test_polygon_is_stored_counterclockwise_and_drops_a_closing_vertex():
    clockwise = np.array(L_SHAPE_CLOCKWISE)
    shape = Polygon(np.vstack([clockwise, clockwise[:1]]))
    assert len(shape.vertices) == 6
    np.testing.assert_array_equal(shape.vertices[0], clockwise[0])
    assert shape.area == pytest.approx(0.75, rel=1e-14)
    cloud = polygon(clockwise, 16)
    assert cloud.measure == pytest.approx(0.75, rel=1e-14)
    np.testing.assert_allclose(cloud.points[cloud.boundary], l_shape(16).points[:64])


L_SHAPE_CLOCKWISE = ((0.0, 0.0), (0.0, 1.0), (0.5, 1.0), (0.5, 0.5), (1.0, 0.5), (1.0, 0.0))


def test_polygon_distance_and_containment():
    shape = Polygon(L_SHAPE_CLOCKWISE)
    points = np.array(
        [[0.25, 0.25], [0.75, 0.75], [0.5, 0.75], [0.25, 0.9], [-1.0, 0.2], [1.5, 1.5]]
    )
    np.testing.assert_allclose(
        shape.distance_to_boundary(points),
        [0.25, -0.25, 0.0, 0.1, -1.0, -np.sqrt(1.25)],
        atol=1e-15,
    )
    np.testing.assert_array_equal(shape.contains(points), [True, False, False, True, False, False])


def test_rectangle_and_box_distances():
    square = Rectangle((0, 0), (2, 1))
    np.testing.assert_allclose(square.distance_to_boundary([[0.5, 0.25], [3.0, 0.5]]), [0.25, -1.0])
    cube = Box((0, 0, 0), (1, 1, 1))
    assert cube.contains([[0.5, 0.5, 0.5], [0.5, 0.5, 1.0]]).tolist() == [True, False]


def test_disc_polygon_distance_matches_the_brute_force_polygon():
    shape = Disc((0.3, -0.2), 0.7)
    dx = 0.05
    nodes, _, measure = shape.boundary_nodes(dx)
    assert len(nodes) == shape.vertex_count(dx) == round(2 * np.pi * 0.7 / dx)
    points = np.random.default_rng(3).uniform(-0.5, 1.1, size=(4000, 2)) - [0.0, 0.5]
    expected = Polygon(nodes).distance_to_boundary(points)
    inside = expected > 0.0
    np.testing.assert_allclose(shape.distance_to_boundary(points, dx)[inside], expected[inside])
    np.testing.assert_array_equal(shape.contains(points, dx), inside)
    assert measure == pytest.approx(Polygon(nodes).area, rel=1e-14)
    circle = shape.distance_to_boundary(points)
    np.testing.assert_allclose(circle, 0.7 - np.linalg.norm(points - shape.center, axis=1))


def test_ball_polyhedron_distance_matches_the_brute_force_hull():
    shape = Ball((0.0, 0.1, -0.2), 0.8)
    dx = 0.08
    nodes, gamma, measure = shape.boundary_nodes(dx)
    assert len(nodes) == shape.node_count(dx) == round(4 * np.pi * 0.8**2 / dx**2)
    hull = ConvexHull(nodes)
    assert measure == pytest.approx(hull.volume, rel=1e-12)
    assert np.linalg.norm(gamma, axis=1).sum() == pytest.approx(hull.area, rel=0.01)
    points = shape.center + np.random.default_rng(5).uniform(-0.9, 0.9, size=(6000, 3))
    planes = hull.equations
    expected = -(points @ planes[:, :-1].T + planes[:, -1]).max(axis=1)
    distance = shape.distance_to_boundary(points, dx)
    inside = expected > 0.0
    np.testing.assert_allclose(distance[inside], expected[inside], atol=1e-14)
    np.testing.assert_array_equal(shape.contains(points, dx), inside)
    assert shape.node_count(10.0) == 12


def test_domains_are_frozen():
    shape = Disc((0.0, 0.0), 1.0)
    with pytest.raises(AttributeError):
        shape.radius = 2.0
    with pytest.raises(ValueError):
        Rectangle((0, 0), (1, 1)).lower[0] = 5.0


# --- samplers ----------------------------------------------------------------------------


def test_halton_unscrambled_skips_the_origin():
    points = sampling.halton(4, (0.0, 0.0), (1.0, 1.0))
    np.testing.assert_allclose(
        points, [[1 / 2, 1 / 3], [1 / 4, 2 / 3], [3 / 4, 1 / 9], [1 / 8, 4 / 9]]
    )
    third = sampling.halton(3, (0, 0, 0), (1, 1, 1))[:, 2]
    np.testing.assert_allclose(third, [1 / 5, 2 / 5, 3 / 5])
    scaled = sampling.halton(1, (1.0, -1.0), (3.0, 2.0))
    np.testing.assert_allclose(scaled, [[2.0, 0.0]])


def test_halton_scrambled_is_seeded():
    first = sampling.halton(50, (0, 0), (1, 1), seed=7)
    np.testing.assert_array_equal(first, sampling.halton(50, (0, 0), (1, 1), seed=7))
    assert not np.array_equal(first, sampling.halton(50, (0, 0), (1, 1), seed=8))
    assert first.dtype == np.float64 and first.min() >= 0.0 and first.max() < 1.0


def test_grid_is_strictly_inside_and_anchored_at_lower():
    points = sampling.grid((0.0, 1.0), (1.0, 1.5), 0.25)
    assert points.shape == (3 * 1, 2)
    np.testing.assert_allclose(points, [[0.25, 1.25], [0.5, 1.25], [0.75, 1.25]])
    assert sampling.grid((0, 0, 0), (1, 1, 1), 0.3).shape == (27, 3)


def test_jittered_moves_each_lattice_point_by_at_most_jitter_dx():
    lattice = sampling.grid((0, 0), (1, 1), 0.1)
    moved = sampling.jittered((0, 0), (1, 1), 0.1, jitter=0.3, seed=2)
    offset = np.abs(moved - lattice)
    assert offset.max() <= 0.03 and offset.max() > 0.02
    np.testing.assert_array_equal(sampling.jittered((0, 0), (1, 1), 0.1, jitter=0.0), lattice)


def test_random_is_uniform_in_the_box():
    points = sampling.random(2000, (0.0, 2.0), (1.0, 4.0), seed=1)
    assert points.shape == (2000, 2)
    assert points[:, 0].min() >= 0.0 and points[:, 1].max() < 4.0
    np.testing.assert_allclose(points.mean(axis=0), [0.5, 3.0], atol=0.05)


@pytest.mark.parametrize(
    ("call", "argument"),
    [
        (lambda: sampling.halton(-1, (0, 0), (1, 1)), "count"),
        (lambda: sampling.halton(2.5, (0, 0), (1, 1)), "count"),
        (lambda: sampling.random(3, (0, 0), (1, 0)), "upper"),
        (lambda: sampling.random(3, (0, 0), (1, 1), seed=-2), "seed"),
        (lambda: sampling.grid((0, 0), (1, 1), 0.0), "dx"),
        (lambda: sampling.grid([], [], 0.1), "lower"),
        (lambda: sampling.jittered((0, 0), (1, 1), 0.1, jitter=-0.1), "jitter"),
    ],
)
def test_sampler_bad_input(call, argument):
    with pytest.raises(InputError) as caught:
        call()
    assert caught.value.argument == argument


SQUARE = ((0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0))
HOLES = (
    ((0.2, 0.2), (0.45, 0.2), (0.45, 0.45), (0.2, 0.45)),  # counterclockwise
    ((0.6, 0.55), (0.7, 0.85), (0.85, 0.6)),  # clockwise
)


def test_polygon_with_holes_has_an_exact_quadrature_and_no_node_in_a_hole():
    cloud = polygon(SQUARE, 24, holes=HOLES, seed=3)
    shape = Polygon(SQUARE, HOLES)
    area = 1.0 - 0.25**2 - abs(_signed_area(HOLES[1]))
    assert cloud.measure == pytest.approx(area, rel=1e-14) and shape.area == cloud.measure
    # Σ Γ = 0 and Σ Γ ⊗ x = |Ω| I: the normals point out of Ω, into the holes
    np.testing.assert_allclose(cloud.surface.sum(axis=0), 0.0, atol=1e-14)
    np.testing.assert_allclose(cloud.surface.T @ cloud.points, area * np.eye(2), atol=1e-14)
    inner = cloud.points[cloud.interior]
    for hole in HOLES:
        inside_hole = Polygon(hole).contains(inner)
        assert not inside_hole.any()
    assert np.all(shape.distance_to_boundary(inner) > 0.0)
    # every boundary node sits on a ring, and the facets chain each ring
    assert np.all(np.abs(shape.distance_to_boundary(cloud.points[cloud.boundary])) < 1e-15)
    facets = cloud.facets
    assert len(facets) == cloud.boundary.sum()
    lengths = np.linalg.norm(cloud.points[facets[:, 1]] - cloud.points[facets[:, 0]], axis=1)
    assert lengths.max() < 1.5 / 24
    # the orientation given does not matter
    flipped = polygon(SQUARE[::-1], 24, holes=[h[::-1] for h in HOLES], seed=3)
    np.testing.assert_allclose(np.sort(flipped.points, axis=0), np.sort(cloud.points, axis=0))


def _signed_area(ring) -> float:
    ring = np.asarray(ring)
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def test_a_ring_that_crosses_itself_is_named_so_with_its_edges():
    """A bowtie has zero signed area; what is wrong with it is that it crosses itself,
    and which edges do; collinear vertices have zero area."""
    with pytest.raises(InputError) as caught:
        polygon([[0, 0], [1, 1], [1, 0], [0, 1]], 10)
    assert str(caught.value) == (
        "vertices: the polygon is not simple, it crosses itself: edge 0 (vertices 0, 1) "
        "meets edge 2 (vertices 2, 3)"
    )
    assert caught.value.argument == "vertices"
    with pytest.raises(InputError, match="touches itself: edge 0 .* meets edge 2"):
        polygon([[0, 0], [2, 0], [2, 2], [1, 0], [0, 2]], 10)
    with pytest.raises(InputError, match=r"zero area \(its vertices lie on a line\)"):
        polygon([[0, 0], [1, 0], [2, 0]], 10)


@pytest.mark.parametrize(
    ("holes", "words"),
    [
        ([((0.9, 0.9), (1.2, 0.9), (1.2, 1.2))], "the outer ring and hole 0 touch"),
        ([((2.0, 2.0), (3.0, 2.0), (3.0, 3.0))], "hole 0 lies outside the outer ring"),
        ([HOLES[0], ((0.25, 0.25), (0.3, 0.25), (0.3, 0.3))], "hole 1 lies inside hole 0"),
        ([HOLES[0], ((0.45, 0.3), (0.55, 0.3), (0.55, 0.4))], "hole 0 and hole 1 touch"),
        (
            [((0.2, 0.2), (0.5, 0.5), (0.5, 0.2), (0.2, 0.3))],
            r"holes\[0\]: the polygon is not simple",
        ),
    ],
)
def test_holes_that_are_not_holes_are_input_errors(holes, words):
    with pytest.raises(InputError, match=words) as caught:
        polygon(SQUARE, 16, holes=holes)
    assert caught.value.argument == "holes"


@pytest.mark.parametrize("make", [cc.unit_square, cc.unit_cube])
def test_repeated_points_are_refused_naming_the_pair(make):
    """Two nodes at one position are an InputError naming both, from Cloud and from
    from_arrays (an order-1 run would go through and an order-2 one fail later)."""
    cloud = make(n=6)
    last = cloud.n_nodes - 1
    points = cloud.points.copy()
    points[last] = points[3]  # an interior node on boundary node 3
    with pytest.raises(cc.InputError, match=f"interior node {last} coincides with boundary node 3"):
        cc.from_arrays(points, cloud.boundary, cloud.surface)
    points[last] = points[last - 1]  # two interior nodes
    with pytest.raises(
        cc.InputError, match=f"nodes {last - 1} and {last} are at the same"
    ) as error:
        cloud.with_points(points)
    assert error.value.argument == "points" and error.value.node == last
    points[-1] = np.nextafter(points[3], 2.0)  # one ulp apart: distinct
    assert cloud.with_points(points).n_nodes == cloud.n_nodes
