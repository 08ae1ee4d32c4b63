"""Convergence studies and the speed/accuracy trade-off on the manufactured diffusion
cases, on the unit square or any domain (``domain=``: a shape of
:data:`compatcloud.geometry.generators.SHAPES` by name, or a scene's cloud recipe).

:func:`diffusion_study` is what ``compatcloud diffusion`` runs and what the tests call;
:func:`tradeoff_study` is ``compatcloud tradeoff``. Both return plain data (lists and
dicts of numbers and strings) ready for JSON.

Methods (how the operators are made compatible before the solve):

* ``uncorrected`` — the gradient as it is;
* ``corrected`` — the global least-norm correction (exact compatibility, one sparse SPD
  system; :func:`compatcloud.correct`); first order on solutions whose second
  derivatives do not oscillate;
* ``corrected2`` — the order-2 correction (rows exact for quadratics, duals exact for
  linear fields, volumes corrected: ``correct(ops, order=2)``): second order on every
  smooth solution;
* ``local1``, ``local2`` — the local corrections of order 1 and 2 (a trial gradient
  whose rows and a test gradient whose columns are changed node by node, no global
  system: ``correct(ops, order=k, local=True)``); ``local2`` passes the quadratic patch
  test and is solved with the quadratic-fit stabilisation;
* ``adapted`` — the nodes moved until ‖∇*1‖ ≤ tol (no global system;
  :func:`compatcloud.adapt`), solved with the pair stabilisation
  (:mod:`compatcloud.solves.stabilisation`) that the crowded supports of adapted clouds need.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, TypedDict, Union

import numpy as np

from ..corrections.local import LOCAL_STABILISATION
from ..corrections.order1 import correct
from ..errors import DegenerateNodesError, InputError, check_choice
from ..geometry.cloud import Cloud
from ..geometry.generators import INTERIOR_KINDS, SHAPES, domain_cloud
from ..motion.adapt import Stopping, adapt
from ..operators.kernels import DEFAULT_KERNEL
from ..operators.nodal import DEFAULT_HFAC, Operators
from ..operators.norms import interior_rms
from ..options import Discretisation, OptionGroup, gather, settle
from ..solves.diffusion import (
    default_case,
    fitted_order,
    manufactured_case,
    solve_diffusion,
)
from ..solves.solvers import SOLVERS
from ..solves.stabilisation import ADAPTED_STABILISATION, check_stabilisation
from .memory import PeakResident
from .sweep import report_stage, run_sweep

if sys.version_info >= (3, 11):  # resolvable by typing.get_type_hints
    from typing import Unpack
elif TYPE_CHECKING:
    from typing_extensions import Unpack

__all__ = [
    "DEFAULT_NS",
    "DEFAULT_NS_3D",
    "DEFAULT_RESOLUTIONS",
    "DOMAINS",
    "DEFAULT_TOLERANCES",
    "METHODS",
    "DiffusionRunFields",
    "Nodes",
    "Problem",
    "adaptation_study",
    "correction_study",
    "default_ns",
    "domain_cloud",
    "diffusion_run",
    "diffusion_study",
    "tradeoff_study",
]

CloudMaker = Callable[..., Cloud]
"""``recipe(n, *, interior, seed) -> Cloud``: the cloud of a run at resolution n (a
scene's :class:`~compatcloud.workflow.scene.CloudRecipe`, whose ``name`` labels the runs and
``dim`` is the dimension, None when unknown)."""

Domain = Union[str, CloudMaker]
"""What a study's ``domain=`` takes: a name of :data:`DOMAINS` (the shape at its default
geometry) or a :data:`CloudMaker` (a shape with parameters, a points file)."""

DEFAULT_NS = (25, 35, 50, 71, 100, 141, 200)
"""Default resolutions n (dx = 1/n); n = 200 is N = 40,401 nodes."""

DEFAULT_TRADEOFF_NS = (25, 35, 50, 71, 100)
"""Default resolutions of the trade-off sweep."""

DEFAULT_NS_3D = (14, 17, 20, 24, 28)
"""Default resolutions in 3D; n = 28 is N = 24,389 nodes in the unit cube."""

DEFAULT_ADVECT_NS = (40, 60, 90, 130)
"""Default resolutions of the advection study: h = 1.3 dx = 0.033 … 0.010, the talk's
h = 3.3·10⁻², 2·10⁻², 1.4·10⁻², 10⁻² (its finest, 6.6·10⁻³, left out: n = 197 alone
would take longer than the rest together). On n = 30 … 90 (h = 0.043 … 0.014) the
fitted h exponent of ‖∇*1‖ came out at 0.62, the talk's 0.35 at these."""

DEFAULT_ADVECT_NS_3D = (10, 14, 20)
"""Default resolutions of the advection study in 3D."""

