"""Your own geometry: a cloud inside a closed surface (3D triangles) or a closed line mesh
(2D segments), from a file or from arrays.

:class:`Surface` is a domain (:class:`~compatcloud.geometry.domains.Domain`) made of the facets:

* checked: closed and manifold (every edge of a triangle, every end of a segment, shared
  by exactly two facets), orientable, and not crossing itself (no two facets that share
  no vertex intersect); otherwise InputError naming the edge or the facets;
* oriented outwards (:func:`~compatcloud.geometry.facets.oriented_facets`: several pieces are the
  outer boundary and its holes or cavities);
* brought to the spacing dx (:meth:`Surface.refined`). A surface finer than dx (its
  median edge shorter than COARSEN_BELOW · dx, as CAD exports and fine STL files are)
  is first coarsened to edges of about dx: in 2D each chain of segments between two
  corners (a turn sharper than CORNER_ANGLE) keeps its vertices about dx of arc apart,
  closer where a chord would stray more than SHAPE_TOLERANCE · dx / 2 from the file's
  vertices, and the corners; in 3D libigl's quadric decimation (``igl.qslim``, Garland and Heckbert
  1997) collapses edges down to the face count of triangles of edge dx, then flat edges
  are flipped (Delaunay flips that move the surface by at most FLIP_GAP · dx, none
  across a crease). Then every segment of length ℓ is split into max(1, round(ℓ/dx))
  equal pieces and triangles are refined by longest-edge bisection until no edge
  exceeds 1.5 dx (the longest edge split at its midpoint in both its triangles, so the
  surface stays closed; short edges are never split); a ``refine_floor`` f keeps every
  piece of a split at least f·dx long (edges split only above max(1.5, 2f) dx, segments
  into at most ⌊ℓ / (f·dx)⌋ pieces), which ``compatcloud pack`` uses to keep boundary
  nodes at its pair floor. A surface at about dx or coarser
  is only refined, so it keeps its own vertices and exactly its own shape. Quadric
  decimation is chosen because it keeps sharp edges and corners where they are (a
  vertex moves to the point nearest the planes of its collapsed faces: a cube stays a
  cube), its collapses keep the surface closed and manifold, and libigl is already a
  dependency (a C++ library kept by its authors, MPL-2.0). The remeshed surface is
  checked like the file (closed, oriented, not crossing itself); its sampled symmetric
  Hausdorff distance to the file and its change of volume (area in 2D) are
  :meth:`Surface.remesh_report`, and a distance above SHAPE_TOLERANCE · dx warns. The
  boundary nodes are the refined surface's vertices, its facets are the cloud's facets
  (the walls ``adapt`` and ``advect`` keep nodes inside) and Γ is their quadrature
  (:func:`~compatcloud.geometry.facets.boundary_quadrature`), exact for linear fields;
* inside test: the generalised winding number of the facets (Jacobson et al. 2013), > ½
  inside, by libigl's fast winding number in 3D, and the crossing parity of the
  segments in 2D (:func:`~compatcloud.geometry.facets.inside_facets`); distance to the facets by
  the core.

:func:`surface_cloud` reads STL, OBJ, PLY, OFF, GLB (trimesh) and every mesh format
meshio reads (its ``triangle`` cells, or ``line`` cells for a 2D boundary), or takes
``(vertices, facets)`` arrays.
"""

from __future__ import annotations

import functools
import heapq
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from .. import _core
from ..errors import InputError, check_positive
from .cloud import Cloud
from .domains import BoundaryNodes, segments_meet
from .facets import facet_vectors, inside_facets, oriented_facets, quadrature_of_oriented
from .sampling import check_margin, generate_cloud, spacing_from

__all__ = [
    "COARSEN_BELOW",
    "LONGEST_EDGE",
    "SHAPE_TOLERANCE",
    "TRIMESH_FORMATS",
    "RemeshReport",
    "Surface",
    "cloud_inside",
    "read_surface",
    "surface_cloud",
    "surface_remesh_report",
]

TRIMESH_FORMATS = (".stl", ".obj", ".ply", ".off", ".glb", ".gltf")
"""The suffixes read by trimesh; the others go to meshio."""

LONGEST_EDGE = 1.5
"""Triangles are bisected until no edge exceeds LONGEST_EDGE · dx: the edges then lie
between 0.75 dx and 1.5 dx (where the surface is not finer), their median about dx."""

COARSEN_BELOW = 0.5
"""A surface whose median edge (segment) is shorter than COARSEN_BELOW · dx is coarsened
to edges of about dx before it is refined; a coarser one is only refined."""

SHAPE_TOLERANCE = 0.25
"""The coarsened surface stays within SHAPE_TOLERANCE · dx of the file's (the sampled
symmetric Hausdorff distance); farther, :meth:`Surface.refined` warns."""

CORNER_ANGLE = 30.0
"""A 2D vertex where the boundary turns by more than CORNER_ANGLE degrees is a corner:
coarsening keeps it where it is."""

FLIP_GAP = 0.03
"""An edge flip after the decimation moves the surface by at most FLIP_GAP · dx (the
distance between the two diagonals of the flipped quadrilateral)."""

COLLAPSE_BELOW = 0.5
"""After the decimation and the bisection, edges shorter than COLLAPSE_BELOW · dx are
collapsed where the surface is flat (within FLIP_GAP · dx)."""

FLIP_CREASE = 20.0
"""No edge flip across two facets whose normals differ by more than FLIP_CREASE degrees
(creases and sharp edges stay as they are)."""

