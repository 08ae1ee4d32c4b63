"""The ``adaptation`` task: the nodes moved until ‖∇*1‖ ≤ tol at each resolution, ‖∇*1‖
before and after with their fitted orders (theory §7)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from ...motion.adapt import ADAPT_METHODS, adapt
from .. import report
from .. import study as studies
from ..schema import default_of, setting
from ..stages import Stage, adapt_arguments, adaptation_stage, cloud_stage
from .task import Task

if TYPE_CHECKING:
    from ..scene import Scene

__all__ = ["TASK", "AdaptationSpec", "plan_adaptation", "write_vtk"]


@dataclass(frozen=True)
class AdaptationSpec:
    """``[adaptation]``: moving the nodes until ‖∇*1‖ ≤ tol (theory §7;
    :func:`compatcloud.adapt`)."""

    tol: float = setting(default_of(adapt, "tol"), "float", "target ‖∇*1‖", low=0.0)
    method: str = setting(default_of(adapt, "method"), "str", "mover", choices=ADAPT_METHODS)
    max_iter: int = setting(default_of(adapt, "max_iter"), "int", "iteration cap", low=0)
    gamma: float = setting(default_of(adapt, "gamma"), "float", "rate γ", low=0.0, strict=True)
    dt: float | None = setting(None, "float", "first step", low=0.0, strict=True)
    alpha: float | None = setting(None, "float", "damping of 'damped'", low=0.0, strict=True)
    max_move: float = setting(
        default_of(adapt, "max_move"), "float", "cap per step, local spacings", low=0, strict=True
    )
    min_gap: float = setting(
        default_of(adapt, "min_gap"), "float", "distance to ∂Ω, in dx", low=0.0, strict=True
    )
    pair_gap: float = setting(
        default_of(adapt, "pair_gap"), "float", "distance between nodes, in dx", low=0, strict=True
    )
    patience: int = setting(
        default_of(adapt, "patience"), "int", "iterations without progress", low=1
    )
    reach: float | None = setting(
        default_of(adapt, "reach"), "float", "farthest a node moves from its start, in dx", low=0
    )


def plan_adaptation(scene: Scene):
    work = [cloud_stage(scene), adaptation_stage(scene, scene.operators.gradient)]
    work.append(Stage("fit", "fitted orders of ‖∇*1‖ before and after"))
    return studies.adaptation_study, adapt_arguments(scene, all_keys=True), len(scene.ns), work


def _draw(scene: Scene, result: dict, kept: dict, path: str) -> None:
    from ..plots import defect_clouds_plot

    defect_clouds_plot(kept["clouds"], path, **scene.operator_options())


def write_vtk(scene: Scene, result: dict, kept: dict):
    """The finest cloud before and after as a VTK series ``PREFIX.pvd`` (its time axis
    counts iterations: 0 and 1 when the cloud already met tol)."""
    from ...io import write_vtk_series

    prefix = scene.output_path("vtk")
    finest = max(result["runs"], key=lambda r: r["n"])
    times = [0.0, float(max(1, finest["iterations"]))]
    snapshots = [kept["clouds"]["before"], kept["clouds"]["after"]]
    options = {"name": prefix.name, **scene.operator_options()}
    return write_vtk_series(prefix.parent, snapshots, times, **options)


TASK = Task(
    name="adaptation",
    spec=AdaptationSpec,
    plan=plan_adaptation,
    table=report.format_defects,
    plot="the finest cloud before and after, coloured by |∇*_i 1|",
    draw=_draw,
    vtk="the finest cloud before and after",
    write_vtk=write_vtk,
    plot_from_positions=True,
)
