"""Exact compatibility by a global least-norm correction of the gradient (SPEC §6).

    ∇^c_i u = ∇_i u + Σ_{j∈N(i)} μ_ij (u_j − u_i − ∇_i u · (x_j − x_i)),   μ_ij ∈ R^d.

Any μ keeps linear consistency. The μ of least norm with ∇^{c*}_j 1 = 0 on the
constrained nodes j solves M μ^d = r^d, r^d_j = Γ^d_j − Σ_i A^d_ij, hence
μ^d = Mᵀ y^d with (M Mᵀ) y^d = r^d: one sparse symmetric positive definite system,
factored once for the d right-hand sides. The Rust core assembles M Mᵀ node by node
(Σ_i V_i² L_iᵀ L_i, see ``rust/core/src/correction.rs``), factors it (supernodal
Cholesky, ``rust/core/src/spd.rs``; SciPy's SuperLU on request) and applies the
correction.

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
import scipy.sparse.linalg as spla
from scipy.sparse.csgraph import connected_components

from . import _core
from .errors import DegenerateNodesError, InputError
from .norms import interior_rms
from .operators import Operators

__all__ = ["CONSTRAINTS", "SOLVERS", "CorrectionReport", "correct", "correction_system"]

CONSTRAINTS = ("interior", "all")

SOLVERS = ("cholesky", "superlu")
"""``cholesky``: supernodal LLᵀ with an approximate-minimum-degree ordering, in the Rust
core (faer); at N = 10⁶ 2D nodes about 10 GB and 90 s on two cores. ``superlu``: SciPy's
SuperLU (LU of the symmetric matrix, MMD ordering); its factors grow faster, an estimated
20 GB or more at N = 10⁶."""


class CorrectionReport(NamedTuple):
    """What the correction did.

    ``defect_before``/``defect_after``: ‖∇*1‖ (interior norm) of the gradient and of the
    corrected gradient; ``residual``: max_d ‖M Mᵀ y^d − r^d‖ / ‖r^d‖ over the constrained
    nodes; ``constrained``: number of constrained nodes; ``nnz``: nonzeros of M Mᵀ;
    ``seconds``: per stage (assembly, factorisation, solve, apply); ``solver``: which
    factorisation solved (see SOLVERS).
    """

    constrain: str
    constrained: int
    nnz: int
    defect_before: float
    defect_after: float
    residual: float
    seconds: dict
    solver: str = "cholesky"


def correction_system(ops: Operators) -> tuple[sp.csr_matrix, np.ndarray]:
    """(M Mᵀ over all N nodes as CSR, r = V ∇*1 as (N, d)), before any restriction."""
    nb = ops.neighbours
    offsets, columns, values = _core.correction_normal_matrix(
        ops.cloud.points, nb.offsets, nb.indices, ops.coefficients, ops.volumes
    )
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
    """R1 and MLS: ∇^c x = I, which any μ keeps in exact arithmetic (SPEC §6).

    It is lost when M Mᵀ is numerically singular: a constraint that no μ can meet, e.g.
    a node all of whose neighbours have only d + 1 neighbours themselves (their rows of
    A are fixed by linear exactness), gets a huge μ that amplifies rounding errors.
    That is a DegenerateNodesError naming the nodes, not a silently wrong operator.
    """
    if ops.gradient not in ("r1", "mls"):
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


def _factored(system: sp.csc_matrix, solver: str):
    """A function solving system @ Y = B (B of shape (n, k)) by the factorisation
    ``solver`` of the SPD ``system``."""
    if solver == "superlu":
        lu = spla.splu(system, permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True})
        return lu.solve
    # the core reads CSC columns (of which it uses the upper triangle): sorted, unique
    # rows, which sum_duplicates makes sure of (a no-op on canonical matrices)
    system.sum_duplicates()
    factor = _core.SparseCholesky(
        system.indptr.astype(np.uint64), system.indices.astype(np.uint32), system.data
    )
    return factor.solve


def correct(
    ops: Operators,
    *,
    constrain: str = "interior",
    solver: str = "cholesky",
    return_report: bool = False,
):
    """The operators of the least-norm corrected gradient ∇^c of ``ops``.

    ``constrain``: "interior" (∇^{c*}1 = 0 on interior nodes, default) or "all" (the
    discrete Stokes formula, least squares). ``solver``: the factorisation of M Mᵀ
    (see SOLVERS; "cholesky" by default). Returns the corrected
    :class:`~compatcloud.operators.Operators` (its matrices A^c have the sparsity of A),
    and with ``return_report=True`` a ``(ops_c, CorrectionReport)`` pair.
    """
    if constrain not in CONSTRAINTS:
        raise InputError(
            f"unknown constrain {constrain!r}; expected one of {', '.join(CONSTRAINTS)}",
            argument="constrain",
        )
    if solver not in SOLVERS:
        raise InputError(
            f"unknown solver {solver!r}; expected one of {', '.join(SOLVERS)}",
            argument="solver",
        )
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
    system = normal[keep][:, keep].tocsc()
    start = time.perf_counter()
    if keep.size:
        try:
            solve = _factored(system, solver)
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
    nb = ops.neighbours
    coefficients = _core.corrected_coefficients(
        cloud.points, nb.offsets, nb.indices, ops.coefficients, ops.volumes, y
    )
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
    )
    return (corrected, report) if return_report else corrected