DEFAULT_RESOLUTIONS = {
    "diffusion": {2: DEFAULT_NS, 3: DEFAULT_NS_3D},
    "correction": {2: DEFAULT_NS, 3: DEFAULT_NS_3D},
    "adaptation": {2: DEFAULT_NS, 3: DEFAULT_NS_3D},
    "tradeoff": {2: DEFAULT_TRADEOFF_NS, 3: DEFAULT_NS_3D},
    "advection": {2: DEFAULT_ADVECT_NS, 3: DEFAULT_ADVECT_NS_3D},
}
"""The default resolutions n of each study (a scene's task) by space dimension."""

DOMAINS = tuple(name for name, shape in SHAPES.items() if not shape.needs)
"""The domains a study runs on by name: the shapes of
:data:`compatcloud.geometry.generators.SHAPES` that need no parameter (all but the polygon, which
needs its vertices: pass a recipe, e.g. a scene's), at their default geometry: the unit
square [0, 1]², the rectangle and box (default: the unit square and cube), the disc of
radius 1/2 about (1/2, 1/2), the L-shape [0, 1]² ∖ [1/2, 1]², the unit cube [0, 1]³ and
the ball of radius 1/2 about (1/2, 1/2, 1/2)."""

DEFAULT_TOLERANCES = (10.0, 3.0, 1.0, 0.3)
"""Default adaptation targets of the trade-off sweep."""

METHODS = ("uncorrected", "corrected", "corrected2", "local1", "local2", "adapted")
"""The ways to treat the operators before the solve."""

CORRECTIONS = {
    "corrected": (1, False),
    "corrected2": (2, False),
    "local1": (1, True),
    "local2": (2, True),
}
"""The methods that correct the operators: (the order of their correction, local)."""


def _operator_seconds(*timings: dict[str, float]) -> float:
    stages = ("volumes", "node_matrices", "coefficients", "assembly")
    return sum(t.get(k, 0.0) for t in timings for k in stages)


def computed_stages(*ops: Operators) -> list[str]:
    """The lazy stages (``Operators.timings`` keys) that ``ops`` computed, in order, once."""
    return list(dict.fromkeys(stage for o in ops for stage in o.timings))


def check_domain(domain: Domain) -> Domain:
    """``domain`` if a study can run on it (a name of :data:`DOMAINS` or a cloud
    recipe), else InputError listing the names."""
    if callable(domain):
        return domain
    hint = " (a polygon needs its vertices: a scene's [domain] table)" * (domain == "polygon")
    return check_choice(domain, DOMAINS, "domain", also=f" or a cloud recipe{hint}")


def domain_name(domain: Domain) -> str:
    """The label of ``domain`` in the run records: its name, or the recipe's ``name``."""
    return domain if isinstance(domain, str) else getattr(domain, "name", "custom")


def _domain_dim(domain: Domain) -> int | None:
    """The space dimension of ``domain`` (None for a recipe that does not say)."""
    if isinstance(domain, str):
        return SHAPES[domain].dim
    return getattr(domain, "dim", None)


def _cloud_of(domain: Domain, n: int, interior: str, seed: int | None) -> Cloud:
    """The cloud of a run: ``domain`` at resolution n."""
    if isinstance(domain, str):
        return domain_cloud(check_domain(domain), n, interior=interior, seed=seed)
    return domain(n, interior=interior, seed=seed)


def default_ns(domain: Domain = "unit_square", task: str = "diffusion") -> tuple[int, ...]:
    """The default resolutions of the study ``task`` on ``domain``
    (:data:`DEFAULT_RESOLUTIONS` of its dimension: 14 … 28 in 3D); InputError for a
    recipe of unknown dimension (a points file: give the n)."""
    dim = _domain_dim(check_domain(domain))
    if dim is None:
        raise InputError(
            f"no default resolutions for {domain_name(domain)}: give ns", argument="ns"
        )
    return DEFAULT_RESOLUTIONS[task][dim]


def _resolutions(ns: Sequence[int] | None, options: dict, task: str) -> list[int]:
    """``ns`` checked, or the default resolutions of ``task`` on ``options["domain"]``."""
    domain = check_domain(options.get("domain", "unit_square"))
    return _check_ns(default_ns(domain, task) if ns is None else ns)


def check_methods(methods: Sequence[str]) -> list[str]:
    """The methods as a list, or InputError naming the unknown one."""
    methods = list(methods)
    for method in methods:
        check_choice(method, METHODS, "method")
    if not methods:
        raise InputError("at least one method is needed", argument="method")
    return methods


@dataclass(frozen=True)
class Nodes(OptionGroup):
    """How the nodes of a run's cloud are placed: ``interior``, the interior generator
    (:data:`compatcloud.geometry.generators.INTERIOR_KINDS`, or "file" for a recipe that reads its
    cloud from a file and ignores it); ``seed``: the seed of the random generators (an
    integer ≥ 0, or None: the generator's default)."""

    interior: str = "halton"
    seed: int | None = None

    def __post_init__(self) -> None:
        check_choice(self.interior, (*INTERIOR_KINDS, "file"), "interior")
        seed = self.seed
        if seed is not None and not (
            isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed >= 0
        ):
            raise InputError(f"seed must be an integer ≥ 0 or None, got {seed!r}", argument="seed")


