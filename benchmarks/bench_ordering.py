"""Elimination orders of the correction system's Cholesky: AMD against METIS's nested
dissection (and CHOLMOD, when scikit-sparse imports), on the same M Mᵀ.

For a Halton unit square at resolution n this builds M Mᵀ restricted to the interior
nodes (the order-1 correction's system) and factors it with the core's supernodal
Cholesky (``_core.SparseCholesky``) with the AMD and the METIS ordering and, with
scikit-sparse installed, with CHOLMOD's supernodal factorisation and its METIS ordering.
Timed: the factorisation, ordering included (not the assembly of M Mᵀ).

Every factorisation runs in a fresh process (so that each peak resident memory is its
own), one per ordering in turn, for ``--repeat`` rounds (round 1: amd, metis, cholmod;
round 2: the same; ...). Each row gives the min and the median of its rounds' seconds,
the factor's entries (the same every round: checked, shown once), the residual of one
solve (shown once, or its range should the rounds differ) and the largest peak resident
memory of its processes; CHOLMOD's row gives its time over the core's METIS time (min
and median). ``--threads`` (default ``all,1``) runs each thread count in a fresh
interpreter (timing.for_each_thread_count: rayon, OpenMP and BLAS sized alike, so that
CHOLMOD's OpenBLAS runs on one thread in the one-thread run). CHOLMOD: ``apt-get install
libsuitesparse-dev libopenblas0-pthread`` (without OpenBLAS, Debian's reference BLAS
makes CHOLMOD about 2.5× slower at 10⁵ nodes) and ``pip install 'scikit-sparse<0.5'`` (built
against Debian 12's SuiteSparse 5.12).

Run (after ``pip install .``):
    python benchmarks/bench_ordering.py --n 316 --repeat 5    # 10⁵ nodes, 5 min
    python benchmarks/bench_ordering.py --n 1000 --repeat 3   # 10⁶ nodes, 40 min; up to
                                                              # 3 min and 18 GB a process
"""

from __future__ import annotations

import argparse
import datetime
import importlib.util
import json
import os
import resource
import sys
import time

import numpy as np
import scipy.sparse as sp
from timing import (
    add_repeat_option,
    add_thread_options,
    in_fresh_process,
    ratios,
    row,
    rows_per_thread_count,
    threads_here,
)

import compatcloud as cc
from compatcloud import _core

HERE = os.path.dirname(os.path.abspath(__file__))
CHILD = (
    f"import sys; sys.path.insert(0, {HERE!r}); import bench_ordering; "
    "bench_ordering.child(int(sys.argv[1]), sys.argv[2])"
)


def system(n: int) -> tuple[sp.csc_matrix, np.ndarray]:
    """(M Mᵀ on the interior nodes, r) of the Halton unit square at resolution n."""
    cloud = cc.unit_square(n)
    normal, rhs = cc.correction_system(cc.operators(cloud, "r1"))
    interior = cloud.interior
    matrix = sp.csc_matrix(normal[interior][:, interior])
    matrix.sort_indices()
    return matrix, np.ascontiguousarray(rhs[interior])


def child(n: int, ordering: str) -> None:
    """Factor with one ordering (in its own process) and print its figures as JSON."""
    matrix, rhs = system(n)
    start = time.perf_counter()
    if ordering == "cholmod":
        from sksparse import cholmod

        factor = cholmod.cholesky(matrix, ordering_method="metis")
        seconds = time.perf_counter() - start
        solution, entries = factor(rhs), factor.L().nnz
    else:
        arrays = (matrix.indptr.astype(np.uint64), matrix.indices.astype(np.uint32))
        factor = _core.SparseCholesky(*arrays, matrix.data, ordering)
        seconds = time.perf_counter() - start
        solution, entries = factor.solve(rhs), factor.factor_entries
    residual = float(np.abs(matrix @ solution - rhs).max() / np.abs(rhs).max())
    pools = threads_here()  # after the factorisation: CHOLMOD's OpenBLAS is loaded
    threads = (
        f"{pools['blas']} (BLAS), {pools['omp']} (OpenMP)"
        if ordering == "cholmod"
        else f"{pools['rayon']} (rayon)"
    )
    figures = {
        "unknowns": matrix.shape[0],
        "seconds": seconds,
        "entries": int(entries),
        "residual": residual,
        "peak_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 1e9,
        "threads": threads,
    }
    print(json.dumps(figures), flush=True)


