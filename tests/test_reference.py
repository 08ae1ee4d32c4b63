"""Tests of the NumPy/SciPy reference implementation (compatcloud.reference)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from compatcloud import reference as ref
from compatcloud.errors import InputError


def _random_cloud(n: int, dim: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).random((n, dim))


def _clustered_cloud(n: int, dim: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    centres = rng.random((5, dim))
    return centres[rng.integers(0, 5, n)] + 0.03 * rng.standard_normal((n, dim))


def _duplicated_cloud(n: int, dim: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    points = rng.random((n, dim))
    copies = rng.integers(0, n, n // 5)
    return np.concatenate([points, points[copies], points[:3]])


def _brute_force_pairs(points: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """O(N²) directed pairs with the strict test Σ_k (x_i,k − x_j,k)² < radius², as CSR."""
    diff = points[:, None, 0] - points[None, :, 0]
    d2 = diff * diff
    for k in range(1, points.shape[1]):
        diff = points[:, None, k] - points[None, :, k]
        d2 += diff * diff
    rows, cols = np.nonzero(d2 < radius * radius)  # row-major: rows and columns sorted
    offsets = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=len(points)))])
    return offsets, cols


def _linear_lattice_h(n: int, dim: int) -> float:
    return 1.3 * n ** (-1.0 / dim)


# ------------------------------------------------------------------------------ kernels


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("name", ref.KERNELS)
def test_kernel_normalised(name: str, dim: int) -> None:
    h = 0.37
    shell = 2.0 * math.pi if dim == 2 else 4.0 * math.pi  # ∫W = shell ∫ W(r) r^(d−1) dr

    def integrand(r: float) -> float:
        return float(ref.kernel(name, np.array([r]), h, dim)[0][0]) * r ** (dim - 1)

    breaks = [k * h / 3.0 for k in range(1, 6)]
    total = shell * quad(integrand, 0.0, 2.0 * h, points=breaks, epsabs=0, epsrel=1e-12)[0]
    assert abs(total - 1.0) < 1e-6


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("name", ref.KERNELS)
def test_kernel_derivative_matches_finite_difference(name: str, dim: int) -> None:
    h = 0.5
    r = np.linspace(0.0, 2.2 * h, 301)[1:]
    eps = 1e-6
    _, dw = ref.kernel(name, r, h, dim)
    w_plus, _ = ref.kernel(name, r + eps, h, dim)
    w_minus, _ = ref.kernel(name, r - eps, h, dim)
    scale = np.max(np.abs(dw))
    np.testing.assert_allclose(dw, (w_plus - w_minus) / (2 * eps), rtol=0, atol=1e-7 * scale)
    assert ref.kernel(name, np.array([0.0]), h, dim)[1][0] == 0.0


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("name", ref.KERNELS)
def test_kernel_vanishes_outside_support(name: str, dim: int) -> None:
    h = 0.25
    r = np.array([2.0, 2.0 + 1e-12, 2.5, 3.0, 10.0]) * h
    w, dw = ref.kernel(name, r, h, dim)
    assert np.all(w == 0.0) and np.all(dw == 0.0)
    w_inside, _ = ref.kernel(name, np.linspace(0.0, 1.99 * h, 50), h, dim)
    assert np.all(w_inside > 0.0)


def test_unknown_kernel_is_an_input_error() -> None:
    with pytest.raises(InputError):
        ref.kernel("gaussian", np.zeros(3), 1.0, 2)


# -------------------------------------------------------------------------------- pairs


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("make", [_random_cloud, _clustered_cloud, _duplicated_cloud])
def test_pairs_match_brute_force(make, dim: int) -> None:
    points = make(300, dim, seed=dim)
    for radius in (0.05, 0.13, 0.3):
        offsets, indices = ref.pairs(points, radius)
        expected_offsets, expected_indices = _brute_force_pairs(points, radius)
        assert offsets.dtype == np.int64 and indices.dtype == np.int64
        np.testing.assert_array_equal(offsets, expected_offsets)
        np.testing.assert_array_equal(indices, expected_indices)


def test_pairs_radius_is_strict() -> None:
    points = np.array([[0.0, 0.0], [0.5, 0.0], [1.0, 0.0]])
    offsets, indices = ref.pairs(points, 0.5)
    np.testing.assert_array_equal(offsets, [0, 1, 2, 3])
    np.testing.assert_array_equal(indices, [0, 1, 2])


# ------------------------------------------------------------------------ gradients


@pytest.fixture(scope="module", params=[2, 3])
def random_cloud(request):
    dim = request.param
    n = 400 if dim == 2 else 800
    points = _random_cloud(n, dim, seed=10 + dim)
    h = _linear_lattice_h(n, dim) * (1.0 if dim == 2 else 1.1)
    offsets, indices = ref.pairs(points, 2.0 * h)
    volumes = ref.shepard_volumes(points, offsets, indices, ref.DEFAULT_KERNEL, h)
    return points, offsets, indices, h, volumes


def _linear_gradient_error(random_cloud, gradient: str) -> float:
    points, offsets, indices, h, volumes = random_cloud
    dim = points.shape[1]
    slope = np.array([1.5, -0.7, 0.4][:dim])
    f = 2.0 + points @ slope
    A = ref.gradient_matrices(points, offsets, indices, ref.DEFAULT_KERNEL, h, volumes, gradient)
    grad = np.stack([a @ f for a in A], axis=1) / volumes[:, None]
    return float(np.max(np.abs(grad - slope)) / np.max(np.abs(slope)))


@pytest.mark.parametrize("gradient", ["r1", "mls"])
def test_linearly_consistent_gradients_reproduce_linear_fields(random_cloud, gradient) -> None:
    assert _linear_gradient_error(random_cloud, gradient) < 1e-12


@pytest.mark.parametrize("gradient", ["sph", "r0"])
def test_sph_and_r0_do_not_reproduce_linear_fields(random_cloud, gradient) -> None:
    assert _linear_gradient_error(random_cloud, gradient) > 1e-2


def test_r0_and_r1_rows_sum_to_zero(random_cloud) -> None:
    points, offsets, indices, h, volumes = random_cloud
    for gradient in ("r0", "r1"):
        A = ref.gradient_matrices(points, offsets, indices, "wendland_c2", h, volumes, gradient)
        for a in A:
            row_sums = np.asarray(a.sum(axis=1)).ravel()
            assert np.max(np.abs(row_sums)) < 1e-12 * abs(a).max()


def test_sph_defect_identity_and_r0_twice(random_cloud) -> None:
    """theory §4: SPH ∇*_i 1 = Σ_j V_j ∇W_ij (no Γ), R0 twice that; Adami via its matrices."""
    points, offsets, indices, h, volumes = random_cloud
    surface = np.zeros_like(points)
    defects = {
        g: ref.defect(
            ref.gradient_matrices(points, offsets, indices, "wendland_c2", h, volumes, g),
            volumes,
            surface,
        )
        for g in ("sph", "r0")
    }
    fast = ref.defect_sph_shepard_from_positions(points, surface, h)
    scale = np.max(np.abs(fast))
    assert np.max(np.abs(defects["sph"] - fast)) < 1e-10 * scale
    assert np.max(np.abs(defects["r0"] - 2.0 * fast)) < 1e-10 * scale


def test_r1_defect_formulas_agree(random_cloud) -> None:
    points, offsets, indices, h, volumes = random_cloud
    rng = np.random.default_rng(7)
    surface = np.zeros_like(points)
    boundary = rng.random(len(points)) < 0.1
    surface[boundary] = rng.standard_normal((int(boundary.sum()), points.shape[1])) * h
    A = ref.gradient_matrices(points, offsets, indices, "wendland_c2", h, volumes, "r1")
    sparse = ref.defect(A, volumes, surface)
    fast = ref.defect_r1_from_positions(points, surface, h)
    assert np.max(np.abs(sparse - fast)) < 1e-10 * np.max(np.abs(sparse))


def test_renormalisation_inverts_the_moment(random_cloud) -> None:
    points, offsets, indices, h, volumes = random_cloud
    B = ref.renormalisation(points, offsets, indices, "wendland_c2", h, volumes)
    A = ref.gradient_matrices(points, offsets, indices, "wendland_c2", h, volumes, "r1")
    dim = points.shape[1]
    # ∇_i x = I_d ⇔ B_i B_i^{-1} = I: check via the gradient of each coordinate
    for b in range(dim):
        grad = np.stack([a @ points[:, b] for a in A], axis=1) / volumes[:, None]
        np.testing.assert_allclose(
            grad, np.eye(dim)[:, b][None, :].repeat(len(points), 0), atol=1e-11
        )
    assert B.shape == (len(points), dim, dim)
    np.testing.assert_allclose(B, np.transpose(B, (0, 2, 1)), rtol=1e-10, atol=1e-14)


def test_shepard_volumes_of_a_lattice() -> None:
    """On a regular lattice far from the edges Σ_j W_ij ≈ 1/dx², so V ≈ dx²."""
    n = 40
    dx = 1.0 / n
    grid = (
        np.stack(np.meshgrid(np.arange(n), np.arange(n), indexing="ij"), -1).reshape(-1, 2) + 0.5
    ) * dx
    h = 1.3 * dx
    offsets, indices = ref.pairs(grid, 2 * h)
    V = ref.shepard_volumes(grid, offsets, indices, "wendland_c2", h)
    inner = np.all((grid > 3 * h) & (grid < 1 - 3 * h), axis=1)
    np.testing.assert_allclose(V[inner], dx**2, rtol=2e-2)


def _central_difference(function, points: np.ndarray, node: int, k: int, eps=1e-7) -> float:
    """∂function/∂(points[node, k]) by central differences of step ``eps``."""
    plus, minus = points.copy(), points.copy()
    plus[node, k] += eps
    minus[node, k] -= eps
    return (function(plus) - function(minus)) / (2 * eps)


def test_adami_defect_is_minus_the_gradient_of_the_total_volume() -> None:
    """theory §4: with Shepard volumes Σ_j (V_i² + V_j²) ∇W_ij = −∂(Σ_k V_k)/∂x_i."""
    points = _random_cloud(200, 2, seed=3)
    h = 1.3 / math.sqrt(200)

    def total_volume(x: np.ndarray) -> float:
        o, i = ref.pairs(x, 2 * h)
        return float(ref.shepard_volumes(x, o, i, "wendland_c2", h).sum())

    offsets, indices = ref.pairs(points, 2 * h)
    V = ref.shepard_volumes(points, offsets, indices, "wendland_c2", h)
    A = ref.gradient_matrices(points, offsets, indices, "wendland_c2", h, V, "adami")
    force = V[:, None] * ref.defect(A, V, np.zeros_like(points))
    for node in (0, 17, 123):
        for k in range(2):
            derivative = _central_difference(total_volume, points, node, k)
            assert abs(force[node, k] + derivative) < 1e-6 * np.max(np.abs(force))


def test_uniform_sph_defect_is_half_the_gradient_of_the_total_volume() -> None:
    """Theory §4: with uniform V, 2 V_i ∇^{SPH*}_i 1 = ∂V_tot/∂x_i,
    V_tot = Σ_k V_k Σ_j V_j W_kj, checked against central differences of V_tot."""
    points = _random_cloud(200, 2, seed=8)
    h = 1.3 / math.sqrt(200)
    volume = 1.0 / len(points)
    kernel_name = "wendland_c2"

    def total(x: np.ndarray) -> float:
        o, i = ref.pairs(x, 2 * h)
        rows = np.repeat(np.arange(len(x)), np.diff(o))
        r = np.linalg.norm(x[rows] - x[i], axis=1)
        return float(volume**2 * ref.kernel(kernel_name, r, h, 2)[0].sum())

    offsets, indices = ref.pairs(points, 2 * h)
    V = np.full(len(points), volume)
    A = ref.gradient_matrices(points, offsets, indices, kernel_name, h, V, "sph")
    twice = 2.0 * V[:, None] * ref.defect(A, V, np.zeros_like(points))
    for node in (0, 41, 150):
        for k in range(2):
            derivative = _central_difference(total, points, node, k)
            assert abs(twice[node, k] - derivative) < 1e-6 * np.max(np.abs(twice))
