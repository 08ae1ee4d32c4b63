"""The geometry of the domains Ω and their boundary quadratures (theory §1).

Each domain knows its bounding box, the distance of points to its boundary and how to
discretise the boundary at a spacing dx into nodes x_i with quadrature vectors Γ_i
(outward normal × length in 2D, × area in 3D). The discretised domain Ω_h is the
polygon (polyhedron) through the boundary nodes: Ω_h = Ω for polygons, rectangles and
boxes; the inscribed polygon of a disc; the inscribed polyhedron of a ball. Γ comes from
hat functions on the boundary segments (triangles, faces) of Ω_h, so that the quadrature
∮_∂C f = Σ_i f_i Γ_i is exact for linear f on Ω_h:

    Σ_i Γ_i = 0   and   Σ_i Γ_i ⊗ x_i = |Ω_h| I.

============================  ====================================================
``Rectangle(lower, upper)``   axis-aligned rectangle (2D)
``Polygon(vertices, holes)``  polygon, convex or not, with holes, any orientation (2D)
``Disc(center, radius)``      disc, discretised as an inscribed regular polygon (2D)
``Box(lower, upper)``         axis-aligned box, structured surface lattice (3D)
``Ball(center, radius)``      ball, discretised as a Fibonacci-point polyhedron (3D)
============================  ====================================================

Every domain has ``dim``, ``bounds()``, ``distance_to_boundary(points, dx=None)``,
``contains(points, dx=None)`` and ``boundary_nodes(dx)`` (see :class:`Domain`). Lengths
are in the units of the coordinates.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar, NamedTuple, Protocol

import numpy as np
from scipy.spatial import ConvexHull, cKDTree

from ..errors import InputError, check_positive, float_array
from .facets import crossing_parity

__all__ = ["Ball", "BoundaryNodes", "Box", "Disc", "Domain", "Polygon", "Rectangle"]

_GOLDEN_ANGLE = np.pi * (3.0 - np.sqrt(5.0))
_NEAREST_PLANES = 8
_DENSE_CHUNK = 1 << 22


class BoundaryNodes(NamedTuple):
    """The discretised boundary: node positions (B, d), Γ (B, d) and |Ω_h|."""

    positions: np.ndarray
    surface: np.ndarray
    measure: float


class Domain(Protocol):
    """What the cloud generators need from a domain Ω."""

    dim: int

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper): the corners of the bounding box of Ω, float64 (d,)."""

    def distance_to_boundary(self, points, dx: float | None = None) -> np.ndarray:
        """(M,) distance from each point to ∂Ω_h (to ∂Ω when dx is None).

        Positive inside, where it is the Euclidean distance to the boundary; ≤ 0 on the
        boundary and outside (outside, its magnitude may underestimate the distance).
        """

    def contains(self, points, dx: float | None = None) -> np.ndarray:
        """(M,) bool: the points strictly inside Ω_h (Ω when dx is None)."""

    def boundary_nodes(self, dx: float) -> BoundaryNodes:
        """The boundary nodes at spacing dx, their Γ and |Ω_h|."""

    def boundary_facets(self, dx: float) -> np.ndarray:
        """(F, d) the facets of ∂Ω_h (segments in 2D, triangles in 3D) as indices into
        the boundary nodes."""


