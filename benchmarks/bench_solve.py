"""The diffusion solve K_II u_I = b: the core's supernodal Cholesky against SciPy's
SuperLU (and multigrid-preconditioned CG) on the same matrix, in one process; and the
whole ``solve_diffusion`` with each.

For each cloud (a Halton cloud of the unit square at resolution n, and the same cloud
adapted to ‖∇*1‖ ≤ 1, whose matrix is the stabilised one the adapted method solves):

- factor + solve on the assembled K_II: ``solve_spd(K_II, b, "cholesky")`` (the core)
  against SuperLU as the library calls it (``solve_spd(K_II, b, "superlu")``:
  ``splu(K_II, permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True})``) and
  SuperLU tuned for an SPD matrix (the same with ``diag_pivot_thresh=0``: diagonal
  pivots, no threshold test), and with ``--cg`` multigrid-preconditioned CG, rtol 10⁻¹⁰;
- end to end: ``cc.solve_diffusion(ops, source, exact, solver=...)`` (assembly of K, its
  restriction, the right-hand side, the solve) with ``cholesky`` and ``superlu``, and
  the same steps by hand with the tuned SuperLU.

Every solution is checked against the Cholesky one (largest difference relative to the
largest value, ≤ 1e-8) before its time counts. After the checks all variants of a cloud
run once per round, in turn, for ``--repeat`` rounds (timing.best_of_alternating): each
row gives the min and the median of its rounds and, for a baseline, both ratios to the
compatcloud row it is compared with (the tuned SuperLU is the like-for-like baseline).
``--threads`` (default ``all,1``) runs each thread count in a fresh interpreter with
RAYON_NUM_THREADS and OPENBLAS_NUM_THREADS set to it (SuperLU itself is sequential; BLAS
is what it may thread).

Run (after ``pip install .``):
    python benchmarks/bench_solve.py [--n 100,200] [--repeat 5] [--cg]
"""

from __future__ import annotations

import argparse
import datetime
import os
import warnings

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
from compatcloud.solves.diffusion import solve_spd
from compatcloud.solves.stabilisation import ADAPTED_STABILISATION

AGREE = 1e-8
TUNED = (
    'splu(K_II.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0, '
    'options={"SymmetricMode": True}).solve(b)'
)


def system(ops, alpha: float) -> tuple[sp.csr_matrix, np.ndarray]:
    """(K_II, b) of the talk's case with the operators ``ops`` and the stabilisation α
    (what ``solve_diffusion`` assembles)."""
    cloud = ops.cloud
    interior = cloud.interior
    k = cc.diffusion_matrix(ops, alpha)
    case = cc.talk_case()
    u0 = case.exact(cloud.points)
    b = ops.volumes[interior] * case.source(cloud.points)[interior]
    b -= k[interior][:, ~interior] @ u0[~interior]
    return sp.csr_matrix(k[interior][:, interior]), b


def tuned_superlu(k: sp.spmatrix, b: np.ndarray) -> np.ndarray:
    """SuperLU for an SPD matrix: symmetric mode, MMD on AᵀA + A, diagonal pivots."""
    lu = spla.splu(
        sp.csc_matrix(k),
        permc_spec="MMD_AT_PLUS_A",
        diag_pivot_thresh=0.0,
        options={"SymmetricMode": True},
    )
    return lu.solve(b)


def tuned_end_to_end(ops, alpha: float) -> np.ndarray:
    """``solve_diffusion``'s steps by hand with the tuned SuperLU: the interior values."""
    k, b = system(ops, alpha)
    return tuned_superlu(k, b)


def run_all(args: argparse.Namespace) -> list[dict]:
    pools = threads_here()
    print(
        f"# bench_solve — {datetime.date.today()}, {os.cpu_count()} CPUs; threads: rayon "
        f"{pools['rayon']}, BLAS {pools['blas']}",
        flush=True,
    )
    rows: list[dict] = []
    for n in (int(v) for v in args.n.split(",")):
        halton = cc.unit_square(n)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            adapted = cc.adapt(halton, tol=1.0, progress=False).cloud
        for label, cloud, alpha in (
            ("Halton", halton, 0.0),
            ("adapted, K + H", adapted, ADAPTED_STABILISATION),
        ):
            rows += cloud_rows(f"{label} n={n}", cloud, alpha, args, pools)
    return rows