@dataclass(frozen=True)
class Problem(OptionGroup):
    """The diffusion problem of a run and its solve: ``case``, the manufactured solution
    (a name of :data:`compatcloud.solves.diffusion.CASE_NAMES` or a formula in x, y, z; None:
    :func:`~compatcloud.solves.diffusion.default_case` of the domain's dimension); ``solver``:
    the linear solver (:data:`compatcloud.solves.solvers.SOLVERS`); ``stabilisation``: α ≥ 0 of
    the solve's K + α H (:func:`~compatcloud.solves.diffusion.diffusion_matrix`; None: the
    method's own, :func:`method_stabilisation`)."""

    case: str | None = None
    solver: str = "auto"
    stabilisation: float | None = None

    def __post_init__(self) -> None:
        if self.case is not None and not isinstance(self.case, str):
            raise InputError(
                f"case must be a case name or a formula, got {self.case!r}", argument="case"
            )
        check_choice(self.solver, SOLVERS, "solver")
        if self.stabilisation is not None:
            settle(self, stabilisation=check_stabilisation(self.stabilisation))


class DiffusionRunFields(TypedDict, total=False):
    """The fields of :func:`diffusion_run`'s groups, as loose keywords (the type of its
    ``**fields``)."""

    gradient: str
    kernel: str
    hfac: float
    volumes: str
    max_condition: float
    interior: str
    seed: int | None
    case: str | None
    solver: str
    stabilisation: float | None
    tol: float
    max_iter: int
    patience: int


_STOPPING_FIELDS = tuple(f.name for f in dataclasses.fields(Stopping))


def diffusion_run(
    n: int,
    *,
    method: str = "uncorrected",
    domain: Domain = "unit_square",
    discretisation: Discretisation = Discretisation(),
    nodes: Nodes = Nodes(),
    problem: Problem = Problem(),
    stop: Stopping = Stopping(),
    adapt_options: dict | None = None,
    progress: bool | None = False,
    **fields: Unpack[DiffusionRunFields],
) -> dict:
    """One resolution of the manufactured case on ``domain``; returns the run record.

    ``discretisation`` (:class:`~compatcloud.options.Discretisation`): the operators
    (gradient, kernel, hfac, volumes, max_condition). ``nodes`` (:class:`Nodes`): the
    interior generator and seed of the cloud. ``problem`` (:class:`Problem`): the
    ``case``, by default :func:`~compatcloud.solves.diffusion.default_case` of the domain's
    dimension (the talk's sin(2πx) sin(4πy) in 2D, sin(πx) sin(2πy) sin(πz) in 3D), the
    ``solver`` and the ``stabilisation`` α of the solve's pair stabilisation
    (:func:`~compatcloud.solves.diffusion.diffusion_matrix`; None:
    :data:`~compatcloud.operators.nodal.ADAPTED_STABILISATION` for ``adapted``, 0 for the
    others).

    ``seconds`` holds the stages: cloud, neighbours, operators (volumes, B_i, matrices),
    defect, correction or adaptation, solve; ``computed`` lists the lazy operator stages
    built (see :func:`computed_stages`). ``peak_memory`` holds the peak resident set of
    the process (bytes, :class:`~compatcloud.workflow.memory.PeakResident`; None where it cannot
    be measured) during each of the stages cloud, adaptation, defect (the operators up
    to ∇*1), correction and solve, ``peak_memory_bytes`` the largest. For ``adapted``,
    ``stop`` (:class:`~compatcloud.motion.adapt.Stopping`) says when the adaptation stops (its
    ``tol``, the target ‖∇*1‖, is recorded), ``adapt_options`` go to
    :func:`compatcloud.adapt` (a Stopping field or ``stop`` among them is taken as
    given here) and ``progress`` is its progress bar (None: on a terminal).

    ``fields`` (:class:`DiffusionRunFields`): each field of a group may be given as a
    keyword of its own instead, as in earlier versions, with the same meaning and
    default — ``diffusion_run(20, method="adapted", gradient="sph", solver="cholesky",
    tol=3.0)`` is ``diffusion_run(20, method="adapted",
    discretisation=Discretisation(gradient="sph"), problem=Problem(solver="cholesky"),
    stop=Stopping(tol=3.0))``: gradient, kernel, hfac, volumes, max_condition
    (``discretisation``); interior, seed (``nodes``); case, solver, stabilisation
    (``problem``); tol, max_iter, patience (``stop``). A group and one of its fields
    together, or an unknown keyword, is an InputError.
    """
    options = dict(adapt_options or {})
    lifted = {key: options.pop(key) for key in _STOPPING_FIELDS if key in options}
    clash = sorted(lifted.keys() & fields.keys())
    if clash:
        raise InputError(
            f"diffusion_run() got both {clash[0]}= and adapt_options[{clash[0]!r}]: give one",
            argument=clash[0],
        )
    if "stop" in options:
        if stop is not diffusion_run.__kwdefaults__["stop"]:
            raise InputError(
                "diffusion_run() got both stop= and adapt_options['stop']: give one",
                argument="stop",
            )
        stop = options.pop("stop")
    discretisation, nodes, problem, stop = gather(
        diffusion_run,
        {**fields, **lifted},
        discretisation=discretisation,
        nodes=nodes,
        problem=problem,
        stop=stop,
    )
    gradient, kernel, hfac, volumes = (
        discretisation.gradient,
        discretisation.kernel,
        discretisation.hfac,
        discretisation.volumes,
    )
    interior, seed, solver = nodes.interior, nodes.seed, problem.solver
    check_methods([method])
    alpha = method_stabilisation(method, problem.stabilisation)
    stage = _Stages()
    with stage("cloud"):
        cloud = _cloud_of(domain, n, interior, seed)
    case = manufactured_case(problem.case, cloud.dim)
    record = {}
    if method == "adapted":
        with stage("adaptation"), warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the reason is recorded instead
            result = adapt(
                cloud, discretisation=discretisation, stop=stop, progress=progress, **options
            )
        record.update(
            tol=stop.tol,
            adapt_reason=result.reason,
            adapt_iterations=result.iterations,
            defect_before=result.initial_norm,
        )
        cloud = result.cloud
    with stage("defect", timed=False):
        ops = base = Operators(cloud, gradient, kernel, hfac, volumes, discretisation.max_condition)
        defect_norm = ops.defect_norm()
    seconds = stage.seconds
    seconds["neighbours"] = ops.timings["neighbours"]
    seconds["defect"] = ops.timings["defect"]
    if method in CORRECTIONS:
        order, local = CORRECTIONS[method]
        with stage("correction"):
            ops, report = correct(base, order=order, local=local, return_report=True)
        record.update(defect_before=defect_norm, correction_residual=report.residual)
        defect_norm = report.defect_after
    elif method == "uncorrected":
        record.update(defect_before=defect_norm)
    with stage("solve"):
        u = solve_diffusion(ops, case.source, case.exact, solver=solver, stabilisation=alpha)
    timings = [base.timings] if ops is base else [base.timings, ops.timings]
    seconds["operators"] = _operator_seconds(*timings)
    exact = case.exact(cloud.points)
    error = interior_rms(u - exact, ops.volumes, cloud.interior)
    return {
        "method": method,
        "domain": domain_name(domain),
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
        "stabilisation": alpha,
        "error": error,
        "solution_rms": interior_rms(exact, ops.volumes, cloud.interior),
        "seconds": seconds,
        "total_seconds": sum(seconds.values()),
        "computed": computed_stages(base, ops),
        "peak_memory": stage.memory,
        "peak_memory_bytes": _largest(stage.memory.values()),
        **record,
    }


