"""Taylor–Green advection with the ALE term: steps per second, and one RK2 step against
a NumPy/SciPy implementation of the same step, side by side in one process.

(a) steps per second of ``cc.advect`` (RK2, γ = 0.1·√h, SPH residual, Shepard volumes)
    at N ≈ 10^4, 10^5, 10^6 (a few steps each), and the projected time of the default
    run to t_end = 1 at N ≈ 10^5;
(b) one RK2 step at N ≈ 10^5 by the core (two ``_core.cloud_state`` + the move) and by
    NumPy/SciPy (two ``reference.sph_shepard_state`` + the same arithmetic); the new
    positions must agree to 1e-12 before the times count;
(c) with ``--full``, the whole default run at N ≈ 10^5 to t_end = 1.

Run (after ``pip install .``):  python benchmarks/bench_advect.py [--full]
"""

from __future__ import annotations

import argparse
import datetime
import os
import time

import numpy as np

import compatcloud as cc
from compatcloud import _core, reference
from compatcloud.advect import ScaledGamma, advect, taylor_green

HFAC = 1.3


def _numpy_rk2_step(cloud, x, gamma, h, dt):
    def rate(y):
        g, _ = reference.sph_shepard_state(y, cloud.surface, h)
        k = taylor_green(y) - gamma * g
        k[cloud.boundary] = 0.0
        return k

    k1 = rate(x)
    k2 = rate(x + dt * k1)
    return x + 0.5 * dt * (k1 + k2)


def _core_rk2_step(cloud, x, gamma, h, dt):
    def rate(y):
        g, _, _ = _core.cloud_state(y, cloud.surface, "wendland_c2", h, "sph")
        k = taylor_green(y) - gamma * g
        k[cloud.boundary] = 0.0
        return k

    k1 = rate(x)
    k2 = rate(x + dt * k1)
    return x + 0.5 * dt * (k1 + k2)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--full", action="store_true", help="also the whole run at 10^5")
    args = parser.parse_args()
    print(f"# bench_advect {datetime.date.today()}  cpus={os.cpu_count()}")
    print(f"{'N':>9} {'steps':>6} {'steps/s':>9} {'dt':>10} {'projected t_end=1 [s]':>22}")
    for n in (100, 316, 1000):
        cloud = cc.unit_square(n=n)
        gamma = ScaledGamma(0.1)
        # the run's own dt: the larger both limits allow (one short call finds it)
        probe = advect(cloud, taylor_green, 1e-9, gamma=gamma, progress=False, samples=1)
        h = HFAC * cloud.dx
        full_dt = min(0.25 * cloud.dx, 0.1 * h**2 / gamma.value(h))
        full_steps = int(np.ceil(1.0 / full_dt))
        steps = 20 if n < 1000 else 4
        start = time.perf_counter()
        result = advect(
            cloud, taylor_green, steps * full_dt, gamma=gamma, dt=full_dt, progress=False, samples=1
        )
        seconds = time.perf_counter() - start
        rate = result.steps / seconds
        print(
            f"{cloud.n_nodes:>9} {result.steps:>6} {rate:>9.1f} {full_dt:>10.3e} "
            f"{full_steps / rate:>22.1f}"
        )
        del probe
    cloud = cc.unit_square(n=316)
    h = HFAC * cloud.dx
    gamma = ScaledGamma(0.1).value(h)
    dt = 0.1 * h**2 / gamma
    x = np.array(cloud.points)
    start = time.perf_counter()
    ours = _core_rk2_step(cloud, x, gamma, h, dt)
    t_core = time.perf_counter() - start
    start = time.perf_counter()
    theirs = _numpy_rk2_step(cloud, x, gamma, h, dt)
    t_numpy = time.perf_counter() - start
    gap = np.abs(ours - theirs).max()
    print(
        f"one RK2 step at N={cloud.n_nodes}: core {t_core:.3f} s, numpy/scipy "
        f"{t_numpy:.3f} s, ratio {t_numpy / t_core:.1f} (positions agree to {gap:.1e})"
    )
    if args.full:
        start = time.perf_counter()
        result = advect(cloud, taylor_green, 1.0, gamma=ScaledGamma(0.1), progress=False)
        print(
            f"full run N={cloud.n_nodes} to t_end=1: {result.steps} steps in "
            f"{time.perf_counter() - start:.1f} s, ‖∇*1‖ = {result.defect_norms[-1]:.3f}"
        )


if __name__ == "__main__":
    main()
