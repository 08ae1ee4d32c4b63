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

from ..operators.nodal import NODE_MATRICES
from . import report
from .scene import Scene
from .stages import Stage, renormalised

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
:class:`~compatcloud.operators.nodal.Operators` (its ``timings`` keys)."""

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
        return {self.scene.task_record.gradient(self.scene)}


def _output_stages(scene: Scene) -> list[Stage]:
    task = scene.task_record
    from_positions = ("defect", *renormalised(task.gradient(scene)), "boundary")
    stages = []
    if scene.outputs.table:
        stages.append(Stage("table", "print the runs as a table"))
    if scene.outputs.json is not None:
        stages.append(Stage("json", f"write {scene.output_path('json')}"))
    if scene.outputs.plot is not None:
        builds = from_positions if task.plot_from_positions else ()
        what = task.plot + (" (∇*1 from positions)" if builds else "")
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
    if scene.outputs.vtk is not None and task.write_vtk is not None:  # (else its study writes)
        stages.append(
            Stage(
                "vtk",
                f"{task.vtk}: ∇*1, |∇*1|, V_i, Γ_i, boundary flags (∇*1 from positions) -> "
                f"{scene.output_path('vtk')}.pvd",
                ("neighbours", "volumes", *from_positions),
            )
        )
    return stages


def plan_scene(scene: Scene) -> Plan:
    """The :class:`Plan` of ``scene``: its study call and its stages."""
    call, arguments, jobs, work = scene.task_record.plan(scene)
    common = {"interior": scene.interior, "seed": scene.cloud.seed, "domain": scene.recipe()}
    if scene.task_record.operator_arguments:
        common.update(scene.operator_options())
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
    echo(scene.task_record.table(result))


def _write_json(scene: Scene, result: dict, kept: dict, echo) -> Path:
    path = _prepared(scene.output_path("json"), echo)
    with open(path, "w", encoding="utf-8") as out:
        json.dump(report.as_json_ready(result), out, indent=2)
    return path


def _write_plot(scene: Scene, result: dict, kept: dict, echo) -> str:
    path = str(_prepared(scene.output_path("plot"), echo))
    scene.task_record.draw(scene, result, kept, path)
    return path


def _write_cloud_plot(scene: Scene, result: dict, kept: dict, echo) -> str:
    path = str(_prepared(scene.output_path("cloud_plot"), echo))
    scene.task_record.draw_clouds(scene, kept, path)
    return path


def _write_vtk(scene: Scene, result: dict, kept: dict, echo):
    """The task's clouds and fields as a VTK series ``PREFIX.pvd`` (its ``write_vtk``)."""
    return scene.task_record.write_vtk(scene, result, kept)


_OUTPUTS = {
    "table": _write_table,
    "json": _write_json,
    "plot": _write_plot,
    "cloud_plot": _write_cloud_plot,
    "vtk": _write_vtk,
}