DISTANCE_REACH = 8.0
"""distance_to_boundary is exact up to DISTANCE_REACH · dx (a lower bound beyond)."""


@dataclass(frozen=True, eq=False)
class Surface:
    """A closed boundary given by ``vertices`` (V, d) and ``facets`` (F, d): triangles in
    3D, segments in 2D (:mod:`compatcloud.geometry.surfaces`). ``name`` labels the clouds.
    ``refine_floor``: when given (a fraction of dx in (0, 1]), refining to dx makes no
    piece shorter than refine_floor · dx — triangles are bisected down to
    max(LONGEST_EDGE, 2 · refine_floor) · dx and a segment of length ℓ is split into at
    most ⌊ℓ / (refine_floor · dx)⌋ pieces — so that the refinement puts no two boundary
    nodes closer than that (the file's own vertices stay where they are)."""

    vertices: np.ndarray
    facets: np.ndarray
    name: str = "surface"
    refine_floor: float | None = None
    dim: int = field(init=False)

    def __post_init__(self) -> None:
        vertices = np.array(self.vertices, dtype=np.float64)
        if vertices.ndim != 2 or vertices.shape[1] not in (2, 3) or len(vertices) < 3:
            raise InputError(
                f"vertices must have shape (V, 2) or (V, 3) with V ≥ 3, got {vertices.shape}",
                argument="vertices",
            )
        bad = np.flatnonzero(~np.isfinite(vertices).all(axis=1))
        if bad.size:
            raise InputError(f"vertex {bad[0]} is not finite", argument="vertices")
        if self.refine_floor is not None:
            floor = check_positive(self.refine_floor, "refine_floor")
            if floor > 1.0:
                raise InputError(
                    f"refine_floor must be at most 1 (a fraction of dx), got {floor:g}",
                    argument="refine_floor",
                )
            object.__setattr__(self, "refine_floor", floor)
        facets = oriented_facets(vertices, self.facets)
        _check_no_crossing(vertices, facets)
        _check_encloses(vertices, facets)
        used = np.unique(facets)
        if used.size < len(vertices):  # drop the vertices no facet uses
            vertices, facets = vertices[used], np.searchsorted(used, facets)
        for array in (vertices, facets):
            array.setflags(write=False)
        object.__setattr__(self, "vertices", vertices)
        object.__setattr__(self, "facets", facets)
        object.__setattr__(self, "dim", vertices.shape[1])

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    @functools.lru_cache(maxsize=4)  # noqa: B019 - a handful of spacings per surface
    def refined(self, dx: float) -> tuple[np.ndarray, np.ndarray]:
        """(nodes, facets) of the surface brought to the spacing ``dx``: coarsened first
        if it is finer than dx, then refined (:mod:`compatcloud.geometry.surfaces`). Warns when the
        coarsened surface strays farther than SHAPE_TOLERANCE · dx from the file's."""
        dx = check_positive(dx, "dx")
        vertices, facets = self._remeshed(dx)[:2]
        if self.dim == 2:
            return _split_segments(vertices, facets, dx, self.refine_floor)
        longest = (
            LONGEST_EDGE if self.refine_floor is None else max(LONGEST_EDGE, 2 * self.refine_floor)
        )
        return _bisect_triangles(vertices, facets, longest * dx)

    def remesh_report(self, dx: float) -> RemeshReport:
        """What bringing the surface to the spacing ``dx`` did to it (:class:`RemeshReport`)."""
        dx = check_positive(dx, "dx")
        vertices, facets, coarsened, seconds, hausdorff = self._remeshed(dx)
        nodes, refined = self.refined(dx)
        change = 0.0  # refining splits facets in place: the same shape
        if coarsened:
            change = _enclosed(vertices, facets) / _enclosed(self.vertices, self.facets) - 1.0
        return RemeshReport(
            dx=dx,
            coarsened=coarsened,
            file_vertices=len(self.vertices),
            file_median_edge=_median_edge(self.vertices, self.facets),
            nodes=len(nodes),
            facets=len(refined),
            hausdorff=hausdorff,
            tolerance=SHAPE_TOLERANCE * dx,
            volume_change=float(change),
            seconds=seconds,
        )

    @functools.lru_cache(maxsize=4)  # noqa: B019 - a handful of spacings per surface
    def _remeshed(self, dx: float) -> tuple[np.ndarray, np.ndarray, bool, float, float]:
        """(vertices, facets, coarsened, seconds, hausdorff): the surface coarsened to
        about dx when its median edge is below COARSEN_BELOW · dx, else itself."""
        if _median_edge(self.vertices, self.facets) >= COARSEN_BELOW * dx:
            return self.vertices, self.facets, False, 0.0, 0.0
        start = time.perf_counter()
        coarsen = _coarsen_segments if self.dim == 2 else _coarsen_triangles
        result = coarsen(self.vertices, self.facets, dx)
        if result is None:
            warnings.warn(
                f"{self.name}: its edges are finer than dx = {dx:g} (median "
                f"{_median_edge(self.vertices, self.facets):.3g}) but coarsening it gave no "
                "closed surface that does not cross itself: its own vertices are the "
                "boundary nodes",
                RuntimeWarning,
                stacklevel=4,
            )
            return self.vertices, self.facets, False, time.perf_counter() - start, 0.0
        vertices, facets = result
        hausdorff = _hausdorff(self.vertices, self.facets, vertices, facets, dx)
        seconds = time.perf_counter() - start
        if hausdorff > SHAPE_TOLERANCE * dx:
            warnings.warn(
                f"{self.name}: coarsened to dx = {dx:g}, it lies up to {hausdorff:.3g} "
                f"({hausdorff / dx:.2f} dx) from the file's surface, beyond the tolerance "
                f"SHAPE_TOLERANCE · dx = {SHAPE_TOLERANCE * dx:.3g}: features smaller than dx "
                "are lost; a smaller dx keeps them",
                RuntimeWarning,
                stacklevel=4,
            )
        return vertices, facets, True, seconds, hausdorff

    def boundary_nodes(self, dx: float):
        nodes, facets = self.refined(dx)  # refining keeps the outward orientation
        surface = quadrature_of_oriented(nodes, facets)
        measure = float(np.einsum("ij,ij->", surface, nodes) / self.dim)
        return BoundaryNodes(nodes.copy(), surface, measure)

    def boundary_facets(self, dx: float) -> np.ndarray:
        return self.refined(dx)[1].copy()

    def contains(self, points, dx: float | None = None) -> np.ndarray:
        """Inside the facets (:func:`~compatcloud.geometry.facets.inside_facets`: the winding
        number in 3D, the crossing parity in 2D): those of the surface brought to dx when
        given (the cloud's facets), else the file's."""
        vertices, facets = (self.vertices, self.facets) if dx is None else self._remeshed(dx)[:2]
        corners = np.ascontiguousarray(vertices[facets])
        return inside_facets(np.ascontiguousarray(points, dtype=np.float64), corners)

    def distance_to_boundary(self, points, dx: float | None = None) -> np.ndarray:
        """Signed distance to the facets (of the surface refined to dx when given): +
        inside. Exact up to DISTANCE_REACH · dx (or · the longest facet edge when dx is
        None), a lower bound beyond."""
        points = np.ascontiguousarray(points, dtype=np.float64)
        nodes, facets = (self.vertices, self.facets) if dx is None else self.refined(dx)
        corners = np.ascontiguousarray(nodes[facets])
        reach = dx if dx is not None else _longest_edge(nodes, facets)
        distance = _core.wall_distances(points, corners, 0.5 * DISTANCE_REACH * reach)
        return np.where(self.contains(points, dx), distance, -distance)


