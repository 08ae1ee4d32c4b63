"""Compatibility without a global system: a trial and a test gradient (theory §10).

The global corrections need one system because one matrix A carries both the row
conditions (the gradient is exact on polynomials) and the column conditions (its dual is
exact on polynomials of one degree less). The local corrections give the weak form two
gradients instead, the trial gradient A (applied to u) and the test gradient Â (applied
to the test functions), and the nodal equations at every interior node j

    Σ_i Σ_d Â^d_ij V_i⁻¹ (A^d u)_i = V_j s_j,   i.e.  K = Σ_d (Â^d)ᵀ V⁻¹ A^d.

* order 1: the rows of A exact on P1 (R1 and MLS already are; any other family's rows
  are made so), the columns of Â with ∇̂* exact on P1 at interior nodes (∇̂*1 = 0 and
  ∇̂*x = I: Σ_i Â^d_ij p(x_i) = −V_j ∂_d p(x_j), p ∈ P1). For u ∈ P1, V⁻¹ A^d u = ∂_d u
  is a constant, which the dual of Â integrates exactly: K u = 0.
* order 2: the same rows, and each interior column of Â made so that the row j of K is
  exact on P_k: (K q)_j = −V_j Δq(x_j) for every q of degree ≤ k, with k = 4 where the
  support of j holds no boundary node and k = 3 where it does (:data:`LOCAL_EXACTNESS`);
  never below 2, the quadratic patch test.

Each row and each column is changed alone by the least change in the kernel metric
(``rust/core/src/corrections/local.rs``), no global system. K is not symmetric: the
solve is an LU factorisation or a Krylov method (:mod:`compatcloud.solves.diffusion`), and its
spectrum is checked against the continuous one in the tests. Both orders add the
polynomial-fit stabilisation α H_s (:func:`compatcloud.solves.diffusion.fit_stabilisation_matrix`),
which vanishes on quadratics and so keeps the patch tests (on cubics away from the walls),
and has the pattern of K; without it the non-symmetric K has spurious low modes.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..errors import DegenerateNodesError, InputError, check_choice
from ..operators.nodal import Operators, check_volumes, uniform_volumes, voronoi_volumes
from ..operators.norms import interior_rms
from ..solves.stabilisation import check_stabilisation

__all__ = [
    "LOCAL_EXACTNESS",
    "LOCAL_STABILISATION",
    "LOCAL_VOLUMES",
    "local_correction",
    "local_residuals",
]

LOCAL_EXACTNESS = (4, 3)
"""The degrees on which the order-2 local correction makes the rows of K exact: at the
interior nodes whose support holds no boundary node, and at those whose support does.
Measured on the disc, the square and the L-shape (Halton, h = 1.3 dx): with (2, 2), the
least the quadratic patch test needs, the errors are about those of the global order-2
correction; with (4, 3) they are 5–1,000 times smaller and the lowest eigenvalues of
K_II those of the continuous problem to three digits; with (4, 4) smaller again on
quasi-uniform clouds (20–100 times in 3D: the cube and the ball, Halton, jittered and
random, h = 1.15 … 2 dx), but clouds whose wall band is irregular (adapted in 2D and 3D,
or h = 1.15 dx in 2D) then have spurious eigenvalues of negative real part, which
(4, 3) does not. Where a
node's conditions are worse conditioned than MAX_CONDITION its degree is lowered, not
below 2 (the report counts those nodes)."""

LOCAL_STABILISATION = {1: 0.3, 2: 3.0}
"""α of the polynomial-fit stabilisation that the solves of each order use by default.
Without it both orders have spurious low modes (the disc at n = 30: order 1's lowest
eigenvalue 4.9 where the continuous one is 23.1, and GMRES needs 270 steps at n = 68).
Order 1: α = 0.3 gives 22.8, 56.2 (continuous 23.1, 58.7) and 65 GMRES steps, for errors
1.6–2.5 times those of α = 0 on the square at n = 68 … 136 (α = 1: 3.7 times). Order 2:
the errors fall by 5–10 % from α = 1 to 3."""

LOCAL_VOLUMES = ("voronoi", "uniform", "operators")
"""The volumes of the corrected operators: ``voronoi`` (the Voronoi cells clipped to the
domain, :func:`~compatcloud.operators.nodal.voronoi_volumes`), ``uniform`` or ``operators``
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
    return check_volumes(choice, ops.cloud.n_nodes)


