"""The order-2 correction as N grows: seconds per stage, the system's size, the volume
change, and the baseline of one global least-norm solve over every coefficient and
volume side by side.

The library eliminates the row constraints node by node and solves one system S y = r
of the dual constraints (d (d + 1) unknowns per interior node, ``correct(ops, order=2)``);
the baseline (``compatcloud.reference.quadratic_correction``, method "sparse") solves the
whole equality-constrained least-norm problem at once with a sparse LU. Both start from
the same uniform volumes and κ, so they compute the same correction.

Up to ``--baseline-n``, both run once untimed and must agree ("agree": their largest
relative coefficient difference, at most 1e-8), then once per round, in turn, for
``--repeat`` rounds (timing.best_of_alternating): min and median of each total and both
ratios (baseline / library). Beyond it the library runs once (rounds = 1). The stage
columns are the library's first timed round; "peak GB" is the process's peak so far (it
only grows down a run). ``--threads`` (default ``all,1``) runs each thread count in a
fresh interpreter (RAYON_NUM_THREADS, OMP_NUM_THREADS and OPENBLAS_NUM_THREADS set to it).

Run (after ``pip install .``; the defaults take about 2 min on 2 cores):
    python benchmarks/bench_correction2.py [--domain unit_square] [--n 17,24,34,48,68,96]
        [--baseline-n 34] [--repeat 5] [--threads all,1]
    python benchmarks/bench_correction2.py --domain unit_cube --n 8,12 --baseline-n 8
"""

from __future__ import annotations

import argparse
import datetime
import os
import resource

import numpy as np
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
from compatcloud import reference
from compatcloud.geometry.generators import domain_cloud

VOLUME_WEIGHT = 1e3
"""κ of both (the library's default start value; the baseline takes it fixed)."""
AGREE = 1e-8
"""The largest relative coefficient difference of the two before their times count."""
LIBRARY = 'cc.correct(ops, order=2, volume_weight=1e3, start_volumes="uniform")'
BASELINE = 'reference.quadratic_correction(..., volume_weight=1e3, method="sparse")'
STAGES = ("assembly", "factorisation", "solve", "apply")


def library(ops) -> tuple[object, object]:
    """(corrected operators, report) of correct(ops, order=2)."""
    return cc.correct(
        ops,
        order=2,
        return_report=True,
        volume_weight=VOLUME_WEIGHT,
        start_volumes="uniform",
    )


def baseline(ops) -> np.ndarray:
    """The coefficients of the global least-norm solve."""
    cloud, nb = ops.cloud, ops.neighbours
    coefficients, _ = reference.quadratic_correction(
        cloud.points,
        nb.offsets,
        nb.indices,
        cloud.boundary,
        cloud.surface,
        cloud.measure,
        ops.kernel,
        ops.h,
        volume_weight=VOLUME_WEIGHT,
        method="sparse",
    )
    return coefficients


