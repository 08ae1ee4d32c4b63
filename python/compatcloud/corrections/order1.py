"""Exact compatibility by a global least-norm correction of the gradient (theory §6).

    ∇^c_i u = ∇_i u + Σ_{j∈N(i)} μ_ij (u_j − u_i − ∇_i u · (x_j − x_i)),   μ_ij ∈ R^d.

Any μ keeps linear consistency. The μ of least norm with ∇^{c*}_j 1 = 0 on the
constrained nodes j solves M μ^d = r^d, r^d_j = Γ^d_j − Σ_i A^d_ij, hence
μ^d = Mᵀ y^d with (M Mᵀ) y^d = r^d: one sparse symmetric positive definite system,
factored once for the d right-hand sides. The Rust core assembles M Mᵀ node by node
(Σ_i V_i² L_iᵀ L_i, see ``rust/core/src/corrections/order1.rs``), factors it
(supernodal Cholesky, ``rust/core/src/corrections/spd.rs``; SciPy's SuperLU on request)
and applies the correction.

Constraining every node (``constrain="all"``) is the discrete Stokes formula
∮ ∇u = ∮_∂ u. Then M Mᵀ is singular (its kernel holds the linear fields) and the system
is consistent only if Σ Γ = 0 and Σ V = |Ω|: it is solved in the least-squares sense
(r projected onto the range of M Mᵀ), with a warning when Σ Γ ≠ 0.
"""

from __future__ import annotations

import time
import warnings
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from ..errors import DegenerateNodesError, InputError, check_choice
from ..operators.nodal import LINEARLY_EXACT, Operators
from ..operators.norms import interior_rms
from ..solves.linalg import factored
from ..solves.solvers import resolve

__all__ = [
    "CONSTRAINTS",
    "ORDERS",
    "CorrectionReport",
    "correct",
    "correction_reach",
    "correction_system",
]

CONSTRAINTS = ("interior", "all")

ORDERS = (1, 2)
"""``1``: the least-norm μ above (∇^{c*}1 = 0; exact for linear fields). ``2``: rows exact
for quadratic fields, duals exact for linear ones, volumes corrected too
(:mod:`compatcloud.corrections.order2`); the diffusion solve then reproduces every quadratic
solution."""

REACH_BANDS = (0.0, 1.0, 2.0, 4.0, 8.0, 16.0, np.inf)
"""The depth bands (distance to the nearest boundary node, in dx) of
:func:`correction_reach`."""


class CorrectionReport(NamedTuple):
    """What the correction did.

    ``defect_before``/``defect_after``: ‖∇*1‖ (interior norm) of the gradient and of the
    corrected gradient; ``residual``: the relative residual of the global system (order
    1: max_d ‖M Mᵀ y^d − r^d‖ / ‖r^d‖); ``constrained``: number of constrained nodes;
    ``nnz``: nonzeros of the matrix factored (the global system; for ``pcg`` its row
    block T); ``seconds``: per stage (assembly, factorisation, solve, apply); ``solver``:
    which solver solved (:data:`~compatcloud.solves.solvers.CORRECTION_SOLVERS`, ``auto``
    resolved); ``iterations``: the
    conjugate-gradient steps of order 2;
    ``order``: see ORDERS; ``reach``: how far into the interior the rows changed
    (:func:`correction_reach`, against the uncorrected rows for order 1 and the
    quadratic MLS start for order 2; for the local corrections, the test gradient
    against the uncorrected rows on the corrected volumes); ``volume_change`` (order 2):
    the corrected volumes against their start (``min_ratio``, ``max_ratio``,
    ``rms_relative_change``); ``lowered`` (local order 2): the interior nodes whose row
    of K was made exact on fewer degrees than asked, their conditions being
    ill-conditioned.
    """

    constrain: str
    constrained: int
    nnz: int
    defect_before: float
    defect_after: float
    residual: float
    seconds: dict
    solver: str = "cholesky"
    order: int = 1
    reach: tuple = ()
    volume_change: dict | None = None
    iterations: int = 0
    lowered: int = 0


def correction_system(ops: Operators) -> tuple[sp.csr_matrix, np.ndarray]:
    """(M Mᵀ over all N nodes as CSR, r = V ∇*1 as (N, d)), before any restriction."""
    offsets, columns, values = ops.stencil.correction_normal_matrix(ops.coefficients)
    n = ops.cloud.n_nodes
    normal = sp.csr_matrix(
        (values, columns.astype(np.int64), offsets.astype(np.int64)), shape=(n, n)
    )
    rhs = ops.volumes[:, None] * ops.defect()
    return normal, rhs


