"""The global least-norm correction as N grows: seconds per stage, up to N = 10^5.

Stages: assembly of M Mᵀ (Rust), sparse factorisation and solve (the core's supernodal
Cholesky, and SciPy's SuperLU as the baseline), the corrected coefficients and their
defect (Rust + SciPy). The target is N = 10^5 in at most 30 s on this 2-core machine.

Run (after ``pip install .``):
    python benchmarks/bench_correction.py [--n 100,178,316] [--solvers cholesky,superlu]
"""

from __future__ import annotations

import argparse
import datetime
import os
import time

import compatcloud as cc


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", default="100,178,316", help="comma-separated n (N ≈ n²)")
    parser.add_argument(
        "--solvers", default="cholesky,superlu", help="comma-separated, of cc.correction.SOLVERS"
    )
    args = parser.parse_args()
    solvers = args.solvers.split(",")
    print(f"# bench_correction {datetime.date.today()}  cpus={os.cpu_count()}")
    print(
        f"{'N':>8} {'solver':>9} {'nnz(MMᵀ)':>10} {'assembly':>9} {'factor':>8} {'solve':>7} "
        f"{'apply':>7} {'total':>7} {'‖∇*1‖ before':>13} {'after':>9}"
    )
    for n in (int(v) for v in args.n.split(",")):
        cloud = cc.unit_square(n=n)
        ops = cc.operators(cloud, "r1")
        _ = ops.coefficients  # the operator itself is not part of the correction
        for solver in solvers:
            report_run(cloud, ops, solver)


def report_run(cloud, ops, solver: str) -> None:
    start = time.perf_counter()
    _, report = cc.correct(ops, solver=solver, return_report=True)
    total = time.perf_counter() - start
    s = report.seconds
    print(
        f"{cloud.n_nodes:>8} {solver:>9} {report.nnz:>10} {s['assembly']:>9.2f} "
        f"{s['factorisation']:>8.2f} {s['solve']:>7.2f} {s['apply']:>7.2f} {total:>7.2f} "
        f"{report.defect_before:>13.2f} {report.defect_after:>9.1e}",
        flush=True,
    )


if __name__ == "__main__":
    main()