class _Stages:
    """``with stage(name): ...`` records the block's wall time in ``seconds[name]``
    (unless ``timed=False``: the caller takes its stages' times from elsewhere) and its
    peak resident set in ``memory[name]`` (:class:`~compatcloud.workflow.memory.PeakResident`)."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self.memory: dict[str, int | None] = {}

    @contextlib.contextmanager
    def __call__(self, name: str, timed: bool = True):
        report_stage(name)
        start = time.perf_counter()
        with PeakResident() as memory:
            yield
        if timed:
            self.seconds[name] = time.perf_counter() - start
        self.memory[name] = memory.peak


def _largest(values) -> int | None:
    """The largest of byte counts, None if any is unknown."""
    values = list(values)
    return None if any(v is None for v in values) else max(values, default=None)


def method_stabilisation(method: str, stabilisation: float | None) -> float:
    """α of a method's solves: ``stabilisation`` if given, else the method's default
    (:data:`~compatcloud.operators.nodal.ADAPTED_STABILISATION` for ``adapted``,
    :data:`~compatcloud.corrections.local.LOCAL_STABILISATION` of their order for the local
    corrections, 0)."""
    if stabilisation is not None:
        return check_stabilisation(stabilisation)
    if method == "adapted":
        return ADAPTED_STABILISATION
    order, local = CORRECTIONS.get(method, (0, False))
    return LOCAL_STABILISATION[order] if local else 0.0


def _check_ns(ns: Sequence[int]) -> list[int]:
    values = [int(n) for n in ns]
    if not values or any(n < 3 for n in values):
        raise InputError(
            f"n must be a non-empty list of integers ≥ 3, got {list(ns)}", argument="n"
        )
    return values


def _sweep(run, jobs: list[dict], desc: str, progress, scheduler, **describe):
    """``run(**job)`` for every job on ``scheduler`` (:func:`compatcloud.workflow.sweep.run_sweep`):
    the records of the runs that succeeded, in the order of the jobs, and the keys every
    study adds, ``failures`` (the runs that raised, with their parameters) and
    ``scheduler`` (where the runs went)."""
    sweep = run_sweep(run, jobs, scheduler=scheduler, progress=progress, desc=desc, **describe)
    return sweep.records, {"failures": sweep.failures, "scheduler": sweep.scheduler}


def _inner_bars(jobs: list[dict], progress, scheduler) -> list[dict]:
    """The jobs of a sweep run in this process show their adaptation's progress under
    the sweep's bar (a worker's would go to its own log)."""
    return [{**job, "progress": progress} for job in jobs] if scheduler is None else jobs


def _orders(runs: list[dict], key: str, group) -> dict:
    orders = {}
    for label in dict.fromkeys(group(r) for r in runs):
        orders[label] = run_order([r for r in runs if group(r) == label], key)
    return orders


DEFECT_ROUNDING = 1e-8
"""‖∇*1‖ after at most this fraction of ‖∇*1‖ before is zero to rounding (a correction):
no order is fitted to it."""

ERROR_ROUNDING = 1e-10
"""An error at most this fraction of the exact solution's interior RMS is rounding (a
solution the method reproduces): no order is fitted to it."""


def noise_floor(run: dict, key: str) -> float:
    """The value of ``run[key]`` at or below which it is rounding: DEFECT_ROUNDING ×
    ‖∇*1‖ before for ``defect_norm``, ERROR_ROUNDING × the solution's RMS for an error,
    0 for what has no floor."""
    if key == "defect_norm":
        return DEFECT_ROUNDING * run.get("defect_before", 0.0)
    if key in ("error", "diffusion_error"):
        return ERROR_ROUNDING * run.get("solution_rms", 0.0)
    return 0.0


def run_order(runs: list[dict], key: str) -> float:
    """The fitted order of ``run[key]`` against h over the runs whose value is above its
    :func:`noise_floor` (NaN with fewer than two: see :func:`order_text`)."""
    return fitted_order(
        [r["h"] for r in runs], [r[key] for r in runs], [noise_floor(r, key) for r in runs]
    )


def above_floor(runs: list[dict], key: str) -> list[bool]:
    """Whether each run's ``key`` is above its :func:`noise_floor` (what an order fits)."""
    return [bool(r[key] > noise_floor(r, key)) for r in runs]


