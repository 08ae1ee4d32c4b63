"""Compatibility without a global system: a trial and a test gradient (theory §10).

The global corrections need one system because one matrix A carries both the row
conditions (the gradient is exact on polynomials) and the column conditions (its dual is
exact on polynomials of one degree less). The local corrections give the weak form two
gradients instead, the trial gradient A (applied to u) and the test gradient Â (applied
to the test functions), and the nodal equations at every interior node j

    Σ_i Σ_d Â^d_ij V_i⁻¹ (A^d u)_i = V_j s_j,   i.e.  K = Σ_d (Â^d)ᵀ V⁻¹ A^d.

* order 1: the rows of A exact on P1 (R1 and MLS already are; any other family's rows
  are made so);
* order 2: the rows of A exact on P2;
* both: the columns of Â with ∇̂* exact on P1 at interior nodes (∇̂*1 = 0 and ∇̂*x = I:
  Σ_i Â^d_ij p(x_i) = −V_j ∂_d p(x_j), p ∈ P1).

Each row and each column is changed alone by the least change in the kernel metric
(``rust/core/src/local.rs``): d·|P_k| conditions per row and d·(d + 1) per column, no
global system. For u ∈ P_k, V⁻¹ A^d u = ∂_d u ∈ P_(k−1), which
the dual of Â integrates exactly, so (K u)_j = −V_j Δu(x_j): the patch test of degree k.

K is not symmetric: the solve is an LU factorisation or a Krylov method
(:mod:`compatcloud.diffusion`), and its spectrum is checked against the continuous one in
the tests. Order 2 adds the quadratic-fit stabilisation H_s
(:func:`compatcloud.diffusion.fit_stabilisation_matrix`), which vanishes on quadratics
and so keeps the patch test, and has the pattern of K; without it the non-symmetric K
has spurious low modes (on the disc at n = 34, an eigenvalue of K_II x = λ V x at −165).
"""

from __future__ import annotations

import time

import numpy as np

from . import _core
from .errors import DegenerateNodesError, check_choice
from .norms import interior_rms
from .operators import Operators, _check_volumes_array, uniform_volumes, voronoi_volumes
from .stabilisation import check_stabilisation

__all__ = [
    "LOCAL_DEGREES",
    "LOCAL_STABILISATION",
    "LOCAL_VOLUMES",
    "local_correction",
    "local_residuals",
]

LOCAL_DEGREES = {1: (1, 1), 2: (2, 1)}
"""The degrees (rows exact on P_a, columns dual-exact on P_b) of each order.

:func:`local_correction` also takes ``degrees=(3, 2)``: rows exact on cubics at the
interior nodes (on quadratics at the boundary nodes, whose one-sided cubic fits make the
scheme unstable) and columns dual-exact on quadratics. On the disc and the square at
n = 34 … 48 its errors are 0.1–0.7 times those of the global order-2 correction, but at
h = 1.3 dx some clouds keep a spurious eigenvalue of negative real part near the wall
(the disc at n = 48 with seed 1: −4·10³); at h = 1.7 dx none was found."""

LOCAL_STABILISATION = {1: 0.0, 2: 3.0}
"""α of the quadratic-fit stabilisation that the solves of each order use by default.
On the disc and the square, n = 24 … 96, the lowest eigenvalues are clean from α = 1;
the errors fall by 5–10 % from α = 1 to 3 and by 3–5 % more to 10."""

LOCAL_VOLUMES = ("voronoi", "uniform", "operators")
"""The volumes of the corrected operators: ``voronoi`` (the Voronoi cells clipped to the
domain, :func:`~compatcloud.operators.voronoi_volumes`), ``uniform`` or ``operators``
(those of the operators corrected), or an array. The gradient (A_i / V_i) of the start
is kept; its rows are rescaled to the new volumes."""

DEFAULT_LOCAL_VOLUMES = {1: "operators", 2: "voronoi"}

MAX_CONDITION = 1e12
"""The largest condition number accepted for a node's moment matrix (monomials of
(x_j − x_i)/h, kernel weights) in the row and column fits."""


def _volumes(ops: Operators, choice) -> np.ndarray:
    if isinstance(choice, str):
        check_choice(choice, LOCAL_VOLUMES, "start_volumes", also=" or an array of N volumes")
        if choice == "operators":
            return ops.volumes
        return {"voronoi": voronoi_volumes, "uniform": uniform_volumes}[choice](ops.cloud)
    return _check_volumes_array(choice, ops.cloud.n_nodes)


