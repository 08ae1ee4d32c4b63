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
Σ_i ‖ΔA_i‖²_{Ω⁻¹} + κ ‖g_i‖²_{Ω⁻¹} ΔV_i² that meets the dual constraints solves one
sparse symmetric positive definite system S y = r of d (d + 1) unknowns per interior
node (``rust/core/src/corrections/order2.rs``). κ (``volume_weight``) weighs a relative
change of a volume against a relative change of its row.

The constraints are homogeneous in (A, V) at interior nodes, so (A, V) can be scaled by
any factor without changing a diffusion solution: the corrected pair is scaled so that
Σ V = |Ω| (the volumes integrate 1 exactly).
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from .. import _core
from ..errors import ConvergenceError, DegenerateNodesError, InputError, check_choice
from ..operators.nodal import Operators, check_volumes, uniform_volumes, voronoi_volumes
from ..operators.norms import interior_rms
from ..solves.linalg import factored
from ..solves.solvers import resolve

__all__ = [
    "DEFAULT_VOLUME_WEIGHT",
    "START_VOLUMES",
    "QuadraticCorrection",
    "quadratic_correction",
]

DEFAULT_VOLUME_WEIGHT = 1e3
"""κ: changing V_i by a fraction ε costs κ ε² ‖V_i g_i‖², as much as changing the row
A_i by a fraction ε √κ."""

START_VOLUMES = ("voronoi", "uniform", "operators")
"""The volumes V⁰ the correction starts from: ``voronoi`` (:func:`voronoi_volumes`, the
default), ``uniform`` (:func:`uniform_volumes`: |Ω| shared out with weight 1/2 on
boundary nodes) or ``operators`` (the operators' own volumes). Shepard volumes of
boundary nodes are 2–4 times their share of |Ω| (half their support lies outside the
domain); started from them, the least change drives the volumes of the first interior
layer negative on the unit square and the disc (measured at n = 24 … 68). Voronoi and
uniform volumes give the boundary nodes their share; Voronoi cells also follow the
local spacing, which uniformly random clouds need."""

MIN_VOLUME_RATIO = 0.1
"""A corrected volume below this fraction of its start raises κ tenfold and solves
again, up to MAX_VOLUME_WEIGHT."""

MAX_VOLUME_WEIGHT = 1e5
"""The largest κ tried. Beyond it the volumes hardly change and the dual constraints are
met through large changes of the rows: on uniformly random clouds the quadratic patch
test then loses digits (10⁻⁸ at κ = 10⁶)."""

MAX_CONDITION = 1e12
"""The largest condition number accepted for a node's quadratic moment matrix (monomials
of (x_j − x_i)/h, kernel weights)."""


