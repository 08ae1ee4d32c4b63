"""Type stub of the Rust extension ``compatcloud._core`` (thin bindings of compatcloud-core).

Arrays are C-contiguous float64 unless stated; neighbour lists are CSR with uint64
offsets (N + 1,) and uint32 indices (nnz,). Errors arrive as
``compatcloud.errors.InputError`` or ``DegenerateNodesError``.
"""

from __future__ import annotations

from typing import Literal, final

import numpy as np
import numpy.typing as npt

_F64 = npt.NDArray[np.float64]
_Offsets = npt.NDArray[np.uint64]
_Indices = npt.NDArray[np.uint32]
_Bool = npt.NDArray[np.bool_]

__all__ = [
    "DEFAULT_MAX_CONDITION",
    "FAMILIES",
    "GRADIENTS",
    "KERNELS",
    "MovingState",
    "Operator",
    "QuadraticCorrection",
    "SparseCholesky",
    "SparseLu",
    "Stencil",
    "__version__",
    "brute_force_neighbours",
    "capped_move",
    "cloud_state",
    "defect_from_positions",
    "kernel_values",
    "neighbours",
    "taylor_green",
    "wall_distances",
]

DEFAULT_MAX_CONDITION: float
FAMILIES: dict[str, dict[str, int | str | None]]
"""Each gradient family's traits: ``exact_degree`` (1: linear fields, 0: constants,
None) and ``node_matrices`` (what it computes per node first, or None)."""
GRADIENTS: tuple[str, ...]
"""The gradient families the core defines, by name."""
KERNELS: tuple[str, ...]
"""The kernels the core defines, by name."""
__version__: str

def neighbours(points: _F64, radius: float, sort: bool = True) -> tuple[_Offsets, _Indices]:
    """All pairs with |x_i − x_j| < radius (strict; self included); rows sorted if ``sort``."""

def brute_force_neighbours(points: _F64, radius: float) -> tuple[_Offsets, _Indices]:
    """The O(N²) oracle of :func:`neighbours` (rows sorted)."""

def kernel_values(kernel: str, r: _F64, h: float, dim: int) -> tuple[_F64, _F64]:
    """(W(r), dW/dr)."""

