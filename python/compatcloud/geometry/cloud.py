"""The point cloud: nodes, boundary flags and the boundary quadrature Γ (theory §1)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError

__all__ = ["Cloud"]


def node_points(points, argument: str = "points") -> np.ndarray:
    """``points`` as a C-contiguous float64 (N, d) array, one row per node, d = 2 or 3;
    InputError naming ``argument`` and the shape it got otherwise."""
    array = np.ascontiguousarray(points, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] not in (2, 3):
        raise InputError(
            f"{argument} must have shape (N, 2) or (N, 3), one row per node, got "
            f"{np.shape(points)}",
            argument=argument,
        )
    return array


@dataclass(frozen=True, eq=False)
class Cloud:
    """A cloud C of N nodes in d = 2 or 3 dimensions.

    Attributes
    ----------
    points : (N, d) float64
        Node positions x_i.
    boundary : (N,) bool
        True on the boundary nodes ∂C.
    surface : (N, d) float64
        Boundary quadrature vectors Γ_i (outward normal times the boundary length in
        2D, area in 3D, carried by node i); zero on interior nodes. The quadrature is
        ∮_∂C f = Σ_{i∈∂C} f_i Γ_i.
    dx : float
        Nominal node spacing (the smoothing length is h = hfac · dx).
    measure : float
        |Ω|, the area (2D) or volume (3D) enclosed by the boundary quadrature. When
        not given it is computed as Σ_i Γ_i · x_i / d, exact for a quadrature that
        integrates linear fields exactly.
    name : str
        A short description of the domain and generator, for tables and plots.
    facets : (F, d) int64 or None
        The discretised boundary ∂Ω_h as facets through boundary nodes (segments in
        2D, triangles in 3D), indices into ``points``. Needed by what moves nodes (the
        interior nodes must stay inside); the generators set it.
    adapted : bool
        True when the nodes were moved to reduce ∇*1 (:func:`~compatcloud.adapt`,
        :func:`~compatcloud.advect` with γ > 0). The nodal Laplacian of such a cloud has
        spurious low modes, so its operators solve with the pair stabilisation by
        default (:data:`~compatcloud.operators.nodal.ADAPTED_STABILISATION`).

    No two nodes may coincide: a repeated point is an InputError naming the pair.
    """

    points: np.ndarray
    boundary: np.ndarray
    surface: np.ndarray
    dx: float
    measure: float = field(default=float("nan"))
    name: str = "cloud"
    facets: np.ndarray | None = None
    adapted: bool = False

    def __post_init__(self) -> None:
        points = node_points(self.points)
        n, d = points.shape
        if n == 0:
            raise InputError("points is empty: a cloud needs at least one node", argument="points")
        _check_finite(points, "points")
        boundary = np.asarray(self.boundary)
        if boundary.shape != (n,):
            raise InputError(
                f"boundary must have shape ({n},), got {boundary.shape}", argument="boundary"
            )
        if boundary.dtype != np.bool_:
            raise InputError(
                f"boundary must be a boolean mask, got dtype {boundary.dtype}",
                argument="boundary",
            )
        _check_distinct(points, boundary)
        surface = np.ascontiguousarray(self.surface, dtype=np.float64)
        if surface.shape != (n, d):
            raise InputError(
                f"surface (Γ) must have shape ({n}, {d}), got {surface.shape}",
                argument="surface",
            )
        _check_finite(surface, "surface")
        magnitude = np.linalg.norm(surface, axis=1)
        missing = np.flatnonzero(boundary & (magnitude == 0.0))
        if missing.size:
            raise InputError(
                f"boundary node {missing[0]} has no boundary quadrature vector Γ "
                f"(surface[{missing[0]}] = 0; {missing.size} boundary nodes in all)",
                argument="surface",
                node=int(missing[0]),
            )
        stray = np.flatnonzero(~boundary & (magnitude != 0.0))
        if stray.size:
            raise InputError(
                f"interior node {stray[0]} carries a nonzero Γ (surface[{stray[0]}] = "
                f"{surface[stray[0]].tolist()}); Γ must vanish off the boundary",
                argument="surface",
                node=int(stray[0]),
            )
        dx = float(self.dx)
        if not np.isfinite(dx) or dx <= 0.0:
            raise InputError(f"dx must be positive and finite, got {self.dx}", argument="dx")
        measure = float(self.measure)
        if np.isnan(measure):
            measure = float(np.einsum("ij,ij->", surface, points) / d)
        if not np.isfinite(measure) or measure <= 0.0:
            raise InputError(
                f"measure |Ω| must be positive and finite, got {measure} (from Σ Γ·x / d "
                "when not given: is Γ oriented outwards?)",
                argument="measure",
            )
        facets = None if self.facets is None else _check_facets(self.facets, boundary, d)
        object.__setattr__(self, "facets", facets)
        points.setflags(write=False)
        surface.setflags(write=False)
        boundary = boundary.copy()
        boundary.setflags(write=False)
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "boundary", boundary)
        object.__setattr__(self, "surface", surface)
        object.__setattr__(self, "dx", dx)
        object.__setattr__(self, "measure", measure)
        if not isinstance(self.adapted, (bool, np.bool_)):
            raise InputError(
                f"adapted must be True or False, got {self.adapted!r}", argument="adapted"
            )
        object.__setattr__(self, "adapted", bool(self.adapted))

    @property
    def n_nodes(self) -> int:
        """N, the number of nodes."""
        return self.points.shape[0]

    @property
    def dim(self) -> int:
        """d, the space dimension (2 or 3)."""
        return self.points.shape[1]

    @property
    def interior(self) -> np.ndarray:
        """(N,) bool mask of the interior nodes C ∖ ∂C."""
        return ~self.boundary

    def with_points(self, points: np.ndarray, *, adapted: bool | None = None) -> Cloud:
        """The same cloud (boundary, Γ, dx, |Ω|, facets) with new node positions, adapted
        as ``adapted`` (None: as this one)."""
        adapted = self.adapted if adapted is None else adapted
        return Cloud(
            points,
            self.boundary,
            self.surface,
            self.dx,
            self.measure,
            self.name,
            self.facets,
            adapted,
        )

    def __repr__(self) -> str:
        return (
            f"Cloud({self.name!r}, N={self.n_nodes}, d={self.dim}, "
            f"boundary={int(self.boundary.sum())}, dx={self.dx:.4g}, |Ω|={self.measure:.6g}"
            f"{', adapted' if self.adapted else ''})"
        )


def _check_distinct(points: np.ndarray, boundary: np.ndarray) -> None:
    """InputError naming the first pair of nodes at the same position, if any (an
    interior node on a boundary node is named as such)."""
    order = np.lexsort(points.T[::-1])
    ordered = points[order]
    same = np.flatnonzero(np.all(ordered[1:] == ordered[:-1], axis=1))
    if not same.size:
        return
    pairs = np.sort(np.column_stack([order[same], order[same + 1]]), axis=1)
    first, second = (int(i) for i in pairs[np.lexsort(pairs.T[::-1])[0]])
    where = f"at the same position {points[first].tolist()}"
    if boundary[first] != boundary[second]:
        inner, wall = (second, first) if boundary[first] else (first, second)
        what = f"interior node {inner} coincides with boundary node {wall} {where}"
        blamed = inner
    else:
        what, blamed = f"nodes {first} and {second} are {where}", second
    raise InputError(
        f"{what}: remove the repeated points ({same.size} in all)",
        argument="points",
        node=blamed,
    )


def _check_facets(facets, boundary: np.ndarray, d: int) -> np.ndarray:
    array = np.asarray(facets)
    if array.ndim != 2 or array.shape[1] != d or not np.issubdtype(array.dtype, np.integer):
        raise InputError(
            f"facets must be an integer array of shape (F, {d}), got {array.dtype} {array.shape}",
            argument="facets",
        )
    array = np.ascontiguousarray(array, dtype=np.int64)
    if array.size and (array.min() < 0 or array.max() >= boundary.size):
        raise InputError(f"facets name nodes outside 0..{boundary.size - 1}", argument="facets")
    off = np.flatnonzero(~boundary[array].all(axis=1))
    if off.size:
        raise InputError(
            f"facet {off[0]} ({array[off[0]].tolist()}) uses an interior node: facets are "
            "made of boundary nodes",
            argument="facets",
        )
    array.setflags(write=False)
    return array


def _check_finite(array: np.ndarray, argument: str) -> None:
    bad = ~np.isfinite(array)
    if bad.any():
        node, axis = np.argwhere(bad)[0]
        raise InputError(
            f"{argument}[{node}, {axis}] is {array[node, axis]}: every value must be finite",
            argument=argument,
            node=int(node),
        )
