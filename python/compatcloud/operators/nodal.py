"""Meshless gradient operators, their duals and the compatibility defect (theory §3, §4).

``operators(cloud, gradient="r1")`` returns an :class:`Operators` object that computes
what is asked of it, when it is asked, once: the neighbour lists, the nodal volumes, the
R1 renormalisation B_i (R1 only) or the MLS moments (MLS only), the sparse matrices A^k
of V_i ∇_i f = Σ_j A_ij f_j (only when a matrix is needed), and the defect ∇*1
(matrix-free unless the matrices already exist).

Gradient families, with ∇W_ij = ∇W(x_i − x_j):

* ``"sph"``:   ∇_i f = Σ_j V_j f_j ∇W_ij — not exact for linear fields;
* ``"r0"``:    ∇_i f = Σ_j V_j (f_j − f_i) ∇W_ij — exact for constants only;
* ``"r1"``:    ∇_i f = Σ_j V_j (f_j − f_i) B_i ∇W_ij, B_i⁻¹ = Σ_j V_j ∇W_ij ⊗ (x_j − x_i)
  — exact for linear fields (the renormalised SPH gradient);
* ``"mls"``:   the gradient of the linear moving-least-squares fit at x_i with weights
  W_ij (diffuse derivative) — exact for linear fields;
* ``"adami"``: ∇_i f = (1/V_i) Σ_j (V_i² + V_j²) f_j ∇W_ij (Adami et al. 2013), whose
  dual of 1 is the background-pressure force.

The dual gradient is V_i ∇*_i f = Σ_j (−A_ji + δ_ij Γ_i) f_j, so that the discrete
integration by parts ∮ f ∇·v + v·∇*f = ∮_∂ f v holds exactly; its value on the constant,
∇*_i 1 = (Γ_i − Σ_j A_ji)/V_i, is the compatibility defect.

Operators may carry a second, test gradient Â (the local corrections,
:func:`compatcloud.correct` with ``local=True``; theory §10): the weak form then tests
with Â and differentiates with A, its diffusion matrix is K = Σ_d (Â^d)ᵀ V⁻¹ A^d, and
the dual, the dual divergence and the defect are those of Â, the divergence that the
weak form integrates by parts against.
"""

from __future__ import annotations

import time
import warnings
from functools import cached_property

import numpy as np
import scipy.sparse as sp

from .. import _core
from ..errors import InputError, check_choice
from ..geometry.cloud import Cloud
from .kernels import DEFAULT_KERNEL, check_kernel
from .neighbours import Neighbours
from .norms import interior_rms

__all__ = [
    "ADAPTED_STABILISATION",
    "GRADIENTS",
    "VOLUMES",
    "Operators",
    "operators",
    "uniform_volumes",
    "voronoi_volumes",
    "defect",
]

GRADIENTS: tuple[str, ...] = tuple(_core.GRADIENTS)
"""The gradient families, by name (case-insensitive): sph, r0, r1, mls, adami, as the
core defines them."""

LINEARLY_EXACT: tuple[str, ...] = tuple(
    name for name, traits in _core.FAMILIES.items() if traits["exact_degree"] == 1
)
"""The families with ∇x = I (R1, MLS), from the core's definitions."""

NODE_MATRICES: dict[str, str] = {
    name: traits["node_matrices"]
    for name, traits in _core.FAMILIES.items()
    if traits["node_matrices"] is not None
}
"""What each family that needs one computes at every node first (R1: B_i, MLS: the
moment matrices), from the core's definitions."""

VOLUMES = ("shepard", "uniform")
"""The nodal volume quadratures, by name (or pass an array)."""

DEFAULT_HFAC = 1.3

ADAPTED_STABILISATION = 1.0
"""α of the pair stabilisation with which the operators of an adapted cloud
(:attr:`Cloud.adapted <compatcloud.geometry.cloud.Cloud>`) solve by default: adapted clouds need
it (docs/orders.md); the error hardly changes between α = 0.5 and 2."""
DEFAULT_MAX_CONDITION = _core.DEFAULT_MAX_CONDITION


def check_gradient(name: str) -> str:
    """The lower-case gradient name, or InputError listing the valid ones."""
    lowered = str(name).lower()
    if lowered not in GRADIENTS:
        check_choice(name, GRADIENTS, "gradient")
    return lowered


