"""The ``diffusion`` task: the manufactured diffusion problem solved by each method at
each resolution, the errors and ‖∇*1‖ with their fitted orders (theory §5)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

from ...errors import InputError
from ...solves.diffusion import CASES, DEFAULT_CASES, manufactured_case
from ...solves.solvers import SOLVERS
from .. import report
from .. import study as studies
from ..schema import case_setting, setting, stabilisation_setting
from ..stages import Stage, adapt_arguments, diffusion_work
from ..study import METHODS
from .task import Task

if TYPE_CHECKING:
    from ..scene import Scene

__all__ = ["TASK", "DiffusionSpec", "complete_case", "draw", "plan_diffusion"]


@dataclass(frozen=True)
class DiffusionSpec:
    """``[diffusion]``: the manufactured diffusion problem for each method and n (theory §5)."""

    methods: tuple = setting(("uncorrected",), "strs", "methods", choices=METHODS)
    solver: str = setting("auto", "str", "linear solver", choices=SOLVERS)
    case: str | None = case_setting()
    stabilisation: float | None = stabilisation_setting()


def plan_diffusion(scene: Scene):
    d = scene.diffusion
    arguments = {
        "methods": list(d.methods),
        "solver": d.solver,
        "case": d.case,
        "stabilisation": d.stabilisation,
    }
    if "adapted" in d.methods:  # the adaptation options go to the adapted runs only
        arguments.update(adapt_arguments(scene))
    work = diffusion_work(scene, d.methods, d.solver, d.stabilisation)
    work.append(Stage("fit", "fitted orders of the error and of ‖∇*1‖ per method"))
    return studies.diffusion_study, arguments, len(d.methods) * len(scene.ns), work


def complete_case(scene: Scene, where) -> Scene:
    """``scene`` with its task table's case: the one given, or the default of the
    scene's dimension, checked to fit it."""
    table = getattr(scene, scene.task)
    case = table.case or DEFAULT_CASES[scene.dim]
    try:
        manufactured_case(case, scene.dim)
    except InputError as error:
        hint = f" (the {scene.dim}D case is {DEFAULT_CASES[scene.dim]!r})" * (case in CASES)
        raise where.error((scene.task, "case"), f"{error}{hint}") from None
    return scene.with_table(scene.task, dataclasses.replace(table, case=case))


def draw(scene: Scene, result: dict, kept: dict, path: str) -> None:
    from ..plots import convergence_plot

    convergence_plot(result, path)


TASK = Task(
    name="diffusion",
    spec=DiffusionSpec,
    plan=plan_diffusion,
    table=report.format_table,
    reads_adaptation=True,
    plot="error and ‖∇*1‖ against h with fitted slopes",
    draw=draw,
    complete=complete_case,
)
