"""The local corrections against the global order-1 correction at scale, stage by stage,
and the solvers of their non-symmetric K_II side by side.

(a) Stages. For each n of ``--n``, each method of ``--methods`` (``corrected``: the
    global order-1 correction and the default solve of its symmetric K; ``local1``,
    ``local2``: the local corrections and the default solve of their non-symmetric K)
    runs the ``exp`` case through ``compatcloud.workflow.study.diffusion_run`` in a fresh
    interpreter, so that its peak resident set is its own: seconds and peak memory per
    stage (cloud; operators: neighbours, coefficients and ∇*1; correction; solve: the
    matrix and its solve), the error. Rounds alternate the methods; the table gives the min and the
    median of the totals and the ratio of the min to ``corrected``'s.
(b) Solvers. For each n of ``--solver-n``, local2's K_II is written to a scratch file
    once; each solver of ``--solvers`` then loads it in a fresh interpreter and solves
    K_II x = b (b seeded random): SciPy's SuperLU in symmetric mode (minimum degree on
    AᵀA + A, diagonal pivots; ``solver="superlu"``), SuperLU with its default partial
    pivoting (COLAMD), faer's supernodal LU (COLAMD), GMRES preconditioned by classical
    (Ruge–Stüben) multigrid of K_II (``gmres-rs``) and GMRES preconditioned by
    smoothed-aggregation multigrid of the compact Laplacian L_II (``gmres``: what
    ``solver="gmres"`` and ``auto`` beyond the direct limits run; the seconds include
    L's assembly). Each row: seconds, GMRES steps, relative residual and the peak memory
    of the solve above that of the loaded matrix. ``--timeout`` bounds every run.

    PYTHONPATH=python python benchmarks/bench_local.py --domain unit_square --n 200 \\
        --solver-n 200,316,1000
    PYTHONPATH=python python benchmarks/bench_local.py --domain unit_cube --n 46 \\
        --solver-n 46,67 --rounds 1
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile

from timing import in_fresh_process

METHODS = ("corrected", "local1", "local2")
SOLVERS = ("superlu", "superlu-pivoting", "faer-lu", "gmres-rs", "gmres")

RUN = r"""
import json, sys
from compatcloud.workflow.report import as_json_ready
from compatcloud.workflow.study import diffusion_run
job = json.loads(sys.argv[1])
print(json.dumps(as_json_ready(diffusion_run(**job))))
"""

WRITE = r"""
import sys, numpy as np, scipy.sparse as sp
import compatcloud as cc
from compatcloud.geometry.generators import domain_cloud
domain, n, path = sys.argv[1], int(sys.argv[2]), sys.argv[3]
cloud = domain_cloud(domain, n)
ops = cc.correct(cc.operators(cloud, "r1"), order=2, local=True)
interior = np.flatnonzero(cloud.interior)
k_ii = cc.diffusion_matrix(ops)[interior][:, interior].tocsr()
np.savez(path, data=k_ii.data, indices=k_ii.indices, indptr=k_ii.indptr, shape=k_ii.shape)
print('{"unknowns": %d, "entries": %d}' % (interior.size, k_ii.nnz))
"""

SOLVE = r"""
import json, resource, sys, time
import numpy as np, scipy.sparse as sp, scipy.sparse.linalg as spla
import compatcloud as cc
from compatcloud import _core
from compatcloud.geometry.generators import domain_cloud
from compatcloud.solves.diffusion import _amg_gmres
name, domain, n, path = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
with np.load(path) as stored:
    k_ii = sp.csr_matrix((stored["data"], stored["indices"], stored["indptr"]),
                         shape=tuple(stored["shape"]))
if name == "gmres":  # its geometry: the cloud and the operators' neighbours, not timed
    cloud = domain_cloud(domain, n)
    ops = cc.correct(cc.operators(cloud, "r1"), order=2, local=True)
    interior = np.flatnonzero(cloud.interior)
    _ = ops.neighbours
rhs = np.random.default_rng(1).random(k_ii.shape[0])
loaded = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
start = time.perf_counter()
steps = None
if name == "superlu":
    x = spla.splu(k_ii.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.1,
                  options={"SymmetricMode": True}).solve(rhs)
elif name == "superlu-pivoting":
    x = spla.splu(k_ii.tocsc(), permc_spec="COLAMD").solve(rhs)
elif name == "faer-lu":
    csc = k_ii.tocsc()
    csc.sort_indices()
    lu = _core.SparseLu(csc.indptr.astype(np.uint64), csc.indices.astype(np.uint32), csc.data)
    x = lu.solve(rhs[:, None])[:, 0]
elif name == "gmres-rs":
    x, steps = _amg_gmres(k_ii, rhs, 1e-10, None)
