"""Type stub of the Rust extension ``compatcloud._core`` (thin bindings of compatcloud-core).

Arrays are C-contiguous float64 unless stated; neighbour lists are CSR with uint64
offsets (N + 1,) and uint32 indices (nnz,). Errors arrive as
``compatcloud.errors.InputError`` or ``DegenerateNodesError``.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]
Offsets = npt.NDArray[np.uint64]
Indices = npt.NDArray[np.uint32]

DEFAULT_MAX_CONDITION: float
__version__: str

def neighbours(points: F64, radius: float, sort: bool = True) -> tuple[Offsets, Indices]:
    """All pairs with |x_i − x_j| < radius (strict; self included); rows sorted if ``sort``."""

def brute_force_neighbours(points: F64, radius: float) -> tuple[Offsets, Indices]:
    """The O(N²) oracle of :func:`neighbours` (rows sorted)."""

def kernel_values(kernel: str, r: F64, h: float, dim: int) -> tuple[F64, F64]:
    """(W(r), dW/dr)."""

def shepard_volumes(points: F64, offsets: Offsets, indices: Indices, kernel: str, h: float) -> F64:
    """V_i = 1/Σ_j W_ij (N,)."""

def node_matrices(
    points: F64,
    offsets: Offsets,
    indices: Indices,
    kernel: str,
    h: float,
    volumes: F64,
    gradient: str,
    max_condition: float = ...,
) -> F64 | None:
    """R1: B (N, d, d); MLS: G (N, d, d+1); None for sph, r0, adami."""

def gradient_coefficients(
    points: F64,
    offsets: Offsets,
    indices: Indices,
    kernel: str,
    h: float,
    volumes: F64,
    gradient: str,
    node_matrices: F64 | None = None,
) -> F64:
    """A_ij (nnz, d), aligned with the CSR: V_i ∇_i f = Σ_j A_ij f_j."""

def defect(
    points: F64,
    offsets: Offsets,
    indices: Indices,
    kernel: str,
    h: float,
    volumes: F64,
    surface: F64,
    gradient: str,
    node_matrices: F64 | None = None,
) -> F64:
    """∇*1 (N, d), matrix-free."""

def defect_from_positions(
    points: F64,
    surface: F64,
    kernel: str,
    h: float,
    gradient: str,
    volumes: str | F64 | None = None,
    max_condition: float = ...,
) -> F64:
    """∇*1 (N, d) from positions: neighbours, volumes, node matrices, defect in one call."""

def correction_normal_matrix(
    points: F64, offsets: Offsets, indices: Indices, coefficients: F64, volumes: F64
) -> tuple[Offsets, Indices, F64]:
    """M Mᵀ of the least-norm correction as N × N CSR (offsets, columns, values)."""

def corrected_coefficients(
    points: F64, offsets: Offsets, indices: Indices, coefficients: F64, volumes: F64, y: F64
) -> F64:
    """A + ΔA (nnz, d) for the multipliers y (N, d)."""

def cloud_state(
    points: F64,
    surface: F64,
    kernel: str,
    h: float,
    gradient: str,
    volumes: str | F64 | None = None,
    max_condition: float = ...,
) -> tuple[F64, F64, float]:
    """(∇*1 (N, d), volumes (N,), smallest distance between two distinct nodes)."""

def wall_distances(points: F64, facets: F64, probe: float) -> F64:
    """min(distance of each point to the facets (F, d, d), probe)."""

def capped_move(
    points: F64,
    movable: npt.NDArray[np.bool_],
    proposed: F64,
    spacing: F64,
    facets: F64,
    wall_distance: F64,
    max_move: float,
    min_gap: float,
    probe: float,
    parity: bool = False,
) -> tuple[F64, F64, tuple[float, int, int]]:
    """(new points, new wall distances, (max displacement, capped, held back))."""

class MovingState:
    """Reusable neighbour lists (built at 2h + skin) for a cloud that moves a little."""

    def __init__(
        self,
        surface: F64,
        kernel: str,
        h: float,
        gradient: str,
        volumes: str | F64 | None = None,
        skin: float = 0.0,
        max_condition: float = ...,
    ) -> None: ...
    def evaluate(self, points: F64) -> tuple[F64, F64, float]:
        """(∇*1 (N, d), volumes (N,), smallest distance between two distinct nodes)."""
    @property
    def builds(self) -> int:
        """How many times the neighbour lists were built."""
