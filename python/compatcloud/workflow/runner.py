"""The plan of a scene and the runner that follows it.

:func:`plan_scene` turns a validated :class:`~compatcloud.workflow.scene.Scene` into a
:class:`Plan`: the study function to call with its arguments, and the ordered stages it
computes — derived from the task and the outputs asked for, so that nothing else is
built. An adaptation builds no operator at all (its iterations evaluate ∇*1 in the core),
B_i exists only for R1 (MLS: its moment matrices), the sparse matrices A^k only where a
matrix is applied (a solve, the dual of a corrected gradient), and the boundary
quadrature term Γ of the dual only where something integrates over the boundary (a
Stokes-formula correction, ∇*1 drawn or written on the boundary nodes).

:func:`run_plan` calls the plan's study, checks that every run computed only the lazy
operator stages the plan lists (``Operators.timings``; anything else is a bug and
raises), then executes the output stages in order. ``compatcloud run --dry-run`` prints
:meth:`Plan.describe` and computes nothing.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..diffusion import manufactured_case
from ..operators import NODE_MATRICES
from . import report
from . import study as studies
from .scene import PLOTS, Scene

__all__ = ["BLOCKS", "Plan", "Stage", "plan_scene", "run_plan"]

BLOCKS = {
    "neighbours": "neighbour lists within 2h",
    "volumes": "nodal volumes V_i",
    "node_matrices": "B_i (R1 renormalisation)",
    "coefficients": "gradient coefficients A_ij",
    "assembly": "sparse matrices A^k",
    "defect": "the defect ∇*1",
    "boundary": "boundary quadrature Γ (the ∮_∂ term)",
    "correction_system": "correction system M Mᵀ",
    "correction2_system": "order-2 correction system S (dual constraints and volumes)",
    "local_correction": "local trial rows and test columns (no global system)",
    "diffusion_matrix": "diffusion matrix K",
    "stabilisation": "pair stabilisation H of the nodal Laplacian",
}
"""What stages build, by name; the first six are the lazy stages of
:class:`~compatcloud.operators.Operators` (its ``timings`` keys)."""

LAZY = ("neighbours", "volumes", "node_matrices", "coefficients", "assembly", "defect")

_NOTABLE = (
    "assembly",
    "node_matrices",
    "boundary",
    "correction_system",
    "correction2_system",
    "local_correction",
    "diffusion_matrix",
    "stabilisation",
)
"""Blocks a dry run says it does *not* build, when it does not."""


@dataclass(frozen=True)
class Stage:
    """One stage of a plan: ``name``, what it does (``detail``), the blocks it builds
    (keys of :data:`BLOCKS`), for which runs (``runs``), and whether they are lazy
    :class:`~compatcloud.operators.Operators` stages the runs record (``lazy``) or built
    inside the core's moving-node state (adaptation, advection)."""

    name: str
    detail: str
    builds: tuple[str, ...] = ()
    runs: str = "every run"
    lazy: bool = True
    methods: tuple[str, ...] = ()
    """The methods whose runs it applies to, where ``runs`` names some (empty: all)."""


