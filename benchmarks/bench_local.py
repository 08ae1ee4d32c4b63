"""The local corrections against the global order-1 correction, stage by stage, and the
solvers of their non-symmetric K_II side by side.

For each n: the R1 operators, then per method (``corrected``: the global order-1
correction and its Cholesky solve; ``local1``, ``local2``: the local corrections) the
seconds of the correction (volumes, rows and columns), of the diffusion matrix and of
the solve, the total against ``corrected``'s and the error on the ``exp`` case; then,
on local2's K_II, each solver of ``--solvers``: SciPy's SuperLU in symmetric mode
(minimum degree on AᵀA + A, diagonal pivots; what ``solver="superlu"`` runs), SuperLU
with its default partial pivoting (COLAMD), faer's supernodal LU (COLAMD), and GMRES
preconditioned by classical (Ruge–Stüben) multigrid of K_II (``solver="gmres"``),
each with its relative residual. Rounds alternate the methods
and report the min and the median.

    PYTHONPATH=python python benchmarks/bench_local.py --domain unit_square --n 100,200
    PYTHONPATH=python python benchmarks/bench_local.py --domain unit_cube --n 20 --rounds 1
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

import compatcloud as cc
from compatcloud import _core
from compatcloud.clouds import domain_cloud
from compatcloud.diffusion import _amg_gmres, manufactured_case

METHODS = ("corrected", "local1", "local2")
SOLVERS = ("superlu", "superlu-pivoting", "faer-lu", "gmres")


def run_method(cloud, method: str, case) -> dict:
    """Seconds per stage and the error of one method on ``cloud``."""
    start = time.perf_counter()
    ops = cc.operators(cloud, "r1")
    _ = ops.coefficients
    seconds = {"operators": time.perf_counter() - start}
    start = time.perf_counter()
    if method == "corrected":
        corrected = cc.correct(ops)
    else:
        corrected = cc.correct(ops, order=int(method[-1]), local=True)
    seconds["correction"] = time.perf_counter() - start
    start = time.perf_counter()
    matrix = cc.diffusion_matrix(corrected)
    seconds["matrix"] = time.perf_counter() - start
    start = time.perf_counter()
    u = cc.solve_diffusion(corrected, case.source, case.exact, matrix=matrix)
    seconds["solve"] = time.perf_counter() - start
    error = cc.interior_rms(u - case.exact(cloud.points), corrected.volumes, cloud.interior)
    return {"seconds": seconds, "total": sum(seconds.values()), "error": error}


def solve_with(name: str, k_ii: sp.csc_matrix, rhs: np.ndarray) -> np.ndarray:
    """The solution of K_II x = rhs by the solver ``name`` of SOLVERS."""
    if name == "superlu":
        return spla.splu(
            k_ii,
            permc_spec="MMD_AT_PLUS_A",
            diag_pivot_thresh=0.1,
            options={"SymmetricMode": True},
        ).solve(rhs)
    if name == "superlu-pivoting":
        return spla.splu(k_ii, permc_spec="COLAMD").solve(rhs)
    if name == "faer-lu":
        k_ii.sort_indices()
        lu = _core.SparseLu(
            k_ii.indptr.astype(np.uint64), k_ii.indices.astype(np.uint32), k_ii.data
        )
        return lu.solve(rhs[:, None])[:, 0]
    return _amg_gmres(sp.csr_matrix(k_ii), rhs, 1e-10, None)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--domain", default="unit_square")
    parser.add_argument("--n", default="100,200")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--solvers", default=",".join(SOLVERS))
    args = parser.parse_args(argv)
    for n in (int(v) for v in args.n.split(",")):
        cloud = domain_cloud(args.domain, n)
        case = manufactured_case("exp", cloud.dim)
        rounds = {m: [] for m in METHODS}
        for _ in range(args.rounds):
            for method in METHODS:
                rounds[method].append(run_method(cloud, method, case))
        base = min(r["total"] for r in rounds["corrected"])
        print(f"{args.domain} n = {n}, N = {cloud.n_nodes}")
        print(
            "method      seconds per stage (min of rounds)  total min / median  ×corrected  error"
        )
        for method in METHODS:
            totals = [r["total"] for r in rounds[method]]
            stages = {
                k: min(r["seconds"][k] for r in rounds[method])
                for k in rounds[method][0]["seconds"]
            }
            text = " ".join(f"{k} {v:6.2f}" for k, v in stages.items())
            print(
                f"{method:10s}  {text}  {min(totals):7.2f} / {statistics.median(totals):7.2f}"
                f"  {min(totals) / base:6.2f}  {rounds[method][0]['error']:.2e}"
            )
        ops = cc.correct(cc.operators(cloud, "r1"), order=2, local=True)
        k = cc.diffusion_matrix(ops)
        interior = np.flatnonzero(cloud.interior)
        k_ii = sp.csc_matrix(k[interior][:, interior])
        rhs = np.random.default_rng(1).random(interior.size)
        print(f"local2 K_II: {interior.size} unknowns, {k_ii.nnz} entries")
        for name in args.solvers.split(","):
            start = time.perf_counter()
            x = solve_with(name, k_ii, rhs)
            seconds = time.perf_counter() - start
            residual = np.linalg.norm(k_ii @ x - rhs) / np.linalg.norm(rhs)
            print(f"  {name:18s} {seconds:8.2f} s   residual {residual:.1e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