def order_text(order: float, runs: list[dict], key: str) -> str:
    """``∝ h^p`` of a fitted order, or why there is none: the values of ``key`` in
    ``runs`` are rounding, or there are fewer than two resolutions."""
    if math.isfinite(order):
        return f"∝ h^{order:.2f}"
    if len(runs) >= 2 and sum(above_floor(runs, key)) < 2:
        return "at rounding level (no order)"
    return "no order (needs two resolutions or more)"


def defect_vanishes(runs: list[dict]) -> bool:
    """True when every run's ‖∇*1‖ is zero to rounding (:data:`DEFECT_ROUNDING`)."""
    return bool(runs) and not any(above_floor(runs, "defect_norm"))


def diffusion_study(
    ns: Sequence[int] | None = None,
    *,
    methods: Sequence[str] = ("uncorrected",),
    progress: bool | None = None,
    scheduler=None,
    **options,
) -> dict:
    """The diffusion study: for each method and n, a :func:`diffusion_run`.

    ``ns``: the resolutions (default :func:`default_ns` of the domain). ``options`` go to
    :func:`diffusion_run` (domain, case, gradient, kernel, hfac, volumes, interior, seed,
    solver, tol, adapt_options). ``progress``: a progress bar on stderr (None: only on a
    terminal). ``scheduler``: where the runs go (None: this process; ``"local"``, an
    address or a Dask client: :mod:`compatcloud.workflow.sweep`). Returns ``{"runs": [...],
    "orders": {method: fitted error order}, "defect_orders": {method: fitted ‖∇*1‖
    order}, "failures": [...], "scheduler": {...}, "options": {...}}``; every run records
    the ``worker`` it ran on, the failed runs are in ``failures`` with their parameters.
    """
    ns = _resolutions(ns, options, "diffusion")
    methods = check_methods(methods)
    jobs = [{"n": n, "method": method, **options} for method in methods for n in ns]
    runs, swept = _sweep(
        diffusion_run, _inner_bars(jobs, progress, scheduler), "diffusion", progress, scheduler
    )
    by_method = lambda r: r["method"]  # noqa: E731
    defect_orders = _orders(runs, "defect_norm", by_method)
    return {
        "runs": runs,
        "orders": _orders(runs, "error", by_method),
        "defect_orders": {
            method: order
            for method, order in defect_orders.items()
            if not defect_vanishes([r for r in runs if r["method"] == method])
        },  # a correction's ‖∇*1‖ after is rounding: no order
        **swept,
        "options": {"ns": ns, "methods": methods, **options},
    }


def label_of(run: dict) -> str:
    """The run's method as the tables name it: ``adapted tol=3`` for an adaptation."""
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
                "label": label_of(best),
                "n": best["n"],
                "error": best["error"],
                "seconds": best["total_seconds"],
            }
        )
    return answers


