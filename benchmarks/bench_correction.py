"""The global least-norm correction as N grows: seconds per stage, up to N = 10^5.

Stages: assembly of M Mᵀ (Rust), sparse factorisation and solve (the core's supernodal
Cholesky; and SciPy's SuperLU as the baseline, both as the library calls it,
``splu(M Mᵀ, permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True})``, and tuned
for the SPD M Mᵀ with ``diag_pivot_thresh=0`` as well, by replacing the library's
factorisation for that call), the corrected coefficients and their defect (Rust +
SciPy). The target is N = 10^5 in at most 30 s on this 2-core machine.

The whole ``cc.correct(ops, solver=...)`` of every solver runs once per round, in turn,
for ``--repeat`` rounds (timing.best_of_alternating): min and median of each; the
corrected coefficients must agree with the Cholesky ones (1e-8 relative) before the
times count. ``--threads`` (default ``all,1``) runs each thread count in a fresh
interpreter (RAYON_NUM_THREADS and OPENBLAS_NUM_THREADS set to it).

Run (after ``pip install .``):
    python benchmarks/bench_correction.py [--n 100,178,316] [--repeat 3]
"""

from __future__ import annotations

import argparse
import datetime
import os
from unittest import mock

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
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
from compatcloud.corrections import order1 as correction

AGREE = 1e-8
CHOLESKY = 'cc.correct(ops, solver="cholesky")'
SUPERLU = 'cc.correct(ops, solver="superlu")'
TUNED = SUPERLU + " with splu(..., diag_pivot_thresh=0) (symmetric mode, MMD_AT_PLUS_A)"
SHORT = {CHOLESKY: "cholesky", SUPERLU: "superlu", TUNED: "superlu tuned"}
OUTPUT = "corrected operators + report"


def tuned_factored(matrix, method="superlu", ordering="auto"):
    """SuperLU for the SPD M Mᵀ: symmetric mode, MMD on AᵀA + A, diagonal pivots."""
    lu = spla.splu(
        sp.csc_matrix(matrix),
        permc_spec="MMD_AT_PLUS_A",
        diag_pivot_thresh=0.0,
        options={"SymmetricMode": True},
    )
    return lu.solve


def tuned_correct(ops):
    """``cc.correct(ops, solver="superlu")`` with the tuned SuperLU."""
    with mock.patch.object(correction, "factored", tuned_factored):
        return cc.correct(ops, solver="superlu", return_report=True)


def run_all(args: argparse.Namespace) -> list[dict]:
    pools = threads_here()
    print(
        f"# bench_correction {datetime.date.today()}  cpus={os.cpu_count()}  threads: rayon "
        f"{pools['rayon']}, BLAS {pools['blas']}"
    )
    print(
        f"{'N':>8} {'solver':<14} {'nnz(MMᵀ)':>10} {'assembly':>9} {'factor':>8} {'solve':>7} "
        f"{'apply':>7} {'‖∇*1‖ before':>13} {'after':>9}  (the last round)"
    )
    core = f"{pools['rayon']} (rayon)"
    lu = f"{pools['rayon']} (rayon: assembly, apply) + 1 (SuperLU; BLAS {pools['blas']})"
    rows: list[dict] = []
    for n in (int(v) for v in args.n.split(",")):
        cloud = cc.unit_square(n=n)
        ops = cc.operators(cloud, "r1")
        _ = ops.coefficients  # the operator itself is not part of the correction
        case = f"order-1 correction N={cloud.n_nodes:,}"
        entries = [
            (CHOLESKY, core, lambda o=ops: cc.correct(o, solver="cholesky", return_report=True)),
            (SUPERLU, lu, lambda o=ops: cc.correct(o, solver="superlu", return_report=True)),
            (TUNED, lu, lambda o=ops: tuned_correct(o)),
        ]
        rounds = best_of_alternating([e[2] for e in entries], args.repeat)
        reference = rounds.values[0][0].coefficients
        for (call, threads, _), times, (corrected, report) in zip(
            entries, rounds.times, rounds.values
        ):
            s = report.seconds
            print(
                f"{cloud.n_nodes:>8} {SHORT[call]:<14} {report.nnz:>10} {s['assembly']:>9.2f} "
                f"{s['factorisation']:>8.2f} {s['solve']:>7.2f} {s['apply']:>7.2f} "
                f"{report.defect_before:>13.2f} {report.defect_after:>9.1e}",
                flush=True,
            )
            gap = float(np.abs(corrected.coefficients - reference).max() / np.abs(reference).max())
            against = None if call == CHOLESKY else CHOLESKY
            note = (
                f"factorisation {s['factorisation']:.2f} s, ‖∇*1‖ after "
                f"{report.defect_after:.1e}, agree {gap:.0e}"
            )
            if gap > AGREE:
                rows.append(row(case, threads, call, OUTPUT, None, note=f"MISMATCH {gap:.1e}"))
            else:
                rows.append(row(case, threads, call, OUTPUT, times, against, note))
    return rows


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", default="100,178,316", help="comma-separated n (N ≈ n²)")
    add_repeat_option(parser, 3)
    add_thread_options(parser)
    args = parser.parse_args(argv)
    rows = rows_per_thread_count(parser, args, lambda: run_all(args))
    if rows is not None:
        print_rows(rows)


if __name__ == "__main__":
    main()
