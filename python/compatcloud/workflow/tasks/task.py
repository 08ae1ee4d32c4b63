"""What a task is: one record per task (:data:`compatcloud.workflow.tasks.TASKS`) that
the scene reader, the planner and the runner read, so that a task is one module."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["Task"]


@dataclass(frozen=True)
class Task:
    """A task of a scene (``task = "<name>"``) and everything about it:

    * ``spec``: the dataclass of its table ``[<name>]`` (its keys, defaults and rules:
      :func:`compatcloud.workflow.schema.setting`);
    * ``plan(scene)``: (the study function, its arguments, the number of runs, the work
      stages): what :func:`compatcloud.workflow.runner.plan_scene` plans;
    * ``table(result)``: the text ``outputs.table`` prints;
    * ``reads_adaptation``: its ``adapted`` method reads ``[adaptation]``;
    * ``plot`` and ``draw(scene, result, kept, path)``: what ``outputs.plot`` draws, and
      drawing it (None: the task has no plot); ``plot_from_positions``: the plot
      measures ∇*1 from the clouds' positions;
    * ``vtk`` and ``write_vtk(scene, result, kept)``: what ``outputs.vtk`` writes (None:
      no VTK output), and writing it after the study (None: its study writes it);
    * ``draw_clouds(scene, kept, path)``: ``outputs.cloud_plot`` (None: not offered);
    * ``check(scene, where)``: SceneError (``where.error``) for keys that do not go with
      the task, before anything is read; ``complete(scene, where)``: the scene with the
      defaults that depend on its domain filled in;
    * ``residual(scene)``: the gradient whose dual the task measures (None: the scene's
      ``operators.gradient``); ``operator_arguments``: its study takes the scene's
      gradient, kernel, hfac and volumes.
    """

    name: str
    spec: type
    plan: Callable
    table: Callable
    reads_adaptation: bool = False
    plot: str | None = None
    draw: Callable | None = None
    vtk: str | None = None
    write_vtk: Callable | None = None
    draw_clouds: Callable | None = None
    check: Callable | None = None
    complete: Callable | None = None
    residual: Callable | None = None
    operator_arguments: bool = True
    plot_from_positions: bool = False

    def gradient(self, scene) -> str:
        """The gradient whose dual the task's runs measure."""
        return self.residual(scene) if self.residual else scene.operators.gradient

    def tables(self) -> tuple[str, ...]:
        """The parameter tables the task reads: its own, and ``adaptation`` when its
        ``adapted`` method does."""
        return (self.name, "adaptation") if self.reads_adaptation else (self.name,)
