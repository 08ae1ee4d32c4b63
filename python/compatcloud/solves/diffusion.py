"""The diffusion (Poisson) problem in nodal integration (theory §5).

Find u with u_i = u0_i on ∂C and, for every interior node i,

    Σ_k A_ki · ∇_k u = V_i s_i      (⇔ −∇*_i · ∇u = s_i).

With K = Σ_d (A^d)ᵀ diag(1/V) A^d (symmetric positive semi-definite) and the split into
interior nodes I and boundary nodes B, the interior unknowns solve the symmetric
positive definite system

    K_II u_I = V_I s_I − K_IB u0_B.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import ConvergenceError, DegenerateNodesError, InputError
from ..operators.kernels import kernel as kernel_values
from ..operators.nodal import Operators
from .linalg import factored
from .solvers import SOLVERS, resolve
from .stabilisation import (
    check_stabilisation,
    pair_laplacian,
    stabilisation_matrix,
    unique_pairs,
)

__all__ = [
    "CASES",
    "CASE_NAMES",
    "DEFAULT_CASES",
    "EXPRESSION_CASES",
    "SOLVERS",
    "ManufacturedCase",
    "cube_case",
    "default_case",
    "expression_case",
    "manufactured_case",
    "sine_case",
    "talk_case",
    "compact_laplacian",
    "diffusion_matrix",
    "fit_stabilisation_degrees",
    "fit_stabilisation_matrix",
    "solve_general",
    "solve_spd",
    "solve_diffusion",
]


class ManufacturedCase(NamedTuple):
    """A diffusion problem with a known solution: −Δu = s, u = exact on ∂Ω, in ``dim``
    dimensions (None: any)."""

    name: str
    source: Callable[[np.ndarray], np.ndarray]
    exact: Callable[[np.ndarray], np.ndarray]
    dim: int | None = None


def sine_case(waves) -> ManufacturedCase:
    """u = Π_k sin(w_k π x_k) and s = −Δu = π² (Σ_k w_k²) u, for the d wave numbers w.

    Smooth in every domain (disc, L-shape, ball too); Dirichlet data u0 = u on ∂C.
    Dimensionless: u and x in domain units, s in 1/length².
    """
    waves = np.asarray(waves, dtype=np.float64)
    if waves.ndim != 1 or waves.size not in (2, 3) or not np.all(np.isfinite(waves)):
        raise InputError(
            f"waves must be 2 or 3 finite wave numbers, got {waves.tolist()}", argument="waves"
        )
    wavenumbers = np.pi * waves
    factor = float(wavenumbers @ wavenumbers)

    def exact(points: np.ndarray) -> np.ndarray:
        if points.shape[1] != waves.size:
            raise InputError(
                f"this case is {waves.size}D, the points are {points.shape[1]}D",
                argument="points",
            )
        return np.prod(np.sin(points * wavenumbers), axis=1)

    def source(points: np.ndarray) -> np.ndarray:
        return factor * exact(points)

    name = "".join(f"sin({w:g}π{x})" for w, x in zip(waves, "xyz")).replace("(1π", "(π")
    return ManufacturedCase(name, source, exact, int(waves.size))


def talk_case() -> ManufacturedCase:
    """The talk's case: s = 20π² sin(2πx) sin(4πy), u = sin(2πx) sin(4πy)."""
    return sine_case((2, 4))


def cube_case() -> ManufacturedCase:
    """The 3D case: u = sin(πx) sin(2πy) sin(πz), s = 6π² u.

    The talk's wave numbers halved (and a third factor in z): its shortest wavelength is
    1 (the talk's is 1/2), so the n = 14 … 28 affordable in 3D put 14 … 28 spacings on
    it, as n = 28 … 56 do for the talk's case in 2D.
    """
    return sine_case((1, 2, 1))


CASES: dict[str, Callable[[], ManufacturedCase]] = {"talk": talk_case, "cube": cube_case}
"""The manufactured cases of one dimension by name: ``talk`` (2D) and ``cube`` (3D)."""