@dataclass(frozen=True, eq=False)
class Polygon:
    """A polygon, convex or not, with holes or not: the outer ring ``vertices`` (V, 2),
    stored counterclockwise, and the rings ``holes`` (each (V_k, 2)), stored clockwise,
    so that every ring runs with Ω on its left.

    Rings are given in either orientation (a repeated closing vertex is dropped; a
    reversed ring keeps its first vertex first). Each must be simple, every hole must
    lie inside the outer ring, and no two rings may touch: otherwise InputError naming
    the ring and the edge. Each edge of length ℓ is split into max(1, round(ℓ/dx)) equal
    segments; the boundary nodes are the segment ends, ring after ring (the outer ring
    first), each from its first vertex. The node between segments a and b gets
    Γ = (ℓ_a n_a + ℓ_b n_b)/2, i.e. Γ_i = R(x_{i+1} − x_{i−1})/2 with R(t) = (t_y, −t_x)
    and x_{i±1} its neighbours on its ring; the normals n point out of Ω (into the
    holes). |Ω| is the outer ring's area less the holes'. Ω_h = Ω.
    """

    vertices: np.ndarray
    holes: tuple = ()
    dim: ClassVar[int] = 2

    def __post_init__(self) -> None:
        vertices = _counterclockwise(_polygon_vertices(self.vertices))
        holes = tuple(
            _clockwise(_polygon_vertices(ring, f"holes[{k}]")) for k, ring in enumerate(self.holes)
        )
        _check_rings_apart((vertices, *holes))
        for ring in (vertices, *holes):
            ring.setflags(write=False)
        object.__setattr__(self, "vertices", vertices)
        object.__setattr__(self, "holes", holes)

    @property
    def rings(self) -> tuple[np.ndarray, ...]:
        """The outer ring (counterclockwise), then the holes (clockwise)."""
        return (self.vertices, *self.holes)

    @property
    def area(self) -> float:
        """|Ω|, by the shoelace formula on every ring (the holes' areas are negative)."""
        return float(sum(_shoelace_area(ring) for ring in self.rings))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    def _edges(self) -> tuple[np.ndarray, np.ndarray]:
        start = np.concatenate(self.rings)
        end = np.concatenate([np.roll(ring, -1, axis=0) for ring in self.rings])
        return start, end

    def distance_to_boundary(self, points, dx: float | None = None) -> np.ndarray:
        """Signed distance to the edges: + inside, − outside (crossing-number test over
        every ring: a point in a hole crosses two rings' edges)."""
        points = _points(points, self.dim)
        start, end = self._edges()
        unsigned = _distance_to_segments(points, start, end)
        return np.where(crossing_parity(points, start, end), unsigned, -unsigned)

    def contains(self, points, dx: float | None = None) -> np.ndarray:
        return self.distance_to_boundary(points, dx) > 0.0

    def boundary_nodes(self, dx: float) -> BoundaryNodes:
        dx = check_positive(dx, "dx")
        rings = [_edge_nodes(ring, dx) for ring in self.rings]
        surface = np.concatenate([_hat_quadrature_2d(nodes) for nodes in rings])
        return BoundaryNodes(np.concatenate(rings), surface, self.area)

    def boundary_facets(self, dx: float) -> np.ndarray:
        """(B, 2) the segments between consecutive boundary nodes of each ring (indices
        into the boundary nodes)."""
        dx = check_positive(dx, "dx")
        chains, first = [], 0
        for ring in self.rings:
            count = len(_edge_nodes(ring, dx))
            chains.append(_closed_chain(count) + first)
            first += count
        return np.concatenate(chains)