@final
class Stencil:
    """The stencil of the nodal operators of one cloud: positions (N, d), symmetric
    neighbour lists (CSR, each row naming its node), the kernel of smoothing length h
    and, for every operator but the Shepard volumes, the nodal volumes (N,). Checked
    once, when made (InputError naming the argument, and the node where there is one):
    the positions and volumes are copied, the lists held and made read-only, and no
    call checks them again."""

    def __new__(
        cls,
        points: _F64,
        offsets: _Offsets,
        indices: _Indices,
        kernel: str,
        h: float,
        volumes: _F64 | None = None,
    ) -> Stencil: ...
    @property
    def n(self) -> int:
        """The number of nodes N."""
    def with_volumes(self, volumes: _F64) -> Stencil:
        """The same stencil with the volumes ``volumes`` (N,)."""
    def shepard_volumes(self) -> _F64:
        """V_i = 1/Σ_j W_ij (N,)."""
    def node_matrices(self, gradient: str, max_condition: float = ...) -> _F64 | None:
        """R1: B (N, d, d); MLS: G (N, d, d+1); None for sph, r0, adami."""
    def gradient_coefficients(self, gradient: str, node_matrices: _F64 | None = None) -> _F64:
        """A_ij (nnz, d), aligned with the CSR: V_i ∇_i f = Σ_j A_ij f_j."""
    def defect(self, surface: _F64, gradient: str, node_matrices: _F64 | None = None) -> _F64:
        """∇*_i 1 = (Γ_i − Σ_j A_ji)/V_i (N, d), matrix-free."""
    def correction_normal_matrix(self, coefficients: _F64) -> tuple[_Offsets, _Indices, _F64]:
        """M Mᵀ of the least-norm correction as N × N CSR (offsets, columns, values)."""
    def corrected_coefficients(self, coefficients: _F64, y: _F64) -> _F64:
        """A + ΔA (nnz, d) for the multipliers y (N, d)."""
    def local_correction(
        self,
        walls: tuple[_F64, _Bool],
        coefficients: _F64,
        degrees: tuple[int, str, tuple[int, int, int]],
        max_condition: float,
    ) -> tuple[_F64, _F64, npt.NDArray[np.uint8]]:
        """(trial, test, degree per node) for ``walls`` = (surface, constrained) and
        ``degrees`` = (row_degree, columns, column_degrees): the trial rows exact on
        P_row_degree, the test columns of the constrained nodes dual-exact on
        P_column_degrees[0] (columns="dual") or making the rows of K = Σ_d Âᵀ V⁻¹ A exact
        on P_k (columns="laplacian", column_degrees = (interior, wall, least)), each
        changed alone; the degree each column reached (0 where not constrained)."""
    def nodal_diffusion_matrix(
        self,
        trial: _F64,
        test: _F64,
        stabilisation: tuple[float, _Bool, tuple[int, int]],
        max_condition: float,
    ) -> tuple[_Offsets, _Indices, _F64, npt.NDArray[np.uint8]]:
        """The CSR (offsets, columns, values) of K = Σ_d Âᵀ V⁻¹ A + α H_s (N × N, rows
        sorted) for ``stabilisation`` = (α, boundary flags, fit_degrees), H_s the
        polynomial-fit stabilisation with fits of degree fit_degrees = (interior,
        boundary node), and the degree of every node's fit (0: no term)."""
    def quadratic_stencils(self, max_condition: float) -> tuple[_F64, _Bool]:
        """(g^d_ij (nnz, d), fitted (N,)): the quadratic MLS gradient stencils of the
        nodes whose kernel-weighted quadratic fit has a moment condition number ≤
        max_condition, zero rows elsewhere."""

@final
class Operator:
    """The operator whose ∇*1 is computed from positions alone: the kernel of smoothing
    length h, the gradient family, the volumes ("shepard", None: the same, or N
    positive volumes) and the bound on the condition number of the node matrices."""

    def __new__(
        cls,
        kernel: str,
        h: float,
        gradient: str,
        volumes: str | _F64 | None = None,
        max_condition: float = ...,
    ) -> Operator: ...

def defect_from_positions(points: _F64, surface: _F64, operator: Operator) -> _F64:
    """∇*1 (N, d) from positions: neighbours, volumes, node matrices, defect in one call."""

def cloud_state(points: _F64, surface: _F64, operator: Operator) -> tuple[_F64, _F64, float]:
    """(∇*1 (N, d), volumes (N,), smallest distance between two distinct nodes)."""

def wall_distances(points: _F64, facets: _F64, probe: float) -> _F64:
    """min(distance of each point to the facets (F, d, d), 2·probe): exact below 2·probe."""

def taylor_green(points: _F64, cells: int = 1) -> _F64:
    """The Taylor–Green field at points (N, 2) or (N, 3), k = cells·π (parallel; the
    formulas of compatcloud.motion.advect.taylor_green and taylor_green_3d)."""

def capped_move(
    points: _F64,
    proposal: tuple[_Bool, _F64, _F64],
    walls: tuple[_F64, _F64],
    rules: tuple[float, float, float, bool],
) -> tuple[_F64, _F64, tuple[float, int, int]]:
    """One capped, wall-respecting move for ``proposal`` = (movable, proposed
    displacements (N, d), local spacing (N,)), ``walls`` = (facets (F, d, d), the current
    wall-distance bounds (N,)) and ``rules`` = (max_move, min_gap, probe, parity): (new
    points, new wall distances, (max displacement, capped, held back))."""