@dataclass(frozen=True)
class Plan:
    """What :func:`run_plan` does for a scene: ``call(**arguments)`` is the study (one run
    per job, each following the ``work`` stages), then the ``outputs`` stages in order."""

    scene: Scene
    call: Callable = field(repr=False)
    arguments: dict = field(repr=False)
    jobs: int
    work: tuple[Stage, ...]
    outputs: tuple[Stage, ...]

    @property
    def stages(self) -> tuple[Stage, ...]:
        return self.work + self.outputs

    def builds(self) -> set[str]:
        """Every block some stage builds."""
        return {block for stage in self.stages for block in stage.builds}

    def run_stages(self, method: str | None = None) -> set[str]:
        """The lazy operator stages the runs may compute (what ``computed`` may hold): of
        the runs of ``method``, or of any run (None)."""
        return {
            b
            for s in self.work
            if s.lazy and (method is None or not s.methods or method in s.methods)
            for b in s.builds
            if b in LAZY
        }

    def check(self, runs: list[dict]) -> None:
        """RuntimeError if a run computed an operator stage the plan does not list."""
        for index, record in enumerate(runs):
            allowed = self.run_stages(record.get("method"))
            extra = [stage for stage in record.get("computed", ()) if stage not in allowed]
            if extra:
                raise RuntimeError(
                    f"run {index} (n = {record['n']}) computed {', '.join(extra)}, which the "
                    f"plan does not list: the plan of {self.scene.task} scenes is wrong"
                )

    def as_list(self) -> list[dict]:
        """The stages as plain data (for the JSON)."""
        return [
            {"stage": s.name, "detail": s.detail, "builds": list(s.builds), "runs": s.runs}
            for s in self.stages
        ]

    def describe(self) -> str:
        """The dry run: the stages, what they build, and what is never built."""
        scene = self.scene
        title = scene.source or "scene"
        name = "" if scene.name == scene.task else f" ({scene.name})"
        runs = f"{self.jobs} run" + ("s" if self.jobs != 1 else "")
        lines = [f"{title}: {scene.task}{name}, {runs}"]
        width = max(len(s.name) for s in self.stages)
        for number, stage in enumerate(self.stages, start=1):
            runs = "" if stage.runs == "every run" or not stage.builds else f"  [{stage.runs}]"
            lines.append(f"{number:>3}. {stage.name:<{width}}  {stage.detail}{runs}")
        built = self.builds()
        names = [self._label(b) for b in BLOCKS if b in built]
        never = [self._label(b) for b in _NOTABLE if b not in built]
        lines.append("builds: " + (", ".join(names) or "no operator"))
        if never:
            lines.append("never builds: " + ", ".join(never))
        return "\n".join(lines)

    def _label(self, block: str) -> str:
        matrices = {NODE_MATRICES.get(g) for g in self._gradients()}
        if block == "node_matrices" and len(matrices) == 1 and not matrices <= {None, "B_i"}:
            return matrices.pop()  # one family whose node matrices are not R1's B_i
        return BLOCKS[block]

    def _gradients(self) -> set[str]:
        scene = self.scene
        if scene.task == "advection":
            return {_advection_residual(scene)}
        return {scene.operators.gradient}


# --- planning ---------------------------------------------------------------------------


def _renormalised(gradient: str) -> tuple[str, ...]:
    """("node_matrices",) for the families that need B_i (R1) or moments (MLS)."""
    return ("node_matrices",) if gradient in NODE_MATRICES else ()


def _renormalisation_text(gradient: str) -> str:
    """ ", B_i" or ", MLS moment matrices" where the family needs them, else ""."""
    return f", {NODE_MATRICES[gradient]}" if gradient in NODE_MATRICES else ""


def _operator_stage(
    gradient: str, volumes: str, runs: str = "every run", coefficients: bool = True
) -> Stage:
    extra = _renormalisation_text(gradient)
    text = ", coefficients A_ij" if coefficients else ""
    return Stage(
        "operators",
        f"{gradient} gradient: neighbours within 2h, {volumes} volumes{extra}, ∇*1 "
        f"(matrix-free){text}",
        ("neighbours", "volumes", *_renormalised(gradient), "defect")
        + (("coefficients",) if coefficients else ()),
        runs,
    )


def _coefficient_stage(gradient: str, methods) -> list[Stage]:
    """The gradient's coefficients, built by every run but the order-2 correction's
    (which starts from quadratic fits): a stage of their own when both kinds run."""
    others = tuple(m for m in methods if m != "corrected2")
    if not others:
        return []
    runs = ", ".join(others) + " runs"
    return [
        Stage(
            "coefficients", f"{gradient} coefficients A_ij", ("coefficients",), runs, methods=others
        )
    ]


def _cloud_stage(scene: Scene) -> Stage:
    if scene.cloud.file:
        return Stage("cloud", f"read {scene.cloud.file} (points, boundary flags, Γ)")
    ns = ", ".join(str(n) for n in scene.ns)
    seed = "" if scene.cloud.seed is None else f", seed {scene.cloud.seed}"
    return Stage(
        "cloud",
        f"{scene.domain.shape}/{scene.cloud.generator}{seed} at n = {ns} (dx = 1/n)",
    )


