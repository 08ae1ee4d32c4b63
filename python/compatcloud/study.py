"""Convergence studies: the talk's diffusion case over a list of resolutions.

:func:`diffusion_study` is what ``compatcloud diffusion`` runs and what the tests call;
it returns plain data (lists and dicts of numbers and strings) ready for JSON.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
from tqdm.auto import tqdm

from . import clouds
from .diffusion import diffusion_matrix, fitted_order, solve_diffusion, talk_case
from .errors import InputError
from .kernels import DEFAULT_KERNEL
from .norms import interior_rms
from .operators import DEFAULT_HFAC, Operators

__all__ = ["DEFAULT_NS", "METHODS", "diffusion_run", "diffusion_study"]

DEFAULT_NS = (25, 35, 50, 71, 100, 141, 200)
"""Default resolutions n (dx = 1/n); n = 200 is N = 40,401 nodes."""

METHODS = ("uncorrected",)
"""The ways to treat the operators before the solve (later: corrected, adapted)."""


def _operator_seconds(timings: dict[str, float]) -> float:
    return sum(
        timings.get(k, 0.0) for k in ("volumes", "node_matrices", "coefficients", "assembly")
    )


def diffusion_run(
    n: int,
    *,
    method: str = "uncorrected",
    gradient: str = "r1",
    kernel: str = DEFAULT_KERNEL,
    hfac: float = DEFAULT_HFAC,
    volumes: str = "shepard",
    interior: str = "halton",
    seed: int | None = None,
    solver: str = "auto",
) -> dict:
    """One resolution of the talk's case on the unit square; returns the run record."""
    if method not in METHODS:
        raise InputError(
            f"unknown method {method!r}; expected one of {', '.join(METHODS)}", argument="method"
        )
    case = talk_case()
    start = time.perf_counter()
    cloud = clouds.unit_square(n, interior=interior, seed=seed)
    seconds = {"cloud": time.perf_counter() - start}
    ops = Operators(cloud, gradient, kernel, hfac, volumes)
    defect_norm = ops.defect_norm()
    start = time.perf_counter()
    k = diffusion_matrix(ops)
    u = solve_diffusion(ops, case.source, case.exact, solver=solver, matrix=k)
    seconds["solve"] = time.perf_counter() - start
    seconds["neighbours"] = ops.timings["neighbours"]
    seconds["operators"] = _operator_seconds(ops.timings)
    seconds["defect"] = ops.timings["defect"]
    error = interior_rms(u - case.exact(cloud.points), ops.volumes, cloud.interior)
    return {
        "method": method,
        "gradient": ops.gradient,
        "kernel": ops.kernel,
        "volumes": ops.volume_kind,
        "interior": interior,
        "n": int(n),
        "N": cloud.n_nodes,
        "dx": cloud.dx,
        "h": ops.h,
        "defect_norm": defect_norm,
        "error": error,
        "seconds": seconds,
    }


def _check_ns(ns: Sequence[int]) -> list[int]:
    values = [int(n) for n in ns]
    if not values or any(n < 3 for n in values):
        raise InputError(
            f"n must be a non-empty list of integers ≥ 3, got {list(ns)}", argument="n"
        )
    return values


def diffusion_study(
    ns: Sequence[int] = DEFAULT_NS,
    *,
    methods: Sequence[str] = ("uncorrected",),
    progress: bool | None = None,
    **options,
) -> dict:
    """The diffusion study: for each method and n, a :func:`diffusion_run`.

    ``options`` go to :func:`diffusion_run` (gradient, kernel, hfac, volumes, interior,
    seed, solver). ``progress``: a progress bar on stderr (None: only on a terminal).
    Returns ``{"runs": [...], "orders": {method: fitted error order},
    "defect_orders": {method: fitted ‖∇*1‖ order}, "options": {...}}``.
    """
    ns = _check_ns(ns)
    jobs = [(method, n) for method in methods for n in ns]
    runs = []
    bar = tqdm(
        jobs, desc="diffusion", unit="run", disable=None if progress is None else not progress
    )
    for method, n in bar:
        bar.set_postfix_str(f"{method} n={n}")
        runs.append(diffusion_run(n, method=method, **options))
    orders, defect_orders = {}, {}
    for method in methods:
        mine = [r for r in runs if r["method"] == method]
        h = [r["h"] for r in mine]
        orders[method] = fitted_order(h, [r["error"] for r in mine])
        defect_orders[method] = fitted_order(h, [r["defect_norm"] for r in mine])
    return {
        "runs": runs,
        "orders": orders,
        "defect_orders": defect_orders,
        "options": {"ns": ns, "methods": list(methods), **options},
    }


def format_table(study: dict) -> str:
    """The study as a fixed-width text table, one line per run, then the fitted orders."""
    header = f"{'method':<12} {'n':>5} {'N':>8} {'h':>9} {'‖∇*1‖':>9} {'error':>10} {'seconds':>8}"
    lines = [header, "-" * len(header)]
    for r in study["runs"]:
        total = sum(r["seconds"].values())
        lines.append(
            f"{r['method']:<12} {r['n']:>5d} {r['N']:>8d} {r['h']:>9.3e} "
            f"{r['defect_norm']:>9.3f} {r['error']:>10.3e} {total:>8.2f}"
        )
    for method, order in study["orders"].items():
        lines.append(
            f"fitted order ({method}): error ∝ h^{order:.2f}, "
            f"‖∇*1‖ ∝ h^{study['defect_orders'][method]:.2f}"
        )
    return "\n".join(lines)


def as_json_ready(value):
    """Converts NumPy scalars and tuples inside ``value`` to plain Python for json."""
    if isinstance(value, dict):
        return {str(k): as_json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [as_json_ready(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value