@dataclass(frozen=True)
class RemeshReport:
    """What :meth:`Surface.refined` did to a surface at the spacing ``dx``.

    ``coarsened``: whether the surface was finer than dx (median edge ``file_median_edge``
    below COARSEN_BELOW · dx) and was coarsened before it was refined; ``file_vertices``
    and ``nodes``: the vertices of the file and the boundary nodes at dx; ``facets``: the
    cloud's facets; ``hausdorff``: the sampled symmetric Hausdorff distance between the
    file's surface and the cloud's (0 when only refined: bisection keeps the shape);
    ``tolerance``: SHAPE_TOLERANCE · dx, the bound it is held to; ``volume_change``:
    the relative change of the enclosed volume (area in 2D); ``seconds``: the time the
    coarsening took.
    """

    dx: float
    coarsened: bool
    file_vertices: int
    file_median_edge: float
    nodes: int
    facets: int
    hausdorff: float
    tolerance: float
    volume_change: float
    seconds: float

    @property
    def within_tolerance(self) -> bool:
        return self.hausdorff <= self.tolerance


def _longest_edge(nodes: np.ndarray, facets: np.ndarray) -> float:
    corner = nodes[facets]
    return float(np.linalg.norm(corner - np.roll(corner, 1, axis=1), axis=2).max())


def _median_edge(nodes: np.ndarray, facets: np.ndarray) -> float:
    """The median length of the distinct edges (segments in 2D)."""
    d = facets.shape[1]
    edges = np.concatenate([facets[:, [k, (k + 1) % d]] for k in range(d if d == 3 else 1)])
    edges = np.unique(np.sort(edges, axis=1), axis=0)
    return float(np.median(np.linalg.norm(nodes[edges[:, 0]] - nodes[edges[:, 1]], axis=1)))


def _enclosed(nodes: np.ndarray, facets: np.ndarray) -> float:
    """|Ω| enclosed by outward facets: Σ s_f · x_f / d."""
    corner = nodes[facets]
    if nodes.shape[1] == 2:
        a, b = corner[:, 0], corner[:, 1]
        return float(0.5 * np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]))
    return float(np.einsum("ij,ij->", corner[:, 0], np.cross(corner[:, 1], corner[:, 2])) / 6.0)


def _surface_samples(nodes: np.ndarray, facets: np.ndarray, dx: float) -> np.ndarray:
    """Points on the facets: their vertices, their centres and, on each facet with an
    edge longer than dx/4, 8 more points of a fixed barycentric pattern (seeded, so the
    same every call)."""
    d = facets.shape[1]
    corner = nodes[facets]
    inner = corner.mean(axis=1)
    large = np.linalg.norm(corner - np.roll(corner, 1, axis=1), axis=2).max(axis=1) > dx / 4
    weights = np.random.default_rng(0).dirichlet(np.ones(d), size=8)
    extra = np.einsum("sk,fkx->fsx", weights, corner[large]).reshape(-1, nodes.shape[1])
    return np.ascontiguousarray(np.vstack([nodes[np.unique(facets)], inner, extra]))


