"""Convergence orders on manufactured solutions whose second derivatives do not oscillate.

The talk's sin(2πx) sin(4πy) has a truncation error that changes sign and cancels; on
exponentials, hyperbolic functions and polynomials it does not, and the order a method
really has shows. For each domain and resolution n this builds the R1 operators once,
corrects them to order 1 (``correct(ops)``) and order 2 (``correct(ops, order=2)``),
adapts the cloud (tol 1; the solve with the adapted method's pair stabilisation), solves
every case of ``CASES`` with the four operators and prints a markdown table of
the fitted orders (least squares over the resolutions) and, in brackets, the local
order between the two finest resolutions, with the error at the finest n; then, at the
finest n, how far into the interior each correction changed the rows of A (median
relative row change by depth band, ``correction_reach``) and, for order 2, the volume
change.

Run (2 cores: about 45 min and 15 GB at peak, most of it the order-2 correction of the
cube and the ball at n = 20 … 28):

    PYTHONPATH=python python benchmarks/orders_smooth.py --json docs/figures/orders_smooth.json

``--quick`` runs reduced sizes (a smoke test of the script).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings

import compatcloud as cc
from compatcloud.corrections.order1 import REACH_BANDS
from compatcloud.geometry.generators import SHAPES, domain_cloud
from compatcloud.solves.diffusion import fitted_order, manufactured_case
from compatcloud.workflow.study import CORRECTIONS, METHODS, method_stabilisation

CASES = ("exp", "cosh", "quartic", "expsin")
NS = {2: (34, 48, 68, 96, 136), 3: (8, 10, 12, 14, 17, 20, 24, 28)}
CORRECTED2_MAX = {2: 10**9, 3: 10**9}
"""The largest n of the order-2 correction's runs (``--corrected2-max``)."""
QUICK = {2: (12, 16, 20), 3: (5, 6, 7)}
DOMAINS = ("unit_square", "disc", "l_shape", "unit_cube", "ball")
REACH_COLUMNS = tuple(zip(REACH_BANDS[:-1], REACH_BANDS[1:]))


def method_operators(base, method: str):
    """(operators, report or None, stabilisation α) of ``method`` from the R1 operators
    ``base``: ``adapted`` moves the nodes of base's cloud (tol 1) and takes the R1
    operators of the adapted cloud, solved with the method's pair stabilisation."""
    if method == "uncorrected":
        return base, None, 0.0
    if method == "adapted":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # stagnation is seen in the errors
            moved = cc.adapt(base.cloud, tol=1.0, progress=False).cloud
        return cc.operators(moved, "r1"), None, method_stabilisation(method, None)
    order, local = CORRECTIONS[method]
    ops, report = cc.correct(base, order=order, local=local, return_report=True)
    return ops, report, method_stabilisation(method, None)


def case_solver(ops) -> tuple[str, float]:
    """(solver, rtol) of the runs: the direct factor, except for a non-symmetric K in 3D,
    where SuperLU's fill grows fastest and GMRES to a relative residual of 10⁻¹² is
    100 times below the smallest error measured (its solutions agree with SuperLU's to
    about 10⁻⁹ relative on the cube at n = 12 and 20)."""
    if ops.petrov_galerkin and ops.cloud.dim == 3:
        return "gmres", 1e-12
    return "direct", 1e-10


def errors_of(domain: str, ns, progress: bool, methods=METHODS) -> dict:
    """{"runs": [...], "reports": [...]}: one run per (n, method, case) with its error, N
    and seconds, one report per (n, corrected method) with the reach and volume change."""
    runs, reports = [], []
    for n in ns:
        cloud = domain_cloud(domain, n)
        base = cc.operators(cloud, "r1")
        for method in methods:
            if method == "corrected2" and n > CORRECTED2_MAX[cloud.dim]:
                continue
            start = time.perf_counter()
            ops, report, alpha = method_operators(base, method)
            seconds = time.perf_counter() - start
            points, interior = ops.cloud.points, ops.cloud.interior
            if report is not None:
                reports.append(
                    {
                        "n": n,
                        "method": method,
                        "reach": report.reach,
                        "volume_change": report.volume_change,
                    }
                )
            matrix = cc.diffusion_matrix(ops, alpha)
            solver, rtol = case_solver(ops)
            for name in CASES:
                case = manufactured_case(name, cloud.dim)
                u = cc.solve_diffusion(
                    ops, case.source, case.exact, solver=solver, rtol=rtol, matrix=matrix
                )
                error = cc.interior_rms(u - case.exact(points), ops.volumes, interior)
                runs.append(
                    {
                        "domain": domain,
                        "n": n,
                        "N": cloud.n_nodes,
                        "h": ops.h,
                        "method": method,
                        "case": case.name,
                        "error": error,
                        "correction_seconds": seconds,
                    }
                )
            if progress:
                print(f"{domain} n = {n} {method}: {seconds:.1f} s", file=sys.stderr, flush=True)
    return {"domain": domain, "runs": runs, "reports": reports}


