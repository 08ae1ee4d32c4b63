"""Boundary facets and the quadrature they give: segments in 2D, triangles in 3D.

A closed boundary ∂Ω_h made of facets f (segments (a, b) in 2D, triangles (a, b, c) in
3D, indices into the nodes) has the area vectors s_f = |f| n_f with n_f the outward
unit normal: s_f = R(x_b − x_a) with R(t) = (t_y, −t_x) for a segment running with Ω on
its left, s_f = ½ (x_b − x_a) × (x_c − x_a) for a triangle counterclockwise seen from
outside. Hat functions on the facets give every vertex the share 1/d of the facets it
touches:

    Γ_i = (1/d) Σ_{f ∋ i} s_f,

exact for linear fields on Ω_h (∫_f p = |f| · mean of p over the d vertices for linear
p): Σ_i Γ_i = 0 and Σ_i Γ_i ⊗ x_i = |Ω_h| I, with |Ω_h| = Σ_i Γ_i · x_i / d.

:func:`oriented_facets` checks that the facets close up (every 2D vertex in exactly two
segments, every 3D edge in exactly two triangles, one from each side) and orients them
outwards: consistently across each connected piece of the boundary, then each piece so
that Ω is inside the piece of largest enclosed measure and outside every other piece
(holes in 2D, cavities in 3D). Several disjoint bodies are not one domain here.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components

from ..errors import InputError
from .cloud import node_points

__all__ = [
    "boundary_quadrature",
    "check_nodes_inside",
    "crossing_parity",
    "facet_vectors",
    "inside_facets",
    "oriented_facets",
    "quadrature_of_oriented",
]


def _facet_array(points: np.ndarray, facets) -> np.ndarray:
    """(F, d) int64 facets of the (N, d) ``points``, or InputError naming the facet."""
    d = points.shape[1]
    try:
        array = np.asarray(facets)
    except (TypeError, ValueError):
        raise InputError(
            "facets must be an (F, d) array of node indices", argument="facets"
        ) from None
    if array.ndim != 2 or array.shape[1] != d or len(array) == 0:
        raise InputError(
            f"facets must have shape (F, {d}) ({'segments' if d == 2 else 'triangles'} of "
            f"node indices) with F ≥ 1, got {array.shape}",
            argument="facets",
        )
    if not np.issubdtype(array.dtype, np.integer):
        rounded = np.asarray(array, dtype=np.float64)
        if not np.all(np.isfinite(rounded) & (rounded == np.round(rounded))):
            raise InputError("facets must hold integer node indices", argument="facets")
        array = rounded
    array = array.astype(np.int64)
    bad = np.flatnonzero(((array < 0) | (array >= len(points))).any(axis=1))
    if bad.size:
        raise InputError(
            f"facet {bad[0]} {array[bad[0]].tolist()} names a node outside 0 … {len(points) - 1}",
            argument="facets",
        )
    repeated = np.flatnonzero(np.array([len(set(row)) < d for row in array.tolist()], dtype=bool))
    if repeated.size:
        raise InputError(
            f"facet {repeated[0]} {array[repeated[0]].tolist()} repeats a node",
            argument="facets",
        )
    return array


def facet_vectors(points: np.ndarray, facets: np.ndarray) -> np.ndarray:
    """(F, d) s_f = |f| n_f of each facet, n_f on the side its vertex order gives (module
    docstring): R(x_b − x_a) in 2D, ½ (x_b − x_a) × (x_c − x_a) in 3D."""
    corner = points[facets]
    if points.shape[1] == 2:
        chord = corner[:, 1] - corner[:, 0]
        return np.stack([chord[:, 1], -chord[:, 0]], axis=1)
    return 0.5 * np.cross(corner[:, 1] - corner[:, 0], corner[:, 2] - corner[:, 0])


def _edges(facets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The directed "edges" of the facets — the vertices of 2D segments (a: −1 for the
    start, +1 for the end, so a consistently oriented chain meets each vertex once with
    each sign), the directed edges of 3D triangles — as (keys (E, 2), sign (E,)) with
    key = (smaller, larger) node and sign +1 when the facet runs from smaller to larger."""
    if facets.shape[1] == 2:
        nodes = facets.reshape(-1)
        keys = np.stack([nodes, nodes], axis=1)
        sign = np.tile([-1, 1], len(facets))
        return keys, sign
    a = facets
    b = np.roll(facets, -1, axis=1)
    start, end = a.reshape(-1), b.reshape(-1)
    keys = np.stack([np.minimum(start, end), np.maximum(start, end)], axis=1)
    return keys, np.where(start < end, 1, -1)