@dataclass(frozen=True, eq=False)
class Rectangle:
    """The rectangle [lower_x, upper_x] × [lower_y, upper_y].

    Its boundary nodes are those of the :class:`Polygon` through its four corners,
    counterclockwise from ``lower``: the unit square at dx = 1/n has 4n of them.
    """

    lower: np.ndarray
    upper: np.ndarray
    dim: ClassVar[int] = 2

    def __post_init__(self) -> None:
        _set_box(self, self.dim)

    @property
    def polygon(self) -> Polygon:
        """The rectangle as a counterclockwise :class:`Polygon`."""
        (x0, y0), (x1, y1) = self.lower, self.upper
        return Polygon(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.lower.copy(), self.upper.copy()

    def distance_to_boundary(self, points, dx: float | None = None) -> np.ndarray:
        """min over the axes of min(x − lower, upper − x): exact inside."""
        return _box_distance(_points(points, self.dim), self.lower, self.upper)

    def contains(self, points, dx: float | None = None) -> np.ndarray:
        return self.distance_to_boundary(points, dx) > 0.0

    def boundary_nodes(self, dx: float) -> BoundaryNodes:
        positions, surface, _ = self.polygon.boundary_nodes(dx)
        return BoundaryNodes(positions, surface, float(np.prod(self.upper - self.lower)))

    def boundary_facets(self, dx: float) -> np.ndarray:
        """(B, 2) the segments between consecutive boundary nodes."""
        return self.polygon.boundary_facets(dx)


@dataclass(frozen=True, eq=False)
class Disc:
    """The disc |x − center| < radius.

    At spacing dx, Ω_h is the inscribed regular polygon with M = max(8, round(2πR/dx))
    vertices c + R(cos 2πk/M, sin 2πk/M), k = 0 … M−1, which are the boundary nodes;
    |Ω_h| = (M/2) R² sin(2π/M), below πR² by about (2π³/3) R²/M².
    """

    center: np.ndarray
    radius: float
    dim: ClassVar[int] = 2

    def __post_init__(self) -> None:
        _set_round(self, self.dim)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.center - self.radius, self.center + self.radius

    def vertex_count(self, dx: float) -> int:
        """M = max(8, round(2πR/dx)), the number of boundary nodes at spacing dx."""
        return max(8, int(np.rint(2.0 * np.pi * self.radius / check_positive(dx, "dx"))))

    def distance_to_boundary(self, points, dx: float | None = None) -> np.ndarray:
        """R − |x − c| for the circle; for the M-gon, a cos(π/M) − max_k n_k·(x − c).

        The nearest edge line of the regular polygon is the one whose angular sector
        holds x, so the polygon distance costs O(1) per point; it is exact inside.
        """
        offset = _points(points, self.dim) - self.center
        rho = np.hypot(offset[:, 0], offset[:, 1])
        if dx is None:
            return self.radius - rho
        count = self.vertex_count(dx)
        sector = 2.0 * np.pi / count
        angle = np.arctan2(offset[:, 1], offset[:, 0]) % (2.0 * np.pi)
        normal_angle = (np.floor(angle / sector) + 0.5) * sector
        return self.radius * np.cos(np.pi / count) - rho * np.cos(angle - normal_angle)

    def contains(self, points, dx: float | None = None) -> np.ndarray:
        return self.distance_to_boundary(points, dx) > 0.0

    def boundary_nodes(self, dx: float) -> BoundaryNodes:
        count = self.vertex_count(dx)
        angle = 2.0 * np.pi * np.arange(count) / count
        unit = np.stack([np.cos(angle), np.sin(angle)], axis=1)
        positions = self.center + self.radius * unit
        measure = 0.5 * count * self.radius**2 * np.sin(2.0 * np.pi / count)
        return BoundaryNodes(positions, _hat_quadrature_2d(positions), float(measure))

    def boundary_facets(self, dx: float) -> np.ndarray:
        """(M, 2) the edges of the inscribed M-gon (indices into the boundary nodes)."""
        return _closed_chain(self.vertex_count(dx))


@dataclass(frozen=True, eq=False)
class Box:
    """The box [lower_x, upper_x] × [lower_y, upper_y] × [lower_z, upper_z].

    Axis k is split into m_k = max(1, round(L_k/dx)) segments of length h_k = L_k/m_k;
    the boundary nodes are the lattice nodes on the surface, in C order of their
    lattice index. On each face with outward normal n_f a node carries the trapezoidal
    weight h_a h_b × (1 inside the face, 1/2 on a face edge, 1/4 at a face corner), and
    Γ_i = Σ_{faces f ∋ i} n_f × weight. Ω_h = Ω.
    """

    lower: np.ndarray
    upper: np.ndarray
    dim: ClassVar[int] = 3

    def __post_init__(self) -> None:
        _set_box(self, self.dim)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.lower.copy(), self.upper.copy()

    def distance_to_boundary(self, points, dx: float | None = None) -> np.ndarray:
        """min over the axes of min(x − lower, upper − x): exact inside."""
        return _box_distance(_points(points, self.dim), self.lower, self.upper)

    def contains(self, points, dx: float | None = None) -> np.ndarray:
        return self.distance_to_boundary(points, dx) > 0.0

    def boundary_nodes(self, dx: float) -> BoundaryNodes:
        extent = self.upper - self.lower
        segments = np.maximum(1, np.rint(extent / check_positive(dx, "dx")).astype(np.int64))
        index = np.argwhere(_lattice_surface(segments))
        at_low, at_high = index == 0, index == segments
        spacing = extent / segments
        positions = self.lower + index * spacing
        positions = np.where(at_high, self.upper, positions)
        surface = _trapezoidal_face_quadrature(spacing, at_low, at_high)
        return BoundaryNodes(positions, surface, float(np.prod(extent)))

    def boundary_facets(self, dx: float) -> np.ndarray:
        """(F, 3) triangles covering the six faces, two per lattice cell of a face."""
        extent = self.upper - self.lower
        segments = np.maximum(1, np.rint(extent / check_positive(dx, "dx")).astype(np.int64))
        mask = _lattice_surface(segments)
        lookup = np.full(mask.shape, -1, dtype=np.int64)
        lookup[mask] = np.arange(int(mask.sum()))  # C order, as boundary_nodes lists them
        triangles = []
        for axis in range(3):
            for side in (0, -1):
                face = np.take(lookup, side if side == 0 else mask.shape[axis] - 1, axis=axis)
                a, b = face[:-1, :-1], face[1:, :-1]
                c, e = face[1:, 1:], face[:-1, 1:]
                triangles.append(np.stack([a, b, c], axis=-1).reshape(-1, 3))
                triangles.append(np.stack([a, c, e], axis=-1).reshape(-1, 3))
        return np.concatenate(triangles)


@dataclass(frozen=True, eq=False)
class Ball:
    """The ball |x − center| < radius.

    At spacing dx the boundary nodes are M = max(12, round(4πR²/dx²)) Fibonacci
    (golden-spiral) points on the sphere, z_k = 1 − (2k+1)/M, φ_k = k·π(3 − √5);
    Ω_h is their convex hull (scipy ``ConvexHull``), every triangle t oriented outwards
    with area A_t and unit normal n_t. Γ_i = Σ_{t ∋ i} A_t n_t / 3 and
    |Ω_h| = Σ_t det(a − c, b − c, e − c)/6 over the triangles (a, b, e).
    """

    center: np.ndarray
    radius: float
    dim: ClassVar[int] = 3

    def __post_init__(self) -> None:
        _set_round(self, self.dim)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.center - self.radius, self.center + self.radius

    def node_count(self, dx: float) -> int:
        """M = max(12, round(4πR²/dx²)), the number of boundary nodes at spacing dx."""
        return max(12, int(np.rint(4.0 * np.pi * (self.radius / check_positive(dx, "dx")) ** 2)))

    def distance_to_boundary(self, points, dx: float | None = None) -> np.ndarray:
        """R − |x − c| for the sphere; min_t (h_t − n_t·(x − c)) for the polyhedron.

        h_t is the distance from c to the plane of triangle t, n_t its outward normal.
        Inside the sphere this is the polyhedron's signed distance (exact inside, a
        convex body), found among the triangles whose normals are nearest the direction
        of x − c, with a certificate that no other triangle is nearer (brute force where
        that fails). Outside the sphere it is R − |x − c| < 0 for both.
        """
        offset = _points(points, self.dim) - self.center
        rho = np.linalg.norm(offset, axis=1)
        distance = self.radius - rho
        if dx is None:
            return distance
        positions, triangles = self._polyhedron(dx)
        normals, heights = _facet_planes(positions, triangles, self.center)
        in_sphere = np.flatnonzero(rho < self.radius)
        distance[in_sphere] = _nearest_plane_distance(
            offset[in_sphere], rho[in_sphere], normals, heights
        )
        return distance

    def contains(self, points, dx: float | None = None) -> np.ndarray:
        return self.distance_to_boundary(points, dx) > 0.0

    def boundary_nodes(self, dx: float) -> BoundaryNodes:
        positions, triangles = self._polyhedron(dx)
        corners = positions[triangles] - self.center
        doubled_area_normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
        surface = np.zeros_like(positions)
        for corner in range(3):
            np.add.at(surface, triangles[:, corner], doubled_area_normal / 6.0)
        measure = np.einsum("ij,ij->", corners[:, 0], np.cross(corners[:, 1], corners[:, 2])) / 6
        return BoundaryNodes(positions, surface, float(measure))

    def boundary_facets(self, dx: float) -> np.ndarray:
        """(T, 3) the outward triangles of the hull of the boundary nodes."""
        return self._polyhedron(dx)[1]

    def _polyhedron(self, dx: float) -> tuple[np.ndarray, np.ndarray]:
        """The Fibonacci nodes (M, 3) and their hull's outward triangles (T, 3)."""
        count = self.node_count(dx)
        positions = self.center + self.radius * _fibonacci_sphere(count)
        hull = ConvexHull(positions)
        if hull.vertices.size != count:
            raise InputError(
                f"the convex hull of the {count} sphere nodes misses "
                f"{count - hull.vertices.size} of them: dx = {dx} is too fine",
                argument="dx",
            )
        return positions, _orient_outwards(positions, hull.simplices, self.center)


# --- 2D boundary: edges, hat quadrature, distances -------------------------------------


def _closed_chain(count: int) -> np.ndarray:
    """(count, 2) the pairs (k, k + 1 mod count)."""
    k = np.arange(count)
    return np.stack([k, (k + 1) % count], axis=1)


def _edge_nodes(vertices: np.ndarray, dx: float) -> np.ndarray:
    """Split edge k into m_k = max(1, round(ℓ_k/dx)) segments; the segment starts, CCW."""
    edges = np.roll(vertices, -1, axis=0) - vertices
    segments = np.maximum(1, np.rint(np.linalg.norm(edges, axis=1) / dx).astype(np.int64))
    edge = np.repeat(np.arange(len(vertices)), segments)
    first_node = np.cumsum(segments) - segments
    fraction = (np.arange(segments.sum()) - first_node[edge]) / segments[edge]
    return vertices[edge] + fraction[:, None] * edges[edge]


def _hat_quadrature_2d(nodes: np.ndarray) -> np.ndarray:
    """Γ_i = (ℓ_a n_a + ℓ_b n_b)/2 = R(x_{i+1} − x_{i−1})/2 on a CCW closed polygon."""
    chord = np.roll(nodes, -1, axis=0) - np.roll(nodes, 1, axis=0)
    return 0.5 * np.stack([chord[:, 1], -chord[:, 0]], axis=1)


def _shoelace_area(vertices: np.ndarray) -> float:
    """Signed area (+ for CCW), computed about the mean vertex to limit cancellation."""
    local = vertices - vertices.mean(axis=0)
    following = np.roll(local, -1, axis=0)
    return float(0.5 * np.sum(local[:, 0] * following[:, 1] - following[:, 0] * local[:, 1]))


def _distance_to_segments(points: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """(M,) distance from each point to the nearest segment [start_k, end_k]."""
    nearest = np.full(len(points), np.inf)
    for a, b in zip(start, end):
        edge = b - a
        along = np.clip((points - a) @ edge / (edge @ edge), 0.0, 1.0)
        gap = points - (a + along[:, None] * edge)
        nearest = np.minimum(nearest, np.hypot(gap[:, 0], gap[:, 1]))
    return nearest


# --- 3D boundary: lattice faces, Fibonacci polyhedron ----------------------------------


def _trapezoidal_face_quadrature(
    spacing: np.ndarray, at_low: np.ndarray, at_high: np.ndarray
) -> np.ndarray:
    """Γ_i = Σ_faces n_f × (trapezoidal weight of node i on face f), for a box lattice."""
    end_factor = np.where(at_low | at_high, 0.5, 1.0) * spacing
    surface = np.zeros(at_low.shape)
    for axis in range(3):
        across = [other for other in range(3) if other != axis]
        face_weight = np.prod(end_factor[:, across], axis=1)
        surface[:, axis] = face_weight * (at_high[:, axis].astype(float) - at_low[:, axis])
    return surface


def _lattice_surface(segments: np.ndarray) -> np.ndarray:
    """Boolean mask of shape segments + 1, True on the lattice nodes of the box surface."""
    mask = np.zeros(tuple(segments + 1), dtype=bool)
    for axis in range(mask.ndim):
        face = [slice(None)] * mask.ndim
        face[axis] = [0, -1]
        mask[tuple(face)] = True
    return mask


def _fibonacci_sphere(count: int) -> np.ndarray:
    """(count, 3) golden-spiral points on the unit sphere."""
    k = np.arange(count)
    z = 1.0 - (2.0 * k + 1.0) / count
    r = np.sqrt(1.0 - z * z)
    phi = _GOLDEN_ANGLE * k
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _orient_outwards(positions: np.ndarray, triangles: np.ndarray, center) -> np.ndarray:
    """The triangles with their corners swapped where the normal points to ``center``."""
    a, b, e = (positions[triangles[:, corner]] for corner in range(3))
    normal = np.cross(b - a, e - a)
    inward = np.einsum("ij,ij->i", normal, (a + b + e) / 3.0 - center) < 0.0
    oriented = triangles.copy()
    oriented[inward, 1], oriented[inward, 2] = triangles[inward, 2], triangles[inward, 1]
    return oriented


def _facet_planes(positions, triangles, center) -> tuple[np.ndarray, np.ndarray]:
    """Unit outward normals n_t (T, 3) and distances h_t of the planes from ``center``."""
    a, b, e = (positions[triangles[:, corner]] - center for corner in range(3))
    normal = np.cross(b - a, e - a)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    return normal, np.einsum("ij,ij->i", normal, a)


def _nearest_plane_distance(
    offset: np.ndarray, rho: np.ndarray, normals: np.ndarray, heights: np.ndarray
) -> np.ndarray:
    """min_t (h_t − n_t·q) for q = x − c with |q| = rho, for planes tangent-ish to a sphere.

    First over the k = 8 planes with normals nearest u = q/|q|. A plane farther than the
    k-th, |n_t − u| ≥ δ, has n_t·u ≤ 1 − δ²/2 and so h_t − n_t·q ≥ h_min − |q|(1 − δ²/2):
    where that bound is no smaller than the candidates' minimum, the minimum is certified;
    elsewhere (near c, where the planes are nearly equidistant) it is taken over all.
    """
    direction = np.where(rho[:, None] > 0.0, offset, [0.0, 0.0, 1.0])
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    nearest = min(_NEAREST_PLANES, len(normals))
    gap, plane = cKDTree(normals).query(direction, k=nearest)
    gap, plane = gap.reshape(len(offset), nearest), plane.reshape(len(offset), nearest)
    candidate = heights[plane] - np.einsum("mkj,mj->mk", normals[plane], offset)
    distance = candidate.min(axis=1)
    bound = heights.min() - rho * (1.0 - 0.5 * gap[:, -1] ** 2)
    uncertified = np.flatnonzero((bound < distance) & (nearest < len(normals)))
    distance[uncertified] = _dense_plane_distance(offset[uncertified], normals, heights)
    return distance


def _dense_plane_distance(offset, normals, heights) -> np.ndarray:
    """min_t (h_t − n_t·q) over every plane, in chunks of about 4M entries."""
    rows = max(1, _DENSE_CHUNK // len(normals))
    parts = [
        (heights - offset[start : start + rows] @ normals.T).min(axis=1)
        for start in range(0, len(offset), rows)
    ]
    return np.concatenate(parts) if parts else np.empty(0)


def _box_distance(points: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """min over the axes of min(x − lower, upper − x)."""
    return np.minimum(points - lower, upper - points).min(axis=1)


# --- validation ------------------------------------------------------------------------


def _polygon_vertices(vertices, what: str = "vertices") -> np.ndarray:
    """(V, 2) float64 vertices of a simple ring, a repeated closing vertex dropped;
    ``what`` names the ring in errors (``vertices``, ``holes[k]``)."""
    argument = what.split("[")[0]
    vertices = float_array(vertices, argument)
    if vertices.ndim != 2 or vertices.shape[1] != 2:
        raise InputError(f"{what} must have shape (V, 2), got {vertices.shape}", argument=argument)
    if len(vertices) > 1 and np.array_equal(vertices[0], vertices[-1]):
        vertices = vertices[:-1]
    if len(vertices) < 3:
        raise InputError(
            f"{what}: a polygon needs at least 3 distinct vertices, got {len(vertices)}",
            argument=argument,
        )
    if not np.all(np.isfinite(vertices)):
        raise InputError(f"{what} must be finite", argument=argument)
    edges = np.roll(vertices, -1, axis=0) - vertices
    repeated = np.flatnonzero(~edges.any(axis=1))
    if repeated.size:
        raise InputError(
            f"{what}: vertex {repeated[0]} repeats the next one: edges must have a positive length",
            argument=argument,
        )
    _check_simple(vertices, what)
    return vertices


def _check_simple(vertices: np.ndarray, what: str = "vertices") -> None:
    """Raise unless the ring has a nonzero area and its edges meet only at shared ends,
    naming two edges that cross or touch (a ring that crosses itself, a bowtie, can have
    zero signed area: the area alone is checked only where the vertices lie on a line)."""
    argument = what.split("[")[0]
    if not np.any(_cross(vertices[1:] - vertices[0], vertices[1] - vertices[0])):
        raise InputError(
            f"{what}: the polygon has zero area (its vertices lie on a line)", argument=argument
        )
    pair = _meeting_edges(vertices)
    if pair is not None:
        count = len(vertices)
        first, second = pair
        a, b = vertices[first], vertices[(first + 1) % count]
        c, e = vertices[second], vertices[(second + 1) % count]
        proper = _cross(b - a, c - a) * _cross(b - a, e - a) < 0.0
        proper &= _cross(e - c, a - c) * _cross(e - c, b - c) < 0.0
        how = "crosses itself" if proper else "touches itself"
        raise InputError(
            f"{what}: the polygon is not simple, it {how}: edge {first} (vertices {first}, "
            f"{(first + 1) % count}) meets edge {second} (vertices {second}, "
            f"{(second + 1) % count})",
            argument=argument,
        )
    if _shoelace_area(vertices) == 0.0:
        raise InputError(
            f"{what}: the polygon has zero area (its vertices lie on a line)", argument=argument
        )


def _ring_name(k: int) -> str:
    return "the outer ring" if k == 0 else f"hole {k - 1}"


def _check_rings_apart(rings: Sequence[np.ndarray]) -> None:
    """Raise unless every hole lies inside the outer ring, outside the other holes, and
    no two rings touch (naming the rings and the edges that meet)."""
    for k in range(len(rings)):
        a, b = rings[k], np.roll(rings[k], -1, axis=0)
        for m in range(k + 1, len(rings)):
            c, e = rings[m], np.roll(rings[m], -1, axis=0)
            meet = segments_meet(a[:, None], b[:, None], c[None, :], e[None, :])
            if meet.any():
                i, j = np.argwhere(meet)[0]
                raise InputError(
                    f"{_ring_name(k)} and {_ring_name(m)} touch: edge {i} of the one meets "
                    f"edge {j} of the other",
                    argument="holes",
                )
    outer = rings[0]
    for k, hole in enumerate(rings[1:]):
        if not crossing_parity(hole[:1], outer, np.roll(outer, -1, axis=0))[0]:
            raise InputError(f"hole {k} lies outside the outer ring", argument="holes")
        for m, other in enumerate(rings[1:]):
            if m != k and crossing_parity(hole[:1], other, np.roll(other, -1, axis=0))[0]:
                raise InputError(f"hole {k} lies inside hole {m}", argument="holes")


def _meeting_edges(vertices: np.ndarray) -> tuple[int, int] | None:
    """A pair of edges (i, j) that meet other than at a shared end, or None.

    Edge k runs from vertex k to vertex k+1. Edges that are not neighbours must not
    touch; neighbours must not fold back onto each other.
    """
    count = len(vertices)
    a, b = vertices, np.roll(vertices, -1, axis=0)
    index = np.arange(count)
    separation = np.abs(index[:, None] - index[None, :])
    apart = (separation > 1) & (separation < count - 1)
    meet = apart & segments_meet(a[:, None], b[:, None], a[None, :], b[None, :])
    if meet.any():
        first, second = np.argwhere(meet)[0]
        return int(first), int(second)
    edges = b - a
    following = np.roll(edges, -1, axis=0)
    folds = (_cross(edges, following) == 0.0) & (np.einsum("ij,ij->i", edges, following) < 0.0)
    if folds.any():
        first = int(np.flatnonzero(folds)[0])
        return first, (first + 1) % count
    return None


def segments_meet(a, b, c, e) -> np.ndarray:
    """Whether the closed segments [a, b] and [c, e] share a point (broadcasting)."""
    side_c, side_e = _cross(b - a, c - a), _cross(b - a, e - a)
    side_a, side_b = _cross(e - c, a - c), _cross(e - c, b - c)
    proper = (side_c * side_e < 0.0) & (side_a * side_b < 0.0)
    touching = (
        ((side_c == 0.0) & _within(a, b, c))
        | ((side_e == 0.0) & _within(a, b, e))
        | ((side_a == 0.0) & _within(c, e, a))
        | ((side_b == 0.0) & _within(c, e, b))
    )
    return proper | touching


def _within(a, b, point) -> np.ndarray:
    """Whether ``point`` lies in the bounding box of the segment [a, b]."""
    low, high = np.minimum(a, b), np.maximum(a, b)
    return np.all((low <= point) & (point <= high), axis=-1)


def _cross(u, v) -> np.ndarray:
    """The 2D cross product u_x v_y − u_y v_x (broadcasting)."""
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _counterclockwise(vertices: np.ndarray) -> np.ndarray:
    """The vertices in counterclockwise order, the first vertex kept first."""
    if _shoelace_area(vertices) > 0.0:
        return vertices
    return np.roll(vertices[::-1], 1, axis=0).copy()


def _clockwise(vertices: np.ndarray) -> np.ndarray:
    """The vertices in clockwise order, the first vertex kept first."""
    if _shoelace_area(vertices) < 0.0:
        return vertices
    return np.roll(vertices[::-1], 1, axis=0).copy()


def _set_box(domain, dim: int) -> None:
    """Validate and freeze ``domain.lower`` < ``domain.upper`` (both of length dim)."""
    lower = _vector(domain.lower, dim, "lower")
    upper = _vector(domain.upper, dim, "upper")
    if np.any(upper <= lower):
        raise InputError(
            f"the box is empty or flat: need lower < upper on every axis, got lower = "
            f"{lower.tolist()}, upper = {upper.tolist()}",
            argument="upper",
        )
    object.__setattr__(domain, "lower", lower)
    object.__setattr__(domain, "upper", upper)


def _set_round(domain, dim: int) -> None:
    """Validate and freeze ``domain.center`` (length dim) and ``domain.radius`` > 0."""
    object.__setattr__(domain, "center", _vector(domain.center, dim, "center"))
    object.__setattr__(domain, "radius", check_positive(domain.radius, "radius"))


def _vector(value, dim: int, argument: str) -> np.ndarray:
    """``value`` as a finite read-only float64 vector of length dim."""
    vector = float_array(value, argument)
    if vector.shape != (dim,):
        raise InputError(
            f"{argument} must be a vector of length {dim}, got {np.shape(value)}",
            argument=argument,
        )
    if not np.all(np.isfinite(vector)):
        raise InputError(f"{argument} must be finite, got {vector.tolist()}", argument=argument)
    vector.setflags(write=False)
    return vector


def _points(points, dim: int) -> np.ndarray:
    """``points`` as a float64 (M, dim) array."""
    points = float_array(points, "points")
    if points.ndim != 2 or points.shape[1] != dim:
        raise InputError(
            f"points must have shape (M, {dim}), got {points.shape}", argument="points"
        )
    return points