def check_hfac(hfac: float) -> float:
    """hfac as a positive finite float, or InputError."""
    value = float(hfac)
    if not np.isfinite(value) or value <= 0.0:
        raise InputError(f"hfac must be positive and finite, got {hfac}", argument="hfac")
    return value


def check_kernel_pair(entry, label: str, argument: str) -> tuple[str, float]:
    """A (kernel, hfac) pair as (checked kernel name, checked hfac), or InputError naming
    it as ``label`` (e.g. "kernels[1]") for ``argument``."""
    try:
        name, hfac = entry
        return check_kernel(name), check_hfac(hfac)
    except (TypeError, ValueError, InputError) as error:
        detail = error if isinstance(error, InputError) else "not a (kernel, hfac) pair"
        raise InputError(f"{label} = {entry!r}: {detail}", argument=argument) from None


def _check_support_fits(cloud: Cloud, hfac: float, h: float) -> None:
    """A warning, before any work, when the support radius 2h exceeds half the cloud's
    diameter: a node's support then holds a large part of the cloud (all of it from the
    middle) and the operators are hardly local, which is what a mistyped hfac (or dx)
    gives. (A cloud of coincident nodes, of diameter 0, is left to the degenerate-node
    checks.)"""
    diameter = float(np.linalg.norm(cloud.points.max(axis=0) - cloud.points.min(axis=0)))
    if 0.0 < diameter < 4.0 * h:
        warnings.warn(
            f"hfac = {hfac:g} makes the support radius 2h = {2.0 * h:.3g} larger than half "
            f"the cloud's diameter ({diameter / 2:.3g}; dx = {cloud.dx:.3g}): a support holds "
            "most of the cloud and the operators are hardly local; hfac is h/dx, "
            "typically 1–2",
            stacklevel=3,
        )


def _finite(values: np.ndarray, argument: str) -> np.ndarray:
    """``values`` unchanged, or InputError naming the first node with a NaN or an ∞."""
    bad = ~np.isfinite(values)
    if bad.any():
        node = int(np.flatnonzero(bad.reshape(len(values), -1).any(axis=1))[0])
        raise InputError(
            f"{argument} at node {node} is {values[node].tolist()}: values must be finite",
            argument=argument,
            node=node,
        )
    return values


def uniform_volumes(cloud: Cloud) -> np.ndarray:
    """V_i = |Ω| w_i / Σ_k w_k with w = 1 on interior and 1/2 on boundary nodes.

    Independent of the node positions; a boundary node stands for half a cell (the
    trapezoidal weight on a flat boundary). Units: length^d.
    """
    weights = np.where(cloud.boundary, 0.5, 1.0)
    return cloud.measure * weights / weights.sum()


def voronoi_volumes(cloud: Cloud) -> np.ndarray:
    """V_i = |cell_i| for interior nodes, the volume of the Voronoi cell of x_i among all
    nodes; the boundary nodes share the rest of |Ω| in proportion to |Γ_i|.

    Position-dependent but free of the kernel: on a lattice with boundary nodes on the
    walls, an interior cell is dx^d and a boundary node gets the half cell between it and
    the first layer (the trapezoidal weight). An interior cell that is unbounded (an
    interior node on the convex hull of the cloud) gets the mean of the bounded ones.
    InputError when the interior cells cover more than |Ω| (interior nodes outside the
    boundary). Units: length^d.

    A bounded cell is the union of the pyramids from x_i over its faces: the face shared
    with x_j lies in the bisecting plane, at |x_j − x_i|/2 from x_i, so
    |cell_i| = Σ_faces |face| |x_j − x_i| / (2d), summed over all faces at once.
    """
    from scipy.spatial import QhullError, Voronoi

    interior = np.flatnonzero(cloud.interior)
    volumes = np.full(cloud.n_nodes, np.nan)
    if interior.size:
        try:
            diagram = Voronoi(cloud.points)
        except QhullError as error:
            raise InputError(
                f"no Voronoi diagram of the points ({str(error).splitlines()[0]})",
                argument="points",
            ) from None
        cells = _voronoi_cells(diagram, cloud.points)
        volumes[interior] = cells[interior]
        unbounded = interior[np.isnan(volumes[interior])]
        if unbounded.size == interior.size:
            volumes[interior] = cloud.measure / cloud.n_nodes
        elif unbounded.size:
            volumes[unbounded] = np.nanmean(volumes[interior])
    rest = cloud.measure - volumes[interior].sum()
    boundary = np.flatnonzero(cloud.boundary)
    if boundary.size == 0:
        return volumes
    if rest <= 0.0:
        raise InputError(
            f"the Voronoi cells of the interior nodes cover {cloud.measure - rest:.6g} > "
            f"|Ω| = {cloud.measure:.6g}: are interior nodes outside the boundary?",
            argument="cloud",
        )
    share = np.linalg.norm(cloud.surface[boundary], axis=1)
    volumes[boundary] = rest * share / share.sum()
    return volumes


