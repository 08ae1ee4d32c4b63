"""Bad input gets a clear InputError naming the argument and node, never a panic or NaN."""

from __future__ import annotations

import numpy as np
import pytest

import compatcloud as cc
from compatcloud import _core


def _square():
    return cc.unit_square(n=8)


def test_non_finite_positions_name_the_node():
    cloud = _square()
    points = cloud.points.copy()
    points[17, 1] = np.inf
    with pytest.raises(cc.InputError, match=r"points\[17, 1\]") as info:
        cc.Cloud(points, cloud.boundary, cloud.surface, cloud.dx)
    assert info.value.node == 17 and info.value.argument == "points"
    points[17, 1] = np.nan
    with pytest.raises(cc.InputError, match=r"points\[17, 1\]"):
        _core.neighbours(points, 0.1)
    with pytest.raises(cc.InputError, match=r"points\[17, 1\]"):
        _core.defect_from_positions(points, cloud.surface, _core.Operator("wendland_c2", 0.1, "r1"))


def test_wrong_shapes_and_dimensions():
    cloud = _square()
    with pytest.raises(cc.InputError, match="shape"):
        cc.Cloud(np.zeros((5, 4)), np.zeros(5, bool), np.zeros((5, 4)), 0.1)
    with pytest.raises(cc.InputError, match="boundary"):
        cc.Cloud(cloud.points, cloud.boundary[:-1], cloud.surface, cloud.dx)
    with pytest.raises(cc.InputError, match="surface"):
        cc.Cloud(cloud.points, cloud.boundary, cloud.surface[:, :1], cloud.dx)
    ops = cc.operators(cloud, "r1")
    with pytest.raises(cc.InputError, match="f must have shape"):
        ops.gradient_of(np.ones(3))
    with pytest.raises(cc.InputError, match="v must have shape"):
        ops.divergence(np.ones((cloud.n_nodes, 3)))


@pytest.mark.parametrize("hfac", [0.0, -1.0, np.nan, np.inf])
def test_bad_hfac(hfac):
    with pytest.raises(cc.InputError, match="hfac"):
        cc.operators(_square(), "r1", hfac=hfac)


def test_unknown_names():
    with pytest.raises(cc.InputError, match="gradient"):
        cc.operators(_square(), "r2")
    with pytest.raises(cc.InputError, match="kernel"):
        cc.operators(_square(), "r1", kernel="gauss")
    with pytest.raises(cc.InputError, match="volumes"):
        cc.operators(_square(), "r1", volumes="voronoi")
    with pytest.raises(cc.InputError, match="gradient"):
        _core.Operator("wendland_c2", 0.1, "xx")


def test_bad_volumes_array_names_the_node():
    cloud = _square()
    volumes = np.full(cloud.n_nodes, 0.01)
    volumes[4] = -1.0
    with pytest.raises(cc.InputError, match=r"volumes\[4\]") as info:
        cc.operators(cloud, "r1", volumes=volumes)
    assert info.value.node == 4


@pytest.mark.parametrize("gradient", ["r1", "mls"])
def test_node_with_too_few_neighbours_is_named(gradient):
    cloud = _square()
    far = np.array([[5.0, 5.0]])
    lonely = cc.Cloud(
        np.vstack([cloud.points, far]),
        np.append(cloud.boundary, False),
        np.vstack([cloud.surface, np.zeros((1, 2))]),
        cloud.dx,
        cloud.measure,
    )
    with pytest.raises(cc.DegenerateNodesError, match=f"node {cloud.n_nodes}") as info:
        cc.operators(lonely, gradient).defect()
    assert info.value.nodes == [cloud.n_nodes]
    with pytest.raises(cc.DegenerateNodesError) as info:
        cc.defect(lonely, gradient)
    assert info.value.nodes == [cloud.n_nodes]
    # SPH needs no renormalisation: no error, finite values
    assert np.all(np.isfinite(cc.operators(lonely, "sph").defect()))


def test_collinear_neighbours_are_degenerate_for_r1():
    x = np.linspace(0, 1, 30)
    points = np.stack([x, np.full_like(x, 0.5)], axis=1)
    boundary = np.zeros(30, bool)
    boundary[[0, -1]] = True
    surface = np.zeros((30, 2))
    surface[0] = [-1.0, 0.0]
    surface[-1] = [1.0, 0.0]
    cloud = cc.Cloud(points, boundary, surface, dx=1 / 29, measure=1.0)
    with pytest.raises(cc.DegenerateNodesError, match="condition") as info:
        cc.operators(cloud, "r1").defect()
    assert len(info.value.nodes) == 30