EXPRESSION_CASES: dict[str, dict[int, str]] = {
    "exp": {2: "exp(x + y)", 3: "exp(x + y + z)"},
    "cosh": {2: "cosh(x)*cosh(2*y)", 3: "cosh(x)*cosh(2*y)*cosh(z)"},
    "quadratic": {2: "x**2 + y**2", 3: "x**2 + y**2 + z**2"},
    "cubic": {2: "x**3 - 2*x*y**2 + y**3", 3: "x**3 - 2*x*y*z + y**3 - z**2*x"},
    "quartic": {2: "x**4 + x**2*y**2 - 2*y**4 + x*y", 3: "x**4 + y**2*z**2 - 2*z**4 + x*y"},
    "expsin": {2: "exp(x)*sin(y)", 3: "exp(x)*sin(y)*cos(z)"},
}
"""Smooth manufactured solutions whose second derivatives do not oscillate, by name, in
each dimension: their truncation errors do not change sign and cancel as the talk's
does, so they show the order a method really has. Any other solution can be given as
an expression (:func:`expression_case`)."""

DEFAULT_CASES = {2: "talk", 3: "cube"}
"""The name of the project's manufactured case in each dimension."""


def default_case(dim: int) -> ManufacturedCase:
    """The project's manufactured case in ``dim`` dimensions: :func:`talk_case` (2D) or
    :func:`cube_case` (3D)."""
    if dim not in DEFAULT_CASES:
        raise InputError(f"no manufactured case in {dim} dimensions", argument="dim")
    return CASES[DEFAULT_CASES[dim]]()


CASE_NAMES = tuple(CASES) + tuple(EXPRESSION_CASES)
"""Every case name :func:`manufactured_case` knows."""

_VARIABLES = ("x", "y", "z")


def expression_case(expression: str, dim: int | None = None) -> ManufacturedCase:
    """The manufactured case of the exact solution ``expression``, a formula in x, y
    (and z) in SymPy's syntax (``exp``, ``sin``, ``cosh``, ``**``, …): s = −Δu, derived
    symbolically and evaluated with NumPy.

    ``dim``: the dimension it is meant for (None: 3 if it names z, else any). InputError
    for a formula SymPy cannot read, one with other variables, or one that names z for
    a 2D cloud, or one that calls a function SymPy does not define.
    """
    import sympy

    symbols = sympy.symbols(_VARIABLES, real=True)
    names = dict(zip(_VARIABLES, symbols))
    try:
        u = sympy.sympify(expression, locals=names)
    except (sympy.SympifyError, SyntaxError, TypeError) as error:
        raise InputError(
            f"cannot read the case {expression!r} as a formula in x, y, z ({type(error).__name__})",
            argument="case",
        ) from None
    if not isinstance(u, sympy.Expr):
        raise InputError(f"the case {expression!r} is not a formula", argument="case")
    unknown = sorted(str(v) for v in u.free_symbols if v not in symbols)
    if unknown:
        raise InputError(
            f"the case {expression!r} names {', '.join(unknown)}; a solution is a "
            "function of x, y (and z)",
            argument="case",
        )
    undefined = sorted({str(f.func) for f in u.atoms(sympy.core.function.AppliedUndef)})
    if undefined:
        raise InputError(
            f"the case {expression!r} calls {', '.join(undefined)}, which is not a function "
            "SymPy knows (exp, sin, cos, tan, sinh, cosh, tanh, log, sqrt, ...)",
            argument="case",
        )
    needs = 3 if symbols[2] in u.free_symbols else None
    if dim is not None and needs is not None and needs > dim:
        raise InputError(f"the case {expression!r} names z, the cloud is {dim}D", argument="case")
    # the Laplacian over x, y and z serves every dimension: a 2D formula has no z
    source = -sum(sympy.diff(u, v, 2) for v in symbols)
    exact_f = sympy.lambdify(symbols, u, "numpy")
    source_f = sympy.lambdify(symbols, sympy.simplify(source), "numpy")

    def evaluate(function, points: np.ndarray) -> np.ndarray:
        points = np.asarray(points, dtype=np.float64)
        columns = [points[:, k] for k in range(points.shape[1])]
        columns += [np.zeros(points.shape[0])] * (3 - points.shape[1])
        values = np.asarray(function(*columns), dtype=np.float64)
        return np.array(np.broadcast_to(values, (points.shape[0],)))

    return ManufacturedCase(
        str(u), lambda p: evaluate(source_f, p), lambda p: evaluate(exact_f, p), dim or needs
    )


