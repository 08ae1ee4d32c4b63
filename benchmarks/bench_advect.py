"""Taylor–Green advection with the ALE term: steps per second, and one RK2 step against
a NumPy/SciPy implementation of the same step, side by side in one process.

(a) steps per second of ``advect`` (RK2, SPH residual, Shepard volumes) at N ≈ 10^4,
    10^5, 10^6, in steady state, for the default run (γ = 0: no ALE term) and the talk's
    γ = 0.1·√h, each at the step advect chooses, and the projected time to t_end = 1;
(b) one RK2 step at N ≈ 10^5 by the core as advect takes it (two fused stages
    ``MovingState.rate``: y = x + dt·k, the Taylor–Green field, ∇^{SPH*}1 and
    k = v − γ∇*1 in one call each, + the Heun combination) and by NumPy/SciPy (two
    ``reference.sph_shepard_state`` and two NumPy Taylor–Green fields + the same
    arithmetic), both on the nodes in the cell order advect's loop keeps them in, the
    two alternating round by round (timing.best_of_alternating: the min and the median
    of each); the new positions must agree to 1e-12 before the times count;
(c) with ``--full``, the whole run with the talk's γ = 0.1·√h at N ≈ 10^5 to t_end = 1.

Run (after ``pip install .``):  python benchmarks/bench_advect.py [--full]
(``--sides ''`` for the one-step comparison alone, ``--step-repeats K`` its rounds;
``--threads`` (default ``all,1``) runs each thread count in a fresh interpreter with
RAYON_NUM_THREADS and OPENBLAS_NUM_THREADS set to it; the NumPy step runs on one thread)
"""

from __future__ import annotations

import argparse
import datetime
import os
import time
from types import SimpleNamespace

import numpy as np
from timing import (
    add_thread_options,
    best_of,
    best_of_alternating,
    print_rows,
    row,
    rows_per_thread_count,
    threads_here,
)

import compatcloud as cc
from compatcloud import _core, reference
from compatcloud.motion.advect import (
    SKIN,
    ScaledGamma,
    _cell_order,
    advect,
    ale_stiffness,
    taylor_green,
)

HFAC = 1.3
# repeats of each one-step measurement (best of): a core step lasts tens of
# milliseconds, the size of the host's noise
STEP_REPEATS = 15


def _rk2_step(velocity, defect, cloud, x, gamma, dt):
    """One Heun step of dx/dt = v − γ∇*1 (boundary nodes fixed), v = ``velocity(y)``,
    ∇*1 = ``defect(y)``."""

    def rate(y):
        k = velocity(y) - gamma * defect(y)
        k[cloud.boundary] = 0.0
        return k

    k1 = rate(x)
    k2 = rate(x + dt * k1)
    return x + 0.5 * dt * (k1 + k2)


def _numpy_taylor_green(points):
    """The Taylor–Green field in NumPy (what compatcloud.motion.advect.taylor_green computes)."""
    k = np.pi
    x, y = points[:, 0], points[:, 1]
    return np.stack([np.sin(k * x) * np.cos(k * y), -np.cos(k * x) * np.sin(k * y)], axis=1)


def _numpy_rk2_step(cloud, x, gamma, h, dt):
    return _rk2_step(
        _numpy_taylor_green,
        lambda y: reference.sph_shepard_state(y, cloud.surface, h)[0],
        cloud,
        x,
        gamma,
        dt,
    )


def _core_rk2_step(lists, movable, x, gamma, dt):
    """One Heun step by the core's fused stages, as advect's loop takes it."""
    advection = (movable, ("taylor_green", 1), (gamma, False))
    k1 = lists.rate(x, advection)
    # the second stage returns the Heun increment (dt/2)·(k1 + k2)
    return x + lists.rate(x, advection, (k1, dt, 0.5 * dt))


def _step_limit(cloud: cc.Cloud, gamma: float) -> float:
    """The step ``advect`` takes on its own: min(0.25 dx/max|v|, 1/(γρ)), ρ the measured
    stiffness of the ALE term (see compatcloud.motion.advect)."""
    h = HFAC * cloud.dx
    v = taylor_green(cloud.points)[cloud.interior]
    limit = 0.25 * cloud.dx / float(np.sqrt((v * v).sum(axis=1).max()))
    if gamma > 0:
        lists = _core.MovingState(
            cloud.surface, _core.Operator("wendland_c2", h, "sph"), skin=0.4 * h
        )
        rho = ale_stiffness(lambda x: lists.evaluate(x)[0], cloud.points, cloud.interior, cloud.dx)
        limit = min(limit, 1.0 / (gamma * rho))
    return limit


