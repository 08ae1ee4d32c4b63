"""Interior point samplers in an axis-aligned box (theory §1), pure NumPy/SciPy.

Each sampler returns an ``(M, d)`` float64 array of points of the box
``[lower, upper]`` and does nothing else; :func:`generate_cloud`, which every cloud
generator of :mod:`compatcloud.geometry.generators` and
:mod:`compatcloud.geometry.surfaces` calls, shrinks the box, filters the points by the
domain and adds the boundary nodes.

=============================================  =============================================
``halton(count, lower, upper, seed=None)``      Halton sequence, bases 2, 3, 5
``grid(lower, upper, dx)``                      lattice ``lower + k·dx`` strictly inside
``jittered(lower, upper, dx, jitter, seed)``    lattice + uniform jitter of ±jitter·dx
``random(count, lower, upper, seed=0)``         independent uniform points
=============================================  =============================================

Every random choice comes from a seed: the same arguments give the same points, bit for
bit.
"""

from __future__ import annotations

import inspect
import numbers
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError, check_positive, float_array
from .cloud import Cloud

if TYPE_CHECKING:
    from .domains import Domain

__all__ = [
    "INTERIOR_KINDS",
    "check_margin",
    "generate_cloud",
    "grid",
    "halton",
    "jittered",
    "random",
    "spacing_from",
]


def halton(count: int, lower, upper, seed: int | None = None) -> np.ndarray:
    """``count`` points of the Halton sequence scaled to the box ``[lower, upper)``.

    Coordinate k uses the k-th prime as base (2, 3, 5 for d = 1, 2, 3), through
    :class:`scipy.stats.qmc.Halton`. With ``seed=None`` the sequence is unscrambled and
    deterministic, and its first point (the origin, on the box's corner) is skipped, so
    the points are ``lower + u_j ⊙ (upper − lower)`` for j = 1 … count. With an integer
    seed the sequence is scrambled with ``numpy.random.default_rng(seed)``.
    """
    count = _count(count)
    lower, upper = _box(lower, upper)
    engine = _halton_engine(lower.size, seed)
    if seed is None:
        engine.fast_forward(1)
    unit = engine.random(count)
    return lower + unit * (upper - lower)


def grid(lower, upper, dx: float) -> np.ndarray:
    """The lattice points ``lower + k ⊙ dx`` (k ∈ ℕ^d, k ≥ 1) strictly inside the box.

    The lattice is anchored at ``lower`` with spacing ``dx`` along every axis; points on
    the box's faces (k = 0, or ``lower + k·dx = upper``) are left out. Rows run in
    C order of the integer index k (the last coordinate varies fastest).
    """
    lower, upper = _box(lower, upper)
    dx = check_positive(dx, "dx")
    axes = [_axis_ticks(low, high, dx) for low, high in zip(lower, upper)]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([coordinate.ravel() for coordinate in mesh], axis=1)


def jittered(lower, upper, dx: float, jitter: float = 0.25, seed: int = 0) -> np.ndarray:
    """The :func:`grid` lattice with each coordinate moved by U[−jitter·dx, jitter·dx].

    The offsets come from ``numpy.random.default_rng(seed)``. ``jitter`` is a fraction of
    dx in [0, 0.5], so that every point stays in its own lattice cell and no two points
    coincide. Points may leave the box by up to jitter·dx: the caller filters.
    """
    lattice = grid(lower, upper, dx)
    jitter = _fraction(jitter)
    rng = np.random.default_rng(_seed(seed))
    half_width = jitter * float(dx)
    return lattice + rng.uniform(-half_width, half_width, size=lattice.shape)


def random(count: int, lower, upper, seed: int = 0) -> np.ndarray:
    """``count`` independent points uniform in the box ``[lower, upper)``.

    Drawn with ``numpy.random.default_rng(seed).uniform``.
    """
    count = _count(count)
    lower, upper = _box(lower, upper)
    rng = np.random.default_rng(_seed(seed))
    return rng.uniform(lower, upper, size=(count, lower.size))


def _halton_engine(dim: int, seed: int | None):
    """A Halton engine, scrambled with ``default_rng(seed)`` unless seed is None.

    SciPy ≥ 1.15 names the generator argument ``rng``, older releases ``seed``; both take
    a Generator and give the same stream.
    """
    from scipy.stats import qmc  # imported here: scipy.stats is slow to import

    if seed is None:
        return qmc.Halton(dim, scramble=False)
    rng = np.random.default_rng(_seed(seed))
    keyword = "rng" if "rng" in inspect.signature(qmc.Halton).parameters else "seed"
    return qmc.Halton(dim, scramble=True, **{keyword: rng})