def manufactured_case(name: str | None, dim: int) -> ManufacturedCase:
    """The case ``name`` for a ``dim``-D cloud: a name of :data:`CASES` or of
    :data:`EXPRESSION_CASES`, or a formula of the exact solution
    (:func:`expression_case`); None: :func:`default_case`. InputError for a formula that
    cannot be read or a case of another dimension."""
    if name is None:
        return default_case(dim)
    if name in EXPRESSION_CASES:
        if dim not in EXPRESSION_CASES[name]:
            raise InputError(f"no {name} case in {dim} dimensions", argument="case")
        case = expression_case(EXPRESSION_CASES[name][dim], dim)
        return case._replace(name=f"{name}: {case.name}")
    if name not in CASES:
        return expression_case(name, dim)
    case = CASES[name]()
    if case.dim is not None and case.dim != dim:
        raise InputError(
            f"the {name} case ({case.name}) is {case.dim}D, the domain is {dim}D", argument="case"
        )
    return case


def diffusion_matrix(ops: Operators, stabilisation: float | None = None) -> sp.csr_matrix:
    """K = Σ_d (Â^d)ᵀ diag(1/V) A^d + α H (N×N CSR).

    Â = A unless the operators carry a test gradient (the local corrections,
    :mod:`compatcloud.corrections.local`): then K is not symmetric, is assembled in the core node by
    node, and H is the quadratic-fit stabilisation (:func:`fit_stabilisation_matrix`),
    which has K's pattern; otherwise K is symmetric positive semi-definite and H is the
    pair stabilisation (:func:`compatcloud.solves.stabilisation.stabilisation_matrix`).
    ``stabilisation`` α ≥ 0; None (default): the operators' own (``ops.stabilisation``:
    0 for plain operators, the local corrections' for theirs); 0 is the plain nodal
    Laplacian.
    """
    alpha = check_stabilisation(ops.stabilisation if stabilisation is None else stabilisation)
    if ops.petrov_galerkin:
        return _nodal_matrix(ops, ops.test_coefficients, alpha)[0]
    inverse_volumes = sp.diags(1.0 / ops.volumes)
    k = sum(a.T @ (inverse_volumes @ a) for a in ops.A)
    if alpha > 0.0:
        k = k + alpha * stabilisation_matrix(ops)
    return sp.csr_matrix(k)


FIT_CONDITION = 1e12
"""The largest condition number of a node's moment matrix in the fit stabilisation."""

FIT_DEGREES = (3, 2)
"""The degrees (interior node, boundary node) of the least-squares fits of the fit
stabilisation. Cubic fits at the interior nodes make E_s vanish on cubics there, so that
the stabilisation does not limit the order that the local order-2 correction's rows of K
reach (exact on quartics away from the walls); quadratic fits at the boundary nodes,
whose one-sided supports carry no well-conditioned cubic."""


def _nodal_matrix(ops: Operators, test: np.ndarray, alpha: float):
    cloud = ops.cloud
    try:
        offsets, columns, values, degrees = ops.stencil.nodal_diffusion_matrix(
            ops.coefficients, test, (alpha, cloud.boundary, FIT_DEGREES), FIT_CONDITION
        )
    except DegenerateNodesError as error:
        raise DegenerateNodesError(
            f"{error} — raise hfac (now {ops.hfac:g}) or solve without stabilisation",
            nodes=error.nodes,
            argument="hfac",
        ) from None
    n = cloud.n_nodes
    matrix = sp.csr_matrix(
        (values, columns.astype(np.int64), offsets.astype(np.int64)), shape=(n, n)
    )
    return matrix, degrees


def fit_stabilisation_matrix(ops: Operators) -> sp.csr_matrix:
    """H_s = ∇²E_s (N×N CSR, symmetric positive semi-definite), the polynomial-fit
    stabilisation of the local corrections' solves:

        E_s(u) = ½ Σ_i c_i Σ_j ω_ij (u_j − q_i(x_j))²,   c_i = V_i / (h² Σ_j ω_ij),

    with q_i the kernel-weighted (ω_ij = W_ij / W(0)) least-squares fit of u over the
    support of node i, of degree 3 at an interior node and 2 at a boundary node
    (FIT_DEGREES), lowered to 2 where the cubic moment matrix is worse conditioned than
    FIT_CONDITION. E_s vanishes on quadratics, so K + α H_s passes every patch test K
    passes, and on cubics but for the boundary nodes' terms; on a node-scale oscillation
    it is of the order of the Dirichlet energy, which lifts the spurious low modes of a
    non-symmetric K. A boundary node whose support carries no quadratic fit (a corner or
    a support in one face of an adapted cloud) adds no term
    (:func:`fit_stabilisation_degrees`); an interior node without one is a
    DegenerateNodesError. Its pattern is that of the nodal Laplacian (two nodes of one
    support)."""
    zero = np.zeros_like(ops.coefficients)
    return _nodal_matrix(ops, zero, 1.0)[0]