def _linear_fields(points: np.ndarray) -> np.ndarray:
    """An orthonormal basis (N, d+1) of the nodal linear fields span{1, x_1, …, x_d}."""
    basis = np.column_stack([np.ones(points.shape[0]), points - points.mean(axis=0)])
    q, _ = np.linalg.qr(basis)
    return q


def _pinned_nodes(points: np.ndarray) -> np.ndarray:
    """d + 1 affinely independent nodes far apart (extremes along the axes)."""
    picks = [int(np.argmin(points.sum(axis=1)))]
    for k in range(points.shape[1]):
        picks.append(int(np.argmax(points[:, k] - points[:, :k].sum(axis=1))))
    return np.unique(picks)


def _grounded(ops: Operators, keep: np.ndarray, target: np.ndarray):
    """The constrained nodes connected to an unconstrained one, and their right-hand
    sides.

    A cluster of constrained nodes that no unconstrained (boundary, or pinned) node
    reaches within 2h — an isolated node, say — makes M Mᵀ singular: on it
    Σ V_i ∇^{c*}_i 1 does not depend on μ. Such clusters are dropped from the system
    when their defect already vanishes (an isolated node's does), and are a
    DegenerateNodesError otherwise.
    """
    count, label = connected_components(ops.neighbours.pattern(), directed=False)
    grounded = np.zeros(count, dtype=bool)
    grounded[label[np.setdiff1d(np.arange(ops.cloud.n_nodes), keep)]] = True
    floating = ~grounded[label[keep]]
    if not floating.any():
        return keep, target
    size = np.abs(target).max(axis=1)
    stuck = np.flatnonzero(floating & (size > 1e-12 * max(size.max(initial=0.0), 1e-300)))
    if stuck.size:
        node = int(keep[stuck[0]])
        raise DegenerateNodesError(
            f"correction: {stuck.size} node(s) with a defect lie in clusters that reach no "
            f"boundary node within 2h, where ∇^c*1 = 0 cannot be imposed; node {node}: "
            f"V ∇*1 = {target[stuck[0]].tolist()} (is hfac too small?)",
            nodes=keep[stuck],
            argument="cloud",
        )
    return keep[~floating], target[~floating]


def _linear_defect(ops: Operators) -> np.ndarray:
    """Per node, max_kl |∂_k x_l − δ_kl| with V_i ∂_k x_l = Σ_j A^k_ij (x_j − x_i)_l
    (R1 and MLS have zero row sums), from the coefficients: no matrix is assembled."""
    nb, points, n, d = ops.neighbours, ops.cloud.points, ops.cloud.n_nodes, ops.cloud.dim
    rows = np.repeat(np.arange(n), nb.counts())
    offsets = points[nb.indices] - points[rows]
    error = np.zeros(n)
    for k in range(d):
        for m in range(d):
            weights = ops.coefficients[:, k] * offsets[:, m]
            derivative = np.bincount(rows, weights=weights, minlength=n) / ops.volumes
            error = np.maximum(error, np.abs(derivative - (k == m)))
    return error


def _check_exactness_kept(ops: Operators, corrected: Operators) -> None:
    """R1 and MLS: ∇^c x = I, which any μ keeps in exact arithmetic (theory §6).

    It is lost when M Mᵀ is numerically singular: a constraint that no μ can meet, e.g.
    a node all of whose neighbours have only d + 1 neighbours themselves (their rows of
    A are fixed by linear exactness), gets a huge μ that amplifies rounding errors.
    That is a DegenerateNodesError naming the nodes, not a silently wrong operator.
    """
    if ops.gradient not in LINEARLY_EXACT:
        return
    before, after = _linear_defect(ops), _linear_defect(corrected)
    lost = np.flatnonzero(after > np.maximum(1e-6, 1e3 * before))
    if lost.size:
        node = int(lost[np.argmax(after[lost])])
        raise DegenerateNodesError(
            f"correction: M Mᵀ is numerically singular, and the corrected gradient is no "
            f"longer exact for linear fields at {lost.size} node(s); node {node}: "
            f"|∇x − I| = {after[node]:.3g}. Nodes whose neighbours have only d + 1 "
            "neighbours leave the correction no freedom (is hfac too small?)",
            nodes=lost,
            argument="cloud",
        )


