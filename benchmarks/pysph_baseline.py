"""The optional PySPH baseline shared by ``bench_core.py`` and ``bench_adapt.py``.

PySPH (``pip install '.[bench]'``, see benchmarks/README.md) is imported lazily: this
module imports without it, and :func:`load` says why PySPH is missing instead of raising,
so the benchmarks skip their PySPH rows with a one-line note.

What is measured, with OpenMP on (``compyle.config.get_config().use_openmp = True``) and
the thread count :func:`load` sets (``OMP_NUM_THREADS`` when set, else the usable CPUs,
the count rayon uses by default):

- neighbour search: ``LinkedListNNPS(..., radius_scale=2, cache=True)`` (bounds, cell
  size, the linked-list binning, the per-thread neighbour buffers) followed by
  ``NeighborCache.find_all_neighbors()``, the OpenMP ``prange`` over every particle that
  PySPH's compiled accelerations run, which stores every particle's neighbours (self
  included, |x_i − x_j| < 2h, rows in linked-list order) in per-thread buffers; the
  lists are not concatenated into one CSR array. Optionally PySPH's
  ``spatially_order_particles`` + ``update()`` first (what its solver's
  ``--reorder-freq`` does), timed too.
- one adaptation iteration: ``SPHEvaluator.update()`` (re-binning after the move) and
  ``evaluate()`` of two groups — PySPH's ``SummationDensity`` with m = 1 (ρ_i = Σ_j W_ij)
  and :class:`ShepardGradient` (V_i = 1/ρ_i, g_i = Γ_i/V_i + Σ_j V_j ∇W_ij) — with
  PySPH's ``WendlandQuintic`` (Wendland C2, support 2h: the same W as compatcloud's
  ``wendland_c2``), compiled by PySPH to Cython with OpenMP; the capped move is then
  done in NumPy.

Building the ``ParticleArray`` (a copy of the coordinates into PySPH's format) and
compiling the equations are set-up and not timed.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import numpy as np

PYSPH_INSTALL = "pip install '.[bench]' (see benchmarks/README.md)"


def load() -> str:
    """'' when PySPH imports (OpenMP switched on, thread count set), else the reason."""
    try:
        from compyle.config import get_config
        from pysph.base import omp_threads
    except ImportError as error:
        return f"pysph is not importable ({error}): PySPH rows skipped; {PYSPH_INSTALL}"
    get_config().use_openmp = True
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count() or 1
    threads = int(os.environ.get("OMP_NUM_THREADS") or usable)
    omp_threads.set_number_of_threads(threads)
    return ""


def describe() -> str:
    """PySPH's version and its OpenMP thread count, for the header."""
    import compyle
    import cyarray
    import Cython
    import pysph
    from pysph.base import omp_threads

    return (
        f"pysph {pysph.__version__} (compyle {compyle.__version__}, cyarray "
        f"{cyarray.__version__}, Cython {Cython.__version__}), OpenMP threads = "
        f"{omp_threads.get_number_of_threads()}"
    )


def particles(points: np.ndarray, h: float, **props: np.ndarray) -> Any:
    """A fresh PySPH ParticleArray "nodes" holding ``points`` (x, y[, z]), h and ``props``."""
    from pysph.base.utils import get_particle_array

    coordinates = {name: points[:, k].copy() for k, name in enumerate("xyz"[: points.shape[1]])}
    array = get_particle_array(
        name="nodes", h=np.full(len(points), float(h)), **coordinates, **props
    )
    array.gid[:] = np.arange(len(points))  # the original numbering (unset: UINT_MAX)
    return array


# ------------------------------------------------------------------ neighbour search


def binning(array: Any, dim: int) -> Any:
    """LinkedListNNPS build alone: bounds, cell size and the linked-list binning."""
    from pysph.base.nnps import LinkedListNNPS

    return LinkedListNNPS(dim=dim, particles=[array], radius_scale=2.0)


def all_neighbours(array: Any, dim: int, ordered: bool = False) -> Any:
    """LinkedListNNPS build + every particle's neighbour list (OpenMP), the NNPS returned;
    ``ordered``: PySPH's spatial reordering of the array and a re-bin first."""
    from pysph.base.nnps import LinkedListNNPS

    nnps = LinkedListNNPS(dim=dim, particles=[array], radius_scale=2.0, cache=True)
    if ordered:
        nnps.spatially_order_particles(0)
        nnps.update()
    nnps.set_context(0, 0)
    nnps.cache[0].find_all_neighbors()
    return nnps