def _adaptation_stage(scene: Scene, gradient: str, runs: str = "every run") -> Stage:
    a = scene.adaptation
    target = "tol" if scene.task == "tradeoff" else f"{a.tol:g}"
    inside = _renormalisation_text(gradient)
    return Stage(
        "adaptation",
        f"{a.method}: move interior nodes until ‖∇^{gradient}*1‖ ≤ {target} (≤ {a.max_iter} "
        f"iterations); each evaluates neighbours, volumes{inside} and ∇*1 in the core, "
        "no matrix",
        ("neighbours", "volumes", *_renormalised(gradient), "defect"),
        runs,
        lazy=False,
    )


def _solve_stages(scene: Scene, solver: str, runs: str = "every run") -> tuple[Stage, ...]:
    case = manufactured_case(scene.diffusion.case, scene.dim)
    return (
        Stage("matrices", "sparse A^k (CSR) of the gradient used", ("assembly",), runs),
        Stage(
            "solve",
            f"K = Σ Âᵀ V⁻¹ A (Â = A but for the local corrections' test gradient); "
            f"K_II u_I = V_I s_I − K_IB u0_B ({solver}); error against the "
            f"exact u = {case.name}",
            ("diffusion_matrix",),
            runs,
        ),
    )


def _correction_stage(constrain: str, solver: str = "auto", runs: str = "every run") -> Stage:
    method = "SuperLU" if solver == "superlu" else "supernodal Cholesky"
    return Stage(
        "correction",
        f"least-norm μ with ∇^c*1 = 0 on {constrain} nodes: M Mᵀ y = r ({method}, "
        "factored once), the corrected A^c, its matrices and ∇^c*1",
        ("correction_system", "assembly", "defect"),
        runs,
    )


def _correction2_stage() -> Stage:
    return Stage(
        "correction2",
        "order-2 correction: quadratic MLS rows, the row constraints eliminated node by node, "
        "S y = r of the dual constraints and volumes (supernodal Cholesky in 2D; in 3D "
        "conjugate gradients preconditioned by one component's row block), the corrected "
        "A and V",
        ("correction2_system", "assembly", "defect"),
        "corrected2 runs",
    )


_LOCAL_METHODS = tuple(m for m, (_, local) in studies.CORRECTIONS.items() if local)
"""The methods of the local corrections (their own stage and stabilisation)."""


def _local_stage(methods) -> list[Stage]:
    local = tuple(m for m in methods if m in _LOCAL_METHODS)
    if not local:
        return []
    return [
        Stage(
            "local",
            "local corrections: every row of the trial gradient made exact on P_k and every "
            "interior column of the test gradient dual-exact on P1 by its own least "
            "change (k = 1 for local1, 2 for local2; Voronoi volumes for local2), no global "
            "system",
            ("local_correction", "defect"),
            ", ".join(local) + " runs",
            methods=local,
        )
    ]


def _stabilisation_stage(methods, stabilisation: float | None) -> list[Stage]:
    """The stabilisation stage of the runs whose solves have α > 0 (none if no run has),
    α as :func:`compatcloud.workflow.study.method_stabilisation` gives it."""
    alphas = {m: studies.method_stabilisation(m, stabilisation) for m in methods}
    stabilised = tuple(m for m in methods if alphas[m] > 0.0)
    if not stabilised:
        return []
    runs = "every run" if len(stabilised) == len(methods) else ", ".join(stabilised) + " runs"
    alpha = ", ".join(sorted({f"α = {alphas[m]:g}" for m in stabilised}))
    local = [m for m in stabilised if m in _LOCAL_METHODS]
    kinds = []
    if len(local) < len(stabilised):
        kinds.append(
            "pair stabilisation H (quadratic MLS gradients over the pairs of each support)"
        )
    if local:
        kinds.append("quadratic-fit stabilisation H (the residual of each support's quadratic fit)")
    detail = f"{' and '.join(kinds)}, solved with K + αH, {alpha}"
    return [Stage("stabilisation", detail, ("stabilisation",), runs, methods=stabilised)]


def _diffusion_work(scene: Scene, methods, solver: str, stabilisation=None) -> list[Stage]:
    gradient, volumes = scene.operators.gradient, scene.operators.volumes
    work = [_cloud_stage(scene)]
    if "adapted" in methods:
        work.append(_adaptation_stage(scene, gradient, "adapted runs"))
    if "corrected2" in methods:
        work.append(_operator_stage(gradient, volumes, coefficients=False))
        work += _coefficient_stage(gradient, methods)
    else:
        work.append(_operator_stage(gradient, volumes))
    if "corrected" in methods:
        work.append(_correction_stage("interior", runs="corrected runs"))
    if "corrected2" in methods:
        work.append(_correction2_stage())
    work += _local_stage(methods)
    work += _stabilisation_stage(methods, stabilisation)
    work += _solve_stages(scene, solver)
    return work