def _steps_per_second(cloud: cc.Cloud, gamma: float, dt: float, steps: int) -> float:
    """Steps per second of ``advect`` in steady state: (3k − k) steps over the difference of
    the best run times of 3k and k steps (best of three each), which cancels the one-off
    set-up (the stiffness estimate, the first state). When the difference is lost in the
    noise (runs of a few milliseconds), 3k steps over the whole 3k-step run."""

    def best_run(count: int) -> float:
        return best_of(
            lambda: advect(
                cloud, taylor_green, count * dt, gamma=gamma, dt=dt, progress=False, samples=1
            ),
            3,
        )[0]

    short, long = best_run(steps), best_run(3 * steps)
    if long > short:
        return 2 * steps / (long - short)
    return 3 * steps / long


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--full", action="store_true", help="also the whole run at 10^5")
    parser.add_argument(
        "--sides",
        default="100,316,1000",
        help="comma-separated lattice sides n of the steps-per-second runs (N ≈ n²); "
        "empty ('') for the one-step comparison alone",
    )
    parser.add_argument(
        "--step-repeats",
        type=int,
        default=STEP_REPEATS,
        help=f"alternating rounds of the one-step comparison (default {STEP_REPEATS})",
    )
    add_thread_options(parser)
    args = parser.parse_args(argv)
    if args.step_repeats < 1:
        parser.error(f"--step-repeats must be at least 1, got {args.step_repeats}")
    rows = rows_per_thread_count(parser, args, lambda: run_all(args))
    if rows is not None:
        print_rows(rows)


def run_all(args: argparse.Namespace) -> list[dict]:
    """The steps-per-second runs, then the one-step comparison (its rows returned)."""
    sides = [int(n) for n in args.sides.split(",") if n.strip()]
    pools = threads_here()
    print(
        f"# bench_advect {datetime.date.today()}  cpus={os.cpu_count()}  threads: rayon "
        f"{pools['rayon']}, BLAS {pools['blas']}"
    )
    if sides:
        print(
            f"{'N':>9} {'gamma':>12} {'steps/s':>9} {'dt':>10} {'steps to t=1':>13} "
            f"{'projected t_end=1 [s]':>22}"
        )
    for n in sides:
        cloud = cc.unit_square(n=n)
        h = HFAC * cloud.dx
        for label, gamma in (("0 (default)", 0.0), ("0.1·√h", ScaledGamma(0.1).value(h))):
            dt = _step_limit(cloud, gamma)
            full_steps = int(np.ceil(1.0 / dt))
            rate = _steps_per_second(cloud, gamma, dt, 10 if n < 1000 else 4)
            print(
                f"{cloud.n_nodes:>9} {label:>12} {rate:>9.1f} {dt:>10.3e} {full_steps:>13} "
                f"{full_steps / rate:>22.1f}"
            )
    cloud = cc.unit_square(n=316)
    h = HFAC * cloud.dx
    gamma = ScaledGamma(0.1).value(h)
    dt = _step_limit(cloud, gamma)
    # the nodes in the order advect's stage loop keeps them in, for both steps
    order = _cell_order(cloud.points, h)
    nodes = SimpleNamespace(boundary=cloud.boundary[order], surface=cloud.surface[order])
    x = np.ascontiguousarray(cloud.points[order])
    lists = _core.MovingState(nodes.surface, _core.Operator("wendland_c2", h, "sph"), skin=SKIN * h)
    movable = ~nodes.boundary
    repeats = args.step_repeats
    # the two steps alternate, round by round, so that both meet the host's slow phases
    rounds = best_of_alternating(
        [
            lambda: _core_rk2_step(lists, movable, x, gamma, dt),
            lambda: _numpy_rk2_step(nodes, x, gamma, h, dt),
        ],
        repeats,
    )
    (t_core, t_numpy), (m_core, m_numpy), (ours, theirs) = (
        rounds.mins,
        rounds.medians,
        rounds.values,
    )
    gap = np.abs(ours - theirs).max()
    if not gap <= 1e-12:
        raise SystemExit(f"the two steps disagree: positions differ by {gap:.3e} (> 1e-12)")
    print(
        f"one RK2 step at N={cloud.n_nodes} ({repeats} alternating rounds): core min "
        f"{t_core:.4f} s / median {m_core:.4f} s, numpy/scipy {t_numpy:.3f} / {m_numpy:.3f} s "
        f"(positions agree to {gap:.1e})"
    )
    case = f"one RK2 step (Taylor–Green, γ = 0.1√h) N={cloud.n_nodes:,}"
    core_call = '2 × MovingState.rate(x, movable, "taylor_green", 1, γ, ...) + x'
    output = "new positions (N, 2)"
    rows = [
        row(
            case,
            "1 (NumPy)",
            "2 × (reference.sph_shepard_state + NumPy Taylor–Green) + Heun",
            output,
            rounds.times[1],
            core_call,
            f"agree {gap:.0e}",
        ),
        row(case, f"{pools['rayon']} (rayon)", core_call, output, rounds.times[0]),
    ]
    if args.full:
        start = time.perf_counter()
        result = advect(cloud, taylor_green, 1.0, gamma=ScaledGamma(0.1), progress=False)
        print(
            f"full run N={cloud.n_nodes} to t_end=1: {result.steps} steps in "
            f"{time.perf_counter() - start:.1f} s, ‖∇*1‖ = {result.defect_norms[-1]:.3f}"
        )
    return rows


if __name__ == "__main__":
    main()