def _hausdorff(nodes, facets, other_nodes, other_facets, dx: float) -> float:
    """The symmetric Hausdorff distance between two facet surfaces, sampled (each
    surface's points of :func:`_surface_samples` to the other's facets); exact below
    2 dx (the core's wall distances), 2 dx beyond."""
    farthest = 0.0
    first, second = (nodes, facets), (other_nodes, other_facets)
    for one, other in ((first, second), (second, first)):
        points = _surface_samples(*one, dx)
        corners = np.ascontiguousarray(other[0][other[1]])
        farthest = max(farthest, float(_core.wall_distances(points, corners, dx).max()))
    return farthest


def _coarsen_triangles(vertices, triangles, dx: float) -> tuple[np.ndarray, np.ndarray] | None:
    """The closed surface decimated by quadric error (libigl's qslim) to the face count
    of equilateral triangles of edge dx over its area, then evened out
    (:func:`_even_out`); the surface itself when it has no more faces than that; None
    when no valid surface comes of it (even with libigl's blocking of
    self-intersections)."""
    import igl

    corner = vertices[triangles]
    area = (
        0.5
        * np.linalg.norm(
            np.cross(corner[:, 1] - corner[:, 0], corner[:, 2] - corner[:, 0]), axis=1
        ).sum()
    )
    target = max(20, int(round(area / (np.sqrt(3.0) / 4.0 * dx**2))))
    if target >= len(triangles):  # short edges, yet no more faces than at dx: keep them
        return np.asarray(vertices), np.asarray(triangles)
    V = np.asfortranarray(vertices, dtype=np.float64)
    F = np.asfortranarray(triangles, dtype=np.int32)
    for block in (False, True):
        nodes, faces = igl.qslim(V, F, target, block)[:2]
        nodes = np.ascontiguousarray(nodes, dtype=np.float64)
        faces = np.ascontiguousarray(faces, dtype=np.int64)
        try:
            faces = oriented_facets(nodes, faces)
            nodes, faces = _even_out(nodes, faces, dx)
            _check_no_crossing(nodes, faces)
        except InputError:
            continue
        return nodes, faces
    return None


def _even_out(nodes: np.ndarray, triangles: np.ndarray, dx: float) -> tuple[np.ndarray, np.ndarray]:
    """A decimated surface brought to edges of about dx: flat edges flipped, long edges
    bisected down to LONGEST_EDGE · dx in halving steps with flips between them (so the
    long thin triangles decimation leaves on cylinders and planes are refined evenly),
    then short edges collapsed where flat and flipped once more."""
    gap = FLIP_GAP * dx
    faces = _flip_flat_edges(nodes, triangles, gap)
    limit = _longest_edge(nodes, faces)
    while limit > LONGEST_EDGE * dx:
        limit = max(LONGEST_EDGE * dx, limit / 2)
        nodes, faces = _bisect_triangles(nodes, faces, limit)
        faces = _flip_flat_edges(nodes, faces, gap)
    nodes, faces = _collapse_short_edges(nodes, faces, dx, gap)
    return nodes, _flip_flat_edges(nodes, faces, gap)


def _flip_flat_edges(nodes: np.ndarray, triangles: np.ndarray, gap: float) -> np.ndarray:
    """Delaunay edge flips on the flat parts of an oriented closed surface: the edge ab of
    the triangles abc and bad becomes cd when the angles at c and d add up to more than
    π, the two triangles' normals differ by at most FLIP_CREASE degrees, the diagonals
    ab and cd lie within ``gap`` of each other (the flip moves the surface by that at
    most), cd is not an edge yet and both new triangles face the old side. Decimation
    leaves fans of long thin triangles on surfaces flat in one direction (cylinders,
    planes); the flips give bisection triangles it refines evenly."""
    points = [np.asarray(p) for p in nodes]
    faces = [list(map(int, f)) for f in triangles]
    owners: dict[tuple[int, int], list[int]] = {}
    for f, face in enumerate(faces):
        for k in range(3):
            owners.setdefault(_key(face[k], face[(k + 1) % 3]), []).append(f)
    crease = np.cos(np.radians(FLIP_CREASE))
    queue = list(owners)
    budget = 20 * len(faces)
    while queue and budget > 0:
        key = queue.pop()
        if key not in owners:
            continue
        f, g = owners[key]
        a, b = key
        k = faces[f].index(a)
        if faces[f][(k + 1) % 3] != b:  # f runs b → a: swap the names
            f, g = g, f
            k = faces[f].index(a)
        c = faces[f][(k + 2) % 3]
        d = next(v for v in faces[g] if v != a and v != b)
        if c == d or _key(c, d) in owners:
            continue
        pa, pb, pc, pd = points[a], points[b], points[c], points[d]
        if _angle(pa - pc, pb - pc) + _angle(pa - pd, pb - pd) <= np.pi + 1e-9:
            continue
        nf, ng = np.cross(pb - pa, pc - pa), np.cross(pa - pb, pd - pb)
        if nf @ ng < crease * np.linalg.norm(nf) * np.linalg.norm(ng):
            continue
        across = np.cross(pb - pa, pd - pc)
        if abs((pb - pa) @ np.cross(pc - pa, pd - pa)) > gap * np.linalg.norm(across):
            continue
        side = nf / np.linalg.norm(nf) + ng / np.linalg.norm(ng)
        if np.cross(pd - pa, pc - pa) @ side <= 0 or np.cross(pb - pd, pc - pd) @ side <= 0:
            continue
        faces[f], faces[g] = [a, d, c], [d, b, c]
        del owners[key]
        owners[_key(c, d)] = [f, g]
        for edge, old, new in ((_key(a, d), g, f), (_key(b, c), f, g)):
            pair = owners[edge]
            pair[pair.index(old)] = new
        queue.extend([_key(a, d), _key(d, b), _key(b, c), _key(c, a)])
        budget -= 1
    return np.array(faces, dtype=np.int64)