else:
    laplacian = cc.compact_laplacian(ops)[interior][:, interior]
    x, steps = _amg_gmres(k_ii, rhs, 1e-10, None, laplacian)
seconds = time.perf_counter() - start
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
residual = float(np.linalg.norm(k_ii @ x - rhs) / np.linalg.norm(rhs))
print(json.dumps({"seconds": seconds, "steps": steps, "residual": residual,
                  "peak_above_loaded": max(peak - loaded, 0)}))
"""

STAGES = {  # a column: the record's seconds summed, the record's peak memory stage
    "cloud": (("cloud",), "cloud"),
    "operators": (("neighbours", "operators", "defect"), "defect"),
    "correction": (("correction",), "correction"),
    "solve": (("solve",), "solve"),
}


def stage_table(domain: str, n: int, methods, rounds: int, timeout: float) -> None:
    """Runs (a) at one n and prints its table."""
    records: dict[str, list[dict]] = {m: [] for m in methods}
    for _ in range(rounds):
        for method in methods:
            job = {"n": n, "method": method, "domain": domain, "case": "exp"}
            records[method].append(in_fresh_process(RUN, [json.dumps(job)], timeout))
    done = {m: [r for r in rs if "failed" not in r] for m, rs in records.items()}
    base = min((r["total_seconds"] for r in done.get("corrected", [])), default=None)
    first = next((rs[0] for rs in done.values() if rs), None)
    size = f", N = {first['N']}" if first else ""
    print(f"\n{domain} n = {n}{size}: seconds (min of {rounds}) and peak MB per stage")
    header = " ".join(f"{s:>16s}" for s in STAGES)
    print(f"{'method':10s} {header}  total min / median  ×corrected     error")
    for method in methods:
        if not done[method]:
            print(f"{method:10s} failed: {records[method][0]['failed']}")
            continue
        runs = done[method]
        cells = []
        for timed, measured in STAGES.values():
            seconds = min(sum(r["seconds"].get(s, 0.0) for s in timed) for r in runs)
            peak = max((r["peak_memory"].get(measured) or 0) for r in runs) / 2**20
            cells.append(f"{seconds:8.2f} {peak:7.0f}")
        totals = [r["total_seconds"] for r in runs]
        ratio = f"{min(totals) / base:10.2f}" if base else f"{'–':>10s}"
        print(
            f"{method:10s} {' '.join(cells)}  {min(totals):7.2f} / {statistics.median(totals):7.2f}"
            f"  {ratio}  {runs[0]['error']:.2e}"
        )


def solver_table(domain: str, n: int, solvers, timeout: float) -> None:
    """Runs (b) at one n and prints its table."""
    with tempfile.TemporaryDirectory() as scratch:
        path = os.path.join(scratch, "k_ii.npz")
        size = in_fresh_process(WRITE, [domain, str(n), path], timeout)
        if "failed" in size:
            print(f"\n{domain} n = {n}: local2's K_II failed: {size['failed']}")
            return
        print(
            f"\n{domain} n = {n}: local2's K_II, {size['unknowns']} unknowns, "
            f"{size['entries']} entries ({size['entries'] * 12 / 2**20:.0f} MB)"
        )
        print(f"{'solver':18s} {'seconds':>9s} {'steps':>6s} {'residual':>9s} {'peak MB':>8s}")
        for name in solvers:
            result = in_fresh_process(SOLVE, [name, domain, str(n), path], timeout)
            if "failed" in result:
                print(f"{name:18s} failed: {result['failed']}")
                continue
            steps = "–" if result["steps"] is None else str(result["steps"])
            print(
                f"{name:18s} {result['seconds']:9.2f} {steps:>6s} {result['residual']:9.1e}"
                f" {result['peak_above_loaded'] / 2**20:8.0f}"
            )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--domain", default="unit_square")
    parser.add_argument("--n", default="100,200", help="the n of the stage tables ('' for none)")
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--solver-n", default="200", help="the n of the solver tables")
    parser.add_argument("--solvers", default=",".join(SOLVERS))
    parser.add_argument("--timeout", type=float, default=1800.0)
    args = parser.parse_args(argv)
    print(f"{os.cpu_count()} logical CPUs; RAYON_NUM_THREADS={os.environ.get('RAYON_NUM_THREADS')}")
    for n in (int(v) for v in args.n.split(",") if v):
        stage_table(args.domain, n, args.methods.split(","), args.rounds, args.timeout)
    for n in (int(v) for v in args.solver_n.split(",") if v):
        solver_table(args.domain, n, args.solvers.split(","), args.timeout)
    return 0


if __name__ == "__main__":
    sys.exit(main())