def _voronoi_cells(diagram, points: np.ndarray) -> np.ndarray:
    """The volume of every bounded Voronoi cell (N,), NaN for the unbounded ones, from
    the faces (ridges) of the diagram: Σ_faces |face| |x_j − x_i| / (2d)."""
    n, dim = points.shape
    pairs = np.asarray(diagram.ridge_points, dtype=np.int64)
    lengths = np.fromiter((len(r) for r in diagram.ridge_vertices), np.int64, len(pairs))
    flat = np.fromiter((v for r in diagram.ridge_vertices for v in r), np.int64, int(lengths.sum()))
    ridge = np.repeat(np.arange(len(pairs)), lengths)
    open_ridge = np.zeros(len(pairs), dtype=bool)
    open_ridge[ridge[flat < 0]] = True
    corners = diagram.vertices[np.where(flat < 0, 0, flat)]
    if dim == 2:
        starts = np.r_[0, np.cumsum(lengths)[:-1]]
        area = np.linalg.norm(corners[starts + 1] - corners[starts], axis=1)
    else:
        area = _polygon_areas(corners, ridge, pairs, points, len(pairs))
    height = np.linalg.norm(points[pairs[:, 1]] - points[pairs[:, 0]], axis=1) / 2.0
    pyramid = np.where(open_ridge, 0.0, area * height / dim)
    cells = np.bincount(pairs.ravel(), np.repeat(pyramid, 2), minlength=n)
    # a cell is unbounded exactly when one of its faces is (reaches a vertex at infinity);
    # a point with no face (a duplicate, which Qhull merges) has no cell
    unbounded = np.bincount(pairs.ravel(), minlength=n) == 0
    unbounded[pairs[open_ridge].ravel()] = True
    cells[unbounded] = np.nan
    return cells


def _polygon_areas(corners, ridge, pairs, points, count: int) -> np.ndarray:
    """The areas of the planar convex polygons of 3D Voronoi faces: ``corners`` (M, 3)
    grouped by ``ridge`` (M,), in any order; sorted by angle about the centroid in the
    face's plane (normal x_j − x_i), then fanned from the centroid."""
    sizes = np.bincount(ridge, minlength=count)
    centroid = (
        np.stack([np.bincount(ridge, corners[:, k], minlength=count) for k in range(3)], axis=1)
        / np.maximum(sizes, 1)[:, None]
    )
    normal = points[pairs[:, 1]] - points[pairs[:, 0]]
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    offset = corners - centroid[ridge]
    first = np.r_[0, np.cumsum(sizes)[:-1]]
    e1 = offset[first]
    e1 /= np.maximum(np.linalg.norm(e1, axis=1), 1e-300)[:, None]
    e2 = np.cross(normal, e1)
    angle = np.arctan2(
        np.einsum("ij,ij->i", offset, e2[ridge]), np.einsum("ij,ij->i", offset, e1[ridge])
    )
    order = np.lexsort((angle, ridge))
    ordered = offset[order]
    following = np.roll(np.arange(len(order)), -1)
    last = np.cumsum(sizes) - 1
    following[last] = first
    triangles = np.linalg.norm(np.cross(ordered, ordered[following]), axis=1) / 2.0
    return np.bincount(ridge[order], triangles, minlength=count)


def check_volumes(volumes, n: int) -> np.ndarray:
    values = np.ascontiguousarray(volumes, dtype=np.float64)
    if values.shape != (n,):
        raise InputError(f"volumes must have shape ({n},), got {values.shape}", argument="volumes")
    bad = np.flatnonzero(~np.isfinite(values) | (values <= 0.0))
    if bad.size:
        raise InputError(
            f"volumes[{bad[0]}] = {values[bad[0]]}: volumes must be positive and finite",
            argument="volumes",
            node=int(bad[0]),
        )
    return values


