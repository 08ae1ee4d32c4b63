"""Property-based tests of the public API (hypothesis): random clouds in 2D and 3D, from
the generators and from the user's arrays, random kernels and hfac, near-degenerate
cases included (nearly coincident nodes, hfac so small that R1 has too few neighbours,
collinear or coplanar interior nodes). Each invariant holds, or a compatcloud error
(InputError, DegenerateNodesError, ConvergenceError) with a message is raised: never a
NaN, never another exception, never a panic.

Profiles (``HYPOTHESIS_PROFILE``): ``ci`` (the default) runs 50 examples per test,
derandomised so that every CI run draws the same examples, without a deadline (the
first call of a test pays for imports) and without an example database; ``deep`` runs
500 random examples per test, for hunting bugs by hand:
``HYPOTHESIS_PROFILE=deep python -m pytest tests/test_properties.py``.
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from typing import NamedTuple

import numpy as np
import pytest
from hypothesis import HealthCheck, event, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import compatcloud as cc
from compatcloud.geometry.domains import Ball, Box, Disc, Polygon, Rectangle
from compatcloud.geometry.generators import L_SHAPE_VERTICES

settings.register_profile(
    "ci",
    max_examples=50,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("deep", max_examples=500, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

CLEAR_ERRORS = (cc.InputError, cc.DegenerateNodesError, cc.ConvergenceError)

DOMAINS = {
    "unit_square": (cc.unit_square, Rectangle((0.0, 0.0), (1.0, 1.0))),
    "disc": (cc.disc, Disc((0.5, 0.5), 0.5)),
    "l_shape": (cc.l_shape, Polygon(L_SHAPE_VERTICES)),
    "unit_cube": (cc.unit_cube, Box((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))),
    "ball": (cc.ball, Ball((0.5, 0.5, 0.5), 0.5)),
}
"""name: (generator, the domain Ω, to tell whether a node is inside Ω_h)."""

FRAMES = {2: "unit_square", 3: "unit_cube"}
"""The domain whose boundary nodes frame the clouds built from arrays."""


class Case(NamedTuple):
    """A cloud to build: from a generator; from arrays (interior points inside a
    generator's boundary, then made degenerate as ``style`` says); or, for the domain
    "free", from arrays alone (``points`` anywhere, Γ = ``surface``, boundary where
    Γ ≠ 0, |Ω| = 1)."""

    domain: str
    n: int
    interior: str = "halton"
    seed: int = 0
    points: np.ndarray | None = None  # interior points in (0, 1)^d: a cloud from arrays
    style: str = "as drawn"  # collinear | coplanar | near duplicates
    offset: float = 0.0  # distance of the near duplicates, in dx
    given_dx: bool = True  # pass the frame's dx, or let from_arrays infer it
    surface: np.ndarray | None = None  # Γ of a "free" cloud

    def build(self) -> cc.Cloud:
        """The cloud (may raise InputError: a generator at too coarse an n, say)."""
        if self.domain == "free":
            boundary = np.abs(self.surface).max(axis=1) > 0.0
            dx = 0.1 if self.given_dx else None
            return cc.from_arrays(self.points, boundary, self.surface, dx=dx, measure=1.0)
        generator, _ = DOMAINS[self.domain]
        frame = generator(n=self.n, interior=self.interior, seed=self.seed)
        if self.points is None:
            return frame
        inner = _degenerate(self.points, self.style, self.offset * frame.dx)
        cloud = cc.from_arrays(
            np.concatenate([frame.points[frame.boundary], inner]),
            np.arange(frame.boundary.sum() + len(inner)) < frame.boundary.sum(),
            np.concatenate([frame.surface[frame.boundary], np.zeros_like(inner)]),
            dx=frame.dx if self.given_dx else None,
        )
        return dataclasses.replace(cloud, facets=frame.facets)  # boundary nodes come first


def _degenerate(points: np.ndarray, style: str, offset: float) -> np.ndarray:
    """Interior points made collinear, coplanar (3D) or doubled by near duplicates."""
    points = np.array(points, dtype=np.float64)
    d = points.shape[1]
    if style == "collinear":  # on the segment from (0.1, 0.2, 0.3) to (0.9, 0.7, 0.6)
        start, end = np.array([0.1, 0.2, 0.3])[:d], np.array([0.9, 0.7, 0.6])[:d]
        return start + points[:, :1] * (end - start)
    if style == "coplanar":
        points[:, -1] = 0.5
        return points
    if style == "near duplicates":  # every node gets a twin `offset` away
        direction = np.random.default_rng(0).standard_normal(points.shape)
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        return np.concatenate([points, points + offset * direction])
    return points


@st.composite
def generated_cases(draw) -> Case:
    domain = draw(st.sampled_from(sorted(DOMAINS)))
    dim = DOMAINS[domain][1].dim
    n = draw(st.integers(4, 16) if dim == 2 else st.integers(3, 6))
    interior = draw(st.sampled_from(cc.INTERIOR_KINDS))
    return Case(domain, n, interior, draw(st.integers(0, 2**16)))


@st.composite
def array_cases(draw) -> Case:
    dim = draw(st.sampled_from([2, 3]))
    count = draw(st.integers(1, 30 if dim == 2 else 20))
    inner = draw(arrays(np.float64, (count, dim), elements=st.floats(0.05, 0.95), unique=False))
    styles = ["as drawn", "collinear", "near duplicates"] + (["coplanar"] if dim == 3 else [])
    style = draw(st.sampled_from(styles))
    offset = draw(st.sampled_from([0.0, 1e-12, 1e-8, 1e-4, 1e-2]))
    n = draw(st.integers(3, 8) if dim == 2 else st.integers(3, 4))
    return Case(FRAMES[dim], n, "grid", 0, inner, style, offset, draw(st.booleans()))


@st.composite
def free_cases(draw) -> Case:
    dim = draw(st.sampled_from([2, 3]))
    count = draw(st.integers(2, 40))
    coordinates = st.floats(-1.0, 1.0)
    points = draw(arrays(np.float64, (count, dim), elements=coordinates))
    surface = draw(arrays(np.float64, (count, dim), elements=st.one_of(st.just(0.0), coordinates)))
    return Case("free", 0, points=points, given_dx=draw(st.booleans()), surface=surface)


framed_cases = st.one_of(generated_cases(), array_cases())
"""Clouds inside a domain (what adaptation needs)."""
cases = st.one_of(generated_cases(), array_cases(), free_cases())
hfacs = st.one_of(
    st.floats(0.9, 2.5), st.floats(0.9, 2.5), st.floats(0.3, 0.9), st.sampled_from([1e-3, 0.05])
)
"""Half the draws where R1 usually exists, a quarter where it often fails, a quarter
with no neighbours at all."""
kernels = st.sampled_from(cc.KERNELS)
volume_kinds = st.sampled_from(cc.VOLUMES)

NEAR_DEGENERATE = [
    Case(
        "unit_square",
        6,
        points=np.array([[0.5, 0.5], [0.3, 0.6], [0.62, 0.35]]),
        style="near duplicates",
        offset=1e-12,
    ),
    Case("unit_square", 5, points=np.linspace(0.1, 0.9, 8)[:, None] * [1, 1], style="collinear"),
    Case(
        "unit_cube",
        3,
        points=np.array([[0.4, 0.4, 0.4], [0.6, 0.3, 0.4], [0.3, 0.7, 0.4], [0.55, 0.6, 0.4]]),
        style="coplanar",
    ),
    Case("unit_square", 8, "random", 3),
]
"""Always tried: twin nodes 10⁻¹² dx apart, collinear interior nodes, a coplanar 3D
interior, a coarse random cloud (hypothesis then draws its random cases)."""


def _clear(error: Exception) -> None:
    """The error is one of compatcloud's and says something."""
    assert isinstance(error, CLEAR_ERRORS), f"{type(error).__name__}: {error}"
    assert len(str(error)) > 10
    event(f"raised {type(error).__name__}")


def _build(case: Case) -> cc.Cloud | None:
    try:
        return case.build()
    except CLEAR_ERRORS as error:
        _clear(error)
        return None


def _linear(cloud: cc.Cloud) -> tuple[np.ndarray, np.ndarray]:
    g = np.array([0.7, -1.3, 2.1])[: cloud.dim]
    return 0.4 + cloud.points @ g, g


def _node_conditions(ops: cc.Operators) -> np.ndarray:
    """cond₁ of B_i (R1) or of the moment matrix in units of h (MLS), per node: the
    factor by which rounding errors grow in the gradient of node i."""
    if ops.gradient == "r1":
        return np.linalg.cond(ops.B, 1)
    nb, pts = ops.neighbours, ops.cloud.points
    rows = np.repeat(np.arange(nb.n_nodes), nb.counts())
    r = (pts[nb.indices] - pts[rows]) / ops.h
    w, _ = cc.kernel(ops.kernel, np.linalg.norm(r, axis=1) * ops.h, ops.h, ops.cloud.dim)
    basis = np.column_stack([np.ones(len(rows)), r])
    moments = np.zeros((nb.n_nodes, basis.shape[1], basis.shape[1]))
    np.add.at(moments, rows, w[:, None, None] * basis[:, :, None] * basis[:, None, :])
    return np.linalg.cond(moments, 1)


def _exactness_tolerance(ops: cc.Operators) -> np.ndarray:
    """Per node: 10⁻¹³ × condition × (1 + neighbours), times |g| by the caller."""
    return 1e-13 * _node_conditions(ops) * (1.0 + ops.neighbours.counts())


@given(case=cases, gradient=st.sampled_from(["r1", "mls"]), kernel=kernels, hfac=hfacs,
       volumes=volume_kinds)  # fmt: skip
@example(NEAR_DEGENERATE[0], "r1", "wendland_c2", 1.3, "shepard")
@example(NEAR_DEGENERATE[1], "mls", "cubic_spline", 1.3, "uniform")
@example(NEAR_DEGENERATE[2], "r1", "quintic_spline", 2.0, "shepard")
@example(NEAR_DEGENERATE[3], "r1", "wendland_c4", 0.05, "shepard")
def test_r1_and_mls_are_exact_for_linear_fields_or_name_the_degenerate_nodes(
    case, gradient, kernel, hfac, volumes
):
    cloud = _build(case)
    if cloud is None:
        return
    ops = cc.operators(cloud, gradient, kernel, hfac, volumes)
    f, g = _linear(cloud)
    try:
        grad = ops.gradient_of(f)
    except CLEAR_ERRORS as error:
        _clear(error)
        if isinstance(error, cc.DegenerateNodesError):
            assert error.nodes and max(error.nodes) < cloud.n_nodes
        return
    assert np.all(np.isfinite(grad))
    error = np.abs(grad - g).max(axis=1)
    tolerance = _exactness_tolerance(ops) * np.abs(g).max()
    worst = int(np.argmax(error / tolerance))
    assert error[worst] <= tolerance[worst], (worst, error[worst], tolerance[worst])


@given(case=cases, gradient=st.sampled_from(cc.GRADIENTS), kernel=kernels, hfac=hfacs,
       volumes=volume_kinds)  # fmt: skip
@example(NEAR_DEGENERATE[0], "sph", "wendland_c2", 1.3, "shepard")
@example(NEAR_DEGENERATE[1], "r1", "cubic_spline", 1.3, "uniform")
@example(NEAR_DEGENERATE[2], "mls", "quintic_spline", 2.0, "shepard")
@example(NEAR_DEGENERATE[3], "adami", "wendland_c4", 1e-3, "shepard")
def test_the_volume_weighted_defect_sums_to_the_boundary_sum(case, gradient, kernel, hfac, volumes):
    """Σ_i V_i ∇*_i 1 = Σ_i Γ_i: Σ_ij A_ij = 0 (zero row sums for R0, R1, MLS; A_ij =
    −A_ji for SPH and Adami). The matrix-free defect, the dual of 1 from the matrices
    and the defect straight from the positions agree."""
    cloud = _build(case)
    if cloud is None:
        return
    ops = cc.operators(cloud, gradient, kernel, hfac, volumes)
    try:
        free = ops.defect()
    except CLEAR_ERRORS as error:
        _clear(error)
        return
    assert np.all(np.isfinite(free)) and np.all(ops.volumes > 0)
    weighted = ops.volumes[:, None] * free
    scale = np.abs(weighted).sum() + np.abs(cloud.surface).sum()
    np.testing.assert_allclose(weighted.sum(axis=0), cloud.surface.sum(axis=0), atol=1e-12 * scale)
    from_matrices = ops.dual(np.ones(cloud.n_nodes))
    from_positions = cc.defect(cloud, gradient, kernel, hfac, volumes)
    size = np.abs(free).max()
    np.testing.assert_allclose(from_matrices, free, rtol=0, atol=1e-10 * size)
    np.testing.assert_allclose(from_positions, free, rtol=0, atol=1e-10 * size)
    if cloud.interior.any():
        assert np.isfinite(ops.defect_norm())
    else:
        with pytest.raises(cc.InputError, match="no interior node"):
            ops.defect_norm()


@given(case=cases, gradient=st.sampled_from(cc.GRADIENTS), kernel=kernels, hfac=hfacs)
@example(NEAR_DEGENERATE[0], "r1", "wendland_c2", 1.3)
@example(NEAR_DEGENERATE[1], "sph", "cubic_spline", 1.3)
@example(NEAR_DEGENERATE[2], "mls", "quintic_spline", 2.0)
@example(NEAR_DEGENERATE[3], "r0", "wendland_c4", 0.05)
def test_the_correction_makes_the_interior_defect_vanish(case, gradient, kernel, hfac):
    cloud = _build(case)
    if cloud is None:
        return
    ops = cc.operators(cloud, gradient, kernel, hfac)
    try:
        corrected, report = cc.correct(ops, return_report=True)
        after = corrected.defect()
    except CLEAR_ERRORS as error:
        _clear(error)
        return
    assert np.all(np.isfinite(after)) and np.isfinite(report.residual)
    before = np.abs(ops.defect()[cloud.interior]).max(initial=0.0)
    assert np.abs(after[cloud.interior]).max(initial=0.0) <= 1e-8 * (1.0 + before)
    if gradient in ("r1", "mls"):  # the correction keeps linear exactness
        f, g = _linear(cloud)
        tolerance = _exactness_tolerance(ops) * np.abs(g).max() * (1.0 + before)
        assert np.all(np.abs(corrected.gradient_of(f) - g).max(axis=1) <= tolerance)


@given(
    case=framed_cases,
    gradient=st.sampled_from(cc.GRADIENTS),
    kernel=kernels,
    hfac=st.floats(0.5, 2.5),
    method=st.sampled_from(cc.ADAPT_METHODS),
    volumes=volume_kinds,
)
@example(NEAR_DEGENERATE[0], "sph", "wendland_c2", 1.3, "fire", "shepard")
@example(NEAR_DEGENERATE[1], "r1", "cubic_spline", 1.3, "flow", "uniform")
@example(NEAR_DEGENERATE[2], "adami", "quintic_spline", 2.0, "damped", "shepard")
def test_adaptation_keeps_every_node_inside(case, gradient, kernel, hfac, method, volumes):
    cloud = _build(case)
    if cloud is None:
        return
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # stopping early warns: not what is tested here
            result = cc.adapt(
                cloud,
                gradient=gradient,
                kernel=kernel,
                hfac=hfac,
                volumes=volumes,
                method=method,
                tol=0.0,
                max_iter=15,
                progress=False,
            )
    except CLEAR_ERRORS as error:
        _clear(error)
        return
    points = result.cloud.points
    assert np.all(np.isfinite(points)) and np.isfinite(result.defect_norm)
    assert all(np.isfinite(step["defect_norm"]) for step in result.history)
    assert result.defect_norm <= result.initial_norm
    np.testing.assert_array_equal(points[cloud.boundary], cloud.points[cloud.boundary])
    domain = DOMAINS[case.domain][1]
    assert np.all(domain.contains(points[cloud.interior], cloud.dx))


def test_the_near_degenerate_cases_are_what_they_claim():
    twins = NEAR_DEGENERATE[0].build().points[-6:]
    assert 0 < np.linalg.norm(twins[:3] - twins[3:], axis=1).max() < 1e-12
    line = NEAR_DEGENERATE[1].build()
    inner = line.points[line.interior]
    assert np.linalg.matrix_rank(inner[1:] - inner[0], tol=1e-12) == 1
    plane = NEAR_DEGENERATE[2].build()
    assert np.ptp(plane.points[plane.interior][:, 2]) == 0.0


@pytest.mark.parametrize("gradient", ["r1", "mls"])
def test_too_small_an_hfac_is_a_degenerate_nodes_error(gradient):
    with pytest.raises(cc.DegenerateNodesError, match="cannot be treated") as caught:
        cc.operators(cc.unit_square(n=8), gradient, hfac=0.05).defect()
    assert len(caught.value.nodes) > 0


def test_clusters_that_reach_no_boundary_node_are_named_not_a_singular_factor():
    """Found by this suite: with hfac = 0.05, interior nodes sit alone or in pairs; M Mᵀ
    was singular and SciPy raised RuntimeError('Factor is exactly singular')."""
    cloud = cc.unit_square(n=8, interior="random", seed=3)
    ops = cc.operators(cloud, "r0", "wendland_c4", 0.05)
    with pytest.raises(cc.DegenerateNodesError, match="reach no boundary node") as caught:
        cc.correct(ops)
    pairs = [i for i in caught.value.nodes if ops.neighbours.counts()[i] == 2]
    assert pairs == caught.value.nodes  # the pairs; lone nodes have no defect to correct


def test_a_correction_that_would_lose_linear_exactness_is_refused():
    """Found by this suite: node 17 of this coarse disc can only be corrected through
    rows of A that linear exactness fixes (d + 1 neighbours); the solve went through and
    returned a gradient with |∇x − I| ≈ 48 at node 18."""
    cloud = cc.disc(n=4, interior="jittered", seed=4)
    ops = cc.operators(cloud, "r1", "wendland_c2", 0.5)
    assert ops.defect_norm() > 1.0  # R1 exists here, and is exact for linear fields
    with pytest.raises(cc.DegenerateNodesError, match="no longer exact") as caught:
        cc.correct(ops)
    assert 18 in caught.value.nodes