def _collapse_short_edges(nodes: np.ndarray, triangles: np.ndarray, dx: float, gap: float):
    """Half-edge collapses of the edges shorter than COLLAPSE_BELOW · dx, shortest first:
    a vertex v merges into its neighbour u when the two share no neighbour but the two
    opposite vertices (the surface stays closed and manifold), no new edge exceeds
    LONGEST_EDGE · dx, every triangle of v moved to u keeps its side, and v lies within
    ``gap`` of the planes of those triangles (the surface moves by about that at most:
    flat parts and straight creases only). Returns (nodes, triangles) without the
    vertices merged away."""
    points = np.asarray(nodes, dtype=np.float64)
    faces = [list(map(int, f)) for f in triangles]
    alive = [True] * len(faces)
    around: list[set[int]] = [set() for _ in range(len(points))]
    for f, face in enumerate(faces):
        for v in face:
            around[v].add(f)

    def neighbours(v: int) -> set[int]:
        return {w for f in around[v] for w in faces[f]} - {v}

    def length(a: int, b: int) -> float:
        return float(np.linalg.norm(points[a] - points[b]))

    shortest = COLLAPSE_BELOW * dx
    longest = LONGEST_EDGE * dx
    edges = {_key(f[k], f[(k + 1) % 3]) for f in faces for k in range(3)}
    queue = [(length(a, b), a, b) for a, b in edges if length(a, b) < shortest]
    heapq.heapify(queue)
    while queue:
        ell, a, b = heapq.heappop(queue)
        if not around[a] or not around[b] or b not in neighbours(a):
            continue
        for v, u in ((a, b), (b, a)):
            if _try_collapse(points, faces, alive, around, v, u, longest, gap, neighbours):
                for w in neighbours(u):
                    if length(u, w) < shortest:
                        heapq.heappush(queue, (length(u, w), *_key(u, w)))
                break
    kept = np.array([f for f, ok in zip(faces, alive) if ok], dtype=np.int64)
    used = np.unique(kept)
    return points[used], np.searchsorted(used, kept)


def _try_collapse(points, faces, alive, around, v, u, longest, gap, neighbours) -> bool:
    """Merge vertex v into u (:func:`_collapse_short_edges`) if that is allowed."""
    shared = around[v] & around[u]
    if len(shared) != 2:
        return False
    opposite = {w for f in shared for w in faces[f]} - {u, v}
    if neighbours(v) & neighbours(u) != opposite:
        return False
    moved = around[v] - shared
    pu, pv = points[u], points[v]
    for f in moved:
        corner = points[[u if w == v else w for w in faces[f]]]
        before = np.cross(
            points[faces[f][1]] - points[faces[f][0]], points[faces[f][2]] - points[faces[f][0]]
        )
        after = np.cross(corner[1] - corner[0], corner[2] - corner[0])
        size = np.linalg.norm(after)
        if size == 0.0 or after @ before <= 0.5 * size * np.linalg.norm(before):
            return False
        if abs(after @ (pv - pu)) > gap * size:
            return False
        if max(np.linalg.norm(corner[k] - pu) for k in range(3)) > longest:
            return False
    for f in shared:
        alive[f] = False
        for w in faces[f]:
            around[w].discard(f)
    for f in moved:
        faces[f] = [u if w == v else w for w in faces[f]]
        around[u].add(f)
    around[v] = set()
    return True


def _angle(u: np.ndarray, v: np.ndarray) -> float:
    return float(np.arctan2(np.linalg.norm(np.cross(u, v)), u @ v))


def _coarsen_segments(vertices, segments, dx: float) -> tuple[np.ndarray, np.ndarray] | None:
    """Each closed chain of outward segments resampled at dx: between two corners (a
    turn sharper than CORNER_ANGLE degrees, kept where it is) a chain of arc length L
    keeps its vertices at about L / max(1, round(L/dx)) of arc from each other (a loop
    without corners at least 3), more where a chord would pass farther than
    SHAPE_TOLERANCE · dx / 2 from the vertices it skips; a chain that has no more
    segments than that stays as it is. None when the result crosses itself."""
    following = np.empty(len(vertices), dtype=np.int64)
    following[segments[:, 0]] = np.arange(len(segments))
    seen = np.zeros(len(segments), dtype=bool)
    rings = []
    for first in range(len(segments)):
        ring = []
        s = first
        while not seen[s]:
            seen[s] = True
            ring.append(segments[s, 0])
            s = following[segments[s, 1]]
        if ring:
            rings.append(vertices[ring])
    new_vertices, new_segments, count = [], [], 0
    for ring in rings:
        kept = _resample_ring(ring, dx)
        k = np.arange(len(kept))
        new_vertices.append(kept)
        new_segments.append(np.stack([k, (k + 1) % len(kept)], axis=1) + count)
        count += len(kept)
    nodes, lines = np.vstack(new_vertices), np.vstack(new_segments)
    try:
        _check_no_crossing(nodes, lines)
    except InputError:
        return None
    return nodes, lines


