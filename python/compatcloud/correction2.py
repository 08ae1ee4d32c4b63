"""Order-2 compatibility: a corrected gradient exact for quadratic fields whose dual is
exact for linear fields, with the nodal volumes corrected too.

The corrected coefficients A (the sparsity of the neighbour lists) and volumes V satisfy

* rows exact on P2: Σ_j A^d_ij p(x_j) = V_i ∂_d p(x_i) for every node i and p of degree ≤ 2;
* duals exact on P1 at interior nodes: Σ_i A^d_ij p(x_i) = Γ_jd p(x_j) − V_j ∂_d p(x_j)
  for p = 1, x_1, …, x_d (p = 1 is ∇*1 = 0).

Then the nodal Laplacian K = Σ_d A_dᵀ V⁻¹ A_d reproduces every quadratic solution: for
u ∈ P2, V⁻¹ A_d u = ∂_d u is linear, so (A_dᵀ ∂_d u)_j = −V_j ∂_d ∂_d u(x_j) at interior j
and (K u)_j = −V_j Δu(x_j) = V_j s_j (the quadratic patch test).

Both sets of constraints are linear in (A, V) jointly. The start is the kernel-weighted
quadratic MLS gradient A⁰_i = V⁰_i g_i on the start volumes V⁰. The row constraints are
eliminated node by node (A_i = V_i g_i + Π_i t_i, Π_i the local projector onto their null
space in the kernel metric), and the least change of (A, V) in the norm
‖ΔA_i‖²_{Ω⁻¹} + (1 + κ) ‖g_i‖²_{Ω⁻¹} ΔV_i² that meets the dual constraints solves one
sparse symmetric positive definite system S y = r of d (d + 1) unknowns per interior
node (``rust/core/src/correction2.rs``). κ (``volume_weight``) weighs a relative change
of a volume against a relative change of its row.

The constraints are homogeneous in (A, V) at interior nodes, so (A, V) can be scaled by
any factor without changing a diffusion solution: the corrected pair is scaled so that
Σ V = |Ω| (the volumes integrate 1 exactly).
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from . import _core
from .errors import DegenerateNodesError, InputError
from .norms import interior_rms
from .operators import Operators, uniform_volumes

__all__ = [
    "DEFAULT_VOLUME_WEIGHT",
    "START_VOLUMES",
    "QuadraticCorrection",
    "quadratic_correction",
]

DEFAULT_VOLUME_WEIGHT = 100.0
"""κ: a relative volume change costs 1 + κ times a relative change of its row."""

START_VOLUMES = ("uniform", "operators")
"""The volumes V⁰ the correction starts from: ``uniform`` (:func:`uniform_volumes`:
|Ω| shared out with weight 1/2 on boundary nodes; the default) or ``operators`` (the
operators' own volumes). Shepard volumes of boundary nodes are 2–4 times their share of
|Ω| (half their support lies outside the domain); started from them, the least change
drives the volumes of the first interior layer negative on the unit square and the disc
(measured at n = 24 … 68), while from uniform volumes every corrected volume stays
within 0.4–1.9 of its start."""

MAX_CONDITION = 1e12
"""The largest condition number accepted for a node's quadratic moment matrix (monomials
of (x_j − x_i)/h, kernel weights)."""


class QuadraticCorrection:
    """The local blocks of the order-2 correction on ``ops``'s cloud and neighbour lists
    (the quadratic stencils g_i and projectors Π_i, computed once in the core)."""

    def __init__(self, ops: Operators):
        nb = ops.neighbours
        self.ops = ops
        self.blocks = _core.QuadraticCorrection(
            ops.cloud.points, nb.offsets, nb.indices, ops.kernel, ops.h, MAX_CONDITION
        )
        self.rows = np.repeat(np.arange(ops.cloud.n_nodes), nb.counts())

    def start(self, volumes: np.ndarray) -> np.ndarray:
        """The quadratic MLS coefficients A⁰_ij = V_i g_ij (nnz, d)."""
        return volumes[self.rows, None] * self.blocks.stencils()

    def residual(self, coefficients: np.ndarray, volumes: np.ndarray, index: np.ndarray):
        """r = b − J (A, V) of the dual constraints on the constrained nodes, in the order
        of the unknowns ((k d + c)(d + 1) + p for the k-th constrained node, component c,
        p ∈ {1, (x − x_j)_m / h})."""
        cloud, h = self.ops.cloud, self.ops.h
        n, d = cloud.n_nodes, cloud.dim
        indptr, indices = self.ops.neighbours.scipy_index_arrays()
        nodes = np.flatnonzero(index != np.iinfo(np.uint32).max)
        nodes = nodes[np.argsort(index[nodes])]
        r = np.zeros((nodes.size, d, d + 1))
        for c in range(d):
            a = sp.csr_matrix((coefficients[:, c], indices, indptr), shape=(n, n))
            colsum = a.T @ np.ones(n)
            moments = a.T @ cloud.points - cloud.points * colsum[:, None]
            r[:, c, 0] = cloud.surface[nodes, c] - colsum[nodes]
            r[:, c, 1:] = -moments[nodes] / h
            r[:, c, 1 + c] -= volumes[nodes] / h
        return r.reshape(-1)


def _constraint_index(cloud) -> np.ndarray:
    """Position of each interior node among the interior nodes; uint32 max elsewhere."""
    index = np.full(cloud.n_nodes, np.iinfo(np.uint32).max, dtype=np.uint32)
    interior = np.flatnonzero(cloud.interior)
    index[interior] = np.arange(interior.size, dtype=np.uint32)
    return index


def _start_volumes(ops: Operators, start_volumes) -> np.ndarray:
    if isinstance(start_volumes, str):
        if start_volumes not in START_VOLUMES:
            raise InputError(
                f"unknown start_volumes {start_volumes!r}; expected one of "
                f"{', '.join(START_VOLUMES)} or an array of N volumes",
                argument="start_volumes",
            )
        return uniform_volumes(ops.cloud) if start_volumes == "uniform" else ops.volumes
    from .operators import _check_volumes_array

    return _check_volumes_array(start_volumes, ops.cloud.n_nodes)


def _check_volume_weight(volume_weight: float) -> float:
    value = float(volume_weight)
    if not np.isfinite(value) or value < 0.0:
        raise InputError(
            f"volume_weight must be finite and ≥ 0, got {volume_weight}",
            argument="volume_weight",
        )
    return value


def quadratic_correction(
    ops: Operators,
    *,
    solver: str = "cholesky",
    volume_weight: float = DEFAULT_VOLUME_WEIGHT,
    start_volumes="uniform",
):
    """(corrected Operators, report fields) of the order-2 correction of ``ops``.

    The corrected operators carry the corrected volumes (``volume_kind`` "given"). Called
    by :func:`compatcloud.correct` with ``order=2``, which builds the report.
    """
    kappa = _check_volume_weight(volume_weight)
    cloud = ops.cloud
    seconds = {}
    start = time.perf_counter()
    v0 = _start_volumes(ops, start_volumes)
    local = QuadraticCorrection(ops)
    index = _constraint_index(cloud)
    weights = (1.0 + kappa) * local.blocks.stencil_norms()
    a0 = local.start(v0)
    target = local.residual(a0, v0, index)
    indptr, columns, values = local.blocks.system(index, weights)
    size = target.size
    system = sp.csr_matrix(
        (values, columns.astype(np.int64), indptr.astype(np.int64)), shape=(size, size)
    )
    seconds["assembly"] = time.perf_counter() - start
    start = time.perf_counter()
    y, residual, seconds["factorisation"] = _solve_consistent(system, target, solver, index, cloud)
    seconds["solve"] = time.perf_counter() - start - seconds["factorisation"]
    start = time.perf_counter()
    coefficients, volumes = local.blocks.apply(index, weights, v0, y)
    scale = cloud.measure / volumes.sum()
    coefficients *= scale
    volumes *= scale
    _check_positive(volumes, kappa)
    corrected = ops.with_coefficients(coefficients, f"{ops.label}+corrected2", volumes=volumes)
    after = corrected.defect()
    seconds["apply"] = time.perf_counter() - start
    ratio = volumes / v0
    fields = {
        "constrained": int(np.count_nonzero(cloud.interior)),
        "nnz": int(system.nnz),
        "defect_after": interior_rms(after, volumes, cloud.interior),
        "residual": residual,
        "seconds": seconds,
        "volume_change": {
            "start": start_volumes if isinstance(start_volumes, str) else "given",
            "min_ratio": float(ratio.min()),
            "max_ratio": float(ratio.max()),
            "rms_relative_change": float(np.sqrt(np.mean((ratio - 1.0) ** 2))),
        },
        "start_coefficients": a0 * scale,
    }
    return corrected, fields


SHIFT = 1e-12
"""The diagonal shift of S, relative to its largest diagonal entry, in the factorisation
that preconditions conjugate gradients on S y = r (see :func:`_solve_consistent`)."""

REFINEMENT_RTOL = 1e-13
REFINEMENT_MAXITER = 100


def _solve_consistent(system: sp.csr_matrix, target: np.ndarray, solver: str, index, cloud):
    """(y, relative residual, seconds of the factorisation) of S y = r.

    S is only semi-definite when the dual constraints are dependent: with the boundary
    nodes on a circle (sphere) every rotation about its centre makes one combination of
    them vanish identically, for every (A, V) exact on P2, and r too. The system is then
    consistent, and any solution gives the same (A, V). So S + σI (σ = SHIFT · max S_kk)
    is factored, and conjugate gradients on S y = r preconditioned by that factor remove
    the shift's bias: the eigenvalues of the preconditioned system are λ / (λ + σ),
    clustered at 1 except for λ ≲ σ.
    """
    from scipy.sparse.linalg import LinearOperator, cg

    from .correction import _factored

    size = target.size
    if size == 0:
        return target, 0.0, 0.0
    start = time.perf_counter()
    diagonal = system.diagonal()
    shift = SHIFT * diagonal.max()
    for attempt in range(4):
        try:
            shifted = (system + sp.diags(np.full(size, shift))).tocsc()
            solve = _factored(shifted, solver)
            break
        except DegenerateNodesError as error:
            if attempt == 3:
                row = int(error.nodes[0]) if error.nodes else 0
                node = int(np.flatnonzero(index == row // (cloud.dim * (cloud.dim + 1)))[0])
                raise DegenerateNodesError(
                    "order-2 correction: the system of the dual constraints is not "
                    f"positive semi-definite (Cholesky pivot ≤ 0 near node {node}, shift "
                    f"{shift:.1e}); is hfac too small, or a node isolated?",
                    nodes=[node],
                    argument="cloud",
                ) from error
            shift *= 100.0
    seconds = time.perf_counter() - start

    def apply_factor(v):
        v = np.ascontiguousarray(v, dtype=np.float64)
        return solve(v.reshape(size, -1)).reshape(v.shape)

    null = _null_space(system, apply_factor, shift, cloud.dim)
    project = (lambda v: v - null @ (null.T @ v)) if null.shape[1] else (lambda v: v)
    target = project(target)
    preconditioner = LinearOperator(
        (size, size), matvec=lambda v: project(apply_factor(v)), dtype=np.float64
    )
    y, _ = cg(
        system,
        target,
        x0=preconditioner.matvec(target),
        M=preconditioner,
        rtol=REFINEMENT_RTOL,
        maxiter=REFINEMENT_MAXITER,
    )
    y = project(y)
    residual = float(np.linalg.norm(system @ y - target) / max(np.linalg.norm(target), 1e-300))
    return y, residual, seconds


NULL_PROBES = {2: 3, 3: 6}
"""How many directions inverse iteration probes for the null space of S (one rotation
in 2D and three in 3D make a combination of the dual constraints vanish)."""


def _null_space(system, apply_factor, shift: float, dim: int) -> np.ndarray:
    """An orthonormal basis (size, k) of the numerical null space of the semi-definite S:
    the Ritz vectors of three steps of block inverse iteration with (S + σI)⁻¹ whose Ritz
    values lie below 10⁻³ σ (an eigenvalue of S that small is lost to rounding anyway)."""
    size = system.shape[0]
    probes = min(NULL_PROBES[dim], size)
    block = np.random.default_rng(0).standard_normal((size, probes))
    for _ in range(3):
        block, _ = np.linalg.qr(apply_factor(block))
    values, vectors = np.linalg.eigh(block.T @ (system @ block))
    return block @ vectors[:, values < 1e-3 * shift]


def _check_positive(volumes: np.ndarray, kappa: float) -> None:
    bad = np.flatnonzero(volumes <= 0.0)
    if bad.size:
        node = int(bad[np.argmin(volumes[bad])])
        raise DegenerateNodesError(
            f"order-2 correction: {bad.size} corrected volume(s) are not positive; node "
            f"{node}: V = {volumes[node]:.3g}. Raise volume_weight (now {kappa:g}) so that "
            "the volumes change less, or start from other volumes (start_volumes)",
            nodes=bad,
            argument="volume_weight",
        )
