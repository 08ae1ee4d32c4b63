"""The ``advection`` task: the cloud advected with the ALE term γ∇*1 for each n × γ,
‖∇*1‖ and ‖c‖ at t_end with their fitted orders (theory §8)."""

from __future__ import annotations

import dataclasses
import inspect
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ...errors import InputError
from ...geometry.generators import SHAPES
from ...motion.advect import (
    INTEGRATORS,
    SHIFTS,
    TANGENT_SHAPES,
    VELOCITIES,
    advect,
    default_velocity,
)
from ...operators.nodal import GRADIENTS
from ...solves.solvers import SOLVERS
from .. import report
from .. import study as studies
from ..schema import default_of, setting
from ..stages import (
    Stage,
    cloud_stage,
    operator_stage,
    renormalisation_text,
    renormalised,
    solve_stages,
)
from ..study import DEFAULT_GAMMAS
from .task import Task

if TYPE_CHECKING:
    from ..scene import Scene

__all__ = ["TASK", "AdvectionSpec", "plan_advection", "residual"]


@dataclass(frozen=True)
class AdvectionSpec:
    """``[advection]``: advection with the ALE term γ∇*1 for each n × γ (theory §8)."""

    velocity: str | None = setting(
        None, "str", "velocity field (default: the domain's vortex)", choices=tuple(VELOCITIES)
    )
    t_end: float = setting(default_of(advect, "t_end"), "float", "final time", low=0.0, strict=True)
    gammas: tuple = setting(DEFAULT_GAMMAS, "floats", "γ of the fixed-γ runs", low=0.0)
    scaled: tuple = setting((0.1,), "floats", "C of the runs γ = C√h", low=0.0, nonempty=False)
    integrator: str = setting(
        default_of(advect, "integrator"), "str", "time integrator", choices=INTEGRATORS
    )
    shift: str = setting(default_of(advect, "shift"), "str", "ALE velocity", choices=SHIFTS)
    residual: str = setting(
        default_of(advect, "residual"), "str", "gradient of c = γ∇*1", choices=GRADIENTS, lower=True
    )
    diffusion: bool = setting(False, "bool", "R1 diffusion solve on each advected cloud")
    solver: str = setting("auto", "str", "solver of that solve", choices=SOLVERS)
    cfl: float = setting(
        default_of(advect, "cfl"), "float", "advective step limit", low=0.0, strict=True
    )
    diffusion_number: float | None = setting(
        default_of(advect, "diffusion_number"),
        "float",
        "fixed diffusive limit ν (dt ≤ νh²/γ; default: from the measured stiffness)",
        low=0,
        strict=True,
    )


def plan_advection(scene: Scene):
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
    dual = residual(scene)
    gammas = f"γ = {', '.join(f'{g:g}' for g in a.gammas)}"
    if a.scaled:
        gammas += " and γ = " + ", ".join(f"{c:g}·√h" for c in a.scaled)
    inside = renormalisation_text(dual)
    work = [
        cloud_stage(scene),
        Stage(
            "advection",
            f"{a.velocity} to t = {a.t_end:g} ({a.integrator}, {a.shift} shift of the "
            f"{dual} dual) for {gammas}; each stage evaluates neighbours, volumes{inside} "
            "and ∇*1 in the core, no matrix",
            ("neighbours", "volumes", *renormalised(dual), "defect"),
            lazy=False,
        ),
    ]
    if a.diffusion:
        work.append(operator_stage("r1", "shepard", "on each advected cloud"))
        work += solve_stages(scene, a.solver, "on each advected cloud")
    work.append(Stage("fit", "‖∇*1‖ and ‖c‖ ∝ h^a γ^b over the fixed γ > 0; the γ = C√h runs"))
    if scene.outputs.vtk is not None:  # written by the study, from each run's snapshots
        arguments["vtk"] = str(scene.output_path("vtk"))
        work.append(
            Stage(
                "vtk",
                f"each run's snapshots with ∇^{dual}*1, |∇*1|, V_i, Γ_i, boundary flags "
                f"(from positions) -> {scene.output_path('vtk')}_n*_gamma*.pvd",
                ("neighbours", "volumes", *renormalised(dual), "defect", "boundary"),
                lazy=False,
            )
        )
    jobs = (len(a.gammas) + len(a.scaled)) * len(scene.ns)
    return studies.advect_study, arguments, jobs, work


def residual(scene: Scene) -> str:
    """The gradient whose dual the advection's shift uses (the shift may impose it)."""
    a = scene.advection
    return {"transport": "adami", "fickian": "sph"}.get(a.shift, a.residual)


def _check(scene: Scene, where) -> None:
    for key in ("gradient", "volumes"):
        if f"operators.{key}" in scene.given:
            raise where.error(
                ("operators", key),
                "not used by an advection (its residual is advection.residual, with "
                "Shepard volumes)",
            )
    if scene.cloud.file is not None:
        raise where.error(("cloud", "file"), "an advection runs on a generated cloud")


def _complete(scene: Scene, where) -> Scene:
    """``scene`` with its ``[advection]`` velocity: the one given or the domain's vortex
    (:func:`compatcloud.motion.advect.default_velocity`), which must be tangent to the walls of
    the domain (:data:`compatcloud.motion.advect.TANGENT_SHAPES`, at its default geometry)."""
    shape, velocity = scene.domain.shape, scene.advection.velocity
    if velocity is None:
        try:
            velocity = default_velocity(shape)
        except InputError as error:
            raise where.error(("domain", "shape"), str(error)) from None
    shapes = TANGENT_SHAPES[velocity]
    if shape not in shapes:
        raise where.error(
            ("advection", "velocity"),
            f"{velocity} is tangent to the walls of {', '.join(shapes)} only, not of a {shape}",
        )
    moved = _off_default_geometry(scene.domain)
    if moved:
        raise where.error(
            ("domain", moved),
            f"{velocity} is tangent to the walls of the {shape} at its default geometry "
            f"only ({_defaults_text(shape)})",
        )
    return scene.with_table("advection", dataclasses.replace(scene.advection, velocity=velocity))


def _generator_defaults(shape: str) -> dict:
    """The defaults of the domain parameters of ``shape``'s generator."""
    parameters = inspect.signature(SHAPES[shape].generate).parameters
    return {key: parameters[key].default for key in SHAPES[shape].keys}


def _off_default_geometry(domain) -> str | None:
    """The first domain key given with a value other than the generator's default."""
    for key, default in _generator_defaults(domain.shape).items():
        value = getattr(domain, key)
        if value is None:
            continue
        if not np.allclose(value, default, rtol=0.0, atol=1e-12):
            return key
    return None


def _defaults_text(shape: str) -> str:
    return ", ".join(f"{k} = {v}" for k, v in _generator_defaults(shape).items()) or "no keys"


def _draw(scene: Scene, result: dict, kept: dict, path: str) -> None:
    from ..plots import advect_plot

    advect_plot(result, path)


def _draw_clouds(scene: Scene, kept: dict, path: str) -> None:
    from ..plots import advect_clouds_plot

    advect_clouds_plot(kept["clouds"], path, residual=residual(scene))


TASK = Task(
    name="advection",
    spec=AdvectionSpec,
    plan=plan_advection,
    table=report.format_advect,
    plot="‖∇*1‖ and ‖c‖ at t_end against γ",
    draw=_draw,
    vtk="each run's snapshots",
    draw_clouds=_draw_clouds,
    check=_check,
    complete=_complete,
    residual=residual,
    operator_arguments=False,
)
