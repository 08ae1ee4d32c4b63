"""Elimination orders of the correction system's Cholesky: AMD against METIS's nested
dissection (and CHOLMOD, when scikit-sparse imports), on the same M Mᵀ.

For a Halton unit square at resolution n this builds M Mᵀ restricted to the interior
nodes (the order-1 correction's system), then, one ordering per fresh process (so that
each peak resident memory is its own), factors it with the core's supernodal Cholesky
and prints seconds (ordering included), factor entries, the residual of one solve and
the peak memory of the process. With scikit-sparse installed (``apt-get install
libsuitesparse-dev``; ``pip install 'scikit-sparse<0.5'`` against Debian 12's SuiteSparse
5.12), CHOLMOD's supernodal factorisation with its METIS ordering runs too.

Run (after ``pip install .``): ``python benchmarks/bench_ordering.py --n 316`` (10⁵
nodes, seconds); ``--n 1000`` (10⁶ nodes: about 4 min and 13 GB at peak).
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import time

import numpy as np
import scipy.sparse as sp

import compatcloud as cc
from compatcloud import _core


def system(n: int) -> tuple[sp.csc_matrix, np.ndarray]:
    """(M Mᵀ on the interior nodes, r) of the Halton unit square at resolution n."""
    cloud = cc.unit_square(n)
    normal, rhs = cc.correction_system(cc.operators(cloud, "r1"))
    interior = cloud.interior
    matrix = sp.csc_matrix(normal[interior][:, interior])
    matrix.sort_indices()
    return matrix, np.ascontiguousarray(rhs[interior])


def one(n: int, ordering: str) -> str:
    """The table row of one ordering (run in its own process)."""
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
    residual = np.abs(matrix @ solution - rhs).max() / np.abs(rhs).max()
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
    return (
        f"| {ordering} | {n} | {matrix.shape[0]:,} | {seconds:.1f} | {entries:,} | "
        f"{residual:.1e} | {peak:.2f} |"
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=316)
    parser.add_argument("--one", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.one:
        print(one(args.n, args.one), flush=True)
        return 0
    orderings = ["amd", "metis"]
    try:
        import sksparse.cholmod  # noqa: F401

        orderings.append("cholmod")
    except ImportError:
        print("(scikit-sparse does not import: no CHOLMOD row)")
    print("| ordering | n | unknowns | seconds | factor entries | residual | peak GB |")
    print("|---|---|---|---|---|---|---|")
    for ordering in orderings:
        command = [sys.executable, __file__, "--n", str(args.n), "--one", ordering]
        subprocess.run(command, check=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