def neighbour_csr(nnps: Any, array: Any) -> tuple[np.ndarray, np.ndarray]:
    """The cached neighbour lists of ``nnps`` as a directed CSR (offsets, indices) in the
    original numbering (PySPH's ``gid``, which spatial reordering permutes along), rows in
    the original order, each row in PySPH's order. For checking only (a Python loop)."""
    from cyarray.carray import UIntArray

    gid = np.asarray(array.gid, dtype=np.int64)
    local = np.empty_like(gid)
    local[gid] = np.arange(len(gid))
    buffer = UIntArray()
    rows = []
    for i in local.tolist():
        nnps.get_nearest_particles(0, 0, i, buffer)
        rows.append(buffer.get_npy_array().copy())
    offsets = np.zeros(len(gid) + 1, dtype=np.int64)
    np.cumsum([len(row) for row in rows], out=offsets[1:])
    indices = gid[np.concatenate(rows).astype(np.int64)]
    return offsets, indices


# ---------------------------------------------------------------- adaptation iteration


def shepard_evaluator(points: np.ndarray, surface: np.ndarray, h: float) -> tuple[Any, Any]:
    """(ParticleArray, compiled SPHEvaluator) computing ρ = Σ W, V = 1/ρ and
    g = Γ/V + Σ_j V_j ∇W_ij on the 2D or 3D nodes (compiled with OpenMP; not timed)."""
    from pysph.base.kernels import WendlandQuintic
    from pysph.sph.basic_equations import SummationDensity
    from pysph.sph.equation import Group
    from pysph.tools.sph_evaluator import SPHEvaluator

    dim = points.shape[1]
    padded = np.zeros((len(points), 3))
    padded[:, :dim] = surface
    array = particles(
        points,
        h,
        m=np.ones(len(points)),
        sx=padded[:, 0].copy(),
        sy=padded[:, 1].copy(),
        sz=padded[:, 2].copy(),
        additional_props=["V", "gx", "gy", "gz"],
    )
    equations = [
        Group(equations=[SummationDensity(dest="nodes", sources=["nodes"])]),
        Group(equations=[_shepard_gradient_class()(dest="nodes", sources=["nodes"])]),
    ]
    evaluator = SPHEvaluator(
        arrays=[array], equations=equations, dim=dim, kernel=WendlandQuintic(dim=dim)
    )
    return array, evaluator


def _shepard_gradient_class() -> type:
    """The Equation V_i = 1/ρ_i, g_i = Γ_i ρ_i + Σ_j V_j ∇W_ij (defined once PySPH imports).

    PySPH runs a group's ``initialize`` over every particle before its ``loop``, so every
    source's V is set when the sums start. DWIJ is ∇_i W(x_i − x_j), zero at r = 0.
    """
    global _SHEPARD_GRADIENT
    if _SHEPARD_GRADIENT is None:
        from pysph.sph.equation import Equation

        class ShepardGradient(Equation):
            def initialize(self, d_idx, d_rho, d_V, d_gx, d_gy, d_gz):
                d_V[d_idx] = 1.0 / d_rho[d_idx]
                d_gx[d_idx] = 0.0
                d_gy[d_idx] = 0.0
                d_gz[d_idx] = 0.0

            def loop(self, d_idx, s_idx, s_V, d_gx, d_gy, d_gz, DWIJ):
                d_gx[d_idx] += s_V[s_idx] * DWIJ[0]
                d_gy[d_idx] += s_V[s_idx] * DWIJ[1]
                d_gz[d_idx] += s_V[s_idx] * DWIJ[2]

            def post_loop(self, d_idx, d_rho, d_gx, d_gy, d_gz, d_sx, d_sy, d_sz):
                d_gx[d_idx] += d_sx[d_idx] * d_rho[d_idx]
                d_gy[d_idx] += d_sy[d_idx] * d_rho[d_idx]
                d_gz[d_idx] += d_sz[d_idx] * d_rho[d_idx]

        _SHEPARD_GRADIENT = ShepardGradient
    return _SHEPARD_GRADIENT


_SHEPARD_GRADIENT: type | None = None


def shepard_state(array: Any, evaluator: Any, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Re-bin (the nodes moved) and evaluate: (g (N, dim), V (N,)) as fresh arrays."""
    evaluator.update()
    evaluator.evaluate()
    g = np.stack([getattr(array, f"g{c}") for c in "xyz"[:dim]], axis=1)
    return g, np.array(array.V)


def timed(setup: Callable[[], Any], function: Callable[[Any], Any], repeat: int) -> float:
    """Best wall-clock time of ``function(setup())`` over ``repeat`` runs, set-up untimed."""
    import gc
    import time

    best = float("inf")
    for _ in range(repeat):
        state = setup()
        gc.collect()
        start = time.perf_counter()
        result = function(state)
        best = min(best, time.perf_counter() - start)
        del result, state
    return best
