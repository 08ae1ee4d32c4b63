"""Convergence orders of the diffusion solve on every domain, for every method.

For each domain of ``DOMAINS`` (the distinct domains of ``compatcloud.workflow.study.DOMAINS``)
this runs the same study as
``compatcloud diffusion --domain DOMAIN --hfac HFAC --method uncorrected,corrected,adapted``
(one :func:`compatcloud.workflow.study.diffusion_study` per domain and smoothing length) and
prints a markdown table of the fitted orders p (error ∝ h^p, least squares over the
resolutions) and, in brackets, the local order between the two finest resolutions, with
the resolutions and node counts used; ``--json`` writes every run. The 2D domains run
at h = 1.3 dx (the default, about 21 neighbours), the 3D ones at h = 1.0 dx
(about 33 neighbours) and at 1.3 dx (about 70): see docs/orders.md for why.

Run (2 cores: about 15 min on the defaults, most of it the 3D correction and adaptation):

    PYTHONPATH=python python benchmarks/orders.py --json docs/figures/orders.json

``--quick`` runs reduced sizes (a smoke test of the script, orders not meaningful).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from compatcloud.geometry.generators import SHAPES
from compatcloud.solves.diffusion import fitted_order
from compatcloud.workflow.report import as_json_ready
from compatcloud.workflow.study import DEFAULT_NS_3D, diffusion_study

DOMAINS = ("unit_square", "disc", "l_shape", "unit_cube", "ball")
"""The rows' domains (the rectangle and the box default to the square and the cube)."""

NS_2D = (25, 35, 50, 71, 100, 141)
"""Resolutions of the 2D domains (n nodes per unit length)."""

NS_3D = DEFAULT_NS_3D
"""Resolutions of the 3D domains: (14, 17, 20, 24, 28)."""

HFAC_2D = (1.3,)
HFAC_3D = (1.0, 1.3)
"""Smoothing lengths h/dx of the 2D and 3D rows."""

QUICK = {2: (12, 16, 20), 3: (6, 8, 10)}

METHODS = ("uncorrected", "corrected", "local1", "local2", "adapted")
"""The methods of the table: the talk's three and the local corrections (the order-2
global correction is tabulated on the non-oscillating solutions by
``benchmarks/orders_smooth.py``)."""


def run(domains, ns_2d, ns_3d, hfacs_3d, tol: float, progress: bool) -> list[dict]:
    """One diffusion study of the methods per domain and h/dx, with its seconds."""
    studies = []
    for domain in domains:
        three = SHAPES[domain].dim == 3
        for hfac in hfacs_3d if three else HFAC_2D:
            start = time.perf_counter()
            study = diffusion_study(
                ns_3d if three else ns_2d,
                methods=METHODS,
                domain=domain,
                hfac=hfac,
                tol=tol,
                progress=progress,
            )
            study["seconds"] = time.perf_counter() - start
            studies.append(study)
            print(
                f"{domain} h = {hfac:g} dx: {format_orders(study)} ({study['seconds']:.0f} s)",
                file=sys.stderr,
                flush=True,
            )
    return studies


def format_orders(study: dict) -> str:
    """'uncorrected h^0.35, corrected h^1.89, …' for one study."""
    return ", ".join(f"{method} h^{order:.2f}" for method, order in study["orders"].items())


def local_order(study: dict, method: str) -> float:
    """The order between the two finest resolutions of ``method``."""
    runs = sorted((r for r in study["runs"] if r["method"] == method), key=lambda r: r["h"])
    return fitted_order([r["h"] for r in runs[:2]], [r["error"] for r in runs[:2]])


def _span(values) -> str:
    return f"{min(values):,} … {max(values):,}"


def markdown(studies: list[dict], tol: float) -> str:
    """The orders table: one row per domain and h/dx, one column per method."""
    lines = [
        "| domain | case u | h/dx | n | N | "
        + " | ".join(f"adapted (tol {tol:g})" if m == "adapted" else m for m in METHODS)
        + " | error at the finest n: "
        + " / ".join(METHODS)
        + " |",
        "|---|---|---|---|---|" + "---|" * (len(METHODS) + 1),
    ]
    for study in studies:
        runs = study["runs"]
        finest = max(r["n"] for r in runs)
        errors = {r["method"]: r["error"] for r in runs if r["n"] == finest}
        orders = study["orders"]
        cells = [f"h^{orders[m]:.2f} ({local_order(study, m):.2f})" for m in METHODS]
        lines.append(
            f"| {runs[0]['domain']} | {runs[0]['case']} | {study['options']['hfac']:.1f} | "
            f"{_span([r['n'] for r in runs])} | {_span([r['N'] for r in runs])} | "
            + " | ".join(cells)
            + " | "
            + " / ".join(f"{errors[m]:.2e}" for m in METHODS)
            + " |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--domains", default=",".join(DOMAINS), help="comma-separated")
    parser.add_argument("--tol", type=float, default=1.0, help="adaptation target ‖∇*1‖")
    parser.add_argument(
        "--hfac-3d",
        default=",".join(f"{h:g}" for h in HFAC_3D),
        help="comma-separated h/dx of the 3D rows",
    )
    parser.add_argument("--json", metavar="FILE", help="write every run as JSON")
    parser.add_argument("--quick", action="store_true", help="reduced sizes (smoke test)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    args = parser.parse_args(argv)
    domains = [d.strip() for d in args.domains.split(",") if d.strip()]
    ns_2d, ns_3d = (QUICK[2], QUICK[3]) if args.quick else (NS_2D, NS_3D)
    hfacs_3d = [float(h) for h in args.hfac_3d.split(",") if h.strip()]
    studies = run(domains, ns_2d, ns_3d, hfacs_3d, args.tol, progress=False if args.quiet else None)
    print(markdown(studies, args.tol))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as out:
            json.dump(as_json_ready(studies), out, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