def correction_reach(ops: Operators, before: np.ndarray, after: np.ndarray) -> tuple:
    """How far into the interior a correction changed the rows of A: for each depth band
    of REACH_BANDS (distance to the nearest boundary node in dx), the number of nodes and
    the median and largest relative change ‖A_i − A⁰_i‖ / ‖A⁰_i‖ of their rows (all d
    components), ``before`` and ``after`` being coefficients (nnz, d)."""
    from scipy.spatial import cKDTree

    cloud = ops.cloud
    rows = np.repeat(np.arange(cloud.n_nodes), ops.neighbours.counts())
    change = np.sqrt(np.bincount(rows, ((after - before) ** 2).sum(1), cloud.n_nodes))
    size = np.sqrt(np.bincount(rows, (before**2).sum(1), cloud.n_nodes))
    relative = change / np.maximum(size, 1e-300)
    if not cloud.boundary.any():
        return ()
    depth = cKDTree(cloud.points[cloud.boundary]).query(cloud.points)[0] / cloud.dx
    bands = []
    for low, high in zip(REACH_BANDS[:-1], REACH_BANDS[1:]):
        inside = (depth >= low) & (depth < high)
        if inside.any():
            bands.append(
                {
                    "depth": (float(low), float(high)),
                    "nodes": int(inside.sum()),
                    "median": float(np.median(relative[inside])),
                    "max": float(relative[inside].max()),
                }
            )
    return tuple(bands)


def correct(
    ops: Operators,
    *,
    order: int = 1,
    local: bool = False,
    constrain: str = "interior",
    solver: str = "auto",
    return_report: bool = False,
    volume_weight: float | None = None,
    start_volumes=None,
    stabilisation: float | None = None,
):
    """The operators of the corrected gradient of ``ops``.

    ``order``: 1 (∇^{c*}1 = 0, the correction of the gradient by μ; default) or 2 (rows
    exact for quadratic fields, duals exact for linear fields, the volumes corrected too:
    :mod:`compatcloud.corrections.order2`). ``local``: False (default) for the global least-norm
    corrections, one sparse system; True for the local corrections of the same order
    (:mod:`compatcloud.corrections.local`): a trial gradient whose rows and a test gradient whose
    columns are each changed alone, no global system; the returned operators then carry
    the test gradient and the stabilisation their solves use (``stabilisation``, None:
    :data:`~compatcloud.corrections.local.LOCAL_STABILISATION`), and their diffusion matrix is not
    symmetric. ``constrain``: "interior" (the dual constraints on interior nodes,
    default) or "all" (global order 1 only: the discrete Stokes formula, least squares).
    ``solver``: how the global system is solved
    (:data:`~compatcloud.solves.solvers.CORRECTION_SOLVERS`; ``auto`` by default: a Cholesky
    factorisation, conjugate gradients for order 2 in 3D). Global order 2 only:
    ``volume_weight`` κ (default :data:`~compatcloud.corrections.order2.DEFAULT_VOLUME_WEIGHT`;
    larger keeps the volumes closer to their start). ``start_volumes``: the volumes the
    order-2 and local corrections start from (:data:`~compatcloud.corrections.order2.START_VOLUMES`
    or an array; None: ``voronoi``, and for the local order 1 the operators' own).
    Returns the corrected :class:`~compatcloud.operators.nodal.Operators` (its matrices have
    the sparsity of A), and with ``return_report=True`` a ``(ops_c, CorrectionReport)``
    pair.
    """
    check_choice(order, ORDERS, "order")
    if local:
        return _correct_locally(
            ops,
            order,
            constrain,
            solver,
            return_report,
            volume_weight,
            start_volumes,
            stabilisation,
        )
    if stabilisation is not None:
        raise InputError("stabilisation applies to local=True only", argument="stabilisation")
    if order == 2:
        return _correct_order2(ops, constrain, solver, return_report, volume_weight, start_volumes)
    if volume_weight is not None:
        raise InputError("volume_weight applies to order=2 only", argument="volume_weight")
    if start_volumes is not None:
        raise InputError(
            "start_volumes applies to order=2 and local=True only", argument="start_volumes"
        )
    check_choice(constrain, CONSTRAINTS, "constrain")
    solver = resolve(solver, "correction1", dim=ops.cloud.dim)
    cloud = ops.cloud
    seconds = {}
    start = time.perf_counter()
    normal, rhs = correction_system(ops)
    seconds["assembly"] = time.perf_counter() - start
    if constrain == "interior":
        keep = np.flatnonzero(cloud.interior)
        target = rhs[keep]
    else:
        total = cloud.surface.sum(axis=0)
        if np.abs(total).max() > 1e-10 * np.abs(cloud.surface).sum():
            warnings.warn(
                f"Σ Γ = {total.tolist()} ≠ 0: the discrete Stokes formula has no exact "
                "solution; solving in the least-squares sense",
                stacklevel=2,
            )
        volume = ops.volumes.sum()
        if abs(volume - cloud.measure) > 1e-10 * cloud.measure:
            warnings.warn(
                f"Σ V = {volume:.6g} ≠ |Ω| = {cloud.measure:.6g}: ∮∇x = ∮_∂ x cannot hold "
                "exactly with these volumes; solving in the least-squares sense",
                stacklevel=2,
            )
        basis = _linear_fields(cloud.points)
        target = rhs - basis @ (basis.T @ rhs)  # the part of r in the range of M Mᵀ
        pinned = _pinned_nodes(cloud.points)
        keep = np.setdiff1d(np.arange(cloud.n_nodes), pinned)
        target = target[keep]
    keep, target = _grounded(ops, keep, target)
    # CSR of the symmetric M Mᵀ restricted to the kept nodes (its CSC as well); the whole
    # M Mᵀ is not needed beyond this
    system = normal[keep][:, keep]
    del normal
    start = time.perf_counter()
    if keep.size:
        try:
            solve = factored(system, solver)
        except DegenerateNodesError as error:
            nodes = keep[np.asarray(error.nodes, dtype=np.int64)]
            raise DegenerateNodesError(
                f"correction: M Mᵀ is not numerically positive definite (Cholesky pivot "
                f"≤ 0 at node {int(nodes[0])}); is hfac too small, or a node isolated?",
                nodes=nodes,
                argument="cloud",
            ) from error
    seconds["factorisation"] = time.perf_counter() - start
    start = time.perf_counter()
    y_kept = solve(np.ascontiguousarray(target)) if keep.size else target
    seconds["solve"] = time.perf_counter() - start
    residual = float(
        max(
            np.linalg.norm(system @ y_kept[:, k] - target[:, k])
            / max(np.linalg.norm(target[:, k]), 1e-300)
            for k in range(cloud.dim)
        )
    )
    y = np.zeros((cloud.n_nodes, cloud.dim))
    y[keep] = y_kept
    start = time.perf_counter()
    coefficients = ops.stencil.corrected_coefficients(ops.coefficients, y)
    corrected = ops.with_coefficients(coefficients, f"{ops.label}+corrected")
    after = corrected.defect()
    seconds["apply"] = time.perf_counter() - start
    _check_exactness_kept(ops, corrected)
    report = CorrectionReport(
        constrain=constrain,
        constrained=int(keep.size),
        nnz=int(system.nnz),
        defect_before=ops.defect_norm(),
        defect_after=interior_rms(after, ops.volumes, cloud.interior),
        residual=residual,
        seconds=seconds,
        solver=solver,
        reach=correction_reach(ops, ops.coefficients, coefficients),
    )
    return (corrected, report) if return_report else corrected