def local_correction(
    ops: Operators,
    order: int = 2,
    *,
    start_volumes=None,
    stabilisation: float | None = None,
    degrees: tuple[int, int] | None = None,
):
    """(corrected Operators, report fields) of the local correction of ``ops``.

    ``order``: 1 or 2 (the degree of the patch test); ``start_volumes``: the volumes of
    the corrected operators (:data:`LOCAL_VOLUMES`; None: ``operators`` for order 1,
    ``voronoi`` for order 2); ``stabilisation``: the α their solves use
    (None: :data:`LOCAL_STABILISATION`); ``degrees``: (rows, columns) instead of
    :data:`LOCAL_DEGREES` (rows 1 to 3, cubic at interior nodes only; columns 0 to 2). Called by
    :func:`compatcloud.correct` with ``local=True``, which builds the report.
    """
    check_choice(order, tuple(LOCAL_DEGREES), "order")
    degrees = LOCAL_DEGREES[order] if degrees is None else tuple(int(k) for k in degrees)
    alpha = LOCAL_STABILISATION[order] if stabilisation is None else stabilisation
    alpha = check_stabilisation(alpha)
    cloud, nb = ops.cloud, ops.neighbours
    seconds = {}
    start = time.perf_counter()
    volumes = _volumes(
        ops, DEFAULT_LOCAL_VOLUMES[order] if start_volumes is None else start_volumes
    )
    seconds["volumes"] = time.perf_counter() - start
    start = time.perf_counter()
    rows = np.repeat(np.arange(cloud.n_nodes), nb.counts())
    scaled = ops.coefficients * (volumes / ops.volumes)[rows, None]
    try:
        trial, test = _core.local_correction(
            cloud.points,
            nb.offsets,
            nb.indices,
            ops.kernel,
            ops.h,
            volumes,
            np.ascontiguousarray(cloud.surface),
            np.ascontiguousarray(cloud.interior),
            np.ascontiguousarray(scaled),
            degrees,
            MAX_CONDITION,
        )
    except DegenerateNodesError as error:
        raise DegenerateNodesError(
            f"{error} — raise hfac (now {ops.hfac:g}) so that every support holds the fit, "
            "or add nodes near them",
            nodes=error.nodes,
            argument="hfac",
        ) from None
    seconds["local"] = time.perf_counter() - start
    start = time.perf_counter()
    corrected = ops.with_coefficients(
        trial,
        f"{ops.label}+local{order}",
        volumes=volumes,
        test_coefficients=test,
        stabilisation=alpha,
    )
    after = corrected.defect()
    residual = max(local_residuals(corrected, degrees))
    seconds["apply"] = time.perf_counter() - start
    fields = {
        "solver": "local",
        "constrained": int(np.count_nonzero(cloud.interior)),
        "nnz": 0,
        "iterations": 0,
        "defect_after": interior_rms(after, volumes, cloud.interior),
        "residual": residual,
        "seconds": seconds,
        "start_coefficients": scaled,
    }
    return corrected, fields


def _monomial_powers(dim: int, degree: int) -> list[tuple[int, ...]]:
    """The exponents of the monomials of degree 1 … ``degree`` in ``dim`` variables."""
    powers = []
    for total in range(1, degree + 1):
        stack = [()]
        for _ in range(dim):
            stack = [p + (k,) for p in stack for k in range(total + 1)]
        powers += sorted((p for p in stack if sum(p) == total), reverse=True)
    return powers


def local_residuals(ops: Operators, degrees: tuple[int, int]) -> tuple[float, float]:
    """The largest violation of the local conditions, relative to the size of a row:
    (rows, columns), computed in NumPy from the coefficients.

    Rows: max over nodes i, components d and monomials p of degree ≤ degrees[0] of
    |Σ_j A^d_ij p(y_ij) − V_i ∂_d p(0)|, y_ij = (x_j − x_i)/h, over V_i/h. Columns (interior
    nodes j): |Σ_i Â^d_ij p(y_ji) + V_j ∂_d p(0) − Γ_jd p(0)| over V_j/h, p of degree ≤
    degrees[1]. A cubic row degree counts the nodes whose rows fell back to P2 at P2.
    """
    cloud, nb = ops.cloud, ops.neighbours
    n, dim, h = cloud.n_nodes, cloud.dim, ops.h
    rows = np.repeat(np.arange(n), nb.counts())
    columns = nb.indices.astype(np.int64)
    y = (cloud.points[columns] - cloud.points[rows]) / h
    scale = ops.volumes / h

    def violation(values, centre, count_at, degree, target_sign):
        worst = 0.0
        for p in [(0,) * dim, *_monomial_powers(dim, degree)]:
            basis = np.ones(len(centre))
            for axis, power in enumerate(p):
                if power:
                    basis = basis * y[:, axis] ** power
            if centre is columns:
                basis = basis * (-1.0) ** sum(p)  # (x_i − x_j)/h = −y_ij
            for d in range(dim):
                total = np.bincount(centre, weights=values[:, d] * basis, minlength=n)
                derivative = 1.0 if sum(p) == 1 and p[d] == 1 else 0.0
                target = target_sign * ops.volumes * derivative / h
                if sum(p) == 0 and centre is columns:
                    target = target + cloud.surface[:, d]
                miss = np.abs(total - target)[count_at] / scale[count_at]
                worst = max(worst, float(miss.max(initial=0.0)))
        return worst

    row_degree = min(degrees[0], 2)
    everywhere = np.ones(n, dtype=bool)
    row_miss = violation(ops.coefficients, rows, everywhere, row_degree, 1.0)
    test = ops.coefficients if ops.test_coefficients is None else ops.test_coefficients
    column_miss = violation(test, columns, cloud.interior, degrees[1], -1.0)
    return row_miss, column_miss