def tradeoff_study(
    ns: Sequence[int] | None = None,
    *,
    methods: Sequence[str] = METHODS,
    tolerances: Sequence[float] = DEFAULT_TOLERANCES,
    progress: bool | None = None,
    scheduler=None,
    **options,
) -> dict:
    """The sweep method × resolution × adaptation tolerance (``ns``: default
    :func:`default_ns` of the domain; ``options`` as for :func:`diffusion_study`).

    Returns ``{"runs": [...], "front": [indices of the Pareto-optimal runs],
    "verdict": [{"target", "label", "n", "error", "seconds"}, ...], "orders": {label:
    order}, "failures": [...], "scheduler": {...}, "options": {...}}``; every run records
    error, ‖∇*1‖, seconds and its worker. ``scheduler`` as for :func:`diffusion_study`.
    """
    ns = _resolutions(ns, options, "tradeoff")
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
    runs, swept = _sweep(
        diffusion_run, _inner_bars(jobs, progress, scheduler), "tradeoff", progress, scheduler
    )
    for r in runs:
        r["label"] = label_of(r)
    return {
        "runs": runs,
        "front": pareto_front(runs),
        "verdict": verdict(runs),
        "orders": _orders(runs, "error", label_of),
        **swept,
        "options": {"ns": ns, "methods": methods, "tolerances": tolerances, **options},
    }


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


def advect_run(
    n: int,
    gamma,
    *,
    t_end: float = 1.0,
    domain: Domain = "unit_square",
    interior: str = "halton",
    seed: int | None = None,
    diffusion: bool = False,
    solver: str = "auto",
    velocity: str | None = None,
    **options,
) -> dict:
    """One advection of the cloud of ``domain`` to ``t_end`` in the field ``velocity`` (a
    name of :data:`compatcloud.motion.advect.VELOCITIES`; default: the domain's vortex,
    :func:`~compatcloud.motion.advect.default_velocity`, the talk's Taylor–Green on the unit
    square); the run record.

    ``gamma``: a float or a :class:`~compatcloud.motion.advect.ScaledGamma`; ``options`` go to
    :func:`compatcloud.advect`. With ``diffusion``, the domain's manufactured diffusion
    problem (:func:`~compatcloud.solves.diffusion.default_case`) is then solved with R1 on the
    advected cloud and its error recorded (``computed``: the lazy operator stages that
    solve built). ``result`` holds the :class:`~compatcloud.motion.advect.AdvectResult` (the
    final cloud; the snapshots with ``snapshots=True``), which :func:`advect_study` takes
    off the record.
    """
    from ..motion.advect import VELOCITIES, advect, default_velocity

    cloud = _cloud_of(domain, n, interior, seed)
    velocity = default_velocity(domain_name(domain)) if velocity is None else velocity
    check_choice(velocity, VELOCITIES, "velocity")
    options = {**options, **_output_fields(options, progress=False)}
    result = advect(cloud, VELOCITIES[velocity], t_end, gamma=gamma, **options)
    record = {
        "result": result,
        "domain": domain_name(domain),
        "velocity": velocity,
        "n": int(n),
        "N": cloud.n_nodes,
        "h": result.hfac * cloud.dx,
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
        record["computed"] = computed_stages(ops)
    return record


def _output_fields(options: dict, **values) -> dict:
    """The keywords that set the fields ``values`` of :func:`compatcloud.advect`'s
    output: its ``output`` group with them replaced when ``options`` holds one, else the
    loose keywords."""
    if "output" in options:
        return {"output": dataclasses.replace(options["output"], **values)}
    return values


def advect_study(
    ns: Sequence[int] | None = None,
    gammas: Sequence[float] = DEFAULT_GAMMAS,
    *,
    scaled: Sequence[float] = (),
    progress: bool | None = None,
    scheduler=None,
    vtk=None,
    **options,
) -> dict:
    """The talk's advection experiment: every n × γ, plus γ = C·√h for each C in
    ``scaled``. Fits log ‖∇*1‖ and log ‖c‖ = a log h + b log γ + k over the fixed γ > 0.

    ``ns``: default :func:`default_ns` of the domain. ``options`` go to
    :func:`advect_run` (domain, velocity, t_end, …). With ``vtk``, a path prefix ``DIR/NAME``, every
    run's snapshots are written by this process as a VTK time series
    ``DIR/NAME_n{n}_gamma{γ}.pvd`` (``gamma{C}sqrth`` for γ = C√h;
    :func:`compatcloud.io.write_advect_vtk`), its path recorded in the run as ``"vtk"``.

    Returns ``{"runs": [...], "fit": {"defect": {a, b, k}, "c": {a, b, k}},
    "scaled": {C: {"defect_spread", "defect_order"}}, "pure": {"defect_order"},
    "diffusion_orders": {...}, "clouds": {label: final cloud of the extreme runs},
    "failures": [...], "scheduler": {...}, "options": {...}}``. ``scheduler`` as for
    :func:`diffusion_study`.
    """
    from ..motion.advect import ScaledGamma

    ns = _resolutions(ns, options, "advection")
    # what the VTK series show
    snapshots = {} if vtk is None else _output_fields(options, snapshots=True)
    gammas_of_jobs = [float(g) for g in gammas] + [ScaledGamma(float(c), 0.5) for c in scaled]
    jobs = [
        {"n": n, "gamma": gamma, **options, **snapshots} for gamma in gammas_of_jobs for n in ns
    ]
    describe = lambda job: f"n={job['n']} γ={job['gamma']}"  # noqa: E731
    runs, swept = _sweep(advect_run, jobs, "advect", progress, scheduler, describe=describe)
    results = [r.pop("result") for r in runs]
    if vtk is not None:
        _write_advect_series(vtk, runs, results)
    # keep the final clouds of the extreme runs (finest n; smallest and largest γ) only
    finest = max(r["n"] for r in runs)
    extremes = [i for i, r in enumerate(runs) if r["n"] == finest and r["gamma_rule"] is None]
    if extremes:
        extremes = [
            min(extremes, key=lambda i: runs[i]["gamma"]),
            max(extremes, key=lambda i: runs[i]["gamma"]),
        ]
    kept = {f"gamma={runs[i]['gamma']:g}": results[i].cloud for i in extremes}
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
        "pure": {"defect_order": run_order(pure, "defect_norm")},
        "scaled": {},
        "clouds": kept,
        **swept,
        "options": {
            "ns": ns,
            "gammas": [float(g) for g in gammas],
            "scaled": [float(c) for c in scaled],
            **({} if vtk is None else {"vtk": str(vtk)}),
            **options,
        },
    }
    for c in scaled:
        mine = [r for r in runs if r["gamma_rule"] is not None and r["gamma_rule"][0] == c]
        if not mine:  # every run of this C failed: see "failures"
            continue
        values = [r["defect_norm"] for r in mine]
        summary["scaled"][f"{c:g}"] = {
            "defect_spread": max(values) / min(values),
            "defect_order": run_order(mine, "defect_norm"),
            "c_order": run_order(mine, "c_norm"),
        }
    if options.get("diffusion"):
        orders = {}
        if pure:
            orders["gamma=0"] = run_order(pure, "diffusion_error")
        for c in scaled:
            mine = [r for r in runs if r["gamma_rule"] is not None and r["gamma_rule"][0] == c]
            orders[f"gamma={c:g}*sqrt(h)"] = run_order(mine, "diffusion_error")
        summary["diffusion_orders"] = orders
    return summary


