"""The diffusion solve K_II u_I = b: the core's supernodal Cholesky against SciPy's
SuperLU (and multigrid-preconditioned CG) on the same matrix, in one process.

For each cloud (a Halton cloud of the unit square at resolution n, and the same cloud
adapted to ‖∇*1‖ ≤ 1, whose matrix is the stabilised one the adapted method solves) this
assembles K_II once, then times each solver on it (factorisation and one solve, best of
``--repeat``), checks that the solutions agree (largest difference relative to the
largest value), and prints the ratio SuperLU seconds / Cholesky seconds.

Run (after ``pip install .``; about 2 min on 2 cores with the defaults):
    python benchmarks/bench_solve.py [--n 100,200] [--repeat 3] [--cg]
"""

from __future__ import annotations

import argparse
import datetime
import os
import time
import warnings

import numpy as np
import scipy.sparse as sp

import compatcloud as cc
from compatcloud.diffusion import solve_spd
from compatcloud.stabilisation import ADAPTED_STABILISATION


def system(cloud, alpha: float) -> tuple[sp.csr_matrix, np.ndarray]:
    """(K_II, b) of the talk's case on ``cloud`` with the stabilisation α."""
    ops = cc.operators(cloud, "r1")
    interior = cloud.interior
    k = cc.diffusion_matrix(ops, alpha)
    case = cc.talk_case()
    u0 = case.exact(cloud.points)
    b = ops.volumes[interior] * case.source(cloud.points)[interior]
    b -= k[interior][:, ~interior] @ u0[~interior]
    return sp.csr_matrix(k[interior][:, interior]), b


def best_of(repeat: int, k, b, solver: str) -> tuple[float, np.ndarray]:
    """(best seconds, solution) of ``repeat`` solves of K_II u = b by ``solver``
    (factorisation included)."""
    best, solution = np.inf, None
    for _ in range(repeat):
        start = time.perf_counter()
        solution = solve_spd(k, b, solver, rtol=1e-10)
        best = min(best, time.perf_counter() - start)
    return best, solution


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", default="100,200", help="comma-separated resolutions")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--cg", action="store_true", help="time multigrid-CG too")
    args = parser.parse_args(argv)
    print(f"# bench_solve — {datetime.date.today()}, {os.cpu_count()} CPUs")
    print()
    columns = "| cloud | n | unknowns | nnz/row | Cholesky s | SuperLU s | ratio | agree |"
    if args.cg:
        columns += " CG s |"
    print(columns)
    print("|---|---|---|---|---|---|---|---|" + ("---|" if args.cg else ""))
    for n in (int(v) for v in args.n.split(",")):
        halton = cc.unit_square(n)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            adapted = cc.adapt(halton, tol=1.0, progress=False).cloud
        for label, cloud, alpha in (
            ("Halton", halton, 0.0),
            ("adapted, K + H", adapted, ADAPTED_STABILISATION),
        ):
            k, b = system(cloud, alpha)
            chol_s, chol = best_of(args.repeat, k, b, "cholesky")
            lu_s, lu = best_of(args.repeat, k, b, "superlu")
            agree = np.abs(chol - lu).max() / np.abs(lu).max()
            row = (
                f"| {label} | {n} | {k.shape[0]:,} | {k.nnz / k.shape[0]:.0f} | "
                f"{chol_s:.2f} | {lu_s:.2f} | {lu_s / chol_s:.1f}× | {agree:.1e} |"
            )
            if args.cg:
                cg_s, _ = best_of(1, k, b, "cg")
                row += f" {cg_s:.2f} |"
            print(row, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
