"""Your own geometry: a cloud inside a closed surface (3D triangles) or a closed line mesh
(2D segments), from a file or from arrays.

:class:`Surface` is a domain (:class:`~compatcloud.domains.Domain`) made of the facets:

* checked: closed and manifold (every edge of a triangle, every end of a segment, shared
  by exactly two facets), orientable, and not crossing itself (no two facets that share
  no vertex intersect); otherwise InputError naming the edge or the facets;
* oriented outwards (:func:`~compatcloud.facets.oriented_facets`: several pieces are the
  outer boundary and its holes or cavities);
* refined to the spacing dx: every segment of length ℓ split into max(1, round(ℓ/dx))
  equal pieces; triangles by longest-edge bisection until no edge exceeds 1.5 dx (the
  longest edge split at its midpoint in both its triangles, so the surface stays
  closed; short edges are never split). A surface finer than dx keeps its own vertices
  (decimate it first to get fewer boundary nodes). The
  boundary nodes are the refined surface's vertices, its facets are the cloud's facets
  (the walls ``adapt`` and ``advect`` keep nodes inside) and Γ is their quadrature
  (:func:`~compatcloud.facets.boundary_quadrature`), exact for linear fields;
* inside test: the generalised winding number of the facets (Jacobson et al. 2013), > ½
  inside, by libigl's fast winding number in 3D, and the crossing parity of the
  segments in 2D (:func:`~compatcloud.facets.inside_facets`); distance to the facets by
  the core.

:func:`surface_cloud` reads STL, OBJ, PLY, OFF, GLB (trimesh) and every mesh format
meshio reads (its ``triangle`` cells, or ``line`` cells for a 2D boundary), or takes
``(vertices, facets)`` arrays.
"""

from __future__ import annotations

import functools
import heapq
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from . import _core
from .cloud import Cloud
from .errors import InputError
from .facets import facet_vectors, inside_facets, oriented_facets, quadrature_of_oriented
from .sampling import _positive

__all__ = [
    "LONGEST_EDGE",
    "TRIMESH_FORMATS",
    "Surface",
    "cloud_inside",
    "read_surface",
    "surface_cloud",
]

TRIMESH_FORMATS = (".stl", ".obj", ".ply", ".off", ".glb", ".gltf")
"""The suffixes read by trimesh; the others go to meshio."""

LONGEST_EDGE = 1.5
"""Triangles are bisected until no edge exceeds LONGEST_EDGE · dx: the edges then lie
between 0.75 dx and 1.5 dx (where the surface is not finer), their median about dx."""

DISTANCE_REACH = 8.0
"""distance_to_boundary is exact up to DISTANCE_REACH · dx (a lower bound beyond)."""


@dataclass(frozen=True, eq=False)
class Surface:
    """A closed boundary given by ``vertices`` (V, d) and ``facets`` (F, d): triangles in
    3D, segments in 2D (:mod:`compatcloud.surfaces`). ``name`` labels the clouds."""

    vertices: np.ndarray
    facets: np.ndarray
    name: str = "surface"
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
        """(nodes, facets) of the surface refined to the spacing ``dx``
        (:mod:`compatcloud.surfaces`)."""
        dx = _positive(dx, "dx")
        if self.dim == 2:
            return _split_segments(self.vertices, self.facets, dx)
        return _bisect_triangles(self.vertices, self.facets, LONGEST_EDGE * dx)

    def boundary_nodes(self, dx: float):
        from .domains import BoundaryNodes

        nodes, facets = self.refined(dx)  # refining keeps the outward orientation
        surface = quadrature_of_oriented(nodes, facets)
        measure = float(np.einsum("ij,ij->", surface, nodes) / self.dim)
        return BoundaryNodes(nodes.copy(), surface, measure)

    def boundary_facets(self, dx: float) -> np.ndarray:
        return self.refined(dx)[1].copy()

    def contains(self, points, dx: float | None = None) -> np.ndarray:
        """Inside the facets (:func:`~compatcloud.facets.inside_facets`: the winding
        number in 3D, the crossing parity in 2D)."""
        corners = np.ascontiguousarray(self.vertices[self.facets])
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
        return np.where(self.contains(points), distance, -distance)


def _longest_edge(nodes: np.ndarray, facets: np.ndarray) -> float:
    corner = nodes[facets]
    return float(np.linalg.norm(corner - np.roll(corner, 1, axis=1), axis=2).max())


def _split_segments(vertices, segments, dx: float) -> tuple[np.ndarray, np.ndarray]:
    """Each segment of length ℓ into max(1, round(ℓ/dx)) equal pieces; the ends shared."""
    start, end = vertices[segments[:, 0]], vertices[segments[:, 1]]
    pieces = np.maximum(1, np.rint(np.linalg.norm(end - start, axis=1) / dx).astype(np.int64))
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
        from .domains import _segments_meet

        a, b = corner[pairs[:, 0], 0], corner[pairs[:, 0], 1]
        c, e = corner[pairs[:, 1], 0], corner[pairs[:, 1], 1]
        hit = _segments_meet(a, b, c, e)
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
    """(vertices, facets, name) of ``source``: a path (:mod:`compatcloud.surfaces`) or a pair of
    arrays. ``dim`` 2 takes the line cells of a mesh file (z must be 0)."""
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
    :mod:`compatcloud.surfaces`) at n nodes per unit length (dx = 1/n) or spacing ``dx``.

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
    from .clouds import _generate, _margin

    if _margin(margin) > DISTANCE_REACH / 2:
        raise InputError(
            f"margin must be ≤ {DISTANCE_REACH / 2:g} for a surface, got {margin}",
            argument="margin",
        )
    return _generate(surface, surface.name, n, dx, interior, seed, jitter, margin)