class QuadraticCorrection:
    """The local blocks of the order-2 correction on ``ops``'s cloud and neighbour lists
    (the quadratic stencils g_i and projectors Π_i, computed once in the core)."""

    def __init__(self, ops: Operators):
        nb = ops.neighbours
        self.ops = ops
        try:
            self.blocks = _core.QuadraticCorrection(ops.stencil, MAX_CONDITION)
        except DegenerateNodesError as error:
            raise DegenerateNodesError(
                f"{error} — raise hfac (now {ops.hfac:g}) so that every support holds a "
                "quadratic fit, or add nodes near them",
                nodes=error.nodes,
                argument="hfac",
            ) from None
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
        check_choice(
            start_volumes, START_VOLUMES, "start_volumes", also=" or an array of N volumes"
        )
        return {
            "voronoi": voronoi_volumes,
            "uniform": uniform_volumes,
            "operators": lambda cloud: ops.volumes,
        }[start_volumes](ops.cloud)
    return check_volumes(start_volumes, ops.cloud.n_nodes)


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
    solver: str = "auto",
    volume_weight: float = DEFAULT_VOLUME_WEIGHT,
    start_volumes="voronoi",
):
    """(corrected Operators, report fields) of the order-2 correction of ``ops``.

    κ starts at ``volume_weight`` and is raised tenfold, up to MAX_VOLUME_WEIGHT, while
    a corrected volume falls below MIN_VOLUME_RATIO of its start. The corrected operators
    carry the corrected volumes (``volume_kind`` "given"). Called by
    :func:`compatcloud.correct` with ``order=2``, which builds the report.
    """
    solver = resolve(solver, "correction2", dim=ops.cloud.dim)
    kappa = _check_volume_weight(volume_weight)
    cloud = ops.cloud
    seconds = dict.fromkeys(("volumes", "assembly", "factorisation", "solve", "apply"), 0.0)
    start = time.perf_counter()
    v0 = _start_volumes(ops, start_volumes)
    seconds["volumes"] = time.perf_counter() - start
    start = time.perf_counter()
    local = QuadraticCorrection(ops)
    index = _constraint_index(cloud)
    a0 = local.start(v0)
    target = local.residual(a0, v0, index)
    seconds["assembly"] += time.perf_counter() - start
    tried, factors = [], {}
    while True:
        tried.append(kappa)
        solution = _solve_with(local, index, v0, target, kappa, solver, seconds, factors)
        coefficients, volumes, account = solution
        ratio = volumes / v0
        if ratio.min() >= MIN_VOLUME_RATIO or kappa * 10.0 > MAX_VOLUME_WEIGHT:
            break
        kappa *= 10.0
    _check_positive(volumes, kappa)
    start = time.perf_counter()
    corrected = ops.with_coefficients(coefficients, f"{ops.label}+corrected2", volumes=volumes)
    after = corrected.defect()
    seconds["apply"] += time.perf_counter() - start
    fields = {
        "solver": solver,
        "constrained": int(np.count_nonzero(cloud.interior)),
        "nnz": account["nnz"],
        "iterations": account["iterations"],
        "defect_after": interior_rms(after, volumes, cloud.interior),
        "residual": account["residual"],
        "seconds": seconds,
        "volume_change": {
            "start": start_volumes if isinstance(start_volumes, str) else "given",
            "volume_weights": tried,
            "min_ratio": float(ratio.min()),
            "max_ratio": float(ratio.max()),
            "rms_relative_change": float(np.sqrt(np.mean((ratio - 1.0) ** 2))),
        },
        "start_coefficients": a0 * (cloud.measure / v0.sum()),
    }
    return corrected, fields


def _solve_with(local, index, v0, target, kappa: float, solver: str, seconds: dict, factors):
    """(coefficients, volumes scaled to Σ V = |Ω|, the solve's account) of the correction
    with volume weight κ; adds its stages to ``seconds``. The account: the relative
    residual, the nonzeros of the matrix factored and the conjugate-gradient steps.
    ``factors``: a dict keeping what does not depend on κ (T's factor) between calls."""
    cloud = local.ops.cloud
    weights = (1.0 + kappa) * local.blocks.stencil_norms()
    if solver == "pcg":
        y, account = _solve_iteratively(local, index, weights, target, seconds, factors)
    else:
        start = time.perf_counter()
        system = _csr(local.blocks.system(index, weights), target.size)
        seconds["assembly"] += time.perf_counter() - start
        start = time.perf_counter()
        y, account, factorisation = _solve_consistent(system, target, solver, index, cloud)
        seconds["factorisation"] += factorisation
        seconds["solve"] += time.perf_counter() - start - factorisation
    start = time.perf_counter()
    coefficients, volumes = local.blocks.apply(index, weights, v0, y)
    scale = cloud.measure / volumes.sum()
    seconds["apply"] += time.perf_counter() - start
    return coefficients * scale, volumes * scale, account


def _csr(arrays, size: int) -> sp.csr_matrix:
    indptr, columns, values = arrays
    return sp.csr_matrix(
        (values, columns.astype(np.int64), indptr.astype(np.int64)), shape=(size, size)
    )


SHIFT = 1e-12
"""The diagonal shift of a factored matrix, relative to its largest diagonal entry: the
factor of S + σI (or of T + σI) preconditions conjugate gradients on the semi-definite
S y = r (see :func:`_solve_consistent` and :func:`_solve_iteratively`)."""

REFINEMENT_RTOL = 1e-13
REFINEMENT_MAXITER = 30

PCG_RTOL = 1e-12
"""The relative residual ‖S y − r‖ / ‖r‖ at which ``solver="pcg"`` stops."""

