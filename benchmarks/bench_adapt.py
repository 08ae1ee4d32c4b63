"""One adaptation iteration at 10^6 nodes: the Rust core against NumPy/SciPy.

An iteration with the SPH residual and Shepard volumes is: neighbours within 2h,
V_i = 1/Σ_j W_ij, g_i = ∇*_i 1 = Γ_i/V_i + Σ_j V_j ∇W_ij, and the capped move
x_i ← x_i − τ V_i g_i with |δ_i| ≤ max_move · V_i^(1/d) (interior nodes only). The Rust
side is ``_core.cloud_state`` + ``_core.capped_move`` (which also keeps every node at
distance ≥ min_gap from the boundary facets); the NumPy side is
``reference.sph_shepard_state`` (cKDTree pairs + bincount) and the same cap in NumPy.
V and g must agree to 1e-10 (relative to their max) before the times count. The same
is then timed with the R1 residual (B_i included) for the Rust core.

Run (after ``pip install .``):  python benchmarks/bench_adapt.py [--n 1000000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import time

import numpy as np

import compatcloud as cc
from compatcloud import _core, reference

HFAC = 1.3
MAX_MOVE = 0.2
TOLERANCE = 1e-10


def _best(function, repeat: int) -> tuple[float, object]:
    best, value = np.inf, None
    for _ in range(repeat):
        start = time.perf_counter()
        value = function()
        best = min(best, time.perf_counter() - start)
    return best, value


def numpy_iteration(cloud: cc.Cloud, h: float, tau: float):
    """The NumPy/SciPy iteration: state, then the capped move."""
    g, v = reference.sph_shepard_state(cloud.points, cloud.surface, h)
    delta = -tau * v[:, None] * g
    cap = MAX_MOVE * np.sqrt(v)
    length = np.sqrt(np.einsum("ij,ij->i", delta, delta))
    scale = np.minimum(1.0, cap / np.maximum(length, 1e-300))
    delta *= scale[:, None]
    delta[cloud.boundary] = 0.0
    return cloud.points + delta, v, g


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

    t_numpy, (x_np, v_np, g_np) = _best(lambda: numpy_iteration(cloud, h, tau), args.repeat)
    t_rust, (x_rs, v_rs, g_rs) = _best(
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
    t_r1, _ = _best(lambda: rust_iteration(cloud, h, tau, facets, wall, "r1"), args.repeat)
    print(f"{'iteration':<32} {'seconds':>9} {'ratio':>8}")
    print(f"{'numpy/scipy (SPH, Shepard)':<32} {t_numpy:>9.3f} {1.0:>8.1f}")
    if agree:
        print(f"{'rust (SPH, Shepard)':<32} {t_rust:>9.3f} {t_numpy / t_rust:>8.1f}")
    print(f"{'rust (R1, Shepard)':<32} {t_r1:>9.3f} {t_numpy / t_r1:>8.1f}")


if __name__ == "__main__":
    main()
