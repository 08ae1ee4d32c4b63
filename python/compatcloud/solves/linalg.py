"""Sparse symmetric positive definite factorisations: the one place the library factors
a matrix (the diffusion solve K_II, the corrections' M Mᵀ and S).

``cholesky``: the core's supernodal Cholesky (faer), L Lᵀ of the upper triangle, with
an approximate-minimum-degree or nested-dissection (METIS) elimination order;
``superlu``: SciPy's SuperLU in symmetric mode (minimum degree on AᵀA + A), the
baseline.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .. import _core
from ..errors import ConvergenceError, check_choice
from .solvers import REGISTRY

__all__ = ["FACTORISATIONS", "METIS_FROM", "ORDERINGS", "factored"]

FACTORISATIONS = tuple(name for name, s in REGISTRY.items() if s.direct and name != "direct")
"""The factorisations :func:`factored` makes: the direct solvers of
:data:`compatcloud.solves.solvers.REGISTRY` (cholesky, superlu)."""

ORDERINGS = ("auto", "amd", "metis")
"""Elimination orders of the core's Cholesky: ``amd`` (approximate minimum degree),
``metis`` (METIS's nested dissection: fewer factor entries than AMD on large systems,
for an ordering that takes longer; the figures are in the benchmarks' README),
``auto``: metis from METIS_FROM unknowns, amd below."""

METIS_FROM = 200_000


def factored(
    matrix: sp.spmatrix, method: str = "cholesky", ordering: str = "auto"
) -> Callable[[np.ndarray], np.ndarray]:
    """A function solving ``matrix @ X = B`` (B of shape (n,) or (n, k)) with one
    factorisation ``method`` of the SPD ``matrix``, made once and reused for every B.
    ``ordering``: the Cholesky's elimination order (see ORDERINGS).

    A matrix that is not positive definite: DegenerateNodesError (cholesky, naming the
    row of the failed pivot) or ConvergenceError (superlu, exactly singular).
    """
    check_choice(method, FACTORISATIONS, "solver", what="factorisation")
    check_choice(ordering, ORDERINGS, "ordering")
    if method == "superlu":
        system = sp.csc_matrix(matrix)
        try:
            lu = spla.splu(system, permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True})
        except RuntimeError as error:  # SuperLU: "Factor is exactly singular"
            raise ConvergenceError(
                f"SuperLU cannot factor the {system.shape[0]} × {system.shape[0]} matrix "
                f"({error}): it is singular"
            ) from None
        return lu.solve
    # the core reads CSC columns (of which it uses the upper triangle): sorted, unique
    # rows, which sum_duplicates makes sure of (a no-op on canonical matrices). The
    # matrix being symmetric, the arrays of its CSR are those of its CSC: no conversion
    compressed = sp.issparse(matrix) and matrix.format in ("csr", "csc")
    system = matrix if compressed else sp.csc_matrix(matrix)
    system.sum_duplicates()
    if ordering == "auto":
        ordering = "metis" if system.shape[0] >= METIS_FROM else "amd"
    factor = _core.SparseCholesky(
        system.indptr.astype(np.uint64), system.indices.astype(np.uint32), system.data, ordering
    )

    def solve(rhs: np.ndarray) -> np.ndarray:
        rhs = np.asarray(rhs, dtype=np.float64)
        if rhs.ndim == 1:
            return factor.solve(np.ascontiguousarray(rhs[:, None]))[:, 0]
        return factor.solve(np.ascontiguousarray(rhs))

    return solve