def _resample_ring(ring: np.ndarray, dx: float) -> np.ndarray:
    """The points of one closed ring (K, 2) resampled at dx (:func:`_coarsen_segments`)."""
    incoming = ring - np.roll(ring, 1, axis=0)
    outgoing = np.roll(incoming, -1, axis=0)
    sine = incoming[:, 0] * outgoing[:, 1] - incoming[:, 1] * outgoing[:, 0]
    turn = np.degrees(np.arctan2(np.abs(sine), np.einsum("ij,ij->i", incoming, outgoing)))
    corners = np.flatnonzero(turn > CORNER_ANGLE)
    closed = corners.size == 0
    if closed:
        corners = np.array([0])
    pieces = []
    for j, start in enumerate(corners):
        stop = corners[(j + 1) % len(corners)]
        chain = np.arange(start, stop + (len(ring) if stop <= start else 0) + 1) % len(ring)
        points = ring[chain]
        count = max(3 if closed else 1, int(round(_arc(points)[-1] / dx)))
        if count >= len(chain) - 1:
            pieces.append(points[:-1])
            continue
        step = _arc(points)[-1] / count
        pieces.append(points[_greedy_chords(points, step, 0.5 * SHAPE_TOLERANCE * dx)][:-1])
    return np.vstack(pieces)


def _arc(points: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])


def _greedy_chords(points: np.ndarray, step: float, tolerance: float) -> np.ndarray:
    """Indices of the points of a chain (its ends included) kept so that each chord spans
    about ``step`` of arc and passes within ``tolerance`` of the points it skips."""
    arc = _arc(points)
    kept = [0]
    while kept[-1] < len(points) - 1:
        i = kept[-1]
        j = int(np.argmin(np.abs(arc - (arc[i] + step))))
        j = min(max(j, i + 1), len(points) - 1)
        if len(points) - 1 - j < 0.5 * (j - i):  # a short last piece joins this one
            j = len(points) - 1
        while j > i + 1 and _chord_gap(points[i : j + 1]) > tolerance:
            j -= 1
        kept.append(j)
    return np.array(kept)


def _chord_gap(points: np.ndarray) -> float:
    """The farthest distance of the points from the chord between the first and last."""
    a, b = points[0], points[-1]
    t = b - a
    rel = points - a
    along = np.clip(rel @ t / (t @ t), 0.0, 1.0)
    return float(np.linalg.norm(rel - along[:, None] * t, axis=1).max())