def _axis_ticks(low: float, high: float, dx: float) -> np.ndarray:
    """The coordinates low + k·dx, k ≥ 1, strictly below high."""
    ticks = low + dx * np.arange(1, int(np.ceil((high - low) / dx)) + 1)
    return ticks[ticks < high]


def _box(lower, upper) -> tuple[np.ndarray, np.ndarray]:
    """``lower`` and ``upper`` as float64 vectors of one length with lower < upper."""
    lower = float_array(lower, "lower")
    upper = float_array(upper, "upper")
    if lower.ndim != 1 or lower.size == 0:
        raise InputError(f"lower must be a nonempty vector, got {lower.tolist()}", argument="lower")
    if upper.shape != lower.shape:
        raise InputError(
            f"upper must have the length of lower ({lower.size}), got {upper.tolist()}",
            argument="upper",
        )
    for argument, corner in (("lower", lower), ("upper", upper)):
        if not np.all(np.isfinite(corner)):
            raise InputError(f"{argument} must be finite, got {corner.tolist()}", argument=argument)
    if np.any(upper <= lower):
        raise InputError(
            f"the box is empty or flat: need lower < upper on every axis, got lower = "
            f"{lower.tolist()}, upper = {upper.tolist()}",
            argument="upper",
        )
    return lower, upper


def _count(count) -> int:
    """``count`` as a nonnegative int."""
    if isinstance(count, bool) or not isinstance(count, numbers.Integral) or count < 0:
        raise InputError(f"count must be a nonnegative integer, got {count!r}", argument="count")
    return int(count)


def _fraction(jitter) -> float:
    """``jitter`` as a float in [0, 0.5]."""
    try:
        number = float(jitter)
    except (TypeError, ValueError):
        raise InputError(f"jitter must be a number, got {jitter!r}", argument="jitter") from None
    if not 0.0 <= number <= 0.5:
        raise InputError(
            f"jitter must be in [0, 0.5] (a fraction of dx), got {jitter!r}", argument="jitter"
        )
    return number


def _seed(seed) -> int:
    """``seed`` as a nonnegative int."""
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise InputError(f"seed must be a nonnegative integer, got {seed!r}", argument="seed")
    return int(seed)


INTERIOR_KINDS = ("halton", "grid", "jittered", "random")
"""The interior samplers, by name."""

_ROUNDING = 32.0 * np.finfo(np.float64).eps


def generate_cloud(
    domain: Domain,
    label: str,
    n: float | None,
    dx: float | None,
    interior: str,
    seed: int | None,
    jitter: float,
    margin: float,
) -> Cloud:
    """Boundary nodes of ``domain``, then its interior nodes of the sampler ``interior``
    at distance ≥ margin·dx from the boundary, as a Cloud named ``label`` (the
    generation of :mod:`compatcloud.geometry.generators`)."""
    spacing, resolution = spacing_from(n, dx)
    _check_node_count(domain, spacing, resolution, "n" if n is not None else "dx")
    kind = _interior_kind(interior)
    jitter = _fraction(jitter)
    margin = check_margin(margin)
    positions, surface, measure = domain.boundary_nodes(spacing)
    inner = _interior_nodes(domain, spacing, kind, seed, jitter, margin)
    if len(inner) == 0:
        raise InputError(
            f"no interior node of {label} lies at distance ≥ margin·dx = {margin * spacing:g} "
            f"from the boundary: {resolution} is too coarse (or margin = {margin:g} too wide)",
            argument="n" if n is not None else "dx",
        )
    points = np.concatenate([positions, inner])
    boundary = np.arange(len(points)) < len(positions)
    surface = np.concatenate([surface, np.zeros_like(inner)])
    name = _name(label, kind, resolution, seed, jitter, margin)
    facets = domain.boundary_facets(spacing)
    return Cloud(points, boundary, surface, spacing, measure, name, facets)


MAX_CANDIDATES = 2e8
"""The most interior candidates a generator draws (the bounding box's volume over dx^d):
beyond, the spacing is taken for a mistake of units (n per unit length on a part
measured in millimetres, say) and refused before any memory is spent."""