def peak_gb() -> float:
    """The process's peak resident memory so far, in GB (Linux reports kB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6


def _s(value: float | None) -> str:
    return "–" if value is None else f"{value:.2f}"


STAGE_HEADER = (
    "| domain | n | N | run | solver | nnz factored | CG steps | assembly s | "
    "factorisation s | solve s | apply s | total min s | total median s | rounds | peak GB "
    "| κ | min V/V⁰ | baseline min s | baseline median s | × (min / median) | agree |\n"
    + "|---" * 21
    + "|"
)


def stage_line(r: dict) -> str:
    """The stage table's line of a library row (its ``stages`` and its baseline's)."""
    t, base = r["stages"], r["baseline"]
    ratio = agree = "–"
    if base.get("min") is not None:
        ratio = f"{base['min'] / r['min']:.1f}× / {base['median'] / r['median']:.1f}×"
    if base.get("agree") is not None:
        agree = f"{base['agree']:.0e}"
    stages = " | ".join(f"{t['seconds'][k]:.2f}" for k in STAGES)
    return (
        f"| {t['domain']} | {t['n']} | {t['N']:,} | {r.get('pool', t['pool'])} | "
        f"{t['solver']} | {t['nnz']:,} | {t['iterations']} | {stages} | {_s(r['min'])} | "
        f"{_s(r['median'])} | {r['rounds']} | {t['peak']:.1f} | {t['kappa']:g} | "
        f"{t['min_ratio']:.2f} | {_s(base.get('min'))} | {_s(base.get('median'))} | "
        f"{ratio} | {agree} |"
    )


def run_all(args: argparse.Namespace) -> list[dict]:
    pools = threads_here()
    print(
        f"# bench_correction2 {args.domain} {datetime.date.today()}  cpus={os.cpu_count()}  "
        f"threads: rayon {pools['rayon']}, BLAS {pools['blas']}; rounds: {args.repeat}"
    )
    print(STAGE_HEADER, flush=True)
    ours = f"{pools['rayon']} (rayon) + 1 (SciPy's sparse products)"
    theirs = f"1 (SciPy, SuperLU; BLAS {pools['blas']})"
    rows: list[dict] = []
    for n in (int(v) for v in args.n.split(",")):
        ops = cc.operators(domain_cloud(args.domain, n), "r1")
        _ = ops.coefficients  # the operator itself is not part of the correction
        case = f"{args.domain} n={n} N={ops.cloud.n_nodes:,}"
        reports: list = []

        def timed(o=ops, reports=reports):
            corrected, report = library(o)
            if not reports:
                reports.append(report)  # the stages of the first timed round
            return corrected

        base: dict = {}
        note = ""
        if n <= args.baseline_n:
            corrected, _report = library(ops)  # the check, untimed
            coefficients = baseline(ops)
            gap = float(
                np.abs(corrected.coefficients - coefficients).max() / np.abs(coefficients).max()
            )
            del corrected, coefficients
            base["agree"] = gap
            if gap > AGREE:
                note = f"MISMATCH {gap:.1e}"
                rounds = best_of_alternating([timed], 1, keep_values=False)
            else:
                rounds = best_of_alternating(
                    [timed, lambda o=ops: baseline(o)], args.repeat, keep_values=False
                )
                base["min"], base["median"] = rounds.mins[1], rounds.medians[1]
        else:
            rounds = best_of_alternating([timed], 1, keep_values=False)
        report = reports[0]
        volumes = report.volume_change
        library_row = row(case, ours, LIBRARY, "corrected operators + report", rounds.times[0])
        library_row["stages"] = {
            "domain": args.domain,
            "n": n,
            "N": ops.cloud.n_nodes,
            "pool": args.threads,
            "solver": report.solver,
            "nnz": report.nnz,
            "iterations": report.iterations,
            "seconds": {k: report.seconds[k] for k in STAGES},
            "peak": peak_gb(),
            "kappa": volumes["volume_weights"][-1],
            "min_ratio": volumes["min_ratio"],
        }
        library_row["baseline"] = base
        library_row["note"] = note or (
            f"{report.solver}, {report.iterations} CG steps, κ {volumes['volume_weights'][-1]:g}"
        )
        rows.append(library_row)
        if n <= args.baseline_n:
            times = rounds.times[1] if len(rounds.times) > 1 else None
            agree = f"agree {base['agree']:.0e}"
            rows.append(
                row(case, theirs, BASELINE, "coefficients, volumes", times, LIBRARY, note or agree)
            )
        print(stage_line(library_row), flush=True)
    return rows


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--domain", default="unit_square", help="a name of cc.SHAPES")
    parser.add_argument("--n", default="17,24,34,48,68,96", help="comma-separated n")
    parser.add_argument("--baseline-n", type=int, default=34, help="largest n of the baseline")
    add_repeat_option(parser, 5)
    add_thread_options(parser)
    args = parser.parse_args(argv)
    rows = rows_per_thread_count(parser, args, lambda: run_all(args))
    if rows is not None:
        print("\n## the stages (the library's first timed round)\n")
        print(STAGE_HEADER)
        cases = list(dict.fromkeys(r["case"] for r in rows))  # each case's runs together
        for r in sorted(rows, key=lambda r: cases.index(r["case"])):
            if "stages" in r:
                print(stage_line(r))
        print_rows(rows)


if __name__ == "__main__":
    main()