def _check_closed(facets: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every 2D vertex in exactly two segments, every 3D edge in exactly two triangles,
    or InputError naming it. Returns the two facets of each shared vertex/edge and
    whether they run the same way (an inconsistent orientation)."""
    keys, sign = _edges(facets)
    owner = np.repeat(np.arange(len(facets)), facets.shape[1])
    unique, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    if np.any(counts != 2):
        k = int(np.flatnonzero(counts != 2)[0])
        users = owner[inverse == k].tolist()
        what = f"node {unique[k, 0]}" if facets.shape[1] == 2 else f"edge {unique[k].tolist()}"
        kind = "segment(s)" if facets.shape[1] == 2 else "triangle(s)"
        problem = "the boundary is open there" if counts[k] < 2 else "the boundary is not manifold"
        raise InputError(
            f"{what} belongs to {counts[k]} {kind} ({users}); {problem} (every "
            f"{'vertex' if facets.shape[1] == 2 else 'edge'} of a closed boundary belongs to two)",
            argument="facets",
        )
    order = np.argsort(inverse, kind="stable")
    first, second = owner[order[0::2]], owner[order[1::2]]
    same_way = sign[order[0::2]] == sign[order[1::2]]
    return first, second, same_way


def oriented_facets(points, facets) -> np.ndarray:
    """The facets of a closed boundary, each reordered (if need be) so that its s_f points
    out of Ω (:mod:`compatcloud.geometry.facets`). InputError naming the vertex, edge or
    facet when the facets do not close up, repeat a node or name a missing one."""
    points = np.asarray(points, dtype=np.float64)
    facets = _facet_array(points, facets).copy()
    first, second, same_way = _check_closed(facets)
    count = len(facets)
    # flip[f] relative to the first facet of its piece: a breadth-first walk over the
    # facet adjacency, flipping a neighbour that runs the same way as its parent
    graph = coo_matrix((np.ones(len(first)), (first, second)), shape=(count, count)).tocsr()
    pieces, label = connected_components(graph, directed=False)
    runs_the_same_way = dict(zip(zip(first.tolist(), second.tolist()), same_way.tolist()))
    runs_the_same_way.update({(b, a): v for (a, b), v in list(runs_the_same_way.items())})
    flip = np.zeros(count, dtype=bool)
    for piece in range(pieces):
        root = int(np.flatnonzero(label == piece)[0])
        visit, parent = breadth_first_order(graph, root, directed=False)
        for f in visit[1:].tolist():
            up = int(parent[f])
            flip[f] = flip[up] ^ runs_the_same_way[(up, f)]
    _reverse(facets, flip)
    first, second, same_way = _check_closed(facets)
    if same_way.any():  # a Möbius-like surface: no consistent side
        k = int(np.flatnonzero(same_way)[0])
        raise InputError(
            f"facets {first[k]} and {second[k]} cannot be oriented consistently (the "
            "boundary has no inside)",
            argument="facets",
        )
    # each piece's enclosed measure, signed by its orientation: Σ_f s_f · x̄_f / d
    vectors = facet_vectors(points, facets)
    centroid = points[facets].mean(axis=1)
    measure = np.bincount(label, np.einsum("fk,fk->f", vectors, centroid), pieces)
    measure /= points.shape[1]
    outer = int(np.argmax(np.abs(measure)))
    wanted = np.where(np.arange(pieces) == outer, 1.0, -1.0)
    _reverse(facets, (np.sign(measure) != wanted)[label])
    return facets


def _reverse(facets: np.ndarray, which: np.ndarray) -> None:
    """Reverses the vertex order of the facets ``which`` in place (swaps two vertices)."""
    facets[which, 0], facets[which, 1] = facets[which, 1], facets[which, 0].copy()


def boundary_quadrature(points, facets) -> np.ndarray:
    """Γ (N, d) of the closed boundary made of ``facets`` (F, d) over the nodes
    ``points`` (N, d): Γ_i = (1/d) Σ_{f ∋ i} s_f with s_f the outward area vector of
    facet f (the facets are oriented first, :func:`oriented_facets`); zero on nodes no
    facet touches. Exact for linear fields: Σ Γ = 0, Σ Γ ⊗ x = |Ω_h| I."""
    points = node_points(points)
    return quadrature_of_oriented(points, oriented_facets(points, facets))


def quadrature_of_oriented(points: np.ndarray, facets: np.ndarray) -> np.ndarray:
    """Γ_i = (1/d) Σ_{f ∋ i} s_f of facets already oriented outwards (what
    :func:`oriented_facets` returns, or a refinement of it)."""
    share = facet_vectors(points, facets) / points.shape[1]
    surface = np.zeros_like(points)
    for corner in range(points.shape[1]):
        np.add.at(surface, facets[:, corner], share)
    return surface


def inside_facets(points, corners) -> np.ndarray:
    """(M,) whether each point lies inside the closed boundary whose facets have the
    corner coordinates ``corners`` (F, d, d), in 3D oriented outwards (or all inwards):
    in 2D the parity of the crossings of a ray
    to +x with the segments (edges bucketed by y, so each point meets a few), in 3D the
    generalised winding number > ½ (libigl's fast winding number)."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    corners = np.asarray(corners, dtype=np.float64)
    if points.shape[1] == 3:
        import igl

        vertices = np.ascontiguousarray(corners.reshape(-1, 3))
        triangles = np.arange(len(vertices), dtype=np.int64).reshape(-1, 3)
        return igl.fast_winding_number(vertices, triangles, points) > 0.5
    return crossing_parity(points, corners[:, 0], corners[:, 1])


def crossing_parity(points, start, end) -> np.ndarray:
    """(M,) bool, True where a ray to +x from each 2D point crosses the segments
    [start_k, end_k] an odd number of times (a segment counts when its ends straddle the
    point's y, the lower end included); the segments are sorted into horizontal bands,
    so each point meets a few."""
    y = points[:, 1]
    low, high = np.minimum(start[:, 1], end[:, 1]), np.maximum(start[:, 1], end[:, 1])
    bottom, top = float(low.min()), float(high.max())
    bands = max(1, min(len(start), 4096))
    width = (top - bottom) / bands or 1.0
    first = np.clip(((low - bottom) // width).astype(np.int64), 0, bands - 1)
    last = np.clip(((high - bottom) // width).astype(np.int64), 0, bands - 1)
    spans = last - first + 1
    edge_of = np.repeat(np.arange(len(start)), spans)
    within = np.arange(spans.sum()) - np.repeat(np.cumsum(spans) - spans, spans)
    band_of = np.repeat(first, spans) + within
    order = np.argsort(band_of, kind="stable")
    edge_of, band_of = edge_of[order], band_of[order]
    band_start = np.searchsorted(band_of, np.arange(bands + 1))
    inside = np.zeros(len(points), dtype=bool)
    candidates = np.flatnonzero((y >= bottom) & (y <= top))
    band = np.clip(((y[candidates] - bottom) // width).astype(np.int64), 0, bands - 1)
    counts = band_start[band + 1] - band_start[band]
    for chunk in np.array_split(np.arange(len(candidates)), max(1, len(candidates) >> 16)):
        point = np.repeat(candidates[chunk], counts[chunk])
        offset = np.arange(counts[chunk].sum()) - np.repeat(
            np.cumsum(counts[chunk]) - counts[chunk], counts[chunk]
        )
        edge = edge_of[np.repeat(band_start[band[chunk]], counts[chunk]) + offset]
        a, b = start[edge], end[edge]
        py = y[point]
        straddles = (a[:, 1] > py) != (b[:, 1] > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            cross_x = a[:, 0] + (py - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
        hits = straddles & (points[point, 0] < cross_x)
        inside ^= np.bincount(point[hits], minlength=len(points)) % 2 == 1
    return inside


def check_nodes_inside(points, interior, facets, dx: float, what: str = "cloud") -> None:
    """InputError naming the first interior node that lies outside the boundary facets
    or on them (closer than 10⁻⁹ dx). (A node on another node is refused by
    :class:`~compatcloud.geometry.cloud.Cloud` itself.)"""
    points = np.ascontiguousarray(points, dtype=np.float64)
    interior = np.asarray(interior, dtype=bool)
    inner = np.flatnonzero(interior)
    if inner.size == 0 or facets is None:
        return
    from .. import _core

    # the winding number needs the facets oriented (the crossing parity of 2D does not)
    facets = oriented_facets(points, facets) if points.shape[1] == 3 else np.asarray(facets)
    corners = np.ascontiguousarray(points[facets])
    outside = inner[~inside_facets(points[inner], corners)]
    if outside.size:
        node = int(outside[0])
        raise InputError(
            f"interior node {node} at {points[node].tolist()} lies outside the boundary "
            f"facets ({outside.size} interior node(s) do)",
            argument=what,
            node=node,
        )
    distance = _core.wall_distances(np.ascontiguousarray(points[inner]), corners, dx)
    touching = inner[distance <= 1e-9 * dx]
    if touching.size:
        node = int(touching[0])
        raise InputError(
            f"interior node {node} at {points[node].tolist()} lies on the boundary facets: "
            "mark it as a boundary node (with its Γ) or move it inside",
            argument=what,
            node=node,
        )
