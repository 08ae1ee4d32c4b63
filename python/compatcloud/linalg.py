"""Sparse symmetric positive definite factorisations: the one place the library factors
a matrix (the diffusion solve K_II, the corrections' M Mᵀ and S).

``cholesky``: the core's supernodal Cholesky (faer, approximate minimum degree
ordering), L Lᵀ of the upper triangle; ``superlu``: SciPy's SuperLU in symmetric mode
(minimum degree on AᵀA + A), the baseline.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from . import _core
from .errors import InputError

__all__ = ["FACTORISATIONS", "factored"]

FACTORISATIONS = ("cholesky", "superlu")


def factored(matrix: sp.spmatrix, method: str = "cholesky") -> Callable[[np.ndarray], np.ndarray]:
    """A function solving ``matrix @ X = B`` (B of shape (n,) or (n, k)) with one
    factorisation ``method`` of the SPD ``matrix``, made once and reused for every B.

    A matrix that is not positive definite: DegenerateNodesError (cholesky, naming the
    row of the failed pivot) or RuntimeError (superlu, exactly singular).
    """
    if method not in FACTORISATIONS:
        raise InputError(
            f"unknown factorisation {method!r}; expected one of {', '.join(FACTORISATIONS)}",
            argument="solver",
        )
    system = sp.csc_matrix(matrix)
    if method == "superlu":
        lu = spla.splu(system, permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True})
        return lu.solve
    # the core reads CSC columns (of which it uses the upper triangle): sorted, unique
    # rows, which sum_duplicates makes sure of (a no-op on canonical matrices)
    system.sum_duplicates()
    factor = _core.SparseCholesky(
        system.indptr.astype(np.uint64), system.indices.astype(np.uint32), system.data
    )

    def solve(rhs: np.ndarray) -> np.ndarray:
        rhs = np.asarray(rhs, dtype=np.float64)
        if rhs.ndim == 1:
            return factor.solve(np.ascontiguousarray(rhs[:, None]))[:, 0]
        return factor.solve(np.ascontiguousarray(rhs))

    return solve