PCG_ACCEPT = 1e-9
"""The largest relative residual ``solver="pcg"`` accepts when rounding stops it before
PCG_RTOL (measured: 10⁻¹² … 10⁻¹¹); above it, a ConvergenceError."""

PCG_CHECK_EVERY = 10
"""``solver="pcg"`` recomputes the residual S y − r from y every this many steps (and
whenever the recurrence says it has converged); between, it follows the recurrence."""

NULL_BELOW = 1e-13
"""An eigenvalue of Zᵀ S Z below NULL_BELOW · max T_kk is S's null space (rounding: the
null directions come out near 10⁻¹⁶ of T, the others above 10⁻⁸ at κ = 10⁵)."""

PCG_MAXITER = 2000
"""The most conjugate-gradient steps of ``solver="pcg"`` (measured, h = 1.3 dx, Halton
interior: the unit cube takes 15 at n = 10, 41 at n = 16, 88 at n = 20 and 137 at
n = 24; the ball 175 at n = 24)."""


DEFLATE = 1e-8
"""The preconditioner of ``solver="pcg"`` treats T's eigenvectors of eigenvalue below
DEFLATE · max T_kk exactly (through S itself): T's null space, and the nearly null
directions whose amplification by (T + σI)⁻¹ would drown the iteration in rounding."""

PCG_PATIENCE = 50
"""``solver="pcg"`` stops when this many steps in a row have not lowered the residual."""