def fit_stabilisation_degrees(ops: Operators) -> np.ndarray:
    """The degree of each node's fit in :func:`fit_stabilisation_matrix` (N, uint8): 3 or
    2, and 0 at a boundary node that adds no term."""
    zero = np.zeros_like(ops.coefficients)
    return _nodal_matrix(ops, zero, 1.0)[1]


def solve_spd(
    matrix: sp.spmatrix,
    rhs: np.ndarray,
    solver: str = "auto",
    rtol: float = 1e-10,
    maxiter: int | None = None,
    dim: int = 2,
) -> np.ndarray:
    """Solves the symmetric positive definite system ``matrix @ x = rhs``.

    ``solver``: a solver of the system "spd" (:mod:`compatcloud.solves.solvers`); ``dim``: the
    space dimension of the cloud the matrix comes from, which sets where ``auto`` changes
    from cholesky to cg (:data:`~compatcloud.solves.solvers.AUTO_DIRECT_LIMITS`). ``rtol`` and
    ``maxiter`` apply to cg, which raises ConvergenceError (with the relative residual
    reached) when it stops short.
    """
    n = matrix.shape[0]
    solver = resolve(solver, "spd", n, dim)
    if n == 0:
        return np.zeros(0)
    if solver == "cg":
        solution = _amg_cg(sp.csr_matrix(matrix), rhs, rtol, maxiter)
    else:
        solution = factored(matrix, solver)(rhs)
    return _finite_solution(solution)


def _finite_solution(solution: np.ndarray) -> np.ndarray:
    if not np.all(np.isfinite(solution)):
        raise ConvergenceError("the linear solve produced non-finite values (singular K_II?)")
    return solution


def compact_laplacian(ops: Operators) -> sp.csr_matrix:
    """L = Σ_{i<j} w_ij (e_i − e_j)(e_i − e_j)ᵀ with w_ij = V_i V_j |W′(r_ij)| / r_ij
    (N×N CSR, symmetric positive semi-definite, L1 = 0): the pair (Brookshaw) Laplacian
    of the operators' supports. It is not consistent on an irregular cloud, but its
    pattern is the neighbour graph (a third of K's entries in 2D, a fifth in 3D) and it
    is spectrally close to K: on the square, the disc, the cube and the ball the
    eigenvalues of L_II⁻¹ K_II of the local corrections have real parts within a factor
    12–50 of each other and imaginary parts below 0.3. Its multigrid preconditions the
    Krylov solve of a non-symmetric K_II (:func:`solve_general`)."""
    i, j, _, distance = unique_pairs(ops)
    _, slope = kernel_values(ops.kernel, distance, ops.h, ops.cloud.dim)
    weight = ops.volumes[i] * ops.volumes[j] * np.abs(slope) / distance
    return pair_laplacian(i, j, weight, ops.cloud.n_nodes)


def solve_general(
    matrix: sp.spmatrix,
    rhs: np.ndarray,
    solver: str = "auto",
    rtol: float = 1e-10,
    maxiter: int | None = None,
    dim: int = 2,
    preconditioner: sp.spmatrix | None = None,
) -> np.ndarray:
    """Solves the non-symmetric system ``matrix @ x = rhs`` (the K_II of operators with a
    test gradient).

    ``solver``: ``superlu`` (SciPy's sparse LU, minimum degree on AᵀA + A, diagonal
    pivots), ``direct`` (the same), ``gmres`` (restarted GMRES, right-preconditioned by
    one multigrid V-cycle) or ``auto`` (superlu up to
    :data:`~compatcloud.solves.solvers.GENERAL_DIRECT_LIMITS` of dim unknowns, gmres beyond);
    cholesky and cg need a symmetric matrix (InputError).
    ``preconditioner``: a symmetric positive definite matrix spectrally close to
    ``matrix`` whose smoothed-aggregation multigrid preconditions gmres (the
    :func:`compact_laplacian` of the operators on the same unknowns, which
    :func:`solve_diffusion` passes: GMRES steps independent of N); None: classical
    (Ruge–Stüben) multigrid of ``matrix`` itself, whose steps grow with N. ``rtol`` and
    ``maxiter`` (restart cycles of 50 steps) apply to gmres, which raises
    ConvergenceError (with the relative residual reached) when it stops short.
    """
    n = matrix.shape[0]
    solver = resolve(solver, "general", n, dim)
    if n == 0:
        return np.zeros(0)
    if solver == "gmres":
        solution, _ = _amg_gmres(sp.csr_matrix(matrix), rhs, rtol, maxiter, preconditioner)
        return _finite_solution(solution)
    system = sp.csc_matrix(matrix)
    try:
        # K_II is structurally symmetric with a dominant diagonal: the symmetric mode
        # keeps the fill-reducing order of AᵀA + A and pivots on the diagonal unless an
        # entry is ten times larger (SuperLU's default threshold 1 pivots off it and,
        # at 4·10⁴ unknowns, took minutes instead of seconds)
        lu = spla.splu(
            system,
            permc_spec="MMD_AT_PLUS_A",
            diag_pivot_thresh=0.1,
            options={"SymmetricMode": True},
        )
    except RuntimeError as error:  # SuperLU: "Factor is exactly singular"
        raise ConvergenceError(
            f"SuperLU cannot factor the {n} × {n} matrix ({error}): it is singular"
        ) from None
    return _finite_solution(lu.solve(rhs))


