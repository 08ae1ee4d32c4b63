"""The pair stabilisation of the nodal Laplacian.

Nodal integration evaluates gradients at the nodes only. Once a support holds many nodes
(as after adaptation, which crowds the bulk of a 3D cloud), the nodal Laplacian
K = Σ_d (A^d)ᵀ V⁻¹ A^d hardly sees fields that oscillate on the scale of the node
spacing: its lowest eigenvalues fall towards zero and the solve picks such modes up.
The stabilisation adds the energy of what the nodal gradients miss, pair by pair:

    E_s(u) = ½ Σ_i Σ_j c_ij ( u_j − u_i − ½ (g_i u + g_j u) · x_ij )²,
    c_ij = V_i V_j W(|x_ij|) / |x_ij|²,   x_ij = x_j − x_i,

over the pairs j ≠ i of each support, with g_i u the quadratic MLS gradient at node i
(the operators' own gradient V_i⁻¹ Σ_j A_ij u_j at the nodes without a quadratic fit),
and the diffusion matrix becomes K + α H, H = ∇²E_s (symmetric positive semi-definite).

The bracket is the trapezoidal rule's error along the pair. It vanishes for every linear
u, and for every quadratic u on pairs whose two nodes have a quadratic fit, so H u = 0
there and K + α H passes every patch test K passes; for a smooth u it is O(|x_ij|³).
For a node-scale oscillation it is the oscillation itself, and E_s is then comparable to
the Dirichlet energy ∫|∇u|² (Σ_j V_j W(x_ij) ≈ 1), which lifts those modes to the
continuum's eigenvalues.

H = 2 Σ_{i<j} c_ij r_ijᵀ r_ij with r_ij = (e_j − e_i) − ½ Σ_d x_ij,d (G^d_i + G^d_j),
G^d the matrix of the d-th gradient component. It is assembled without the pair rows:

    H = L − ½ (M Ĝ + Ĝᵀ Mᵀ) + ¼ Ĝᵀ Q Ĝ,   Ĝ = [G¹; …; G^d] (dN × N),

with the pair-weighted matrices (every one on the neighbour pattern)
L = Σ 2c (e_j − e_i)(e_j − e_i)ᵀ, M = [M¹ … M^d], M^d = Σ 2c x_d (e_j − e_i)(e_i + e_j)ᵀ,
and Q^{de} = Σ 2c x_d x_e (e_i + e_j)(e_i + e_j)ᵀ, the sums over the pairs i < j.
H couples nodes up to three support radii apart (K: two).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp

from ..errors import InputError
from ..operators.kernels import kernel as kernel_values
from ..operators.nodal import ADAPTED_STABILISATION, Operators

__all__ = [
    "ADAPTED_STABILISATION",
    "QUADRATIC_FIT_CONDITION",
    "check_stabilisation",
    "stabilisation_matrix",
]


QUADRATIC_FIT_CONDITION = 1e10
"""The largest condition number of a node's quadratic moment matrix (monomials of
(x_j − x_i)/h, kernel weights) for its quadratic MLS gradient; worse-conditioned nodes
use the operators' gradient."""


def check_stabilisation(alpha) -> float:
    """α as a float; InputError unless it is finite and ≥ 0."""
    try:
        value = float(alpha)
    except (TypeError, ValueError):
        raise InputError(
            f"stabilisation must be a number ≥ 0, got {alpha!r}", argument="stabilisation"
        ) from None
    if not math.isfinite(value) or value < 0.0:
        raise InputError(
            f"stabilisation must be finite and ≥ 0, got {value}", argument="stabilisation"
        )
    return value


def pair_gradients(ops: Operators) -> tuple[list[sp.csr_matrix], np.ndarray]:
    """The gradient matrices G^d (N×N CSR, d of them) of the stabilisation and the nodes
    (N, bool) where they are the quadratic MLS gradient; elsewhere they are V⁻¹ A^d."""
    nb, cloud = ops.neighbours, ops.cloud
    stencils, fitted = ops.stencil.quadratic_stencils(QUADRATIC_FIT_CONDITION)
    indptr, indices = nb.scipy_index_arrays()
    n = cloud.n_nodes
    rows = np.repeat(np.arange(n), nb.counts())
    own = ~fitted[rows]
    gradients = []
    for d, a in enumerate(ops.A):
        values = np.where(own, a.data / ops.volumes[rows], stencils[:, d])
        gradients.append(sp.csr_matrix((values, indices, indptr), shape=(n, n)))
    return gradients, fitted


def _pair_entries(i, j, ii, ij, ji, jj, row_shift: int = 0, column_shift: int = 0):
    """(values, rows, columns) of Σ_p [[ii, ij], [ji, jj]]_p on the rows and columns
    (i_p, j_p), shifted to a block of a larger matrix."""
    values = np.concatenate([ii, ij, ji, jj])
    rows = np.concatenate([i, i, j, j]) + row_shift
    columns = np.concatenate([i, j, i, j]) + column_shift
    return values, rows, columns


def _matrix(entries, shape) -> sp.csr_matrix:
    """The CSR matrix of one or more (values, rows, columns), duplicates summed."""
    values, rows, columns = (np.concatenate(part) for part in zip(*entries))
    return sp.csr_matrix((values, (rows, columns)), shape=shape)


def unique_pairs(ops: Operators):
    """(i, j, x_j − x_i, |x_j − x_i|) of every neighbour pair i < j of ``ops``."""
    nb, points = ops.neighbours, ops.cloud.points
    rows = np.repeat(np.arange(ops.cloud.n_nodes), nb.counts())
    columns = nb.indices.astype(np.int64)
    upper = rows < columns
    i, j = rows[upper], columns[upper]
    x = points[j] - points[i]
    return i, j, x, np.sqrt(np.einsum("pd,pd->p", x, x))


def pair_laplacian(i, j, weight, n: int) -> sp.csr_matrix:
    """Σ_p w_p (e_i − e_j)(e_i − e_j)ᵀ over the pairs (i_p, j_p) (N×N CSR)."""
    return _matrix([_pair_entries(i, j, weight, -weight, -weight, weight)], (n, n))


def stabilisation_matrix(ops: Operators) -> sp.csr_matrix:
    """H = ∇²E_s (N×N CSR, symmetric positive semi-definite) of the module's formula, on
    the cloud, kernel, h and volumes of ``ops``."""
    n, dim = ops.cloud.n_nodes, ops.cloud.dim
    i, j, x, distance = unique_pairs(ops)
    w, _ = kernel_values(ops.kernel, distance, ops.h, dim)
    weight = 2.0 * ops.volumes[i] * ops.volumes[j] * w / distance**2
    gradients, _ = pair_gradients(ops)
    stacked = sp.vstack(gradients, format="csr")
    laplacian = pair_laplacian(i, j, weight, n)
    mixed = _matrix(
        [
            _pair_entries(i, j, -wx, -wx, wx, wx, column_shift=d * n)
            for d in range(dim)
            for wx in [weight * x[:, d]]
        ],
        (n, dim * n),
    )
    quadratic = _matrix(
        [
            _pair_entries(i, j, wxx, wxx, wxx, wxx, d * n, e * n)
            for d in range(dim)
            for e in range(dim)
            for wxx in [weight * x[:, d] * x[:, e]]
        ],
        (dim * n, dim * n),
    )
    mixed_gradient = mixed @ stacked
    gradient_energy = stacked.T.tocsr() @ (quadratic @ stacked)
    h = laplacian - 0.5 * (mixed_gradient + mixed_gradient.T) + 0.25 * gradient_energy
    return sp.csr_matrix(h)