def local_correction(
    ops: Operators,
    order: int = 2,
    *,
    start_volumes=None,
    stabilisation: float | None = None,
    exactness: tuple[int, int] | None = None,
):
    """(corrected Operators, report fields) of the local correction of ``ops``.

    ``order``: 1 or 2 (the degree of the patch test); ``start_volumes``: the volumes of
    the corrected operators (:data:`LOCAL_VOLUMES`; None: ``operators`` for order 1,
    ``voronoi`` for order 2); ``stabilisation``: the α their solves use
    (None: :data:`LOCAL_STABILISATION`); ``exactness``: order 2's (interior, wall)
    degrees of the rows of K, 2 ≤ wall ≤ interior ≤ 4 (None: :data:`LOCAL_EXACTNESS`).
    Called by :func:`compatcloud.correct` with ``local=True``, which builds the report.
    """
    check_choice(order, tuple(LOCAL_STABILISATION), "order")
    columns, degrees = _column_conditions(order, exactness)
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
        trial, test, reached = ops.stencil.with_volumes(volumes).local_correction(
            (np.ascontiguousarray(cloud.surface), np.ascontiguousarray(cloud.interior)),
            np.ascontiguousarray(scaled),
            (1, columns, degrees),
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
    residual = local_residuals(corrected, reached if columns == "laplacian" else None)
    seconds["apply"] = time.perf_counter() - start
    asked = degrees[0] if columns == "laplacian" else None
    fields = {
        "solver": "local",
        "constrained": int(np.count_nonzero(cloud.interior)),
        "nnz": 0,
        "iterations": 0,
        "defect_after": interior_rms(after, volumes, cloud.interior),
        "residual": residual,
        "seconds": seconds,
        "start_coefficients": scaled,
        "lowered": 0 if asked is None else _lowered(cloud, nb, reached, degrees),
    }
    return corrected, fields


def _column_conditions(order: int, exactness) -> tuple[str, tuple[int, int, int]]:
    """The core's column mode and (interior, wall, least) degrees of an order."""
    if order == 1:
        if exactness is not None:
            raise InputError("exactness applies to order=2 only", argument="exactness")
        return "dual", (1, 1, 1)
    interior, wall = LOCAL_EXACTNESS if exactness is None else exactness
    if not (isinstance(interior, (int, np.integer)) and isinstance(wall, (int, np.integer))):
        raise InputError(
            f"exactness must be two integer degrees (interior, wall), got {exactness!r}",
            argument="exactness",
        )
    if not 2 <= wall <= interior <= 4:
        raise InputError(
            f"exactness must satisfy 2 ≤ wall ≤ interior ≤ 4, got {exactness!r}",
            argument="exactness",
        )
    return "laplacian", (int(interior), int(wall), 2)


def _lowered(cloud, nb, reached: np.ndarray, degrees) -> int:
    """How many interior nodes' rows of K were made exact on less than they were asked."""
    rows = np.repeat(np.arange(cloud.n_nodes), nb.counts())
    at_wall = np.bincount(rows, cloud.boundary[nb.indices], cloud.n_nodes) > 0
    asked = np.where(at_wall, degrees[1], degrees[0])
    return int(np.count_nonzero(cloud.interior & (reached < asked)))


def _monomial_powers(dim: int, degree: int) -> list[tuple[int, ...]]:
    """The exponents of the monomials of degree 1 … ``degree`` in ``dim`` variables."""
    powers = []
    for total in range(1, degree + 1):
        stack = [()]
        for _ in range(dim):
            stack = [p + (k,) for p in stack for k in range(total + 1)]
        powers += sorted((p for p in stack if sum(p) == total), reverse=True)
    return powers


RESIDUAL_SAMPLE = 500
"""How many interior columns (a seeded sample; all of them on smaller clouds) the NumPy
check of the order-2 column conditions visits: a spot check of the core's pass, whose
every column the tests check."""


def local_residuals(ops: Operators, reached: np.ndarray | None = None) -> float:
    """The largest violation of the local conditions, relative, computed in NumPy from
    the coefficients (independently of the core's passes).

    Rows (every node i, component d, monomial p of degree ≤ 1 of y_ij = (x_j − x_i)/h):
    |Σ_j A^d_ij p(y_ij) − V_i ∂_d p(0)| over V_i/h. Columns, order 1 (``reached`` None:
    interior j, p of degree ≤ 1): |Σ_i Â^d_ij p(y_ji) + V_j ∂_d p(0) − Γ_jd p(0)| over
    V_j/h. Columns, order 2 (``reached``: the degree of each node's row of K, from the
    core): |(K q)_j + V_j Δq(x_j)| over V_j/h² for q = ((x − x_j)/h)^p, 1 ≤ |p| ≤
    reached[j], with (K q)_j = Σ_i Σ_d Â^d_ij V_i⁻¹ (A^d q)_i, at RESIDUAL_SAMPLE interior
    columns at most.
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
            basis = _monomial(y, p)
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

    everywhere = np.ones(n, dtype=bool)
    row_miss = violation(ops.coefficients, rows, everywhere, 1, 1.0)
    test = ops.coefficients if ops.test_coefficients is None else ops.test_coefficients
    if reached is None:
        return max(row_miss, violation(test, columns, cloud.interior, 1, -1.0))
    return max(row_miss, _laplacian_miss(ops, test, rows, columns, y, reached))


def _monomial(y: np.ndarray, p) -> np.ndarray:
    basis = np.ones(len(y))
    for axis, power in enumerate(p):
        if power:
            basis = basis * y[:, axis] ** power
    return basis


def _laplacian_miss(ops, test, rows, columns, y, reached) -> float:
    """The order-2 column check of :func:`local_residuals`."""
    cloud, n, dim, h = ops.cloud, ops.cloud.n_nodes, ops.cloud.dim, ops.h
    interior = np.flatnonzero(cloud.interior)
    if interior.size > RESIDUAL_SAMPLE:
        interior = np.sort(np.random.default_rng(0).choice(interior, RESIDUAL_SAMPLE, False))
    checked = np.zeros(n, dtype=bool)
    checked[interior] = True
    edges = np.flatnonzero(checked[columns])  # stored (i, j): Â^d_ij of column j
    involved = np.zeros(n, dtype=bool)
    involved[rows[edges]] = True
    row_edges = np.flatnonzero(involved[rows])
    top = int(reached.max(initial=0))
    powers = [(0,) * dim, *_monomial_powers(dim, top)]
    # moments[β][d] (n,): V_i⁻¹ Σ_l A^d_il y_il^β on the rows involved
    moments = {}
    for b in powers:
        basis = _monomial(y[row_edges], b)
        moments[b] = [
            np.bincount(rows[row_edges], ops.coefficients[row_edges, d] * basis, n) / ops.volumes
            for d in range(dim)
        ]
    i, j = rows[edges], columns[edges]
    shift = -y[edges]  # (x_i − x_j)/h
    worst = 0.0
    for p in powers[1:]:
        kq = np.zeros(n)
        for d in range(dim):
            g = np.zeros(edges.size)
            for b in powers:
                if all(bb <= pp for bb, pp in zip(b, p)):
                    rest = tuple(pp - bb for bb, pp in zip(b, p))
                    coefficient = math.prod(math.comb(pp, bb) for bb, pp in zip(b, p))
                    g += coefficient * _monomial(shift, rest) * moments[b][d][i]
            kq += np.bincount(j, test[edges, d] * g, n)
        square = sum(p) == 2 and max(p) == 2
        target = -2.0 * ops.volumes / h**2 if square else np.zeros(n)
        due = checked & (reached >= sum(p))
        miss = np.abs(kq - target)[due] / (ops.volumes[due] / h**2)
        worst = max(worst, float(miss.max(initial=0.0)))
    return worst
