"""Convergence studies and the speed/accuracy trade-off on the talk's diffusion case,
on the unit square or any domain of :data:`DOMAINS`.

:func:`diffusion_study` is what ``compatcloud diffusion`` runs and what the tests call;
:func:`tradeoff_study` is ``compatcloud tradeoff``. Both return plain data (lists and
dicts of numbers and strings) ready for JSON.

Methods (how the operators are made compatible before the solve):

* ``uncorrected`` — the gradient as it is;
* ``corrected`` — the global least-norm correction (exact compatibility, one sparse SPD
  system; :func:`compatcloud.correct`);
* ``adapted`` — the nodes moved until ‖∇*1‖ ≤ tol (no global system;
  :func:`compatcloud.adapt`).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Sequence

import numpy as np
from tqdm.auto import tqdm

from . import clouds
from .adapt import adapt
from .cloud import Cloud
from .correction import correct
from .diffusion import default_case, diffusion_matrix, fitted_order, solve_diffusion
from .errors import DegenerateNodesError, InputError
from .kernels import DEFAULT_KERNEL
from .norms import interior_rms
from .operators import DEFAULT_HFAC, Operators

__all__ = [
    "DEFAULT_NS",
    "DEFAULT_NS_3D",
    "DOMAINS",
    "DEFAULT_TOLERANCES",
    "METHODS",
    "diffusion_run",
    "diffusion_study",
    "tradeoff_study",
]

DEFAULT_NS = (25, 35, 50, 71, 100, 141, 200)
"""Default resolutions n (dx = 1/n); n = 200 is N = 40,401 nodes."""

DEFAULT_NS_3D = (14, 17, 20, 24, 28)
"""Default resolutions in 3D; n = 28 is N = 24,389 nodes in the unit cube."""

DOMAINS = ("unit_square", "disc", "l_shape", "unit_cube", "ball")
"""The domains of the studies, by generator name (:mod:`compatcloud.clouds`): the unit
square [0, 1]², the disc of radius 1/2 about (1/2, 1/2), the L-shape [0, 1]² ∖ [1/2, 1]²,
the unit cube [0, 1]³ and the ball of radius 1/2 about (1/2, 1/2, 1/2)."""

DOMAIN_DIMENSIONS = {"unit_square": 2, "disc": 2, "l_shape": 2, "unit_cube": 3, "ball": 3}

DEFAULT_TOLERANCES = (10.0, 3.0, 1.0, 0.3)
"""Default adaptation targets of the trade-off sweep."""

METHODS = ("uncorrected", "corrected", "adapted")
"""The ways to treat the operators before the solve."""


def _operator_seconds(timings: dict[str, float]) -> float:
    return sum(
        timings.get(k, 0.0) for k in ("volumes", "node_matrices", "coefficients", "assembly")
    )


def check_domain(domain: str) -> str:
    """The domain name, or InputError listing the valid ones."""
    if domain not in DOMAINS:
        raise InputError(
            f"unknown domain {domain!r}; expected one of {', '.join(DOMAINS)}", argument="domain"
        )
    return domain


def default_ns(domain: str) -> tuple[int, ...]:
    """The default resolutions of a study on ``domain``: DEFAULT_NS in 2D, DEFAULT_NS_3D
    in 3D."""
    return DEFAULT_NS_3D if DOMAIN_DIMENSIONS[check_domain(domain)] == 3 else DEFAULT_NS


def domain_cloud(domain: str, n: int, interior: str = "halton", seed: int | None = None) -> Cloud:
    """The cloud of ``domain`` (see DOMAINS) at n nodes per unit length."""
    generator = getattr(clouds, check_domain(domain))
    return generator(n=n, interior=interior, seed=seed)


def check_methods(methods: Sequence[str]) -> list[str]:
    """The methods as a list, or InputError naming the unknown one."""
    methods = list(methods)
    for method in methods:
        if method not in METHODS:
            raise InputError(
                f"unknown method {method!r}; expected one of {', '.join(METHODS)}",
                argument="method",
            )
    if not methods:
        raise InputError("at least one method is needed", argument="method")
    return methods


def diffusion_run(
    n: int,
    *,
    method: str = "uncorrected",
    domain: str = "unit_square",
    gradient: str = "r1",
    kernel: str = DEFAULT_KERNEL,
    hfac: float = DEFAULT_HFAC,
    volumes: str = "shepard",
    interior: str = "halton",
    seed: int | None = None,
    solver: str = "auto",
    tol: float = 1.0,
    adapt_options: dict | None = None,
) -> dict:
    """One resolution of the manufactured case on ``domain``; returns the run record.

    The case is :func:`~compatcloud.diffusion.default_case` of the domain's dimension:
    the talk's sin(2πx) sin(4πy) in 2D, sin(πx) sin(2πy) sin(πz) in 3D.

    ``seconds`` holds the stages: cloud, neighbours, operators (volumes, B_i, matrices),
    defect, correction or adaptation, solve. For ``adapted``, ``tol`` is the target
    ‖∇*1‖ and ``adapt_options`` go to :func:`compatcloud.adapt`.
    """
    check_methods([method])
    start = time.perf_counter()
    cloud = domain_cloud(domain, n, interior, seed)
    case = default_case(cloud.dim)
    seconds = {"cloud": time.perf_counter() - start}
    record = {}
    if method == "adapted":
        start = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the reason is recorded instead
            result = adapt(
                cloud,
                gradient=gradient,
                kernel=kernel,
                hfac=hfac,
                volumes=volumes,
                tol=tol,
                progress=False,
                **(adapt_options or {}),
            )
        seconds["adaptation"] = time.perf_counter() - start
        record.update(
            tol=tol,
            adapt_reason=result.reason,
            adapt_iterations=result.iterations,
            defect_before=result.initial_norm,
        )
        cloud = result.cloud
    ops = Operators(cloud, gradient, kernel, hfac, volumes)
    defect_norm = ops.defect_norm()
    seconds["neighbours"] = ops.timings["neighbours"]
    seconds["defect"] = ops.timings["defect"]
    if method == "corrected":
        start = time.perf_counter()
        ops, report = correct(ops, return_report=True)
        seconds["correction"] = time.perf_counter() - start
        record.update(defect_before=defect_norm, correction_residual=report.residual)
        defect_norm = report.defect_after
    elif method == "uncorrected":
        record.update(defect_before=defect_norm)
    start = time.perf_counter()
    u = solve_diffusion(ops, case.source, case.exact, solver=solver, matrix=diffusion_matrix(ops))
    seconds["solve"] = time.perf_counter() - start
    seconds["operators"] = _operator_seconds(ops.timings)
    error = interior_rms(u - case.exact(cloud.points), ops.volumes, cloud.interior)
    return {
        "method": method,
        "domain": domain,
        "case": case.name,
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
        "total_seconds": sum(seconds.values()),
        **record,
    }


def _check_ns(ns: Sequence[int]) -> list[int]:
    values = [int(n) for n in ns]
    if not values or any(n < 3 for n in values):
        raise InputError(
            f"n must be a non-empty list of integers ≥ 3, got {list(ns)}", argument="n"
        )
    return values


def _run_all(jobs: list[dict], desc: str, progress: bool | None) -> list[dict]:
    runs = []
    disable = None if progress is None else not progress
    with tqdm(jobs, desc=desc, unit="run", disable=disable) as bar:
        for job in bar:
            bar.set_postfix_str(f"{job['method']} n={job['n']}")
            runs.append(diffusion_run(**job))
    return runs


def _orders(runs: list[dict], key: str, group) -> dict:
    orders = {}
    for label in dict.fromkeys(group(r) for r in runs):
        mine = [r for r in runs if group(r) == label]
        orders[label] = fitted_order([r["h"] for r in mine], [r[key] for r in mine])
    return orders


def diffusion_study(
    ns: Sequence[int] | None = None,
    *,
    methods: Sequence[str] = ("uncorrected",),
    progress: bool | None = None,
    **options,
) -> dict:
    """The diffusion study: for each method and n, a :func:`diffusion_run`.

    ``ns``: the resolutions (default :func:`default_ns` of the domain). ``options`` go to
    :func:`diffusion_run` (domain, gradient, kernel, hfac, volumes, interior, seed,
    solver, tol, adapt_options). ``progress``: a progress bar on stderr (None: only on a
    terminal). Returns ``{"runs": [...], "orders": {method: fitted error order},
    "defect_orders": {method: fitted ‖∇*1‖ order}, "options": {...}}``.
    """
    domain = check_domain(options.get("domain", "unit_square"))
    ns = _check_ns(default_ns(domain) if ns is None else ns)
    methods = check_methods(methods)
    jobs = [{"n": n, "method": method, **options} for method in methods for n in ns]
    runs = _run_all(jobs, "diffusion", progress)
    by_method = lambda r: r["method"]  # noqa: E731
    return {
        "runs": runs,
        "orders": _orders(runs, "error", by_method),
        "defect_orders": _orders(runs, "defect_norm", by_method),
        "options": {"ns": ns, "methods": methods, **options},
    }


def _label(run: dict) -> str:
    return f"adapted tol={run['tol']:g}" if run["method"] == "adapted" else run["method"]


def pareto_front(runs: list[dict]) -> list[int]:
    """Indices of the runs no other run beats in both error and total seconds."""
    front = []
    for i, r in enumerate(runs):
        dominated = any(
            o["error"] <= r["error"]
            and o["total_seconds"] <= r["total_seconds"]
            and (o["error"] < r["error"] or o["total_seconds"] < r["total_seconds"])
            for o in runs
        )
        if not dominated:
            front.append(i)
    return sorted(front, key=lambda i: runs[i]["total_seconds"])


def verdict(runs: list[dict], targets: Sequence[float] | None = None) -> list[dict]:
    """For each target error, the fastest run that reaches it (and its method)."""
    errors = sorted(r["error"] for r in runs)
    if targets is None:
        # a few round targets spanning the errors reached
        exponents = np.arange(np.floor(np.log10(errors[0])), np.ceil(np.log10(errors[-1])) + 1)
        targets = [float(10.0**e) for e in exponents[::-1]][1:]
    answers = []
    for target in targets:
        reaching = [r for r in runs if r["error"] <= target]
        if not reaching:
            answers.append({"target": target, "label": None})
            continue
        best = min(reaching, key=lambda r: r["total_seconds"])
        answers.append(
            {
                "target": target,
                "label": _label(best),
                "n": best["n"],
                "error": best["error"],
                "seconds": best["total_seconds"],
            }
        )
    return answers


def tradeoff_study(
    ns: Sequence[int] = (25, 35, 50, 71, 100),
    *,
    methods: Sequence[str] = METHODS,
    tolerances: Sequence[float] = DEFAULT_TOLERANCES,
    progress: bool | None = None,
    **options,
) -> dict:
    """The sweep method × resolution × adaptation tolerance.

    Returns ``{"runs": [...], "front": [indices of the Pareto-optimal runs],
    "verdict": [{"target", "label", "n", "error", "seconds"}, ...], "orders": {label:
    order}, "options": {...}}``; every run records error, ‖∇*1‖ and seconds.
    """
    check_domain(options.get("domain", "unit_square"))
    ns = _check_ns(ns)
    methods = check_methods(methods)
    tolerances = [float(t) for t in tolerances]
    if any(not t > 0 for t in tolerances) or not tolerances:
        raise InputError(f"tolerances must be positive, got {tolerances}", argument="tol")
    jobs = []
    for method in methods:
        for tol in tolerances if method == "adapted" else [None]:
            for n in ns:
                job = {"n": n, "method": method, **options}
                if tol is not None:
                    job["tol"] = tol
                jobs.append(job)
    runs = _run_all(jobs, "tradeoff", progress)
    for r in runs:
        r["label"] = _label(r)
    return {
        "runs": runs,
        "front": pareto_front(runs),
        "verdict": verdict(runs),
        "orders": _orders(runs, "error", _label),
        "options": {"ns": ns, "methods": methods, "tolerances": tolerances, **options},
    }


def format_table(study: dict) -> str:
    """The study as a fixed-width text table, one line per run, then the fitted orders."""
    first = study["runs"][0]
    title = f"{first.get('domain', 'unit_square')}: −Δu = s with u = {first.get('case', '')}"
    header = (
        f"{'method':<18} {'n':>5} {'N':>8} {'h':>9} {'‖∇*1‖ before':>13} {'after':>9} "
        f"{'error':>10} {'seconds':>8}"
    )
    lines = [title, header, "-" * len(header)]
    for r in study["runs"]:
        lines.append(
            f"{_label(r):<18} {r['n']:>5d} {r['N']:>8d} {r['h']:>9.3e} "
            f"{r.get('defect_before', r['defect_norm']):>13.3f} {r['defect_norm']:>9.2e} "
            f"{r['error']:>10.3e} {r['total_seconds']:>8.2f}"
        )
    for label, order in study["orders"].items():
        defect = study.get("defect_orders", {}).get(label)
        tail = f", ‖∇*1‖ ∝ h^{defect:.2f}" if defect is not None else ""
        lines.append(f"fitted order ({label}): error ∝ h^{order:.2f}{tail}")
    return "\n".join(lines)


def format_verdict(study: dict) -> str:
    """The trade-off verdict: the fastest way to each target error."""
    lines = ["fastest way to reach a given error:"]
    for answer in study["verdict"]:
        if answer["label"] is None:
            lines.append(f"  error ≤ {answer['target']:g}: not reached by any run")
        else:
            lines.append(
                f"  error ≤ {answer['target']:g}: {answer['label']} at n = {answer['n']} "
                f"({answer['seconds']:.2f} s, error {answer['error']:.2e})"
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


DEFAULT_ADVECT_NS = (30, 42, 60, 90)
"""Default resolutions of the advection study (the talk's h ≈ 0.033 … 0.014)."""

DEFAULT_ADVECT_NS_3D = (10, 14, 20)
"""Default resolutions of the advection study in 3D."""

DEFAULT_GAMMAS = (0.0, 0.003, 0.01, 0.03, 0.1)
"""Default γ of the advection study (0 is pure advection, left out of the fits)."""


def _fit_power_law(h, gamma, values) -> dict:
    """a, b, k of log v = a log h + b log γ + k (least squares over positive values)."""
    h, gamma, values = (np.asarray(v, dtype=np.float64) for v in (h, gamma, values))
    keep = (gamma > 0) & (values > 0)
    if keep.sum() < 3:
        return {"a": float("nan"), "b": float("nan"), "k": float("nan")}
    design = np.column_stack([np.log(h[keep]), np.log(gamma[keep]), np.ones(keep.sum())])
    (a, b, k), *_ = np.linalg.lstsq(design, np.log(values[keep]), rcond=None)
    return {"a": float(a), "b": float(b), "k": float(k)}


def domain_velocity(domain: str):
    """The vortex field an advection study uses on ``domain``; each is steady,
    divergence-free and tangent to the domain's walls (v·n = 0):

    unit_square: :func:`~compatcloud.advect.taylor_green` (the talk's); l_shape: the same
    with 2 cells per side (v·n = 0 on the re-entrant edges too); disc:
    :func:`~compatcloud.advect.swirl`; unit_cube: :func:`~compatcloud.advect.taylor_green_3d`;
    ball: :func:`~compatcloud.advect.hill_vortex`.
    """
    from functools import partial

    from .advect import hill_vortex, swirl, taylor_green, taylor_green_3d

    fields = {
        "unit_square": lambda: taylor_green,
        "l_shape": lambda: partial(taylor_green, cells=2),
        "disc": swirl,
        "unit_cube": lambda: taylor_green_3d,
        "ball": hill_vortex,
    }
    return fields[check_domain(domain)]()


def advect_run(
    n: int,
    gamma,
    *,
    t_end: float = 1.0,
    domain: str = "unit_square",
    interior: str = "halton",
    seed: int | None = None,
    diffusion: bool = False,
    solver: str = "auto",
    **options,
) -> dict:
    """One advection to ``t_end`` in :func:`domain_velocity` (Taylor–Green on the unit
    square); the run record.

    ``gamma``: a float or a :class:`~compatcloud.advect.ScaledGamma`; ``options`` go to
    :func:`compatcloud.advect`. With ``diffusion``, the domain's manufactured diffusion
    problem is then solved with R1 on the advected cloud and its error recorded.
    """
    from .advect import advect

    cloud = domain_cloud(domain, n, interior, seed)
    velocity = domain_velocity(domain)
    result = advect(cloud, velocity, t_end, gamma=gamma, progress=False, **options)
    record = {
        "cloud": result.cloud,
        "domain": domain,
        "n": int(n),
        "N": cloud.n_nodes,
        "h": options.get("hfac", DEFAULT_HFAC) * cloud.dx,
        "gamma": result.gamma,
        "gamma_rule": list(gamma) if isinstance(gamma, tuple) else None,
        "defect_norm": float(result.defect_norms[-1]),
        "c_norm": float(result.c_norms[-1]),
        "initial_defect_norm": float(result.defect_norms[0]),
        "steps": result.steps,
        "dt": result.dt,
        "seconds": result.seconds,
    }
    if diffusion:
        case = default_case(cloud.dim)
        ops = Operators(result.cloud, "r1")
        start = time.perf_counter()
        try:
            u = solve_diffusion(ops, case.source, case.exact, solver=solver)
        except DegenerateNodesError as error:
            # pure advection can empty the neighbourhood of boundary nodes (corners):
            # R1 does not exist there, which is a result, not a crash of the study
            record["diffusion_error"] = float("nan")
            record["diffusion_failure"] = str(error)
        else:
            record["diffusion_error"] = interior_rms(
                u - case.exact(result.cloud.points), ops.volumes, result.cloud.interior
            )
            record["diffusion_defect_norm"] = ops.defect_norm()
        record["diffusion_seconds"] = time.perf_counter() - start
    return record


def advect_study(
    ns: Sequence[int] = DEFAULT_ADVECT_NS,
    gammas: Sequence[float] = DEFAULT_GAMMAS,
    *,
    scaled: Sequence[float] = (),
    progress: bool | None = None,
    **options,
) -> dict:
    """The talk's advection experiment: every n × γ, plus γ = C·√h for each C in
    ``scaled``. Fits log ‖∇*1‖ and log ‖c‖ = a log h + b log γ + k over the fixed γ > 0.

    Returns ``{"runs": [...], "fit": {"defect": {a, b, k}, "c": {a, b, k}},
    "scaled": {C: {"defect_spread", "defect_order"}}, "pure": {"defect_order"},
    "diffusion_orders": {...}, "options": {...}}``.
    """
    from .advect import ScaledGamma

    check_domain(options.get("domain", "unit_square"))
    ns = _check_ns(ns)
    jobs = [(n, float(g)) for g in gammas for n in ns]
    jobs += [(n, ScaledGamma(float(c), 0.5)) for c in scaled for n in ns]
    runs = []
    disable = None if progress is None else not progress
    with tqdm(jobs, desc="advect", unit="run", disable=disable) as bar:
        for n, gamma in bar:
            bar.set_postfix_str(f"n={n} γ={gamma}")
            runs.append(advect_run(n, gamma, **options))
    # keep the final clouds of the extreme runs (finest n; smallest and largest γ) only
    finest = max(ns)
    extremes = [r for r in runs if r["n"] == finest and r["gamma_rule"] is None]
    extremes = [min(extremes, key=lambda r: r["gamma"]), max(extremes, key=lambda r: r["gamma"])]
    kept = {f"gamma={r['gamma']:g}": r["cloud"] for r in extremes}
    for r in runs:
        del r["cloud"]
    fixed = [r for r in runs if r["gamma_rule"] is None]
    fit = {
        key: _fit_power_law(
            [r["h"] for r in fixed], [r["gamma"] for r in fixed], [r[name] for r in fixed]
        )
        for key, name in (("defect", "defect_norm"), ("c", "c_norm"))
    }
    pure = [r for r in fixed if r["gamma"] == 0.0]
    summary = {
        "runs": runs,
        "fit": fit,
        "pure": {
            "defect_order": fitted_order([r["h"] for r in pure], [r["defect_norm"] for r in pure])
        },
        "scaled": {},
        "clouds": kept,
        "options": {
            "ns": ns,
            "gammas": [float(g) for g in gammas],
            "scaled": [float(c) for c in scaled],
            **options,
        },
    }
    for c in scaled:
        mine = [r for r in runs if r["gamma_rule"] is not None and r["gamma_rule"][0] == c]
        values = [r["defect_norm"] for r in mine]
        summary["scaled"][f"{c:g}"] = {
            "defect_spread": max(values) / min(values),
            "defect_order": fitted_order([r["h"] for r in mine], values),
            "c_order": fitted_order([r["h"] for r in mine], [r["c_norm"] for r in mine]),
        }
    if options.get("diffusion"):
        orders = {}
        if pure:
            orders["gamma=0"] = fitted_order(
                [r["h"] for r in pure], [r["diffusion_error"] for r in pure]
            )
        for c in scaled:
            mine = [r for r in runs if r["gamma_rule"] is not None and r["gamma_rule"][0] == c]
            orders[f"gamma={c:g}*sqrt(h)"] = fitted_order(
                [r["h"] for r in mine], [r["diffusion_error"] for r in mine]
            )
        summary["diffusion_orders"] = orders
    return summary


def format_advect(study: dict) -> str:
    """The advection study as a table, then the fitted exponents."""
    header = (
        f"{'n':>5} {'N':>7} {'h':>9} {'γ':>10} {'‖∇*1‖':>9} {'‖c‖':>10} {'steps':>7} {'seconds':>8}"
    )
    diffusion = any("diffusion_error" in r for r in study["runs"])
    if diffusion:
        header += f" {'R1 error':>10}"
    lines = [header, "-" * len(header)]
    for r in study["runs"]:
        line = (
            f"{r['n']:>5d} {r['N']:>7d} {r['h']:>9.3e} {r['gamma']:>10.3e} "
            f"{r['defect_norm']:>9.3f} {r['c_norm']:>10.3e} {r['steps']:>7d} "
            f"{r['seconds']:>8.2f}"
        )
        if diffusion:
            line += f" {r['diffusion_error']:>10.3e}"
        lines.append(line)
    f = study["fit"]
    lines.append(
        f"fit ‖∇*1‖ ∝ h^{f['defect']['a']:.2f} γ^{f['defect']['b']:.2f}   (talk: h^0.35 γ^-0.65)"
    )
    lines.append(f"fit ‖c‖    ∝ h^{f['c']['a']:.2f} γ^{f['c']['b']:.2f}   (talk: h^0.35 γ^0.35)")
    lines.append(f"γ = 0: ‖∇*1‖ ∝ h^{study['pure']['defect_order']:.2f}")
    for c, s in study["scaled"].items():
        lines.append(
            f"γ = {c}·√h: ‖∇*1‖ spread {s['defect_spread']:.2f}× over the n "
            f"(∝ h^{s['defect_order']:.2f}), ‖c‖ ∝ h^{s['c_order']:.2f}"
        )
    for label, order in study.get("diffusion_orders", {}).items():
        lines.append(f"diffusion on the advected cloud ({label}): error ∝ h^{order:.2f}")
    return "\n".join(lines)