def _split_segments(
    vertices, segments, dx: float, floor: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Each segment of length ℓ into max(1, round(ℓ/dx)) equal pieces, at most
    ⌊ℓ / (floor · dx)⌋ when ``floor`` is given; the ends shared."""
    start, end = vertices[segments[:, 0]], vertices[segments[:, 1]]
    length = np.linalg.norm(end - start, axis=1)
    pieces = np.maximum(1, np.rint(length / dx).astype(np.int64))
    if floor is not None:
        pieces = np.minimum(pieces, np.maximum(1, np.floor(length / (floor * dx)).astype(np.int64)))
    inner = pieces - 1
    first_new = len(vertices) + np.concatenate([[0], np.cumsum(inner)[:-1]])
    owner = np.repeat(np.arange(len(segments)), inner)
    step = np.arange(inner.sum()) - np.repeat(first_new - len(vertices), inner) + 1
    fraction = step / pieces[owner]
    new = start[owner] + fraction[:, None] * (end - start)[owner]
    nodes = np.vstack([vertices, new])
    chains = []
    for s in range(len(segments)):
        chain = [segments[s, 0], *range(first_new[s], first_new[s] + inner[s]), segments[s, 1]]
        chains.append(np.stack([chain[:-1], chain[1:]], axis=1))
    return nodes, np.concatenate(chains).astype(np.int64)


def _bisect_triangles(vertices, triangles, dx: float) -> tuple[np.ndarray, np.ndarray]:
    """Longest-edge bisection (Rivara) until no edge exceeds dx: the longest edge left is
    split at its midpoint in both triangles that share it (each into two, through the
    opposite vertex), so the surface stays closed and oriented, and short edges are
    never split."""
    nodes = [tuple(v) for v in np.asarray(vertices, dtype=np.float64)]
    faces = [list(map(int, f)) for f in triangles]
    owners: dict[tuple[int, int], list[int]] = {}
    for f, face in enumerate(faces):
        for k in range(3):
            owners.setdefault(_key(face[k], face[(k + 1) % 3]), []).append(f)

    def length(a: int, b: int) -> float:
        return float(np.linalg.norm(np.subtract(nodes[a], nodes[b])))

    queue = [(-length(a, b), a, b) for (a, b) in owners if length(a, b) > dx]
    heapq.heapify(queue)
    while queue:
        _, a, b = heapq.heappop(queue)
        key = _key(a, b)
        if key not in owners:
            continue  # already split
        middle = len(nodes)
        nodes.append(tuple(0.5 * (np.asarray(nodes[a]) + np.asarray(nodes[b]))))
        for f in owners.pop(key):
            face = faces[f]
            k = next(k for k in range(3) if _key(face[k], face[(k + 1) % 3]) == key)
            p, q, r = face[k], face[(k + 1) % 3], face[(k + 2) % 3]
            faces[f] = [p, middle, r]
            faces.append([middle, q, r])
            g = len(faces) - 1
            across = owners[_key(q, r)]
            across[across.index(f)] = g
            owners.setdefault(_key(p, middle), []).append(f)
            owners.setdefault(_key(middle, q), []).append(g)
            owners[_key(middle, r)] = [f, g]
            if length(middle, r) > dx:
                heapq.heappush(queue, (-length(middle, r), middle, r))
        half = 0.5 * length(a, b)
        if half > dx:
            for end in (a, b):
                heapq.heappush(queue, (-half, end, middle))
    return np.array(nodes, dtype=np.float64), np.array(faces, dtype=np.int64)


def _key(a: int, b: int) -> tuple[int, int]:
    return (a, b) if a < b else (b, a)


EMPTY_MEASURE = 1e-10
"""A closed piece of a boundary that encloses less than EMPTY_MEASURE · L^d (L the
longest side of the boundary's bounding box) encloses nothing: it is flat (or
degenerate)."""


def _check_encloses(vertices: np.ndarray, facets: np.ndarray) -> None:
    """InputError unless each closed piece of the oriented boundary (its facets connected
    through shared vertices) encloses a volume (2D: an area), |Σ_f s_f · x̄_f| / d, of
    more than EMPTY_MEASURE · L^d."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    dim = vertices.shape[1]
    count = len(vertices)
    rows = np.repeat(facets[:, 0], dim)
    graph = coo_matrix((np.ones(rows.size), (rows, facets.ravel())), shape=(count, count))
    pieces, label = connected_components(graph, directed=False)
    share = np.einsum("fk,fk->f", facet_vectors(vertices, facets), vertices[facets].mean(axis=1))
    measure = np.bincount(label[facets[:, 0]], share, pieces) / dim
    used = vertices[np.unique(facets)]
    extent = float(np.max(used.max(axis=0) - used.min(axis=0)))
    empty = np.flatnonzero(np.abs(measure) <= EMPTY_MEASURE * extent**dim)
    empty = empty[np.isin(empty, label[facets[:, 0]])]  # pieces of unused vertices: none
    if empty.size:
        what = "volume" if dim == 3 else "area"
        shape = "surface" if dim == 3 else "line mesh"
        piece = int(empty[0])
        first = int(np.flatnonzero(label[facets[:, 0]] == piece)[0])
        several = len(np.unique(label[facets[:, 0]])) > 1
        where = f" (the piece of facet {first})" if several else ""
        raise InputError(
            f"the {shape} encloses no {what}{where}: |Ω| = {abs(measure[piece]):.3g} inside "
            f"a bounding box {extent:.3g} across; it is flat or degenerate",
            argument="facets",
        )


def _check_no_crossing(vertices: np.ndarray, facets: np.ndarray) -> None:
    """InputError naming two facets that share no vertex and intersect."""
    corner = vertices[facets]
    centre = corner.mean(axis=1)
    radius = np.linalg.norm(corner - centre[:, None], axis=2).max(axis=1)
    pairs = cKDTree(centre).query_pairs(2.0 * radius.max(), output_type="ndarray")
    if len(pairs) == 0:
        return
    near = np.linalg.norm(centre[pairs[:, 0]] - centre[pairs[:, 1]], axis=1)
    pairs = pairs[near <= radius[pairs[:, 0]] + radius[pairs[:, 1]]]
    shares = (facets[pairs[:, 0], :, None] == facets[pairs[:, 1], None, :]).any(axis=(1, 2))
    pairs = pairs[~shares]
    if len(pairs) == 0:
        return
    if vertices.shape[1] == 2:
        a, b = corner[pairs[:, 0], 0], corner[pairs[:, 0], 1]
        c, e = corner[pairs[:, 1], 0], corner[pairs[:, 1], 1]
        hit = segments_meet(a, b, c, e)
    else:
        hit = _triangles_cross(corner[pairs[:, 0]], corner[pairs[:, 1]])
    if hit.any():
        first, second = pairs[np.flatnonzero(hit)[0]]
        kind = "segments" if vertices.shape[1] == 2 else "triangles"
        raise InputError(
            f"the boundary crosses itself: {kind} {first} {facets[first].tolist()} and "
            f"{second} {facets[second].tolist()} intersect",
            argument="facets",
        )


def _triangles_cross(t: np.ndarray, u: np.ndarray) -> np.ndarray:
    """(P,) whether an edge of triangle t_p pierces u_p or an edge of u_p pierces t_p."""
    hit = np.zeros(len(t), dtype=bool)
    for one, other in ((t, u), (u, t)):
        for k in range(3):
            hit |= _segment_hits_triangle(one[:, k], one[:, (k + 1) % 3], other)
    return hit


def _segment_hits_triangle(p: np.ndarray, q: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Möller–Trumbore: whether the closed segment [p, q] meets the triangle (P, 3, 3)."""
    direction = q - p
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    h = np.cross(direction, e2)
    det = np.einsum("pk,pk->p", e1, h)
    scale = (
        np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1) * np.linalg.norm(direction, axis=1)
    )
    ok = np.abs(det) > 1e-12 * scale
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = p - tri[:, 0]
    u = inv * np.einsum("pk,pk->p", s, h)
    qv = np.cross(s, e1)
    v = inv * np.einsum("pk,pk->p", direction, qv)
    t = inv * np.einsum("pk,pk->p", e2, qv)
    return ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0) & (t <= 1)


def read_surface(source, dim: int | None = None) -> tuple[np.ndarray, np.ndarray, str]:
    """(vertices, facets, name) of ``source``: a path (:mod:`compatcloud.geometry.surfaces`)
    or a pair of arrays. ``dim`` 2 takes the line cells of a mesh file (z must be 0)."""
    if isinstance(source, (str, Path)):
        path = Path(source)
        if not path.is_file():
            raise InputError(f"{path}: no such file", argument="source")
        if path.suffix.lower() in TRIMESH_FORMATS and dim != 2:
            vertices, facets = _read_trimesh(path)
        else:
            vertices, facets = _read_meshio(path, dim)
        return vertices, facets, path.name
    try:
        vertices, facets = source
    except (TypeError, ValueError):
        raise InputError(
            "source must be a path or a pair (vertices, facets)", argument="source"
        ) from None
    return np.asarray(vertices, dtype=np.float64), np.asarray(facets), "surface"


def _read_trimesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    try:
        # unprocessed first: processing drops the triangles of non-finite vertices,
        # which would leave a hole where the file has a bad number
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as error:  # trimesh raises whatever its loaders raise
        raise InputError(f"{path}: trimesh cannot read it ({error})", argument="source") from None
    if len(mesh.faces) == 0:
        raise InputError(f"{path}: no triangles in the file", argument="source")
    _check_finite(path, np.asarray(mesh.vertices), np.asarray(mesh.faces))
    mesh.merge_vertices()  # the coincident vertices of STL's separate triangles
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def _check_finite(path: Path, vertices: np.ndarray, facets: np.ndarray) -> None:
    """InputError naming the first facet of the file with a non-finite (NaN, infinite)
    vertex, its corner and coordinates, or the first such vertex if no facet uses it."""
    bad = ~np.isfinite(vertices).all(axis=1)
    if not bad.any():
        return
    kind = "triangle" if facets.shape[1] == 3 else "segment"
    inside = ((facets >= 0) & (facets < len(vertices))).all(axis=1)  # others: checked later
    used = np.flatnonzero(inside & bad[np.where(inside[:, None], facets, 0)].any(axis=1))
    if used.size:
        facet = int(used[0])
        corner = int(np.flatnonzero(bad[facets[facet]])[0])
        vertex = int(facets[facet, corner])
        raise InputError(
            f"{path}: {kind} {facet} has a non-finite vertex: its corner {corner} (vertex "
            f"{vertex}) is {vertices[vertex].tolist()}",
            argument="source",
        )
    vertex = int(np.flatnonzero(bad)[0])
    raise InputError(
        f"{path}: vertex {vertex} is not finite: {vertices[vertex].tolist()}", argument="source"
    )


def _read_meshio(path: Path, dim: int | None) -> tuple[np.ndarray, np.ndarray]:
    import meshio

    try:
        mesh = meshio.read(path)
    except Exception as error:  # meshio raises ReadError, KeyError, ... by format
        raise InputError(f"{path}: meshio cannot read it ({error})", argument="source") from None
    points = np.asarray(mesh.points, dtype=np.float64)
    flat = points.shape[1] == 2 or not np.any(points[:, 2:])
    dim = dim or (2 if flat and not any(b.type == "triangle" for b in mesh.cells) else 3)
    kind = "line" if dim == 2 else "triangle"
    blocks = [b.data for b in mesh.cells if b.type == kind]
    if not blocks:
        found = ", ".join(sorted({b.type for b in mesh.cells})) or "none"
        raise InputError(
            f"{path}: no {kind} cells (found: {found}); a {dim}D boundary is made of them",
            argument="source",
        )
    facets = np.concatenate(blocks).astype(np.int64)
    _check_finite(path, points, facets)
    if dim == 2 and np.any(points[:, 2:]):
        raise InputError(f"{path}: a 2D line mesh must have z = 0", argument="source")
    return np.ascontiguousarray(points[:, :dim]), facets


def surface_cloud(
    source,
    n: float | None = None,
    *,
    dx: float | None = None,
    interior: str = "halton",
    seed: int | None = None,
    jitter: float = 0.25,
    margin: float = 0.5,
    dim: int | None = None,
) -> Cloud:
    """A cloud inside the closed surface ``source`` (a path or ``(vertices, facets)``;
    :mod:`compatcloud.geometry.surfaces`) at n nodes per unit length (dx = 1/n) or spacing ``dx``.

    Boundary nodes: the surface refined to dx, with Γ from its facets; interior nodes:
    the generator ``interior`` ("halton", "grid", "jittered", "random") over the bounding
    box, kept inside (winding number > ½) at distance ≥ margin·dx from the facets. The
    cloud's facets are the refined surface's. An open, non-manifold or self-crossing
    surface raises InputError naming the edge or the facets.
    """
    vertices, facets, name = read_surface(source, dim)
    domain = Surface(vertices, facets, name)
    return cloud_inside(
        domain, n, dx=dx, interior=interior, seed=seed, jitter=jitter, margin=margin
    )


def cloud_inside(
    surface: Surface,
    n: float | None = None,
    *,
    dx: float | None = None,
    interior: str = "halton",
    seed: int | None = None,
    jitter: float = 0.25,
    margin: float = 0.5,
) -> Cloud:
    """:func:`surface_cloud` of a :class:`Surface` already read and checked."""
    if check_margin(margin) > DISTANCE_REACH / 2:
        raise InputError(
            f"margin must be ≤ {DISTANCE_REACH / 2:g} for a surface, got {margin}",
            argument="margin",
        )
    return generate_cloud(surface, surface.name, n, dx, interior, seed, jitter, margin)


def surface_remesh_report(
    source, n: float | None = None, *, dx: float | None = None, dim: int | None = None
) -> RemeshReport:
    """What :func:`surface_cloud` does to the surface ``source`` at n nodes per unit
    length (dx = 1/n) or spacing ``dx`` (:class:`RemeshReport`: whether it was coarsened,
    the boundary nodes, the Hausdorff distance to the file's surface and the change of
    volume), without the interior nodes."""
    spacing = spacing_from(n, dx)[0]
    vertices, facets, name = read_surface(source, dim)
    return Surface(vertices, facets, name).remesh_report(spacing)
