"""The stages of a plan and the pieces the tasks' plans are made of: what each stage
does, which blocks it builds (:data:`compatcloud.workflow.runner.BLOCKS`) and for which
runs."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from ..operators.nodal import NODE_MATRICES
from ..solves.diffusion import manufactured_case
from . import study as studies

if TYPE_CHECKING:
    from .scene import Scene

__all__ = [
    "LOCAL_METHODS",
    "Stage",
    "adapt_arguments",
    "adaptation_stage",
    "cloud_stage",
    "coefficient_stage",
    "correction2_stage",
    "correction_stage",
    "diffusion_work",
    "local_stage",
    "operator_stage",
    "renormalisation_text",
    "renormalised",
    "solve_stages",
    "stabilisation_stage",
]


@dataclass(frozen=True)
class Stage:
    """One stage of a plan: ``name``, what it does (``detail``), the blocks it builds
    (keys of :data:`BLOCKS`), for which runs (``runs``), and whether they are lazy
    :class:`~compatcloud.operators.nodal.Operators` stages the runs record (``lazy``) or built
    inside the core's moving-node state (adaptation, advection)."""

    name: str
    detail: str
    builds: tuple[str, ...] = ()
    runs: str = "every run"
    lazy: bool = True
    methods: tuple[str, ...] = ()
    """The methods whose runs it applies to, where ``runs`` names some (empty: all)."""


def renormalised(gradient: str) -> tuple[str, ...]:
    """("node_matrices",) for the families that need B_i (R1) or moments (MLS)."""
    return ("node_matrices",) if gradient in NODE_MATRICES else ()


def renormalisation_text(gradient: str) -> str:
    """ ", B_i" or ", MLS moment matrices" where the family needs them, else ""."""
    return f", {NODE_MATRICES[gradient]}" if gradient in NODE_MATRICES else ""


def operator_stage(
    gradient: str, volumes: str, runs: str = "every run", coefficients: bool = True
) -> Stage:
    extra = renormalisation_text(gradient)
    text = ", coefficients A_ij" if coefficients else ""
    return Stage(
        "operators",
        f"{gradient} gradient: neighbours within 2h, {volumes} volumes{extra}, ∇*1 "
        f"(matrix-free){text}",
        ("neighbours", "volumes", *renormalised(gradient), "defect")
        + (("coefficients",) if coefficients else ()),
        runs,
    )


def coefficient_stage(gradient: str, methods) -> list[Stage]:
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


def cloud_stage(scene: Scene) -> Stage:
    if scene.cloud.file:
        return Stage("cloud", f"read {scene.cloud.file} (points, boundary flags, Γ)")
    ns = ", ".join(str(n) for n in scene.ns)
    seed = "" if scene.cloud.seed is None else f", seed {scene.cloud.seed}"
    return Stage(
        "cloud",
        f"{scene.domain.shape}/{scene.cloud.generator}{seed} at n = {ns} (dx = 1/n)",
    )


def adaptation_stage(
    scene: Scene, gradient: str, runs: str = "every run", target: str | None = None
) -> Stage:
    """The adaptation of the runs ``runs``, to ‖∇*1‖ ≤ ``target`` (None: adaptation.tol)."""
    a = scene.adaptation
    target = f"{a.tol:g}" if target is None else target
    inside = renormalisation_text(gradient)
    return Stage(
        "adaptation",
        f"{a.method}: move interior nodes until ‖∇^{gradient}*1‖ ≤ {target} (≤ {a.max_iter} "
        f"iterations); each evaluates neighbours, volumes{inside} and ∇*1 in the core, "
        "no matrix",
        ("neighbours", "volumes", *renormalised(gradient), "defect"),
        runs,
        lazy=False,
    )


def solve_stages(scene: Scene, solver: str, runs: str = "every run") -> tuple[Stage, ...]:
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


def correction_stage(constrain: str, solver: str = "auto", runs: str = "every run") -> Stage:
    method = "SuperLU" if solver == "superlu" else "supernodal Cholesky"
    return Stage(
        "correction",
        f"least-norm μ with ∇^c*1 = 0 on {constrain} nodes: M Mᵀ y = r ({method}, "
        "factored once), the corrected A^c, its matrices and ∇^c*1",
        ("correction_system", "assembly", "defect"),
        runs,
    )


def correction2_stage() -> Stage:
    return Stage(
        "correction2",
        "order-2 correction: quadratic MLS rows, the row constraints eliminated node by node, "
        "S y = r of the dual constraints and volumes (supernodal Cholesky in 2D; in 3D "
        "conjugate gradients preconditioned by one component's row block), the corrected "
        "A and V",
        ("correction2_system", "assembly", "defect"),
        "corrected2 runs",
    )


LOCAL_METHODS = tuple(m for m, (_, local) in studies.CORRECTIONS.items() if local)
"""The methods of the local corrections (their own stage and stabilisation)."""


def local_stage(methods) -> list[Stage]:
    local = tuple(m for m in methods if m in LOCAL_METHODS)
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


def stabilisation_stage(methods, stabilisation: float | None) -> list[Stage]:
    """The stabilisation stage of the runs whose solves have α > 0 (none if no run has),
    α as :func:`compatcloud.workflow.study.method_stabilisation` gives it."""
    alphas = {m: studies.method_stabilisation(m, stabilisation) for m in methods}
    stabilised = tuple(m for m in methods if alphas[m] > 0.0)
    if not stabilised:
        return []
    runs = "every run" if len(stabilised) == len(methods) else ", ".join(stabilised) + " runs"
    alpha = ", ".join(sorted({f"α = {alphas[m]:g}" for m in stabilised}))
    local = [m for m in stabilised if m in LOCAL_METHODS]
    kinds = []
    if len(local) < len(stabilised):
        kinds.append(
            "pair stabilisation H (quadratic MLS gradients over the pairs of each support)"
        )
    if local:
        kinds.append("quadratic-fit stabilisation H (the residual of each support's quadratic fit)")
    detail = f"{' and '.join(kinds)}, solved with K + αH, {alpha}"
    return [Stage("stabilisation", detail, ("stabilisation",), runs, methods=stabilised)]


def diffusion_work(
    scene: Scene, methods, solver: str, stabilisation=None, adapt_target: str | None = None
) -> list[Stage]:
    """The work stages of a diffusion study of ``methods`` (the adapted runs' target
    ‖∇*1‖ is ``adapt_target``, None: adaptation.tol)."""
    gradient, volumes = scene.operators.gradient, scene.operators.volumes
    work = [cloud_stage(scene)]
    if "adapted" in methods:
        work.append(adaptation_stage(scene, gradient, "adapted runs", adapt_target))
    if "corrected2" in methods:
        work.append(operator_stage(gradient, volumes, coefficients=False))
        work += coefficient_stage(gradient, methods)
    else:
        work.append(operator_stage(gradient, volumes))
    if "corrected" in methods:
        work.append(correction_stage("interior", runs="corrected runs"))
    if "corrected2" in methods:
        work.append(correction2_stage())
    work += local_stage(methods)
    work += stabilisation_stage(methods, stabilisation)
    work += solve_stages(scene, solver)
    return work


def adapt_arguments(scene: Scene, all_keys: bool = False) -> dict:
    """The adaptation options given in the scene (all of them for an adaptation)."""
    a = scene.adaptation
    keys = [k for k in a.__dataclass_fields__ if all_keys or f"adaptation.{k}" in scene.given]
    options = {k: getattr(a, k) for k in keys if getattr(a, k) is not None}
    if all_keys:
        return options
    tol = options.pop("tol", a.tol)
    return {"tol": tol, **({"adapt_options": options} if options else {})}
