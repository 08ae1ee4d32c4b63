"""One adaptation iteration at 10^6 nodes: the Rust core against NumPy/SciPy.

An iteration with the SPH residual and Shepard volumes is: neighbours within 2h,
V_i = 1/Σ_j W_ij, g_i = ∇*_i 1 = Γ_i/V_i + Σ_j V_j ∇W_ij, and the capped move
x_i ← x_i − τ V_i g_i with |δ_i| ≤ max_move · V_i^(1/d) (interior nodes only). The Rust
side is ``_core.cloud_state`` + ``_core.capped_move`` (which also keeps every node at
distance ≥ min_gap from the boundary facets); the NumPy side is
``reference.sph_shepard_state`` (cKDTree pairs + bincount) and the same cap in NumPy.
V and g must agree to 1e-10 (relative to their max) before the times count. The same
is then timed with the R1 residual (B_i included) for the Rust core.

When ``pysph`` imports (the optional ``bench`` extra, see benchmarks/README.md), the
same SPH iteration is timed with PySPH (``pysph_baseline.py``): ``SPHEvaluator.update()``
(PySPH's LinkedListNNPS re-binned, neighbours cached on first use) and ``evaluate()`` of
PySPH's ``SummationDensity`` (m = 1: ρ_i = Σ_j W_ij) and a ``ShepardGradient`` equation
(V_i = 1/ρ_i, g_i = Γ_i/V_i + Σ_j V_j ∇W_ij), ``WendlandQuintic`` (Wendland C2, support
2h, compatcloud's ``wendland_c2``), compiled to Cython with OpenMP on OMP_NUM_THREADS
threads (all usable CPUs when unset); then the same capped move in NumPy (no wall
clamp, like the NumPy side). Its V and g are checked against the NumPy ones to 1e-10
before its time counts; building the ParticleArray and compiling are set-up, untimed.

Run (after ``pip install .``):  python benchmarks/bench_adapt.py [--n 1000000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import time

import numpy as np
import pysph_baseline  # the optional PySPH baseline (this folder); imports without pysph
from timing import best_of

import compatcloud as cc
from compatcloud import _core, reference

HFAC = 1.3
MAX_MOVE = 0.2
TOLERANCE = 1e-10


def numpy_move(points, v, g, tau: float, boundary) -> np.ndarray:
    """The capped move in NumPy: x − τ V g, |δ_i| ≤ MAX_MOVE V_i^(1/2), boundary fixed."""
    delta = -tau * v[:, None] * g
    cap = MAX_MOVE * np.sqrt(v)
    length = np.sqrt(np.einsum("ij,ij->i", delta, delta))
    scale = np.minimum(1.0, cap / np.maximum(length, 1e-300))
    delta *= scale[:, None]
    delta[boundary] = 0.0
    return points + delta


def numpy_iteration(cloud: cc.Cloud, h: float, tau: float):
    """The NumPy/SciPy iteration: state, then the capped move."""
    g, v = reference.sph_shepard_state(cloud.points, cloud.surface, h)
    return numpy_move(cloud.points, v, g, tau, cloud.boundary), v, g


def pysph_iteration(array, evaluator, boundary, tau: float):
    """The PySPH iteration: re-bin + the two groups (OpenMP), then the capped move in NumPy
    on the positions held by the ParticleArray (left unmoved, so every repeat is alike)."""
    g, v = pysph_baseline.shepard_state(array, evaluator, 2)
    points = np.stack([array.x, array.y], axis=1)
    return numpy_move(points, v, g, tau, boundary), v, g


def rust_iteration(cloud, h, tau, facets, wall, gradient="sph"):
    """The Rust iteration: state, then the capped, wall-respecting move."""
    g, v, _ = _core.cloud_state(cloud.points, cloud.surface, "wendland_c2", h, gradient)
    proposed = np.ascontiguousarray(-tau * v[:, None] * g)
    moved, _, _ = _core.capped_move(
        cloud.points,
        np.ascontiguousarray(cloud.interior),
        proposed,
        np.sqrt(v),
        facets,
        wall,
        MAX_MOVE,
        0.25 * cloud.dx,
        2.0 * cloud.dx,
    )
    return moved, v, g


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", type=int, default=1_000_000, help="number of nodes")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    side = int(round(np.sqrt(args.n)))
    cloud = cc.unit_square(dx=1.0 / side, interior="jittered", seed=0)
    h = HFAC * cloud.dx
    tau = 0.1 * h**2 / cloud.dx**2
    facets = np.ascontiguousarray(cloud.points[cloud.facets])
    wall = _core.wall_distances(cloud.points, facets, 2.0 * cloud.dx)
    print(
        f"# bench_adapt {datetime.date.today()}  {platform.processor() or platform.machine()}"
        f"  cpus={os.cpu_count()}  N={cloud.n_nodes}"
    )

    t_numpy, (x_np, v_np, g_np) = best_of(lambda: numpy_iteration(cloud, h, tau), args.repeat)
    t_rust, (x_rs, v_rs, g_rs) = best_of(
        lambda: rust_iteration(cloud, h, tau, facets, wall), args.repeat
    )
    err_v = np.abs(v_rs - v_np).max() / np.abs(v_np).max()
    err_g = np.abs(g_rs - g_np).max() / np.abs(g_np).max()
    agree = err_v < TOLERANCE and err_g < TOLERANCE
    print(f"agreement: V {err_v:.1e}, g {err_g:.1e} -> {'ok' if agree else 'MISMATCH'}")
    inner = cloud.interior
    moved_np = np.abs(x_np - cloud.points)[inner].max() / cloud.dx
    moved_rs = np.abs(x_rs - cloud.points)[inner].max() / cloud.dx
    print(f"largest move: numpy {moved_np:.3f} dx, rust {moved_rs:.3f} dx")
    t_r1, _ = best_of(lambda: rust_iteration(cloud, h, tau, facets, wall, "r1"), args.repeat)
    t_pysph = bench_pysph(cloud, h, tau, v_np, g_np, x_np, args.repeat)
    print(f"{'iteration':<32} {'seconds':>9} {'ratio':>8}")
    print(f"{'numpy/scipy (SPH, Shepard)':<32} {t_numpy:>9.3f} {1.0:>8.1f}")
    if t_pysph is not None:
        print(f"{'pysph OpenMP (SPH, Shepard)':<32} {t_pysph:>9.3f} {t_numpy / t_pysph:>8.1f}")
    if agree:
        print(f"{'rust (SPH, Shepard)':<32} {t_rust:>9.3f} {t_numpy / t_rust:>8.1f}")
    print(f"{'rust (R1, Shepard)':<32} {t_r1:>9.3f} {t_numpy / t_r1:>8.1f}")
    if t_pysph is not None and agree:
        print(f"rust (SPH) against pysph: {t_pysph / t_rust:.2f}x faster (target: >= 2x)")


def bench_pysph(cloud, h, tau, v_np, g_np, x_np, repeat: int) -> float | None:
    """The PySPH iteration's best time once its V and g agree with NumPy's, else None."""
    reason = pysph_baseline.load()
    if reason:
        print(reason)
        return None
    start = time.perf_counter()
    array, evaluator = pysph_baseline.shepard_evaluator(cloud.points, cloud.surface, h)
    print(f"{pysph_baseline.describe()}; set-up {time.perf_counter() - start:.1f} s (untimed)")
    t_pysph, (x_ps, v_ps, g_ps) = best_of(
        lambda: pysph_iteration(array, evaluator, cloud.boundary, tau), repeat
    )
    err_v = np.abs(v_ps - v_np).max() / np.abs(v_np).max()
    err_g = np.abs(g_ps - g_np).max() / np.abs(g_np).max()
    err_x = np.abs(x_ps - x_np).max() / cloud.dx
    agree = err_v < TOLERANCE and err_g < TOLERANCE
    print(
        f"pysph agreement: V {err_v:.1e}, g {err_g:.1e}, moved positions {err_x:.1e} dx"
        f" -> {'ok' if agree else 'MISMATCH'}"
    )
    return t_pysph if agree else None


if __name__ == "__main__":
    main()
