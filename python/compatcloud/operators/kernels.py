"""Smoothing kernels W(r; h) with support radius 2h, normalised to ∫W = 1 (theory §2).

The formulas (Wendland C2, the default; Wendland C4; cubic spline; quintic spline) and
their constants are documented in the Rust core (``rust/core/src/operators/kernel/``,
one file per kernel); this module names them and evaluates them for inspection and
tests.
"""

from __future__ import annotations

import numpy as np

from .. import _core
from ..errors import check_choice

__all__ = ["KERNELS", "DEFAULT_KERNEL", "kernel", "check_kernel"]

KERNELS: tuple[str, ...] = tuple(_core.KERNELS)
"""The kernel names, as the core defines them: wendland_c2, wendland_c4, cubic_spline,
quintic_spline."""

DEFAULT_KERNEL = "wendland_c2"


def check_kernel(name: str) -> str:
    """Returns the kernel name, or raises InputError listing the valid ones."""
    check_choice(name, KERNELS, "kernel")
    return name


def kernel(name: str, r, h: float, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """(W(r), dW/dr) at distances ``r`` ≥ 0 for smoothing length ``h`` in ``dim`` = 2 or 3.

    Units: W in 1/length^dim, dW/dr in 1/length^(dim+1). W vanishes for r ≥ 2h.
    """
    r = np.ascontiguousarray(r, dtype=np.float64).ravel()
    return _core.kernel_values(check_kernel(name), r, float(h), int(dim))