def test_boundary_nodes_without_gamma_are_named():
    cloud = _square()
    surface = cloud.surface.copy()
    surface[3] = 0.0
    with pytest.raises(cc.InputError, match="boundary node 3") as info:
        cc.Cloud(cloud.points, cloud.boundary, surface, cloud.dx)
    assert info.value.node == 3


def test_core_rejects_malformed_neighbour_lists():
    cloud = _square()
    ops = cc.operators(cloud, "sph")
    nb = ops.neighbours
    bad = nb.indices.copy()
    bad[10] = cloud.n_nodes + 3
    with pytest.raises(cc.InputError, match="names node"):
        _core.Stencil(cloud.points, nb.offsets, bad, "wendland_c2", ops.h)
    with pytest.raises(cc.InputError, match="offsets"):
        _core.Stencil(cloud.points, nb.offsets[:-1], nb.indices, "wendland_c2", ops.h)
    stencil = _core.Stencil(cloud.points, nb.offsets, nb.indices, "wendland_c2", ops.h)
    with pytest.raises(cc.InputError, match="volumes"):
        stencil.defect(cloud.surface, "sph")
    with pytest.raises(cc.InputError, match=r"volumes\[4\]"):
        stencil.with_volumes(np.where(np.arange(cloud.n_nodes) == 4, -1.0, ops.volumes))
    with pytest.raises(cc.InputError, match="node_matrices"):
        stencil.with_volumes(ops.volumes).defect(cloud.surface, "r1", np.zeros((2, 2, 2)))
    # a row that does not name its own node: refused when the stencil is made
    first = slice(nb.offsets[0], nb.offsets[1])
    own = nb.offsets[0] + int(np.flatnonzero(nb.indices[first] == 0)[0])
    no_self = nb.indices.copy()
    no_self[own] = nb.indices[first][nb.indices[first] != 0][0]
    with pytest.raises(cc.InputError, match="row 0 does not list node 0"):
        _core.Stencil(cloud.points, nb.offsets, no_self, "wendland_c2", ops.h)
    # arrays of the wrong length for the stencil, each named
    full = stencil.with_volumes(ops.volumes)
    with pytest.raises(cc.InputError, match="surface"):
        full.defect(cloud.surface[:-1], "sph")
    with pytest.raises(cc.InputError, match="coefficients"):
        full.correction_normal_matrix(np.zeros((3, 2)))
    with pytest.raises(cc.InputError, match="y"):
        full.corrected_coefficients(ops.coefficients, np.zeros((3, 2)))


def test_a_moving_state_refuses_points_of_another_dimension():
    cloud = _square()
    state = _core.MovingState(cloud.surface, _core.Operator("wendland_c2", 0.1, "sph"))
    with pytest.raises(cc.InputError, match="dimension 3") as info:
        state.evaluate(np.zeros((cloud.n_nodes, 3)))
    assert info.value.argument == "points"
    with pytest.raises(cc.InputError, match="surface"):
        _core.MovingState(np.full((4, 2), np.nan), _core.Operator("wendland_c2", 0.1, "sph"))
    with pytest.raises(cc.InputError, match="volumes"):
        _core.Operator("wendland_c2", 0.1, "sph", "voronoi")


def test_node_in_a_hole_is_named_in_input_order():
    """A quasi-uniform cloud (the cell-grid pair passes) with one node alone in a hole:
    R1 names it by its index in the caller's order, not the grid's."""
    n = 30
    side = (np.arange(n) + 0.5) / n
    points = np.stack(np.meshgrid(side, side), axis=-1).reshape(-1, 2)
    centre = np.array([0.5, 0.5])
    keep = np.linalg.norm(points - centre, axis=1) > 4.0 / n
    points = np.vstack([points[keep], centre])
    order = np.random.default_rng(1).permutation(len(points))
    points = points[order]
    lonely = int(np.flatnonzero(order == len(order) - 1)[0])
    boundary = np.zeros(len(points), bool)
    cloud = cc.Cloud(points, boundary, np.zeros_like(points), 1.0 / n, 1.0)
    with pytest.raises(cc.DegenerateNodesError, match=f"node {lonely}") as info:
        cc.defect(cloud, "r1")
    assert info.value.nodes == [lonely]
    assert np.all(np.isfinite(cc.defect(cloud, "sph")))


# --- a user's cloud, checked on the way in -------------------------------------------


def _square_with(node_position):
    square = cc.unit_square(n=10)
    points = square.points.copy()
    node = int(np.flatnonzero(square.interior)[0])
    points[node] = node_position(square)
    return square, points, node


