"""Cloud generators (theory §1): boundary nodes with their quadrature, then interior nodes.

Every generator returns a :class:`~compatcloud.geometry.cloud.Cloud` whose nodes come in two
blocks: first the B boundary nodes (in the order of the domain's ``boundary_nodes``:
counterclockwise from the first vertex in 2D), then the interior nodes (in the order the
sampler drew them). ``cloud.boundary`` is True exactly on the first B rows, and
``cloud.surface`` holds Γ there and zeros below.

The resolution is ``n`` nodes per unit length (dx = 1/n) or ``dx`` itself: give exactly
one. Interior nodes come from ``interior`` = ``"halton"`` | ``"grid"`` | ``"jittered"`` |
``"random"`` and are kept only at distance ≥ margin·dx from the discretised boundary:

* halton, random: round(|B'| / dx^d) points drawn in the bounding box B shrunk by
  margin·dx on every side (|B'| its volume), then filtered by the domain;
* grid, jittered: the lattice lower + k·dx (k ≥ 1) of the bounding box, jittered by
  U[−jitter·dx, jitter·dx] per coordinate for ``"jittered"``, then filtered.

The talk's reference cloud is ``unit_square(n)``: 4n boundary nodes evenly spaced on
the edges and exactly (n − 1)² Halton interior nodes at least dx/2 from the boundary.

>>> cloud = unit_square(16)
>>> int(cloud.boundary.sum()), int(cloud.interior.sum())
(64, 225)
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from ..errors import InputError, check_choice, float_array
from .cloud import Cloud, node_points
from .domains import Ball, Box, Disc, Domain, Polygon, Rectangle
from .facets import check_nodes_inside, oriented_facets, quadrature_of_oriented
from .sampling import INTERIOR_KINDS, generate_cloud

__all__ = [
    "INTERIOR_KINDS",
    "SHAPES",
    "Shape",
    "ball",
    "box",
    "disc",
    "domain_cloud",
    "from_arrays",
    "l_shape",
    "polygon",
    "rectangle",
    "shape_domain",
    "unit_cube",
    "unit_square",
]

L_SHAPE_VERTICES = ((0.0, 0.0), (1.0, 0.0), (1.0, 0.5), (0.5, 0.5), (0.5, 1.0), (0.0, 1.0))
"""[0, 1]² minus [0.5, 1] × [0.5, 1], counterclockwise."""


def unit_square(
    n: float | None = None,
    *,
    dx: float | None = None,
    interior: str = "halton",
    seed: int | None = None,
    jitter: float = 0.25,
    margin: float = 0.5,
) -> Cloud:
    """The unit square [0, 1]²: 4n boundary nodes, (n−1)² interior nodes (halton, grid).

    With the defaults this is the talk's reference cloud. See
    :mod:`compatcloud.geometry.generators` for the arguments.
    """
    domain = Rectangle((0.0, 0.0), (1.0, 1.0))
    return generate_cloud(domain, "unit_square", n, dx, interior, seed, jitter, margin)


def rectangle(
    lower=(0.0, 0.0),
    upper=(1.0, 1.0),
    n: float | None = None,
    *,
    dx: float | None = None,
    interior: str = "halton",
    seed: int | None = None,
    jitter: float = 0.25,
    margin: float = 0.5,
) -> Cloud:
    """The rectangle [lower, upper]; each edge of length L gets max(1, round(L/dx)) segments."""
    domain = _DOMAINS["rectangle"](lower, upper)
    return generate_cloud(domain, "rectangle", n, dx, interior, seed, jitter, margin)


def disc(
    center=(0.5, 0.5),
    radius: float = 0.5,
    n: float | None = None,
    *,
    dx: float | None = None,
    interior: str = "halton",
    seed: int | None = None,
    jitter: float = 0.25,
    margin: float = 0.5,
) -> Cloud:
    """The disc |x − center| < radius, bounded by its inscribed regular M-gon.

    M = max(8, round(2π·radius/dx)) boundary nodes on the circle; |Ω_h| is the M-gon's
    area (M/2)·radius²·sin(2π/M), and interior nodes keep margin·dx from its edges.
    """
    domain = _DOMAINS["disc"](center, radius)
    return generate_cloud(domain, "disc", n, dx, interior, seed, jitter, margin)


def polygon(
    vertices,
    n: float | None = None,
    *,
    holes=(),
    dx: float | None = None,
    interior: str = "halton",
    seed: int | None = None,
    jitter: float = 0.25,
    margin: float = 0.5,
) -> Cloud:
    """A polygon with the outer ring ``vertices`` (V, 2) and the rings ``holes`` (a list
    of (V_k, 2) arrays), convex or not, each ring in either orientation; ``n`` nodes per
    unit length (dx = 1/n) or ``dx``.

    Each edge of length ℓ gets max(1, round(ℓ/dx)) segments; the boundary nodes run
    along the outer ring (counterclockwise from its first vertex), then along each hole
    (clockwise), with Γ pointing out of Ω (:class:`~compatcloud.geometry.domains.Polygon`).
    """
    domain = _DOMAINS["polygon"](vertices, holes)
    return generate_cloud(domain, "polygon", n, dx, interior, seed, jitter, margin)


def l_shape(
    n: float | None = None,
    *,
    dx: float | None = None,
    interior: str = "halton",
    seed: int | None = None,
    jitter: float = 0.25,
    margin: float = 0.5,
) -> Cloud:
    """The L-shaped polygon [0, 1]² minus [0.5, 1] × [0.5, 1] (|Ω| = 3/4)."""
    domain = Polygon(L_SHAPE_VERTICES)
    return generate_cloud(domain, "l_shape", n, dx, interior, seed, jitter, margin)


def box(
    lower=(0.0, 0.0, 0.0),
    upper=(1.0, 1.0, 1.0),
    n: float | None = None,
    *,
    dx: float | None = None,
    interior: str = "halton",
    seed: int | None = None,
    jitter: float = 0.25,
    margin: float = 0.5,
) -> Cloud:
    """The box [lower, upper] in 3D; its boundary nodes are the surface of a lattice.

    Axis k gets max(1, round(L_k/dx)) segments; Γ is the trapezoidal rule on each face.
    """
    domain = _DOMAINS["box"](lower, upper)
    return generate_cloud(domain, "box", n, dx, interior, seed, jitter, margin)


def unit_cube(
    n: float | None = None,
    *,
    dx: float | None = None,
    interior: str = "halton",
    seed: int | None = None,
    jitter: float = 0.25,
    margin: float = 0.5,
) -> Cloud:
    """The unit cube [0, 1]³: 6n² + 2 boundary nodes, (n−1)³ interior (halton, grid)."""
    domain = Box((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
    return generate_cloud(domain, "unit_cube", n, dx, interior, seed, jitter, margin)


def ball(
    center=(0.5, 0.5, 0.5),
    radius: float = 0.5,
    n: float | None = None,
    *,
    dx: float | None = None,
    interior: str = "halton",
    seed: int | None = None,
    jitter: float = 0.25,
    margin: float = 0.5,
) -> Cloud:
    """The ball |x − center| < radius, bounded by a triangulated Fibonacci polyhedron.

    M = max(12, round(4π·radius²/dx²)) boundary nodes on the sphere; |Ω_h| is the
    polyhedron's volume, and interior nodes keep margin·dx from its faces.
    """
    domain = _DOMAINS["ball"](center, radius)
    return generate_cloud(domain, "ball", n, dx, interior, seed, jitter, margin)


def surface(
    file,
    n: float | None = None,
    *,
    dx: float | None = None,
    interior: str = "halton",
    seed: int | None = None,
    jitter: float = 0.25,
    margin: float = 0.5,
) -> Cloud:
    """The cloud inside the closed surface (3D) or line mesh (2D) in ``file``:
    :func:`compatcloud.geometry.surfaces.surface_cloud` of a path, as scenes name it."""
    from .surfaces import surface_cloud

    return surface_cloud(file, n, dx=dx, interior=interior, seed=seed, jitter=jitter, margin=margin)


class Shape(NamedTuple):
    """A domain shape: its generator (a function of this module), its dimension ``dim``
    (None: the file given decides), the domain parameters the generator takes
    (``keys``) and those it cannot do without (``needs``)."""

    generate: Callable[..., Cloud]
    dim: int | None
    keys: tuple[str, ...] = ()
    needs: tuple[str, ...] = ()


SHAPES: dict[str, Shape] = {
    "unit_square": Shape(unit_square, 2),
    "rectangle": Shape(rectangle, 2, ("lower", "upper")),
    "disc": Shape(disc, 2, ("center", "radius")),
    "polygon": Shape(polygon, 2, ("vertices", "holes"), needs=("vertices",)),
    "l_shape": Shape(l_shape, 2),
    "unit_cube": Shape(unit_cube, 3),
    "box": Shape(box, 3, ("lower", "upper")),
    "ball": Shape(ball, 3, ("center", "radius")),
    "surface": Shape(surface, None, ("file",), needs=("file",)),
}
"""The domain shapes by name (each generated by the function of the same name): the one
registry of the domains, which a scene's ``[domain]`` table, the studies' ``domain=``
and :func:`domain_cloud` read."""


def _surface_domain(file) -> Domain:
    """The checked closed surface (or line mesh) of ``file``."""
    from .surfaces import Surface, read_surface

    vertices, facets, name = read_surface(file)
    try:
        return Surface(vertices, facets, name)
    except InputError as error:  # say which file
        raise InputError(f"{file}: {error}", argument=error.argument, node=error.node) from None


_DOMAINS: dict[str, Callable[..., Domain]] = {
    "unit_square": lambda: Rectangle((0.0, 0.0), (1.0, 1.0)),
    "rectangle": lambda lower, upper: Rectangle(_point(lower, "lower"), _point(upper, "upper")),
    "disc": lambda center, radius: Disc(_point(center, "center"), radius),
    "polygon": lambda vertices, holes: Polygon(vertices, tuple(holes)),
    "l_shape": lambda: Polygon(L_SHAPE_VERTICES),
    "unit_cube": lambda: Box((0.0, 0.0, 0.0), (1.0, 1.0, 1.0)),
    "box": lambda lower, upper: Box(_point(lower, "lower"), _point(upper, "upper")),
    "ball": lambda center, radius: Ball(_point(center, "center"), radius),
    "surface": _surface_domain,
}
"""The domain each shape's generator fills, from all of the shape's keys (in order)."""


def shape_domain(shape: str, **parameters) -> Domain:
    """The domain the generator of ``shape`` fills, built (and so checked) from its
    ``parameters`` without generating a node: a polygon's rings simple and apart, a
    radius positive, a surface file read, closed and not crossing itself; the
    generator's defaults for the keys not given. InputError naming the parameter (as
    :func:`domain_cloud`'s), for a surface file the file's."""
    import inspect

    check_choice(shape, SHAPES, "domain")
    keys, needs = SHAPES[shape].keys, SHAPES[shape].needs
    for key in parameters:
        if key not in keys:
            takes = f"only {', '.join(keys)}" if keys else "none"
            raise InputError(f"{shape} takes no {key} ({takes})", argument=key)
    for key in needs:
        if parameters.get(key) is None:
            raise InputError(f"a {shape} needs its {key}", argument=key)
    defaults = inspect.signature(SHAPES[shape].generate).parameters
    values = [parameters[k] if parameters.get(k) is not None else defaults[k].default for k in keys]
    return _DOMAINS[shape](*values)


def domain_cloud(
    shape: str,
    n: float | None = None,
    *,
    dx: float | None = None,
    interior: str = "halton",
    seed: int | None = None,
    jitter: float = 0.25,
    margin: float = 0.5,
    **parameters,
) -> Cloud:
    """The cloud of the domain ``shape`` (a name of :data:`SHAPES`) with its
    ``parameters`` (the shape's keys: ``center``/``radius``, ``lower``/``upper`` or
    ``vertices``; the generator's defaults otherwise), at n nodes per unit length.

    InputError for an unknown shape, a parameter the shape does not take or one it needs.
    """
    check_choice(shape, SHAPES, "domain")
    keys, needs = SHAPES[shape].keys, SHAPES[shape].needs
    for key in parameters:
        if key not in keys:
            takes = f"only {', '.join(keys)}" if keys else "none"
            raise InputError(f"{shape} takes no {key} ({takes})", argument=key)
    for key in needs:
        if parameters.get(key) is None:
            raise InputError(f"a {shape} needs its {key}", argument=key)
    return SHAPES[shape].generate(
        n=n, dx=dx, interior=interior, seed=seed, jitter=jitter, margin=margin, **parameters
    )


def from_arrays(
    points,
    boundary,
    surface=None,
    dx: float | None = None,
    measure: float | None = None,
    name: str = "user",
    facets=None,
    adapted: bool = False,
) -> Cloud:
    """A cloud from the user's own arrays: points (N, d), boundary (N,) (booleans or the
    numbers 0 and 1), Γ (N, d), or instead of Γ the boundary ``facets``.

    Without ``surface``, Γ is :func:`~compatcloud.geometry.facets.boundary_quadrature` of the
    ``facets`` (segments in 2D, triangles in 3D, between boundary nodes, in any
    orientation: they are oriented outwards), exact for linear fields.

    ``measure`` |Ω| defaults to Σ Γ_i·x_i / d (see :class:`~compatcloud.geometry.cloud.Cloud`).
    ``dx`` defaults to the spacing of nodes that fill Ω evenly, boundary nodes counting
    half (they own half a cell): dx = (|Ω| / (N_interior + N_boundary / 2))^(1/d), which
    is 1/n on an n × n grid of the unit square and the mean spacing of random points
    (the nearest-neighbour distance of random points is about half of it); where |Ω| is
    not positive, the median distance to the nearest other node. Pass the dx your cloud
    was made with when you know it: the support radius is h = hfac · dx. ``facets`` (F,
    d) int, the boundary facets, are needed only to move nodes. ``adapted``: whether the
    nodes were moved to reduce ∇*1 (:attr:`Cloud.adapted <compatcloud.geometry.cloud.Cloud>`).

    An interior node on a boundary node, or (with facets) outside the facets or on them,
    is an InputError naming the node.
    """
    points = node_points(points)
    boundary = boundary_flags(boundary, "boundary")
    if surface is None:
        surface, facets = _quadrature_of_facets(points, boundary, facets)
    measure = float("nan") if measure is None else measure
    cloud = Cloud(
        points, boundary, surface, 1.0 if dx is None else dx, measure, name, facets, adapted
    )
    if dx is None:
        cloud = dataclasses.replace(cloud, dx=filling_spacing(cloud))
    check_nodes_inside(cloud.points, cloud.interior, cloud.facets, cloud.dx, "points")
    return cloud


def _quadrature_of_facets(points, boundary: np.ndarray, facets) -> tuple[np.ndarray, np.ndarray]:
    """Γ and the outward-oriented facets, which must join boundary nodes only."""
    if facets is None:
        raise InputError(
            "give the boundary quadrature surface (Γ, (N, d)) or the boundary facets",
            argument="surface",
        )
    points = float_array(points, "points")
    if points.ndim != 2 or boundary.shape != (len(points),):
        raise InputError(
            f"boundary must have one flag per point: points {points.shape}, boundary "
            f"{boundary.shape}",
            argument="boundary",
        )
    oriented = oriented_facets(points, facets)
    inside = np.flatnonzero(~boundary[oriented].all(axis=1))
    if inside.size:
        facet = oriented[inside[0]]
        node = int(facet[~boundary[facet]][0])
        raise InputError(
            f"facet {int(inside[0])} {facet.tolist()} joins node {node}, which is not a "
            "boundary node",
            argument="facets",
            node=node,
        )
    return quadrature_of_oriented(points, oriented), oriented


def filling_spacing(cloud: Cloud) -> float:
    """dx = (|Ω| / (N_interior + N_boundary / 2))^(1/d), the spacing of nodes filling
    |Ω| evenly, boundary nodes counting half; the median distance to the nearest other
    node where |Ω| is not positive."""
    share = np.count_nonzero(cloud.interior) + 0.5 * np.count_nonzero(cloud.boundary)
    if np.isfinite(cloud.measure) and cloud.measure > 0.0 and share > 0.0:
        return float((cloud.measure / share) ** (1.0 / cloud.dim))
    return _median_spacing(cloud.points)


def boundary_flags(values, what: str) -> np.ndarray:
    """A boolean mask from booleans or the numbers 0 and 1, or InputError naming ``what``
    and the first node that is neither."""
    values = np.asarray(values)
    if values.ndim == 2 and values.shape[1] == 1:
        values = values[:, 0]
    if values.dtype == np.bool_:
        return values
    if values.ndim != 1:
        raise InputError(
            f"{what} must hold one flag per node, got shape {values.shape}", argument="boundary"
        )
    try:
        numbers = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{what} must hold booleans or 0/1", argument="boundary") from None
    bad = np.flatnonzero((numbers != 0.0) & (numbers != 1.0))
    if bad.size:
        raise InputError(
            f"{what} must be 0 or 1 (or booleans), node {bad[0]} has {values[bad[0]]!r}",
            argument="boundary",
            node=int(bad[0]),
        )
    return numbers == 1.0


def _point(value, argument: str):
    """``value`` unchanged, unless it is a number where a point is expected.

    Catches ``disc(64)``, which would set the center: the resolution is by keyword.
    """
    if np.ndim(value) == 0:
        raise InputError(
            f"{argument} must be a point (a sequence of coordinates), got {value!r}; "
            "pass the resolution by keyword, e.g. n=64",
            argument=argument,
        )
    return value


def _median_spacing(points) -> float:
    """The median over the nodes of the distance to the nearest other node."""
    points = float_array(points, "points")
    if points.ndim != 2 or len(points) < 2 or not np.all(np.isfinite(points)):
        raise InputError(
            "dx cannot be inferred: points must be a finite (N, d) array with N ≥ 2 "
            f"(got shape {points.shape}); pass dx",
            argument="dx",
        )
    distance, _ = cKDTree(points).query(points, k=2)
    spacing = float(np.median(distance[:, 1]))
    if spacing <= 0.0:
        raise InputError(
            "dx cannot be inferred: more than half of the nodes coincide with another node",
            argument="dx",
        )
    return spacing