def _write_advect_series(prefix, runs: list[dict], results: list) -> None:
    """The snapshots of every run as a VTK series ``DIR/NAME_n{n}_gamma{γ}.pvd``
    (``prefix`` = DIR/NAME), recorded as the run's ``"vtk"``."""
    from ..io import write_advect_vtk

    prefix = Path(prefix)
    for run, result in zip(runs, results):
        rule = run["gamma_rule"]
        label = f"{rule[0]:g}sqrth" if rule is not None else f"{run['gamma']:g}"
        name = f"{prefix.name}_n{run['n']}_gamma{label}"
        run["vtk"] = str(write_advect_vtk(prefix.parent, result, name=name))


def _defect_study(run, key: str, ns, progress, scheduler, options: dict) -> dict:
    """``run`` (:func:`adaptation_run` or :func:`correction_run`) for each n (default:
    :func:`default_ns` of the domain): the runs, the fitted ‖∇*1‖ orders before and
    after, ``key`` (the clouds or fields the runs hold) of the finest run only, the
    failures, the scheduler and the options."""
    task = run.__name__.split("_")[0]
    ns = _resolutions(ns, options, task)
    jobs = [{"n": n, **options} for n in ns]
    runs, swept = _sweep(run, jobs, task, progress, scheduler)
    finest = max(runs, key=lambda r: r["n"])[key]
    for r in runs:
        del r[key]
    h = [r["h"] for r in runs]
    return {
        "runs": runs,
        "defect_orders": {
            "before": fitted_order(h, [r["defect_before"] for r in runs]),
            "after": run_order(runs, "defect_norm"),
        },
        key: finest,
        **swept,
        "options": {"ns": ns, **options},
    }