_SHARED_STATE = (
    "cloud",
    "gradient",
    "kernel",
    "hfac",
    "h",
    "max_condition",
    "volume_kind",
    "_given_volumes",
    "neighbours",
    "_lists",
    "volumes",
    "stencil",
    "node_matrices",
)


class Operators:
    """The operators of one gradient family on one cloud, computed lazily.

    Attributes set at construction: ``cloud``, ``gradient`` (lower-case name),
    ``kernel``, ``hfac``, ``h`` = hfac·dx (smoothing length; support radius 2h),
    ``volume_kind`` ("shepard", "uniform" or "given"), ``max_condition``.
    ``timings`` maps each computed stage ("neighbours", "volumes", "node_matrices",
    "coefficients", "assembly", "defect") to the seconds it took; each stage runs at
    most once.
    """

    def __init__(
        self,
        cloud: Cloud,
        gradient: str = "r1",
        kernel: str = DEFAULT_KERNEL,
        hfac: float = DEFAULT_HFAC,
        volumes="shepard",
        max_condition: float = DEFAULT_MAX_CONDITION,
    ):
        if not isinstance(cloud, Cloud):
            raise InputError(
                f"cloud must be a compatcloud.Cloud, got {type(cloud).__name__}", argument="cloud"
            )
        self.cloud = cloud
        self.gradient = check_gradient(gradient)
        self.kernel = check_kernel(kernel)
        self.hfac = check_hfac(hfac)
        self.h = self.hfac * cloud.dx
        _check_support_fits(cloud, self.hfac, self.h)
        self.max_condition = float(max_condition)
        if isinstance(volumes, str):
            check_choice(volumes, VOLUMES, "volumes", also=" or an array of N volumes")
            self.volume_kind = volumes
            self._given_volumes = None
        else:
            self.volume_kind = "given"
            self._given_volumes = check_volumes(volumes, cloud.n_nodes)
        self.timings: dict[str, float] = {}
        self.label = self.gradient
        self._matrix_only = False
        self.test_coefficients: np.ndarray | None = None
        self.stabilisation = ADAPTED_STABILISATION if cloud.adapted else 0.0

    def with_coefficients(
        self,
        coefficients: np.ndarray,
        label: str,
        volumes: np.ndarray | None = None,
        *,
        test_coefficients: np.ndarray | None = None,
        stabilisation: float = 0.0,
    ) -> Operators:
        """The same cloud and neighbours with other coefficients A_ij (nnz, d), e.g. a
        corrected gradient, and the same volumes unless ``volumes`` (N,) are given; its
        defect is computed from the matrices.

        ``test_coefficients`` (nnz, d): a test gradient Â for the weak form (see the
        :mod:`compatcloud.operators.nodal`; None: Â = A). ``stabilisation``: the α of the pair
        stabilisation that the diffusion solves of these operators use by default.
        """
        derived = Operators.__new__(Operators)
        derived.__dict__.update({k: v for k, v in self.__dict__.items() if k in _SHARED_STATE})
        if volumes is not None:
            given = check_volumes(volumes, self.cloud.n_nodes)
            derived.__dict__.update(volume_kind="given", _given_volumes=given, volumes=given)
            derived.__dict__.pop("stencil", None)
        derived.timings = {}
        derived.label = label
        derived._matrix_only = True
        derived.__dict__["coefficients"] = np.ascontiguousarray(coefficients, dtype=np.float64)
        derived.test_coefficients = (
            None
            if test_coefficients is None
            else np.ascontiguousarray(test_coefficients, dtype=np.float64)
        )
        derived.stabilisation = float(stabilisation)
        return derived

    @property
    def petrov_galerkin(self) -> bool:
        """Whether the weak form tests with a gradient Â other than A (K not symmetric)."""
        return self.test_coefficients is not None

    def _timed(self, stage: str, compute):
        start = time.perf_counter()
        value = compute()
        self.timings[stage] = time.perf_counter() - start
        return value

    # --- the stages, each computed at most once -------------------------------------

    @cached_property
    def neighbours(self) -> Neighbours:
        """Neighbour lists within the support radius 2h."""
        points = self.cloud.points
        radius = 2.0 * self.h
        return self._timed("neighbours", lambda: Neighbours(*_core.neighbours(points, radius)))

    @cached_property
    def _lists(self) -> _core.Stencil:
        """The core's stencil without volumes (positions, lists, kernel), checked once."""
        nbrs = self.neighbours
        return _core.Stencil(self.cloud.points, nbrs.offsets, nbrs.indices, self.kernel, self.h)

    @cached_property
    def volumes(self) -> np.ndarray:
        """Nodal volumes V_i (N,), in length^d."""
        if self.volume_kind == "given":
            return self._given_volumes
        if self.volume_kind == "uniform":
            return self._timed("volumes", lambda: uniform_volumes(self.cloud))
        lists = self._lists
        return self._timed("volumes", lists.shepard_volumes)

    @cached_property
    def stencil(self) -> _core.Stencil:
        """The core's stencil of these operators: positions, neighbour lists, kernel and
        volumes, checked once; every pass over the lists takes it
        (``stencil.with_volumes(v)`` for other volumes)."""
        return self._lists.with_volumes(self.volumes)

    @cached_property
    def node_matrices(self) -> np.ndarray | None:
        """R1: B_i (N, d, d); MLS: the inverse moment rows G_i (N, d, d+1); else None.

        Raises DegenerateNodesError naming the nodes where they do not exist.
        """
        if self.gradient not in NODE_MATRICES:
            return None
        stencil = self.stencil
        return self._timed(
            "node_matrices", lambda: stencil.node_matrices(self.gradient, self.max_condition)
        )

    @property
    def B(self) -> np.ndarray:  # noqa: N802 (the name in docs/theory.md)
        """The R1 renormalisation matrices B_i (N, d, d) (R1 only)."""
        if self.gradient != "r1":
            raise InputError(f"B_i exists for the r1 gradient only, not {self.gradient}")
        return self.node_matrices

    @cached_property
    def coefficients(self) -> np.ndarray:
        """A_ij (nnz, d), aligned with the neighbour lists."""
        stencil, mats = self.stencil, self.node_matrices
        return self._timed(
            "coefficients", lambda: stencil.gradient_coefficients(self.gradient, mats)
        )

    def _matrices(self, data: np.ndarray) -> tuple[sp.csr_matrix, ...]:
        indptr, indices = self.neighbours.scipy_index_arrays()
        n = self.cloud.n_nodes
        return tuple(
            sp.csr_matrix((np.ascontiguousarray(data[:, k]), indices, indptr), shape=(n, n))
            for k in range(self.cloud.dim)
        )

    @cached_property
    def A(self) -> tuple[sp.csr_matrix, ...]:  # noqa: N802 (the name in docs/theory.md)
        """The d sparse matrices A^k (CSR, N×N) of V_i ∂_k f(x_i) = Σ_j A^k_ij f_j."""
        data = self.coefficients
        return self._timed("assembly", lambda: self._matrices(data))

    @cached_property
    def test_A(self) -> tuple[sp.csr_matrix, ...]:  # noqa: N802 (the name in docs/theory.md)
        """The d matrices Â^k (CSR, N×N) of the test gradient; A itself unless the
        operators carry a test gradient (:attr:`petrov_galerkin`)."""
        if self.test_coefficients is None:
            return self.A
        return self._matrices(self.test_coefficients)

    @cached_property
    def dual_matrices(self) -> tuple[sp.csr_matrix, ...]:
        """The d matrices D^k = −(Â^k)ᵀ + diag(Γ^k) of V_i ∇*_i f = Σ_j D^k_ij f_j (Â = A
        unless the operators carry a test gradient)."""
        surface = self.cloud.surface
        return tuple((sp.diags(surface[:, k]) - a.T).tocsr() for k, a in enumerate(self.test_A))

    # --- fields -------------------------------------------------------------------

    def gradient_of(self, f) -> np.ndarray:
        """∇_i f (N, d) of a nodal scalar field f (N,)."""
        f = self._field(f, "f")
        return np.stack([a @ f for a in self.A], axis=1) / self.volumes[:, None]

    def divergence(self, v) -> np.ndarray:
        """∇·v (N,) of a nodal vector field v (N, d): Σ_k (1/V_i) Σ_j A^k_ij v^k_j."""
        v = self._vector_field(v, "v")
        return sum(a @ v[:, k] for k, a in enumerate(self.A)) / self.volumes

    def dual(self, f) -> np.ndarray:
        """∇*_i f (N, d) = (Γ_i f_i − Σ_j Â_ji f_j) / V_i of a nodal scalar field f (Â = A
        unless the operators carry a test gradient)."""
        f = self._field(f, "f")
        surface = self.cloud.surface
        return (
            np.stack([surface[:, k] * f - a.T @ f for k, a in enumerate(self.test_A)], axis=1)
            / self.volumes[:, None]
        )

    def dual_divergence(self, v) -> np.ndarray:
        """∇*·v (N,): the dual of the divergence, Σ_k ∇*_k v^k (of Â, as :meth:`dual`)."""
        v = self._vector_field(v, "v")
        surface = self.cloud.surface
        total = sum(surface[:, k] * v[:, k] - a.T @ v[:, k] for k, a in enumerate(self.test_A))
        return total / self.volumes

    @cached_property
    def _defect(self) -> np.ndarray:
        if "A" in self.__dict__ or self._matrix_only:
            # the matrices exist: the column sums cost one sparse product
            ones = np.ones(self.cloud.n_nodes)
            return self._timed("defect", lambda: self.dual(ones))
        stencil, mats = self.stencil, self.node_matrices
        return self._timed(
            "defect", lambda: stencil.defect(self.cloud.surface, self.gradient, mats)
        )

    def defect(self) -> np.ndarray:
        """∇*_i 1 (N, d) in 1/length (of Â, as :meth:`dual`); computed once, matrix-free
        unless A exists."""
        return self._defect

    def defect_norm(self) -> float:
        """‖∇*1‖ = sqrt(Σ_{i∉∂C} V_i |∇*_i 1|² / Σ_{i∉∂C} V_i) (theory §4), in 1/length."""
        return interior_rms(self.defect(), self.volumes, self.cloud.interior)

    # --- helpers ------------------------------------------------------------------

    def _field(self, f, argument: str) -> np.ndarray:
        f = np.asarray(f, dtype=np.float64)
        if f.shape != (self.cloud.n_nodes,):
            raise InputError(
                f"{argument} must have shape ({self.cloud.n_nodes},), got {f.shape}",
                argument=argument,
            )
        return _finite(f, argument)

    def _vector_field(self, v, argument: str) -> np.ndarray:
        v = np.asarray(v, dtype=np.float64)
        shape = (self.cloud.n_nodes, self.cloud.dim)
        if v.shape != shape:
            raise InputError(
                f"{argument} must have shape {shape}, got {v.shape}", argument=argument
            )
        return _finite(v, argument)

    def __repr__(self) -> str:
        return (
            f"Operators({self.label}, kernel={self.kernel}, hfac={self.hfac}, "
            f"volumes={self.volume_kind}, cloud={self.cloud!r})"
        )