def rows(study: dict) -> list[str]:
    """Markdown rows: one per case, the fitted (local) order and finest error per method."""
    out = []
    methods = list(dict.fromkeys(r["method"] for r in study["runs"]))
    for name in dict.fromkeys(r["case"] for r in study["runs"]):
        cells = []
        for method in methods:
            mine = sorted(
                (r for r in study["runs"] if r["case"] == name and r["method"] == method),
                key=lambda r: r["n"],
            )
            h = [r["h"] for r in mine]
            e = [r["error"] for r in mine]
            cells.append(
                f"{fitted_order(h, e):.2f} ({fitted_order(h[-2:], e[-2:]):.2f}) {e[-1]:.2e}"
            )
        ns = sorted({r["n"] for r in study["runs"]})
        out.append(
            f"| {study['domain']} | {name} | {ns[0]} … {ns[-1]} | " + " | ".join(cells) + " |"
        )
    return out


def reach_rows(study: dict) -> list[str]:
    """Markdown rows at the finest n: per corrected method, the median relative row
    change ‖A_i − A⁰_i‖/‖A⁰_i‖ of each depth band (in dx from the nearest boundary node)."""
    finest = max(r["n"] for r in study["reports"])
    out = []
    for report in (r for r in study["reports"] if r["n"] == finest):
        bands = {tuple(b["depth"]): b["median"] for b in report["reach"]}
        cells = [f"{bands[band]:.1e}" if band in bands else "–" for band in REACH_COLUMNS]
        volumes = report["volume_change"]
        change = (
            f"{volumes['rms_relative_change']:.3f} (min V/V⁰ {volumes['min_ratio']:.2f})"
            if volumes
            else "–"
        )
        out.append(
            f"| {study['domain']} | {finest} | {report['method']} | "
            + " | ".join(cells)
            + f" | {change} |"
        )
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--domains", default=",".join(DOMAINS))
    parser.add_argument("--quick", action="store_true", help="reduced sizes")
    parser.add_argument("--json", metavar="FILE", help="write every run")
    parser.add_argument("--methods", default=",".join(METHODS), help="the methods run")
    parser.add_argument("--ns", help="the resolutions (default: by dimension)")
    parser.add_argument(
        "--corrected2-max", type=int, help="the largest n of corrected2 (default: all)"
    )
    args = parser.parse_args(argv)
    sizes = QUICK if args.quick else NS
    methods = args.methods.split(",")
    if args.corrected2_max is not None:
        CORRECTED2_MAX.update({2: args.corrected2_max, 3: args.corrected2_max})
    studies = []
    for domain in args.domains.split(","):
        ns = [int(n) for n in args.ns.split(",")] if args.ns else sizes[SHAPES[domain].dim]
        studies.append(errors_of(domain, ns, progress=True, methods=methods))
    print("| domain | case u | n | " + " | ".join(methods) + " |")
    print("|---|---|---|" + "---|" * len(methods))
    for study in studies:
        print("\n".join(rows(study)))
    print()
    print(
        "| domain | n | method | "
        + " | ".join(f"{low:g}–{high:g} dx" for low, high in REACH_COLUMNS)
        + " | volume change |"
    )
    print("|---|---|---|" + "---|" * (len(REACH_COLUMNS) + 1))
    for study in studies:
        print("\n".join(reach_rows(study)))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as out:
            json.dump(studies, out, indent=1, default=float)
    return 0


if __name__ == "__main__":
    sys.exit(main())