def _plan_diffusion(scene: Scene):
    d = scene.diffusion
    arguments = {
        "methods": list(d.methods),
        "solver": d.solver,
        "case": d.case,
        "stabilisation": d.stabilisation,
    }
    if "adapted" in d.methods:  # the adaptation options go to the adapted runs only
        arguments.update(_adapt_arguments(scene))
    work = _diffusion_work(scene, d.methods, d.solver, d.stabilisation)
    work.append(Stage("fit", "fitted orders of the error and of ‖∇*1‖ per method"))
    return studies.diffusion_study, arguments, len(d.methods) * len(scene.ns), work


def _plan_tradeoff(scene: Scene):
    t = scene.tradeoff
    arguments = {
        "methods": list(t.methods),
        "tolerances": list(t.tolerances),
        "solver": t.solver,
        "case": t.case,
        "stabilisation": t.stabilisation,
        **_adapt_arguments(scene),
    }
    arguments.pop("tol", None)
    work = _diffusion_work(scene, t.methods, t.solver, t.stabilisation)
    work.append(Stage("front", "Pareto front (error, seconds), verdict, fitted orders"))
    labels = sum(len(t.tolerances) if m == "adapted" else 1 for m in t.methods)
    return studies.tradeoff_study, arguments, labels * len(scene.ns), work


def _plan_correction(scene: Scene):
    o = scene.operators
    constrain = scene.correction.constrain
    work = [_cloud_stage(scene), _operator_stage(o.gradient, o.volumes)]
    solver = scene.correction.solver
    work.append(_correction_stage(constrain, solver))
    if constrain == "all":
        work.append(
            Stage(
                "boundary",
                "Γ_i: the discrete Stokes formula also constrains the boundary nodes",
                ("boundary",),
            )
        )
    work.append(Stage("fit", "fitted orders of ‖∇*1‖ before and after"))
    arguments = {"constrain": constrain, "solver": solver}
    return studies.correction_study, arguments, len(scene.ns), work


def _plan_adaptation(scene: Scene):
    work = [_cloud_stage(scene), _adaptation_stage(scene, scene.operators.gradient)]
    work.append(Stage("fit", "fitted orders of ‖∇*1‖ before and after"))
    return studies.adaptation_study, _adapt_arguments(scene, all_keys=True), len(scene.ns), work


def _plan_advection(scene: Scene):
    a = scene.advection
    keys = ("t_end", "integrator", "shift", "residual", "diffusion", "solver", "cfl")
    arguments = {k: getattr(a, k) for k in keys}
    arguments.update(
        gammas=list(a.gammas),
        scaled=list(a.scaled),
        velocity=a.velocity,
        diffusion_number=a.diffusion_number,
        kernel=scene.operators.kernel,
        hfac=scene.operators.hfac,
    )
    residual = _advection_residual(scene)
    gammas = f"γ = {', '.join(f'{g:g}' for g in a.gammas)}"
    if a.scaled:
        gammas += " and γ = " + ", ".join(f"{c:g}·√h" for c in a.scaled)
    inside = _renormalisation_text(residual)
    work = [
        _cloud_stage(scene),
        Stage(
            "advection",
            f"{a.velocity} to t = {a.t_end:g} ({a.integrator}, {a.shift} shift of the "
            f"{residual} dual) for {gammas}; each stage evaluates neighbours, volumes{inside} "
            "and ∇*1 in the core, no matrix",
            ("neighbours", "volumes", *_renormalised(residual), "defect"),
            lazy=False,
        ),
    ]
    if a.diffusion:
        work.append(_operator_stage("r1", "shepard", "on each advected cloud"))
        work += _solve_stages(scene, a.solver, "on each advected cloud")
    work.append(Stage("fit", "‖∇*1‖ and ‖c‖ ∝ h^a γ^b over the fixed γ > 0; the γ = C√h runs"))
    if scene.outputs.vtk is not None:  # written by the study, from each run's snapshots
        arguments["vtk"] = str(scene.output_path("vtk"))
        work.append(
            Stage(
                "vtk",
                f"each run's snapshots with ∇^{residual}*1, |∇*1|, V_i, Γ_i, boundary flags "
                f"(from positions) -> {scene.output_path('vtk')}_n*_gamma*.pvd",
                ("neighbours", "volumes", *_renormalised(residual), "defect", "boundary"),
                lazy=False,
            )
        )
    jobs = (len(a.gammas) + len(a.scaled)) * len(scene.ns)
    return studies.advect_study, arguments, jobs, work