def operators(
    cloud: Cloud,
    gradient: str = "r1",
    kernel: str = DEFAULT_KERNEL,
    hfac: float = DEFAULT_HFAC,
    volumes="shepard",
    max_condition: float = DEFAULT_MAX_CONDITION,
) -> Operators:
    """The operators of ``gradient`` on ``cloud`` (nothing is computed until asked).

    ``kernel``: one of KERNELS; ``hfac``: h = hfac·dx (support radius 2h);
    ``volumes``: "shepard" (V_i = 1/Σ_j W_ij), "uniform" (see :func:`uniform_volumes`)
    or an array of N positive volumes; ``max_condition``: the bound on the condition
    number of B_i⁻¹ (R1) or of the MLS moment matrix beyond which a node is degenerate.
    The operators of an adapted cloud (``cloud.adapted``) solve with the pair
    stabilisation α = :data:`ADAPTED_STABILISATION` by default (``ops.stabilisation``).
    """
    return Operators(cloud, gradient, kernel, hfac, volumes, max_condition)


def defect(
    cloud: Cloud,
    gradient: str = "r1",
    kernel: str = DEFAULT_KERNEL,
    hfac: float = DEFAULT_HFAC,
    volumes="shepard",
    max_condition: float = DEFAULT_MAX_CONDITION,
) -> np.ndarray:
    """∇*1 (N, d) straight from the positions, in one call to the core (no matrix, no
    neighbour list kept): the fastest way to measure a cloud."""
    ops = Operators(cloud, gradient, kernel, hfac, volumes, max_condition)
    return _core.defect_from_positions(cloud.points, cloud.surface, core_operator(ops))


def core_operator(ops: Operators) -> _core.Operator:
    """The core's description of the operator ``ops`` for ∇*1 from positions alone
    (kernel, h, gradient family, volumes, condition bound)."""
    volumes = ops.volume_kind if ops.volume_kind == "shepard" else ops.volumes
    return _core.Operator(ops.kernel, ops.h, ops.gradient, volumes, ops.max_condition)