def _factor_shifted(system: sp.csr_matrix, solver: str, index, cloud, per_node: int):
    """(solve, σ) of the factor of ``system`` + σI, σ = SHIFT · its largest diagonal
    entry, raised a hundredfold (three times at most) while a pivot fails;
    ``per_node`` unknowns per constrained node name the node of a failed pivot."""
    shift = SHIFT * system.diagonal().max()
    identity = sp.identity(system.shape[0], format="csr")
    for attempt in range(4):
        try:
            return factored((system + shift * identity).tocsc(), solver), shift
        except DegenerateNodesError as error:
            if attempt == 3:
                row = int(error.nodes[0]) if error.nodes else 0
                node = int(np.flatnonzero(index == row // per_node)[0])
                raise DegenerateNodesError(
                    "order-2 correction: the system of the dual constraints is not "
                    f"positive semi-definite (Cholesky pivot ≤ 0 near node {node}, shift "
                    f"{shift:.1e}); is hfac too small, or a node isolated?",
                    nodes=[node],
                    argument="cloud",
                ) from error
            shift *= 100.0
    raise AssertionError("unreachable")


def _as_solver(solve, size: int):
    def apply_factor(v):
        v = np.ascontiguousarray(v, dtype=np.float64)
        return solve(v.reshape(size, -1)).reshape(v.shape)

    return apply_factor


def _solve_consistent(system: sp.csr_matrix, target: np.ndarray, solver: str, index, cloud):
    """(y, account, seconds of the factorisation) of S y = r by a factorisation of S.

    S is only semi-definite when the dual constraints are dependent: with the boundary
    nodes on a circle (sphere) every rotation about its centre makes one combination of
    them vanish identically, for every (A, V) exact on P2, and r too. The system is then
    consistent, and any solution gives the same (A, V). So S + σI (σ = SHIFT · max S_kk)
    is factored, and conjugate gradients on S y = r preconditioned by that factor remove
    the shift's bias: the eigenvalues of the preconditioned system are λ / (λ + σ),
    clustered at 1 except for λ ≲ σ.
    """

    size = target.size
    if size == 0:
        return target, _account(0.0, system.nnz, 0), 0.0
    start = time.perf_counter()
    dim = cloud.dim
    solve, shift = _factor_shifted(system, solver, index, cloud, dim * (dim + 1))
    seconds = time.perf_counter() - start
    apply_factor = _as_solver(solve, size)
    null = _null_space(system, apply_factor, shift, NULL_PROBES[dim])
    project = (lambda v: v - null @ (null.T @ v)) if null.shape[1] else (lambda v: v)
    target = project(target)
    y, steps = _pcg(
        system.__matmul__,
        target,
        lambda v: project(apply_factor(v)),
        REFINEMENT_RTOL,
        REFINEMENT_MAXITER,
    )
    residual = float(np.linalg.norm(system @ y - target) / max(np.linalg.norm(target), 1e-300))
    return y, _account(residual, system.nnz, steps), seconds


def _account(residual: float, nnz: int, steps: int) -> dict:
    return {"residual": residual, "nnz": int(nnz), "iterations": int(steps)}


def _solve_iteratively(local, index, weights, target: np.ndarray, seconds: dict, factors):
    """(y, account) of S y = r by preconditioned conjugate gradients, S never assembled.

    S y is the change of the dual constraints that the multipliers' change of (A, V)
    makes: J (ΔA(y), ΔV(y)), with ``apply`` giving the change and ``residual`` mapping it.
    Structure: S = I_d ⊗ T + J_V ω⁻¹ J_Vᵀ, where T (d + 1 unknowns per node, the rows'
    part of one component) is the same for every component and J_V ω⁻¹ J_Vᵀ, the
    volumes' part, is small against it (ω carries the factor 1 + κ) except on T's null
    space. The preconditioner is therefore M = (T + σI)⁻¹ for each component on the
    complement of T's near-null space Z (eigenvalues below DEFLATE · max T_kk: the dual
    combinations only the volumes can meet, d + 1 per component on a disc or a ball and
    none on a square or a cube, and on irregular clouds a few nearly null ones), plus
    Z (Zᵀ S Z)⁺ Zᵀ on Z. T's factor has d² times fewer entries than S's would
    (3 unknowns per node in 2D, 4 in 3D, instead of 6 and 12), and no S is stored:
    this is the order-2 correction at the 3D sizes whose S does not fit in memory.
    """
    cloud = local.ops.cloud
    dim, size = cloud.dim, target.size
    if size == 0:
        return target, _account(0.0, 0, 0)
    if not factors:
        start = time.perf_counter()
        factors["rows"] = _csr(local.blocks.row_system(index), size // dim)
        seconds["assembly"] += time.perf_counter() - start
        start = time.perf_counter()
        factors["solve"] = _factor_shifted(factors["rows"], "cholesky", index, cloud, dim + 1)
        seconds["factorisation"] += time.perf_counter() - start
    rows, (solve, shift) = factors["rows"], factors["solve"]
    start = time.perf_counter()
    zero_coefficients = np.zeros((local.ops.neighbours.nnz, dim))
    zero_volumes = np.zeros(cloud.n_nodes)
    offset = local.residual(zero_coefficients, zero_volumes, index)

    def apply(y):
        change = local.blocks.apply(index, weights, zero_volumes, np.ascontiguousarray(y))
        return offset - local.residual(*change, index)

    apply_rows = _as_solver(solve, rows.shape[0])
    precondition, null = _component_preconditioner(rows, apply_rows, shift, apply, dim, factors)
    target = target - null @ (null.T @ target)
    y, steps = _pcg(
        apply, target, precondition, PCG_RTOL, PCG_MAXITER, PCG_PATIENCE, PCG_CHECK_EVERY
    )
    # the residual in S's range: S's null directions (the rotations, found at rounding)
    # change no coefficient, and what S y holds along them is the rounding of that basis
    left = apply(y) - target
    left = left - null @ (null.T @ left)
    residual = float(np.linalg.norm(left) / max(np.linalg.norm(target), 1e-300))
    seconds["solve"] += time.perf_counter() - start
    if residual > PCG_ACCEPT:
        raise ConvergenceError(
            f"order-2 correction: conjugate gradients stopped at relative residual "
            f"{residual:.1e} after {steps} steps (PCG_MAXITER = {PCG_MAXITER}); "
            "solver='cholesky' factors S directly where it fits in memory"
        )
    return y, _account(residual, rows.nnz, steps)


def _component_preconditioner(rows, solve_rows, shift: float, apply, dim: int, factors):
    """(M, null): the preconditioner of :func:`_solve_iteratively` and an orthonormal
    basis of S's null space (inside span Z: S z = 0 needs T z = 0 and J_Vᵀ z = 0).
    T's near-null space is kept in ``factors`` for the next κ."""
    per = dim + 1
    m = rows.shape[0] // per

    def columns(v):  # (m (d + 1), d): one column per component, in T's order
        return v.reshape(m, dim, per).transpose(1, 0, 2).reshape(dim, -1).T

    def vector(c):
        return c.T.reshape(dim, m, per).transpose(1, 0, 2).reshape(-1)

    largest = rows.diagonal().max()
    if "deflated" not in factors:
        factors["deflated"] = _null_space(rows, solve_rows, shift, 2 * per, DEFLATE * largest)
    z = factors["deflated"]
    k = z.shape[1]
    lifted = np.zeros((z.shape[0] * dim, dim * k))  # Z: z_j in component c, column c k + j
    for c in range(dim):
        for j in range(k):
            block = np.zeros((z.shape[0], dim))
            block[:, c] = z[:, j]
            lifted[:, c * k + j] = vector(block)
    products = np.column_stack([apply(column) for column in lifted.T]) if k else lifted
    coarse = lifted.T @ products
    values, vectors = np.linalg.eigh(0.5 * (coarse + coarse.T))
    # S's null directions are T's too, at rounding (10⁻¹⁶ of T); the kept ones carry at
    # least the volumes' part, which shrinks only as 1/(1 + κ)
    keep = values > NULL_BELOW * largest
    pseudo = (vectors[:, keep] / values[keep]) @ vectors[:, keep].T
    null = lifted @ vectors[:, ~keep]

    def precondition(r):
        c = columns(r)
        c = c - z @ (z.T @ c)
        s = solve_rows(c)
        s = s - z @ (z.T @ s)
        return vector(s) + lifted @ (pseudo @ (lifted.T @ r))

    return precondition, null


def _pcg(
    apply,
    target: np.ndarray,
    precondition,
    rtol: float,
    maxiter: int,
    patience: int = 3,
    check_every: int = 1,
):
    """(the iterate of least residual, steps) of conjugate gradients on
    apply(y) = target preconditioned by ``precondition``, from y = precondition(target).

    The residual's norm is recomputed from y every ``check_every`` steps and whenever
    the recurrence's falls below ``rtol``; between, the recurrence's is used. Stops at
    relative residual ``rtol``, after ``maxiter`` steps, or when ``patience`` steps in a
    row have not lowered it (rounding; conjugate gradients lower the energy norm of the
    error at every step, the residual not always)."""
    scale = max(np.linalg.norm(target), 1e-300)
    y = precondition(target)
    r = target - apply(y)
    best, best_norm, stalled = y, np.linalg.norm(r) / scale, 0
    z = precondition(r)
    p, rz = z, r @ z
    steps = 0
    while steps < maxiter and best_norm > rtol and stalled < patience and rz > 0:
        steps += 1
        q = apply(p)
        alpha = rz / (p @ q)
        y = y + alpha * p
        r = r - alpha * q
        norm = np.linalg.norm(r) / scale
        if steps % check_every == 0 or norm <= rtol:
            norm = np.linalg.norm(target - apply(y)) / scale
        if norm < best_norm:
            best, best_norm, stalled = y, norm, 0
        else:
            stalled += 1
        z = precondition(r)
        rz, rz_old = r @ z, rz
        p = z + (rz / rz_old) * p
    return best, steps


NULL_PROBES = {2: 3, 3: 6}
"""How many directions inverse iteration probes for the null space of S (one rotation
in 2D and three in 3D make a combination of the dual constraints vanish)."""


def _null_space(
    system, apply_factor, shift: float, probes: int, below: float | None = None
) -> np.ndarray:
    """An orthonormal basis (size, k) of the numerical null space of the semi-definite
    ``system``: the Ritz vectors of three steps of block inverse iteration with
    (system + σI)⁻¹ whose Ritz values lie below ``below`` (10⁻³ σ by default: an
    eigenvalue that small is lost to rounding anyway). ``probes`` directions are tried,
    doubled while all of them fall below."""
    below = 1e-3 * shift if below is None else below
    size = system.shape[0]
    while True:
        probes = min(probes, size)
        block = np.random.default_rng(0).standard_normal((size, probes))
        for _ in range(3):
            block, _ = np.linalg.qr(apply_factor(block))
        values, vectors = np.linalg.eigh(block.T @ (system @ block))
        null = values < below
        if not null.all() or probes == size:
            return block @ vectors[:, null]
        probes *= 2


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