def _amg_gmres(
    matrix: sp.csr_matrix,
    rhs: np.ndarray,
    rtol: float,
    maxiter: int | None,
    preconditioner: sp.spmatrix | None = None,
) -> tuple[np.ndarray, int]:
    """(x, GMRES steps taken) for matrix @ x = rhs (see :func:`solve_general`)."""
    import pyamg

    if preconditioner is None:
        hierarchy = pyamg.ruge_stuben_solver(matrix)
    else:
        hierarchy = pyamg.smoothed_aggregation_solver(
            sp.csr_matrix(preconditioner), symmetry="symmetric", smooth=SA_SMOOTH
        )
    steps = [0]

    def count(_residual) -> None:
        steps[0] += 1

    solution, info = spla.gmres(
        matrix,
        rhs,
        rtol=rtol,
        restart=50,
        maxiter=maxiter or 40,
        M=hierarchy.aspreconditioner(cycle="V"),
        callback=count,
        callback_type="pr_norm",
    )
    residual = float(np.linalg.norm(rhs - matrix @ solution) / max(np.linalg.norm(rhs), 1e-300))
    if info != 0:
        raise ConvergenceError(
            f"gmres stopped after {info} iterations at relative residual {residual:.3e} "
            f"(rtol {rtol:g})",
            residual=residual,
        )
    return solution, steps[0]


# Jacobi-smoothed prolongation weighted row by row (Gershgorin): pyamg's default weight
# divides by a spectral radius estimated from an unseeded np.random start vector, which
# made the solution differ in its last bits from run to run
SA_SMOOTH = ("jacobi", {"omega": 4.0 / 3.0, "weighting": "local"})


def _amg_cg(matrix: sp.csr_matrix, rhs: np.ndarray, rtol: float, maxiter: int | None):
    import pyamg

    hierarchy = pyamg.smoothed_aggregation_solver(matrix, symmetry="symmetric", smooth=SA_SMOOTH)
    preconditioner = hierarchy.aspreconditioner(cycle="V")
    solution, info = spla.cg(matrix, rhs, rtol=rtol, maxiter=maxiter or 1000, M=preconditioner)
    residual = float(np.linalg.norm(rhs - matrix @ solution) / max(np.linalg.norm(rhs), 1e-300))
    if info != 0:
        raise ConvergenceError(
            f"cg stopped after {info} iterations at relative residual {residual:.3e} "
            f"(rtol {rtol:g})",
            residual=residual,
        )
    return solution


def _nodal(values, ops: Operators, argument: str) -> np.ndarray:
    if callable(values):
        values = values(ops.cloud.points)
    values = np.asarray(values, dtype=np.float64)
    if values.shape != (ops.cloud.n_nodes,):
        raise InputError(
            f"{argument} must have shape ({ops.cloud.n_nodes},) or be a callable of the "
            f"points returning that, got {values.shape}",
            argument=argument,
        )
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        raise InputError(
            f"{argument}[{bad[0]}] is {values[bad[0]]}: values must be finite",
            argument=argument,
            node=int(bad[0]),
        )
    return values