def run_all(args: argparse.Namespace) -> list[dict]:
    """The rows of this thread count: ``--repeat`` rounds of one process per ordering."""
    orderings = ["amd", "metis"]
    if importlib.util.find_spec("sksparse") is not None:
        orderings.append("cholmod")
    else:
        print("(scikit-sparse is not installed: no CHOLMOD row)")
    print(f"# bench_ordering {datetime.date.today()}  cpus={os.cpu_count()}  n={args.n}")
    results: dict[str, list[dict]] = {o: [] for o in orderings}
    for k in range(args.repeat):
        for ordering in orderings:
            result = in_fresh_process(CHILD, [str(args.n), ordering], args.timeout)
            results[ordering].append(result)
            shown = result.get("failed") or (
                f"{result['seconds']:.2f} s, {result['peak_gb']:.2f} GB, {result['threads']}"
            )
            print(f"round {k + 1}: {ordering:<8} {shown}", flush=True)
    case = f"n={args.n}"
    rows = []
    for ordering, done in results.items():
        failed = [r["failed"] for r in done if "failed" in r]
        figures = {(r["unknowns"], r["entries"]) for r in done if not failed}
        if failed or len(figures) != 1:
            note = failed[0] if failed else f"factors differ: {sorted(figures)}"
            rows.append(row(case, "-", ordering, "-", None, note=note))
            continue
        (unknowns, entries), residuals = figures.pop(), [r["residual"] for r in done]
        residual = f"{min(residuals):.1e}"  # the same every round, else the range
        if f"{max(residuals):.1e}" != residual:
            residual += f"–{max(residuals):.1e}"
        line = row(
            case,
            done[0]["threads"],
            ordering,
            f"factor, {entries:,} entries",
            [r["seconds"] for r in done],
            against="metis" if ordering == "cholmod" else None,
        )
        peak = max(r["peak_gb"] for r in done)
        line.update(n=args.n, unknowns=unknowns, entries=entries, residual=residual, peak=peak)
        rows.append(line)
    return rows


def print_table(rows: list[dict]) -> None:
    """The rows as a Markdown table, each thread count's run together."""
    print()
    print(
        "| ordering | n | unknowns | threads | min s | median s | factor entries | residual "
        "| peak GB | cholmod / metis (min / median) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in ratios(rows):
        if r["min"] is None:
            print(
                f"| {r['call']} | {r['case']} | – | {r['pool']} | – | – | – | – | – | {r['note']} |"
            )
            continue
        ratio = f"{r['ratio_min']:.2f}× / {r['ratio_median']:.2f}×" if r["ratio_min"] else ""
        print(
            f"| {r['call']} | {r['n']} | {r['unknowns']:,} | {r['threads']} | {r['min']:.2f} | "
            f"{r['median']:.2f} | {r['entries']:,} | {r['residual']} | {r['peak']:.2f} | "
            f"{ratio} |",
            flush=True,
        )


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=316, help="resolution (N ≈ n²)")
    add_repeat_option(parser, 3)
    parser.add_argument("--timeout", type=float, default=1800.0, help="s per process")
    add_thread_options(parser)
    args = parser.parse_args(argv)
    rows = rows_per_thread_count(parser, args, lambda: run_all(args))
    if rows is not None:
        print_table(rows)


if __name__ == "__main__":
    sys.exit(main())
