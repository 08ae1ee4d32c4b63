"""The order-2 correction as N grows: seconds per stage, the system's size, the volume
change, and the baseline of one global least-norm solve over every coefficient and
volume side by side.

The library eliminates the row constraints node by node and solves one system S y = r
of the dual constraints (d (d + 1) unknowns per interior node, ``correct(ops, order=2)``);
the baseline (``compatcloud.reference.quadratic_correction``, method "sparse") solves the
whole equality-constrained least-norm problem at once with a sparse LU. Both start from
the same uniform volumes and κ, so they compute the same correction (the ratio column
is baseline seconds / library seconds, and "agree" their largest relative coefficient
difference). The baseline runs up to ``--baseline-n``.

The peak memory column is the process's peak so far (it only grows down the table).

Run (after ``pip install .``; about 3 min on 2 cores with the defaults):
    python benchmarks/bench_correction2.py [--domain unit_square] [--n 17,24,34,48,68,96]
    python benchmarks/bench_correction2.py --domain unit_cube --n 8,12,16,20,24 --baseline-n 8
"""

from __future__ import annotations

import argparse
import datetime
import os
import resource
import time

import numpy as np

import compatcloud as cc
from compatcloud import reference
from compatcloud.clouds import domain_cloud

VOLUME_WEIGHT = 1e3
"""κ of both (the library's default start value; the baseline takes it fixed)."""


def library(ops) -> tuple[float, object, object]:
    """(seconds, corrected operators, report) of correct(ops, order=2)."""
    start = time.perf_counter()
    corrected, report = cc.correct(
        ops,
        order=2,
        return_report=True,
        volume_weight=VOLUME_WEIGHT,
        start_volumes="uniform",
    )
    return time.perf_counter() - start, corrected, report


def baseline(ops) -> tuple[float, np.ndarray]:
    """(seconds, coefficients) of the global least-norm solve."""
    cloud, nb = ops.cloud, ops.neighbours
    start = time.perf_counter()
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
    return time.perf_counter() - start, coefficients


def peak_gb() -> float:
    """The process's peak resident memory so far, in GB (Linux reports kB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--domain", default="unit_square", help="a name of cc.SHAPES")
    parser.add_argument("--n", default="17,24,34,48,68,96", help="comma-separated n")
    parser.add_argument("--baseline-n", type=int, default=34, help="largest n of the baseline")
    args = parser.parse_args()
    print(f"# bench_correction2 {args.domain} {datetime.date.today()}  cpus={os.cpu_count()}")
    print(
        "| domain | n | N | solver | nnz factored | CG steps | assembly s | factorisation s "
        "| solve s | apply s | total s | peak GB | κ | min V/V⁰ | baseline s | ratio | agree |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for n in (int(v) for v in args.n.split(",")):
        ops = cc.operators(domain_cloud(args.domain, n), "r1")
        _ = ops.coefficients  # the operator itself is not part of the correction
        seconds, corrected, report = library(ops)
        s, volumes = report.seconds, report.volume_change
        cells = ["–", "–", "–"]
        if n <= args.baseline_n:
            base_seconds, base_coefficients = baseline(ops)
            difference = np.abs(corrected.coefficients - base_coefficients).max()
            agree = difference / np.abs(base_coefficients).max()
            cells = [f"{base_seconds:.2f}", f"{base_seconds / seconds:.1f}×", f"{agree:.0e}"]
        print(
            f"| {args.domain} | {n} | {ops.cloud.n_nodes:,} | {report.solver} | {report.nnz:,} "
            f"| {report.iterations} | {s['assembly']:.2f} | {s['factorisation']:.2f} "
            f"| {s['solve']:.2f} | {s['apply']:.2f} | {seconds:.2f} | {peak_gb():.1f} "
            f"| {volumes['volume_weights'][-1]:g} | {volumes['min_ratio']:.2f} | "
            + " | ".join(cells)
            + " |",
            flush=True,
        )


if __name__ == "__main__":
    main()
