"""Kernels from the Rust core: normalisation, support, derivative, oddness."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad

import compatcloud as cc
from compatcloud import _core, reference


@pytest.mark.parametrize("name", cc.KERNELS)
@pytest.mark.parametrize("dim", [2, 3])
def test_kernel_integrates_to_one(name, dim):
    h = 0.7
    sphere = 2 * np.pi if dim == 2 else 4 * np.pi

    def integrand(r):
        w, _ = cc.kernel(name, [r], h, dim)
        return w[0] * sphere * r ** (dim - 1)

    # piecewise (the splines have kinks at q = 2/3, 1, 4/3)
    edges = np.linspace(0.0, 2 * h, 7)
    total = sum(
        quad(integrand, a, b, epsabs=1e-13, epsrel=1e-13)[0] for a, b in zip(edges, edges[1:])
    )
    assert abs(total - 1.0) < 1e-6


@pytest.mark.parametrize("name", cc.KERNELS)
@pytest.mark.parametrize("dim", [2, 3])
def test_support_radius_is_two_h_and_values_match_the_reference(name, dim):
    h = 0.31
    r = np.linspace(0.0, 3 * h, 301)
    w, dw = cc.kernel(name, r, h, dim)
    assert np.all(w[r >= 2 * h] == 0.0) and np.all(dw[r >= 2 * h] == 0.0)
    assert np.all(w[r < 2 * h] > 0.0)
    w_ref, dw_ref = reference.kernel(name, r, h, dim)
    np.testing.assert_allclose(w, w_ref, rtol=1e-12, atol=1e-12 * w.max())
    np.testing.assert_allclose(dw, dw_ref, rtol=1e-12, atol=1e-12 * np.abs(dw).max())
    # dW/dr against a central difference
    e = 1e-6
    inner = r[(r > 2 * e) & (r < 2 * h - 2 * e)]
    fd = (cc.kernel(name, inner + e, h, dim)[0] - cc.kernel(name, inner - e, h, dim)[0]) / (2 * e)
    np.testing.assert_allclose(cc.kernel(name, inner, h, dim)[1], fd, atol=1e-5 * np.abs(dw).max())


@pytest.mark.parametrize("name", cc.KERNELS)
def test_kernel_gradient_is_odd(name, halton_square):
    """∇W(−r) = −∇W(r): with equal volumes the SPH matrix A_ij = V² ∇W_ij is antisymmetric."""
    cloud = halton_square
    volumes = np.full(cloud.n_nodes, 1.0 / cloud.n_nodes)
    ops = cc.operators(cloud, "sph", kernel=name, volumes=volumes)
    for a in ops.A:
        assert abs(a + a.T).max() == 0.0
        assert abs(a).max() > 0.0


def test_unknown_kernel_and_bad_h_are_input_errors():
    with pytest.raises(cc.InputError, match="gaussian"):
        cc.kernel("gaussian", [0.1], 1.0, 2)
    with pytest.raises(cc.InputError, match="smoothing length"):
        _core.kernel_values("wendland_c2", np.array([0.1]), 0.0, 2)
    with pytest.raises(cc.InputError, match="dimension"):
        cc.kernel("wendland_c2", [0.1], 1.0, 4)
    with pytest.raises(cc.InputError, match="non-negative"):
        cc.kernel("wendland_c2", [-0.1], 1.0, 2)