@pytest.mark.parametrize(
    ("position", "words"),
    [
        (lambda s: [1.5, 0.5], "lies outside the boundary facets"),
        (lambda s: [0.55, 0.0], "lies on the boundary facets"),
        (lambda s: s.points[3], "coincides with boundary node 3"),
    ],
)
def test_interior_nodes_outside_on_the_wall_or_on_a_boundary_node_are_refused(position, words):
    square, points, node = _square_with(position)
    with pytest.raises(cc.InputError, match=words) as caught:
        cc.from_arrays(points, square.boundary, square.surface, dx=square.dx, facets=square.facets)
    assert caught.value.node == node
    with pytest.raises(cc.InputError, match=words):  # by Cloud itself, or before adapting
        cloud = cc.Cloud(points, square.boundary, square.surface, square.dx, facets=square.facets)
        cc.adapt(cloud, progress=False)


def test_fields_with_nan_name_the_node():
    ops = cc.operators(cc.unit_square(n=8), "r1")
    values = np.ones(ops.cloud.n_nodes)
    values[7] = np.nan
    with pytest.raises(cc.InputError, match="at node 7") as caught:
        ops.gradient_of(values)
    assert caught.value.node == 7
    vectors = np.ones((ops.cloud.n_nodes, 2))
    vectors[3, 1] = np.inf
    with pytest.raises(cc.InputError, match="at node 3"):
        ops.divergence(vectors)


def test_supports_too_small_or_too_large_say_which_option():
    cloud = cc.unit_square(n=12)
    with pytest.warns(UserWarning, match="larger than half the cloud's diameter"):
        cc.operators(cloud, "r1", hfac=50)
    ops = cc.operators(cloud, "sph", hfac=0.3)
    case = cc.talk_case()
    for solver in ("auto", "superlu", "cg"):
        with pytest.raises(cc.DegenerateNodesError, match="coupled to no other node") as caught:
            cc.solve_diffusion(ops, case.source, case.exact, solver=solver)
        assert caught.value.argument == "hfac" and cloud.interior[caught.value.node]


def test_a_stiff_ale_term_warns_how_many_steps_it_takes(monkeypatch):
    import importlib

    monkeypatch.setattr(importlib.import_module("compatcloud.motion.advect"), "MANY_STEPS", 50)
    with pytest.warns(UserWarning, match=r"advect takes [\d,]+ steps.*diffusive"):
        cc.advect(cc.unit_square(n=10), t_end=0.05, gamma=10.0, progress=False)


def test_an_unreachable_scheduler_is_an_input_error_not_a_traceback(monkeypatch):
    pytest.importorskip("distributed")
    from compatcloud.workflow import sweep

    monkeypatch.setattr(sweep, "CONNECT_TIMEOUT", 1.0)
    with pytest.raises(cc.InputError, match="cannot reach a Dask scheduler") as caught:
        with sweep.connect("tcp://127.0.0.1:1", 2):
            pass
    assert caught.value.argument == "scheduler"


def test_one_check_for_a_name_among_choices():
    from compatcloud.errors import check_choice

    assert check_choice("b", ("a", "b"), "mode") == "b"
    with pytest.raises(cc.InputError, match=r"unknown mode 'c'; expected one of a, b$") as e:
        check_choice("c", ("a", "b"), "mode")
    assert e.value.argument == "mode"
    with pytest.raises(cc.InputError, match="unknown solver 'x'; expected one of 1, 2 or more"):
        check_choice("x", (1, 2), "method", what="solver", also=" or more")
    with pytest.raises(cc.InputError, match="unknown mode"):
        check_choice(["a"], {"a": 1}, "mode")  # unhashable: not a name
    for call, words in [
        (lambda: cc.operators(cc.unit_square(n=8), "foo"), "unknown gradient 'foo'"),
        (lambda: cc.kernel("foo", [0.1], 0.1, 2), "unknown kernel 'foo'"),
        (lambda: cc.adapt(cc.unit_square(n=8), method="foo"), "unknown method 'foo'"),
        (lambda: cc.advect(cc.unit_square(n=8), shift="foo"), "unknown shift 'foo'"),
    ]:
        with pytest.raises(cc.InputError, match=words):
            call()


def test_from_arrays_says_the_points_shape_first():
    facets = np.array([[0, 1], [1, 2], [2, 0]])
    boundary = np.ones(50)
    for shape in [(50,), (50, 4), (50, 1), (2, 50)]:
        with pytest.raises(cc.InputError, match=r"points must have shape \(N, 2\) or \(N, 3\)"):
            cc.from_arrays(np.zeros(shape), boundary, facets=facets)


def test_the_support_warning_gives_half_the_diameter():
    with pytest.warns(UserWarning, match=r"half the cloud's diameter \(0\.707"):
        cc.operators(cc.unit_square(n=2))