@final
class QuadraticCorrection:
    """The local blocks of the order-2 correction of one cloud (quadratic MLS stencils
    g_i, projectors Π_i onto the null space of the row constraints), computed once.
    A node whose quadratic fit is singular: DegenerateNodesError naming every one."""

    def __new__(cls, stencil: Stencil, max_condition: float) -> QuadraticCorrection: ...
    def stencils(self) -> _F64:
        """g^d_ij (nnz, d): V_i g_i differentiates every quadratic exactly."""
    def stencil_norms(self) -> _F64:
        """‖g_i‖² in the kernel metric (N,)."""
    def system(self, index: _Indices, weights: _F64) -> tuple[_Offsets, _Indices, _F64]:
        """S of the dual constraints on the nodes with index < u32 max (CSR arrays)."""
    def row_system(self, index: _Indices) -> tuple[_Offsets, _Indices, _F64]:
        """T, one component's block of S without the volumes' term (CSR arrays, d + 1
        unknowns per constrained node)."""
    def apply(self, index: _Indices, weights: _F64, volumes: _F64, y: _F64) -> tuple[_F64, _F64]:
        """(corrected coefficients (nnz, d), corrected volumes (N,)) for the multipliers y."""

@final
class SparseLu:
    """The supernodal LU factors (faer; COLAMD column order, partial pivoting) of the
    square matrix whose CSC arrays these are."""

    def __new__(cls, offsets: _Offsets, indices: _Indices, values: _F64) -> SparseLu: ...
    def solve(self, rhs: _F64) -> _F64:
        """X (n, k) with A X = rhs (n, k)."""

@final
class SparseCholesky:
    """Supernodal Cholesky factor (faer; AMD or a given ordering) of a sparse symmetric positive
    definite matrix given by its CSC (= CSR, the matrix being symmetric) arrays; only
    the upper triangle is read. Not positive definite: DegenerateNodesError naming the
    row of the failed pivot."""

    def __new__(
        cls,
        offsets: _Offsets,
        indices: _Indices,
        values: _F64,
        ordering: Literal["amd", "metis"] | _Offsets | None = None,
    ) -> SparseCholesky:
        """``ordering``: "amd" (None: approximate minimum degree), "metis" (METIS's
        nested dissection) or the elimination order itself (row ordering[k] eliminated
        k-th), a permutation of the n rows."""
    @property
    def n(self) -> int: ...
    @property
    def factor_entries(self) -> int: ...
    def solve(self, rhs: _F64) -> _F64:
        """X (n, k) with A X = rhs (n, k)."""

@final
class MovingState:
    """Reusable neighbour lists (built at 2h + skin) for a cloud that moves a little."""

    def __new__(cls, surface: _F64, operator: Operator, skin: float = 0.0) -> MovingState: ...
    def evaluate(self, points: _F64) -> tuple[_F64, _F64, float]:
        """(∇*1 (N, d), volumes (N,), smallest distance between two distinct nodes)."""
    def rate(
        self,
        points: _F64,
        advection: tuple[_Bool, tuple[str, int], tuple[float, bool]],
        stage: tuple[_F64, float, float | None] | None = None,
    ) -> _F64:
        """dx/dt = v(y) − c on the movable nodes (0 elsewhere) for ``advection`` =
        (movable, (field, cells), (scale, by_speed)) at y = points + dt·offset for
        ``stage`` = (offset, dt, heun) (y = points without a stage), v the built-in field
        ("taylor_green", ``cells`` per unit length), c = scale·∇*1 (``by_speed``:
        scale·|v|·∇*1); with a heun weight w the increment w·(offset + dx/dt) in its
        place, RK2's Heun step for w = dt/2."""
    def rate_parts(
        self,
        points: _F64,
        advection: tuple[_Bool, tuple[str, int], tuple[float, bool]],
        stage: tuple[_F64, float, float | None] | None = None,
    ) -> tuple[_F64, _F64, _F64, _F64]:
        """(rate, ∇*1, volumes, c) at y: :meth:`rate` and what it is made of."""
    @property
    def builds(self) -> int:
        """How many times the neighbour lists were built."""