def solve_diffusion(
    ops: Operators,
    source,
    dirichlet,
    *,
    solver: str = "auto",
    rtol: float = 1e-10,
    matrix: sp.spmatrix | None = None,
    stabilisation: float | None = None,
) -> np.ndarray:
    """The nodal solution u (N,) of the diffusion problem with the operators ``ops``.

    ``source`` s and ``dirichlet`` u0: arrays of N nodal values or callables of the
    (N, d) points; only the boundary values of u0 are used. ``stabilisation`` α: solve
    with K + α H (see :func:`diffusion_matrix`; None: the operators' own α, which the
    local corrections set). ``matrix``: that matrix if already assembled (then
    ``stabilisation`` must be left out). ``solver``: one of
    :data:`~compatcloud.solves.solvers.SOLVERS`; operators with a test gradient (a non-symmetric
    K) are solved by :func:`solve_general`. Returns u with u = u0 on ∂C.
    """
    resolve(solver, "general" if ops.petrov_galerkin else "spd", 0, ops.cloud.dim)  # checked
    s = _nodal(source, ops, "source")
    u0 = _nodal(dirichlet, ops, "dirichlet")
    if matrix is not None and stabilisation is not None and check_stabilisation(stabilisation):
        raise InputError(
            "give either matrix (already stabilised if need be) or stabilisation, not both",
            argument="stabilisation",
        )
    k = diffusion_matrix(ops, stabilisation) if matrix is None else sp.csr_matrix(matrix)
    interior = np.flatnonzero(ops.cloud.interior)
    boundary = np.flatnonzero(ops.cloud.boundary)
    k_ii = k[interior][:, interior]
    k_ib = k[interior][:, boundary]
    rhs = ops.volumes[interior] * s[interior] - k_ib @ u0[boundary]
    _check_coupled(k_ii, interior, ops)
    u = u0.copy()
    try:
        if ops.petrov_galerkin:
            u[interior] = _solve_petrov_galerkin(ops, k_ii, rhs, solver, rtol, interior)
        else:
            u[interior] = solve_spd(k_ii, rhs, solver=solver, rtol=rtol, dim=ops.cloud.dim)
    except DegenerateNodesError as error:  # rows of K_II: the cloud's nodes instead
        nodes = interior[np.asarray(error.nodes, dtype=np.int64)]
        raise DegenerateNodesError(
            f"K_II is not numerically positive definite (Cholesky pivot ≤ 0 at node "
            f"{int(nodes[0])}); are its supports too small (hfac = {ops.hfac:g}, "
            f"h = {ops.h:.3g}) or its nodes crowded?",
            nodes=nodes,
            argument="hfac",
        ) from None
    return u


def _solve_petrov_galerkin(ops, k_ii, rhs, solver, rtol, interior) -> np.ndarray:
    """solve_general on K_II, gmres preconditioned by the compact Laplacian's L_II."""
    dim = ops.cloud.dim
    solver = resolve(solver, "general", interior.size, dim)
    preconditioner = None
    if solver == "gmres":
        preconditioner = compact_laplacian(ops)[interior][:, interior]
    return solve_general(
        k_ii, rhs, solver=solver, rtol=rtol, dim=dim, preconditioner=preconditioner
    )


def _check_coupled(k_ii: sp.spmatrix, interior: np.ndarray, ops: Operators) -> None:
    """DegenerateNodesError naming the interior nodes whose row of K_II is zero (no
    neighbour within the support): K_II is then singular."""
    empty = np.flatnonzero(np.asarray(abs(k_ii).sum(axis=1)).ravel() == 0.0)
    if empty.size:
        nodes = interior[empty]
        raise DegenerateNodesError(
            f"{nodes.size} interior node(s) are coupled to no other node: their row of "
            f"K_II is zero (node {int(nodes[0])} has "
            f"{int(ops.neighbours.counts()[nodes[0]]) - 1} neighbour(s) within the "
            f"support 2h = {2 * ops.h:.3g}); raise hfac (now {ops.hfac:g})",
            nodes=nodes,
            argument="hfac",
        )


def fitted_order(h, values, floor=0.0) -> float:
    """The slope p of log(values) ≈ p log(h) + c (least squares) over the values above
    ``floor`` (a number or one per value: their noise floor, below which a value is
    rounding and has no slope), NaN with fewer than 2 such values."""
    h = np.asarray(h, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    keep = (h > 0) & (values > np.asarray(floor, dtype=np.float64)) & np.isfinite(values)
    if keep.sum() < 2:
        return math.nan
    return float(np.polyfit(np.log(h[keep]), np.log(values[keep]), 1)[0])
