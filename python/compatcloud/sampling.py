"""Interior point samplers in an axis-aligned box (theory §1), pure NumPy/SciPy.

Each sampler returns an ``(M, d)`` float64 array of points of the box
``[lower, upper]`` and does nothing else: the cloud generators of
:mod:`compatcloud.clouds` shrink the box, filter by the domain and add the boundary.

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

import numpy as np

from .errors import InputError

__all__ = ["grid", "halton", "jittered", "random"]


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
    dx = _positive(dx, "dx")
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
    lower = _float_array(lower, "lower")
    upper = _float_array(upper, "upper")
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


def _float_array(value, argument: str) -> np.ndarray:
    """``value`` as a new float64 array, or InputError naming ``argument``."""
    try:
        return np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(
            f"{argument} must be an array of numbers, got {value!r}", argument=argument
        ) from None


def _count(count) -> int:
    """``count`` as a nonnegative int."""
    if isinstance(count, bool) or not isinstance(count, numbers.Integral) or count < 0:
        raise InputError(f"count must be a nonnegative integer, got {count!r}", argument="count")
    return int(count)


def _positive(value, argument: str) -> float:
    """``value`` as a positive finite float."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{argument} must be a number, got {value!r}", argument=argument) from None
    if not np.isfinite(number) or number <= 0.0:
        raise InputError(
            f"{argument} must be positive and finite, got {value!r}", argument=argument
        )
    return number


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