def _check_node_count(domain: Domain, spacing: float, resolution: str, argument: str) -> None:
    lower, upper = domain.bounds()
    count = float(np.prod((upper - lower) / spacing))
    if count > MAX_CANDIDATES:
        extent = ", ".join(f"{e:.4g}" for e in upper - lower)
        raise InputError(
            f"{resolution} gives a spacing {spacing:.3g} that would fill the domain's "
            f"bounding box (extent {extent}) with about {count:.2g} nodes; pass a larger "
            "dx (n is nodes per unit length, in the units of the coordinates)",
            argument=argument,
        )


def _interior_nodes(
    domain: Domain, dx: float, kind: str, seed: int | None, jitter: float, margin: float
) -> np.ndarray:
    """The candidates of ``kind`` at distance ≥ margin·dx from ∂Ω_h (and > 0).

    A slack of 32 ulp of the domain's largest coordinate absorbs the rounding of the
    samplers' affine maps, so that a point drawn on the face of the shrunk box is kept.
    """
    candidates = _candidates(domain, dx, kind, seed, jitter, margin)
    lower, upper = domain.bounds()
    slack = _ROUNDING * max(np.abs(lower).max(), np.abs(upper).max(), dx)
    distance = domain.distance_to_boundary(candidates, dx)
    keep = (distance >= margin * dx - slack) & (distance > slack)
    return candidates[keep]


def _candidates(
    domain: Domain, dx: float, kind: str, seed: int | None, jitter: float, margin: float
) -> np.ndarray:
    """The sampler's points for the bounding box of ``domain`` (see
    :mod:`compatcloud.geometry.generators`)."""
    lower, upper = domain.bounds()
    if kind == "grid":
        return grid(lower, upper, dx)
    if kind == "jittered":
        return jittered(lower, upper, dx, jitter, _seed_or_zero(seed))
    inner_lower, inner_upper = lower + margin * dx, upper - margin * dx
    if np.any(inner_upper <= inner_lower):
        return np.empty((0, domain.dim))
    count = int(np.rint(np.prod(inner_upper - inner_lower) / dx**domain.dim))
    if kind == "halton":
        return halton(count, inner_lower, inner_upper, seed)
    return random(count, inner_lower, inner_upper, _seed_or_zero(seed))


def spacing_from(n: float | None, dx: float | None) -> tuple[float, str]:
    """dx from exactly one of n (dx = 1/n) and dx, and the resolution as text."""
    if (n is None) == (dx is None):
        given = "both" if n is not None else "neither"
        raise InputError(
            f"give exactly one of n (nodes per unit length) and dx (node spacing); got {given}",
            argument="n",
        )
    if n is not None:
        return 1.0 / check_positive(n, "n"), f"n={n:g}"
    return check_positive(dx, "dx"), f"dx={dx:g}"


def _interior_kind(interior: str) -> str:
    """``interior`` if it names a sampler of INTERIOR_KINDS."""
    if interior not in INTERIOR_KINDS:
        raise InputError(
            f"unknown interior sampler {interior!r}; valid names: {', '.join(INTERIOR_KINDS)}",
            argument="interior",
        )
    return interior


def check_margin(margin: float) -> float:
    """``margin`` as a finite float ≥ 0."""
    try:
        number = float(margin)
    except (TypeError, ValueError):
        raise InputError(f"margin must be a number, got {margin!r}", argument="margin") from None
    if not np.isfinite(number) or number < 0.0:
        raise InputError(
            f"margin must be finite and ≥ 0 (a fraction of dx), got {margin!r}", argument="margin"
        )
    return number


def _seed_or_zero(seed: int | None) -> int:
    """The seed of the jittered and random samplers: 0 unless given."""
    return 0 if seed is None else seed


def _name(
    label: str, kind: str, resolution: str, seed: int | None, jitter: float, margin: float
) -> str:
    """A readable name, e.g. ``"unit_square/halton n=64"``, with non-default settings."""
    parts = [f"{label}/{kind}", resolution]
    if kind in ("jittered", "random") or (kind == "halton" and seed is not None):
        parts.append(f"seed={_seed_or_zero(seed)}")
    if kind == "jittered" and jitter != 0.25:
        parts.append(f"jitter={jitter:g}")
    if margin != 0.5:
        parts.append(f"margin={margin:g}")
    return " ".join(parts)
