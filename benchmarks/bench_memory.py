"""Peak memory of the operators, the correction and the adaptation as N grows.

Each case runs in a fresh subprocess (so that one case's peak does not hide another's),
which reports its peak resident set (``resource.getrusage(RUSAGE_SELF).ru_maxrss``) and
the resident set of the cloud alone, before the work. Cases:

- ``operators``: R1 with Shepard volumes, the sparse matrices A_d assembled
  (``cc.operators(cloud, "r1").A``), and the defect;
- ``correction``: the least-norm correction (``cc.correct``: M Mᵀ, its Cholesky factor);
- ``adaptation``: 10 iterations of ``cc.adapt`` with the R1 residual;
- ``defect``: ∇^{R1*}1 from positions alone (``cc.defect``), no matrices.

Run (after ``pip install .``):
    python benchmarks/bench_memory.py [--n 316,1000] [--cases operators,correction,...]
A case that takes longer than ``--timeout`` seconds is reported as such.
"""

from __future__ import annotations

import argparse
import datetime
import os

from timing import in_fresh_process

CASES = ("defect", "operators", "adaptation", "correction")

CHILD = r"""
import json, resource, sys, time
import compatcloud as cc

case, n = sys.argv[1], int(sys.argv[2])
cloud = cc.unit_square(n=n, interior="halton")
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
start = time.perf_counter()
if case == "defect":
    cc.defect(cloud, "r1")
elif case == "operators":
    ops = cc.operators(cloud, "r1")
    ops.A
    ops.defect()
elif case == "adaptation":
    cc.adapt(cloud, gradient="r1", max_iter=10, tol=0.0, progress=False)
elif case == "correction":
    cc.correct(cc.operators(cloud, "r1"))
seconds = time.perf_counter() - start
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"N": cloud.n_nodes, "base_kib": base, "peak_kib": peak, "seconds": seconds}))
"""


def run_case(case: str, n: int, timeout: float) -> dict:
    """One case in a fresh interpreter: its JSON line, or the reason it has none."""
    return in_fresh_process(CHILD, [case, str(n)], timeout)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", default="316,1000", help="comma-separated n (N ≈ n²)")
    parser.add_argument("--cases", default=",".join(CASES))
    parser.add_argument("--timeout", type=float, default=900.0)
    args = parser.parse_args()
    print(f"# bench_memory {datetime.date.today()}  cpus={os.cpu_count()}")
    print(f"{'case':<11} {'N':>9} {'cloud [MiB]':>12} {'peak [MiB]':>11} {'B/node':>8} {'s':>7}")
    for n in (int(v) for v in args.n.split(",")):
        for case in args.cases.split(","):
            result = run_case(case, n, args.timeout)
            if "failed" in result:
                print(f"{case:<11} {'n=' + str(n):>9}  {result['failed']}")
                continue
            base, peak = result["base_kib"] / 1024, result["peak_kib"] / 1024
            per_node = (peak - base) * 2**20 / result["N"]
            print(
                f"{case:<11} {result['N']:>9} {base:>12.0f} {peak:>11.0f} {per_node:>8.0f} "
                f"{result['seconds']:>7.1f}"
            )


if __name__ == "__main__":
    main()