def cloud_rows(label: str, cloud, alpha: float, args, pools: dict) -> list[dict]:
    """Every variant on one cloud, checked, then alternating round by round."""
    core = f"{pools['rayon']} (rayon)"
    lu_threads = f"1 (SuperLU; BLAS {pools['blas']})"
    case_talk = cc.talk_case()
    rows: list[dict] = []
    ops = cc.operators(cloud, "r1")
    _ = ops.coefficients  # the operators are not part of the solve
    k, b = system(ops, alpha)
    case = f"{label}: {k.shape[0]:,} unknowns, {k.nnz / k.shape[0]:.0f}/row"
    print(f"\n[{case}]", flush=True)
    stab = {} if alpha == 0.0 else {"stabilisation": alpha}
    stab_text = "" if alpha == 0.0 else ", stabilisation=α"
    chol_call = 'solve_spd(K_II, b, "cholesky")'
    e2e_call = f'cc.solve_diffusion(ops, source, exact, solver="cholesky"{stab_text})'
    interior = cloud.interior
    # (call, output, threads, function, against, interior only)
    entries = [
        (chol_call, "u_I", core, lambda: solve_spd(k, b, "cholesky"), None, False),
        (
            'solve_spd(K_II, b, "superlu")',
            "u_I",
            lu_threads,
            lambda: solve_spd(k, b, "superlu"),
            chol_call,
            False,
        ),
        (TUNED, "u_I", lu_threads, lambda: tuned_superlu(k, b), chol_call, False),
        (
            e2e_call,
            "u (N,): K assembled, restricted, solved",
            core,
            lambda: cc.solve_diffusion(
                ops, case_talk.source, case_talk.exact, solver="cholesky", **stab
            ),
            None,
            True,
        ),
        (
            e2e_call.replace('"cholesky"', '"superlu"'),
            "u (N,): K assembled, restricted, solved",
            f"{pools['rayon']} (rayon: K) + {lu_threads}",
            lambda: cc.solve_diffusion(
                ops, case_talk.source, case_talk.exact, solver="superlu", **stab
            ),
            e2e_call,
            True,
        ),
        (
            "the same steps by hand, " + TUNED.split(".solve")[0],
            "u_I: K assembled, restricted, solved",
            f"{pools['rayon']} (rayon: K) + {lu_threads}",
            lambda: tuned_end_to_end(ops, alpha),
            e2e_call,
            False,
        ),
    ]
    if args.cg:
        entries.append(
            (
                'solve_spd(K_II, b, "cg", rtol=1e-10)',
                "u_I (pyamg smoothed aggregation + CG)",
                f"1 (NumPy; BLAS {pools['blas']})",
                lambda: solve_spd(k, b, "cg", rtol=1e-10),
                chol_call,
                False,
            )
        )
    reference = solve_spd(k, b, "cholesky")
    checked = []
    for entry in entries:
        value = entry[3]()
        value = value[interior] if entry[5] else value
        gap = float(np.abs(value - reference).max() / np.abs(reference).max())
        if gap <= AGREE:
            checked.append((*entry, f"agree {gap:.1e}"))
        else:
            print(f"  {entry[0]} DISAGREES with Cholesky: {gap:.1e}")
            rows.append(row(case, entry[2], entry[0], entry[1], None, note=f"{gap:.1e}"))
    rounds = best_of_alternating([e[3] for e in checked], args.repeat, keep_values=False)
    for (call, output, threads, _, against, _, note), times in zip(checked, rounds.times):
        rows.append(row(case, threads, call, output, times, against, note))
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", default="100,200", help="comma-separated resolutions")
    add_repeat_option(parser, 5)
    parser.add_argument("--cg", action="store_true", help="time multigrid-CG too")
    add_thread_options(parser)
    args = parser.parse_args(argv)
    rows = rows_per_thread_count(parser, args, lambda: run_all(args))
    if rows is not None:
        print_rows(rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
