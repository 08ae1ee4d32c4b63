"""Fixed-radius neighbour lists (kd-tree in the Rust core).

The pairs are those with |x_i − x_j| < radius, strictly, with |x_i − x_j|² evaluated as
Σ_k (x_i,k − x_j,k)²: every node is its own neighbour, duplicates are neighbours of each
other, a pair exactly at the radius is not a pair, and the relation is symmetric.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.sparse as sp

from .. import _core
from ..errors import InputError

__all__ = ["Neighbours", "neighbours"]


class Neighbours(NamedTuple):
    """CSR neighbour lists: the neighbours of node i are ``indices[offsets[i]:offsets[i+1]]``.

    ``offsets`` is uint64 of length N + 1, ``indices`` uint32 of length nnz.
    """

    offsets: np.ndarray
    indices: np.ndarray

    @property
    def n_nodes(self) -> int:
        return self.offsets.shape[0] - 1

    @property
    def nnz(self) -> int:
        """Number of stored (directed) pairs, self pairs included."""
        return self.indices.shape[0]

    def counts(self) -> np.ndarray:
        """Number of neighbours of each node (itself included)."""
        return np.diff(self.offsets).astype(np.int64)

    def row(self, i: int) -> np.ndarray:
        """The neighbours of node i."""
        return self.indices[self.offsets[i] : self.offsets[i + 1]]

    def scipy_index_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(indptr, indices) in the signed dtype scipy.sparse uses, for building matrices."""
        dtype = np.int32 if self.nnz < 2**31 - 1 else np.int64
        return self.offsets.astype(dtype), self.indices.astype(dtype)

    def pattern(self) -> sp.csr_matrix:
        """The adjacency pattern as an N×N CSR matrix of ones."""
        indptr, indices = self.scipy_index_arrays()
        n = self.n_nodes
        return sp.csr_matrix((np.ones(self.nnz), indices, indptr), shape=(n, n))


def neighbours(points, radius: float) -> Neighbours:
    """All neighbour lists of ``points`` (N, d), d = 2 or 3, within ``radius``; rows sorted."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    if points.ndim != 2:
        raise InputError(f"points must have shape (N, d), got {points.shape}", argument="points")
    offsets, indices = _core.neighbours(points, float(radius))
    return Neighbours(offsets, indices)