def _advection_residual(scene: Scene) -> str:
    """The gradient whose dual the advection's shift uses (the shift may impose it)."""
    a = scene.advection
    return {"transport": "adami", "fickian": "sph"}.get(a.shift, a.residual)


def _adapt_arguments(scene: Scene, all_keys: bool = False) -> dict:
    """The adaptation options given in the scene (all of them for an adaptation)."""
    a = scene.adaptation
    keys = [k for k in a.__dataclass_fields__ if all_keys or f"adaptation.{k}" in scene.given]
    options = {k: getattr(a, k) for k in keys if getattr(a, k) is not None}
    if all_keys:
        return options
    tol = options.pop("tol", a.tol)
    return {"tol": tol, **({"adapt_options": options} if options else {})}


_PLANNERS = {
    "diffusion": _plan_diffusion,
    "tradeoff": _plan_tradeoff,
    "correction": _plan_correction,
    "adaptation": _plan_adaptation,
    "advection": _plan_advection,
}


def _output_stages(scene: Scene) -> list[Stage]:
    gradient = _advection_residual(scene) if scene.task == "advection" else scene.operators.gradient
    from_positions = ("defect", *_renormalised(gradient), "boundary")
    stages = []
    if scene.outputs.table:
        stages.append(Stage("table", "print the runs as a table"))
    if scene.outputs.json is not None:
        stages.append(Stage("json", f"write {scene.output_path('json')}"))
    if scene.outputs.plot is not None:
        builds = from_positions if scene.task == "adaptation" else ()
        what = PLOTS[scene.task] + (" (∇*1 from positions)" if builds else "")
        stages.append(Stage("plot", f"{what} -> {scene.output_path('plot')}", builds))
    if scene.outputs.cloud_plot is not None:
        stages.append(
            Stage(
                "cloud_plot",
                f"final clouds of the extreme runs by |∇*_i 1| (from positions) -> "
                f"{scene.output_path('cloud_plot')}",
                from_positions,
            )
        )
    if scene.outputs.vtk is not None and scene.task != "advection":  # (the study writes)
        what = {"adaptation": "the finest cloud before and after", "correction": "the finest"
                " cloud with ∇^c*1 as defect_corrected"}[scene.task]  # fmt: skip
        stages.append(
            Stage(
                "vtk",
                f"{what}: ∇*1, |∇*1|, V_i, Γ_i, boundary flags (∇*1 from positions) -> "
                f"{scene.output_path('vtk')}.pvd",
                ("neighbours", "volumes", *from_positions),
            )
        )
    return stages


def plan_scene(scene: Scene) -> Plan:
    """The :class:`Plan` of ``scene``: its study call and its stages."""
    call, arguments, jobs, work = _PLANNERS[scene.task](scene)
    o = scene.operators
    common = {"interior": scene.interior, "seed": scene.cloud.seed, "domain": scene.recipe()}
    if scene.task != "advection":
        common.update(gradient=o.gradient, kernel=o.kernel, hfac=o.hfac, volumes=o.volumes)
    arguments = {"ns": list(scene.ns), **arguments, **common}
    return Plan(scene, call, arguments, jobs, tuple(work), tuple(_output_stages(scene)))


# --- running ----------------------------------------------------------------------------

_KEPT = ("clouds", "fields")
"""Parts of a study that are arrays and clouds, for the plots and VTK, not the JSON."""


