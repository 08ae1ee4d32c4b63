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

Every iteration is checked first; then all run once per round, in turn, for ``--repeat``
rounds (timing.best_of_alternating: min and median of each). ``--threads`` (default
``all,1``) runs each thread count in a fresh interpreter (RAYON_NUM_THREADS,
OMP_NUM_THREADS and OPENBLAS_NUM_THREADS set to it): the NumPy side runs on one thread
in both.

Run (after ``pip install .``):  python benchmarks/bench_adapt.py [--n 1000000] [--repeat 5]
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import time

import numpy as np
import pysph_baseline  # the optional PySPH baseline (this folder); imports without pysph
from timing import (
    add_repeat_option,
    add_thread_options,
    best_of_alternating,
    print_rows,
    row,
    rows_per_thread_count,
    threads_here,
)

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
    operator = _core.Operator("wendland_c2", h, gradient)
    g, v, _ = _core.cloud_state(cloud.points, cloud.surface, operator)
    proposed = np.ascontiguousarray(-tau * v[:, None] * g)
    moved, _, _ = _core.capped_move(
        cloud.points,
        (np.ascontiguousarray(cloud.interior), proposed, np.sqrt(v)),
        (facets, wall),
        (MAX_MOVE, 0.25 * cloud.dx, 2.0 * cloud.dx, False),
    )
    return moved, v, g


NUMPY_CALL = "reference.sph_shepard_state(points, surface, h) + numpy_move(...)"
RUST_CALL = (
    '_core.cloud_state(points, surface, _core.Operator("wendland_c2", h, "{gradient}"))'
    " + _core.capped_move(...)"
)
PYSPH_CALL = (
    "SPHEvaluator.update() + evaluate() [SummationDensity, ShepardGradient; WendlandQuintic]"
    " + numpy_move(...)"
)
OUTPUT = "moved points (N, 2), V (N,), g (N, 2)"


def agreement(v, g, v_np, g_np) -> tuple[float, float]:
    """Relative max differences of V and g to NumPy's."""
    return (
        float(np.abs(v - v_np).max() / np.abs(v_np).max()),
        float(np.abs(g - g_np).max() / np.abs(g_np).max()),
    )


def run_all(args: argparse.Namespace) -> list[dict]:
    """Every iteration checked against NumPy's, then all alternating round by round."""
    side = int(round(np.sqrt(args.n)))
    cloud = cc.unit_square(dx=1.0 / side, interior="jittered", seed=0)
    h = HFAC * cloud.dx
    tau = 0.1 * h**2 / cloud.dx**2
    facets = np.ascontiguousarray(cloud.points[cloud.facets])
    wall = _core.wall_distances(cloud.points, facets, 2.0 * cloud.dx)
    pools = threads_here()
    print(
        f"# bench_adapt {datetime.date.today()}  {platform.processor() or platform.machine()}"
        f"  cpus={os.cpu_count()}  N={cloud.n_nodes}  threads: rayon {pools['rayon']}, "
        f"OpenMP {pools['omp']}, BLAS {pools['blas']}"
    )
    case = f"adaptation iteration N={cloud.n_nodes:,}"
    rust_threads = f"{pools['rayon']} (rayon)"
    sph_call = RUST_CALL.format(gradient="sph")
    x_np, v_np, g_np = numpy_iteration(cloud, h, tau)
    _, v_rs, g_rs = rust_iteration(cloud, h, tau, facets, wall)
    err_v, err_g = agreement(v_rs, g_rs, v_np, g_np)
    agree = err_v < TOLERANCE and err_g < TOLERANCE
    print(f"agreement: V {err_v:.1e}, g {err_g:.1e} -> {'ok' if agree else 'MISMATCH'}")
    # (call, threads, function, against, note)
    entries = [
        (NUMPY_CALL, "1 (NumPy)", lambda: numpy_iteration(cloud, h, tau), sph_call, "SPH"),
        (
            RUST_CALL.format(gradient="r1"),
            rust_threads,
            lambda: rust_iteration(cloud, h, tau, facets, wall, "r1"),
            None,
            "R1 residual (B_i included): no baseline",
        ),
    ]
    rows: list[dict] = []
    if agree:
        entries.insert(
            1,
            (
                sph_call,
                rust_threads,
                lambda: rust_iteration(cloud, h, tau, facets, wall),
                None,
                f"SPH; V {err_v:.0e}, g {err_g:.0e} from NumPy's",
            ),
        )
    else:
        rows.append(row(case, rust_threads, sph_call, OUTPUT, None, note="MISMATCH"))
    entries += pysph_entries(cloud, h, tau, v_np, g_np, x_np, pools, sph_call)
    rounds = best_of_alternating([e[2] for e in entries], args.repeat, keep_values=False)
    for (call, threads, _, against, note), times in zip(entries, rounds.times):
        rows.append(row(case, threads, call, OUTPUT, times, against, note))
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", type=int, default=1_000_000, help="number of nodes")
    add_repeat_option(parser, 5)
    add_thread_options(parser)
    args = parser.parse_args(argv)
    rows = rows_per_thread_count(parser, args, lambda: run_all(args))
    if rows is not None:
        print_rows(rows)


def pysph_entries(cloud, h, tau, v_np, g_np, x_np, pools, against) -> list[tuple]:
    """The PySPH iteration as an entry of the rounds once its V and g agree with NumPy's
    (its set-up untimed), else none."""
    reason = pysph_baseline.load()
    if reason:
        print(reason)
        return []
    start = time.perf_counter()
    array, evaluator = pysph_baseline.shepard_evaluator(cloud.points, cloud.surface, h)
    print(f"{pysph_baseline.describe()}; set-up {time.perf_counter() - start:.1f} s (untimed)")
    x_ps, v_ps, g_ps = pysph_iteration(array, evaluator, cloud.boundary, tau)
    err_v, err_g = agreement(v_ps, g_ps, v_np, g_np)
    err_x = np.abs(x_ps - x_np).max() / cloud.dx
    agree = err_v < TOLERANCE and err_g < TOLERANCE
    print(
        f"pysph agreement: V {err_v:.1e}, g {err_g:.1e}, moved positions {err_x:.1e} dx"
        f" -> {'ok' if agree else 'MISMATCH'}"
    )
    if not agree:
        return []
    return [
        (
            PYSPH_CALL,
            f"{pools['omp']} (OpenMP)",
            lambda: pysph_iteration(array, evaluator, cloud.boundary, tau),
            against,
            f"SPH; V {err_v:.0e}, g {err_g:.0e} from NumPy's",
        )
    ]


if __name__ == "__main__":
    main()