def adaptation_run(
    n: int,
    *,
    gradient: str = "r1",
    kernel: str = DEFAULT_KERNEL,
    hfac: float = DEFAULT_HFAC,
    volumes: str = "shepard",
    interior: str = "halton",
    seed: int | None = None,
    domain: Domain = "unit_square",
    **adapt_options,
) -> dict:
    """One static adaptation (theory §7) of the cloud of ``domain`` at resolution n; the
    run record.

    No operator is built: :func:`compatcloud.adapt` evaluates ∇*1 in the core at every
    iteration. ``adapt_options`` go to it (tol, method, max_iter, gamma, …). The record
    holds ‖∇*1‖ before (``defect_before``) and after (``defect_norm``), ``reason``,
    ``iterations``, ``history`` (‖∇*1‖ after each iteration), and the clouds before and
    after (``clouds``).
    """
    start = time.perf_counter()
    cloud = _cloud_of(domain, n, interior, seed)
    seconds = {"cloud": time.perf_counter() - start}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the reason is recorded instead
        result = adapt(
            cloud,
            gradient=gradient,
            kernel=kernel,
            hfac=hfac,
            volumes=volumes,
            progress=False,
            **adapt_options,
        )
    seconds["adaptation"] = result.seconds
    return {
        "domain": domain_name(domain),
        "gradient": gradient,
        "kernel": kernel,
        "volumes": volumes,
        "interior": interior,
        "n": int(n),
        "N": cloud.n_nodes,
        "dx": cloud.dx,
        "h": hfac * cloud.dx,
        "defect_before": result.initial_norm,
        "defect_norm": result.defect_norm,
        "reason": result.reason,
        "iterations": result.iterations,
        "history": [step["defect_norm"] for step in result.history],
        "seconds": seconds,
        "total_seconds": sum(seconds.values()),
        "computed": [],
        "clouds": {"before": cloud, "after": result.cloud},
    }


def adaptation_study(
    ns: Sequence[int] | None = None,
    *,
    progress: bool | None = None,
    scheduler=None,
    **options,
) -> dict:
    """:func:`adaptation_run` for each n (default: :func:`default_ns` of the domain).
    Returns ``{"runs": [...], "defect_orders":
    {"before", "after"}: fitted ‖∇*1‖ orders, "clouds": {"before", "after"} of the finest
    n, "failures": [...], "scheduler": {...}, "options": {...}}``; ``scheduler`` as for
    :func:`diffusion_study`."""
    return _defect_study(adaptation_run, "clouds", ns, progress, scheduler, options)


def correction_run(
    n: int,
    *,
    gradient: str = "r1",
    kernel: str = DEFAULT_KERNEL,
    hfac: float = DEFAULT_HFAC,
    volumes: str = "shepard",
    interior: str = "halton",
    seed: int | None = None,
    constrain: str = "interior",
    solver: str = "auto",
    domain: Domain = "unit_square",
) -> dict:
    """The global least-norm correction (theory §6) on the cloud of ``domain`` at
    resolution n, M Mᵀ factored by ``solver`` (:data:`compatcloud.solves.solvers.ORDER1_SOLVERS`);
    the run record.

    Holds ‖∇*1‖ before (``defect_before``) and after (``defect_norm``), the relative
    ``residual`` of M Mᵀ y = r, ``constrained`` nodes, ``nnz`` of M Mᵀ, ``seconds`` per
    stage, ``computed`` (lazy operator stages), and ``fields``: the cloud, V and ∇*1
    (N, d) before and after.
    """
    start = time.perf_counter()
    cloud = _cloud_of(domain, n, interior, seed)
    seconds = {"cloud": time.perf_counter() - start}
    ops = Operators(cloud, gradient, kernel, hfac, volumes)
    ops.defect()
    start = time.perf_counter()
    corrected, report = correct(ops, constrain=constrain, solver=solver, return_report=True)
    seconds["correction"] = time.perf_counter() - start
    seconds["neighbours"] = ops.timings["neighbours"]
    seconds["defect"] = ops.timings["defect"]
    seconds["operators"] = _operator_seconds(ops.timings, corrected.timings)
    return {
        "domain": domain_name(domain),
        "gradient": ops.gradient,
        "kernel": ops.kernel,
        "volumes": ops.volume_kind,
        "interior": interior,
        "constrain": constrain,
        "solver": solver,
        "n": int(n),
        "N": cloud.n_nodes,
        "dx": cloud.dx,
        "h": ops.h,
        "defect_before": report.defect_before,
        "defect_norm": report.defect_after,
        "residual": report.residual,
        "constrained": report.constrained,
        "nnz": report.nnz,
        "seconds": seconds,
        "total_seconds": sum(seconds.values()),
        "computed": computed_stages(ops, corrected),
        "fields": {
            "cloud": cloud,
            "volumes": ops.volumes,
            "defect_before": ops.defect(),
            "defect_after": corrected.defect(),
        },
    }


def correction_study(
    ns: Sequence[int] | None = None,
    *,
    progress: bool | None = None,
    scheduler=None,
    **options,
) -> dict:
    """:func:`correction_run` for each n (default: :func:`default_ns` of the domain).
    Returns ``{"runs": [...], "defect_orders":
    {"before", "after"}, "fields": {...} of the finest n, "failures": [...], "scheduler":
    {...}, "options": {...}}``; ``scheduler`` as for :func:`diffusion_study`."""
    return _defect_study(correction_run, "fields", ns, progress, scheduler, options)