def _correct_order2(ops, constrain, solver, return_report, volume_weight, start_volumes):
    from .order2 import DEFAULT_VOLUME_WEIGHT, quadratic_correction

    if constrain != "interior":
        raise InputError(
            f"order=2 constrains the interior nodes only, got constrain={constrain!r}",
            argument="constrain",
        )
    weight = DEFAULT_VOLUME_WEIGHT if volume_weight is None else volume_weight
    corrected, fields = quadratic_correction(
        ops,
        solver=solver,
        volume_weight=weight,
        start_volumes="voronoi" if start_volumes is None else start_volumes,
    )
    return _reported(ops, corrected, fields, 2, constrain, return_report, corrected.coefficients)


def _reported(ops, corrected, fields, order, constrain, return_report, changed):
    """``corrected``, or with ``return_report`` the pair (corrected, CorrectionReport) of
    the fields of an order-2 or local correction; ``changed``: the coefficients whose
    reach (against the start's) is reported."""
    if not return_report:
        return corrected
    start = fields.pop("start_coefficients")
    report = CorrectionReport(
        constrain=constrain,
        defect_before=ops.defect_norm(),
        order=order,
        reach=correction_reach(ops, start, changed),
        **fields,
    )
    return corrected, report


def _correct_locally(
    ops, order, constrain, solver, return_report, volume_weight, start_volumes, stabilisation
):
    from .local import local_correction

    if constrain != "interior":
        raise InputError(
            f"local=True constrains the interior nodes only, got constrain={constrain!r}",
            argument="constrain",
        )
    if solver != "auto":
        raise InputError(
            f"local=True solves no global system, got solver={solver!r}", argument="solver"
        )
    if volume_weight is not None:
        raise InputError("volume_weight applies to order=2 only", argument="volume_weight")
    corrected, fields = local_correction(
        ops, order, start_volumes=start_volumes, stabilisation=stabilisation
    )
    return _reported(
        ops, corrected, fields, order, constrain, return_report, corrected.test_coefficients
    )