def run_plan(plan: Plan, *, progress: bool | None = None, scheduler=None, echo=print) -> dict:
    """Runs ``plan``: the study, the check of what the runs computed, then the outputs.

    ``scheduler``: where the study's runs go (None: one after the other in this process;
    ``"local"``, a scheduler address or a Dask client: :mod:`compatcloud.workflow.sweep`). Returns
    the study as plain data (what the JSON holds): the study's own keys (with
    ``failures`` and ``scheduler``) plus ``scene`` (the validated scene) and ``plan``
    (the stages). ``echo`` prints the table.
    """
    result = plan.call(progress=progress, scheduler=scheduler, **plan.arguments)
    plan.check(result["runs"])
    kept = {key: result.pop(key) for key in _KEPT if key in result}
    result["scene"] = plan.scene.as_dict()
    result["plan"] = plan.as_list()
    for run in result["runs"]:  # the series an advection study wrote itself
        if "vtk" in run:
            echo(f"wrote {run['vtk']}")
    for stage in plan.outputs:
        written = _OUTPUTS[stage.name](plan.scene, result, kept, echo)
        if written is not None:
            echo(f"wrote {written}")
    return result


def _prepared(path: Path, echo) -> Path:
    """``path``, its directory created (and said) if it did not exist."""
    if not path.parent.is_dir():
        path.parent.mkdir(parents=True, exist_ok=True)
        echo(f"created the directory {path.parent}")
    return path


def _write_table(scene: Scene, result: dict, kept: dict, echo) -> None:
    if scene.task == "advection":
        echo(report.format_advect(result))
    elif scene.task in ("adaptation", "correction"):
        echo(report.format_defects(result))
    else:
        echo(report.format_table(result))
        if scene.task == "tradeoff":
            echo(report.format_verdict(result))


def _write_json(scene: Scene, result: dict, kept: dict, echo) -> Path:
    path = _prepared(scene.output_path("json"), echo)
    with open(path, "w", encoding="utf-8") as out:
        json.dump(report.as_json_ready(result), out, indent=2)
    return path


def _write_plot(scene: Scene, result: dict, kept: dict, echo) -> str:
    from . import plots

    path = str(_prepared(scene.output_path("plot"), echo))
    if scene.task == "diffusion":
        plots.convergence_plot(result, path)
    elif scene.task == "tradeoff":
        plots.tradeoff_plot(result, path)
    elif scene.task == "advection":
        plots.advect_plot(result, path)
    else:
        plots.defect_clouds_plot(kept["clouds"], path, **_operator_options(scene))
    return path


def _operator_options(scene: Scene) -> dict:
    """The scene's gradient, kernel, hfac and volumes, as keyword arguments."""
    o = scene.operators
    return {"gradient": o.gradient, "kernel": o.kernel, "hfac": o.hfac, "volumes": o.volumes}


def _write_cloud_plot(scene: Scene, result: dict, kept: dict, echo) -> str:
    from .plots import advect_clouds_plot

    path = str(_prepared(scene.output_path("cloud_plot"), echo))
    advect_clouds_plot(kept["clouds"], path, residual=_advection_residual(scene))
    return path


def _write_vtk(scene: Scene, result: dict, kept: dict, echo) -> Path:
    """The finest cloud of an adaptation (before and after) or of a correction (with the
    corrected ∇^c*1) as a VTK series ``PREFIX.pvd`` (:func:`compatcloud.io.write_vtk_series`
    measures ∇*1 and V_i of the scene's operators on each cloud)."""
    from ..io import write_vtk_series

    prefix = scene.output_path("vtk")
    options = {"name": prefix.name, **_operator_options(scene)}
    if scene.task == "adaptation":
        finest = max(result["runs"], key=lambda r: r["n"])
        # the time axis counts iterations (0 and 1 when the cloud already met tol)
        times = [0.0, float(max(1, finest["iterations"]))]
        snapshots = [kept["clouds"]["before"], kept["clouds"]["after"]]
        return write_vtk_series(prefix.parent, snapshots, times, **options)
    else:
        f = kept["fields"]
        corrected = {
            "defect_corrected": f["defect_after"],
            "defect_corrected_norm": np.linalg.norm(f["defect_after"], axis=1),
        }
        return write_vtk_series(prefix.parent, [f["cloud"]], [0.0], [corrected], **options)


_OUTPUTS = {
    "table": _write_table,
    "json": _write_json,
    "plot": _write_plot,
    "cloud_plot": _write_cloud_plot,
    "vtk": _write_vtk,
}
