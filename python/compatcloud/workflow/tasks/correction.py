"""The ``correction`` task: the global least-norm correction at each resolution, ‖∇*1‖
before and after with their fitted orders (theory §6)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ...corrections.order1 import CONSTRAINTS
from ...solves.solvers import ORDER1_SOLVERS
from .. import report
from .. import study as studies
from ..schema import setting
from ..stages import Stage, cloud_stage, correction_stage, operator_stage
from .task import Task

if TYPE_CHECKING:
    from ..scene import Scene

__all__ = ["TASK", "CorrectionSpec", "plan_correction", "write_vtk"]


@dataclass(frozen=True)
class CorrectionSpec:
    """``[correction]``: the global least-norm correction (theory §6)."""

    constrain: str = setting("interior", "str", "constrained nodes", choices=CONSTRAINTS)
    solver: str = setting("auto", "str", "solver of the global system", choices=ORDER1_SOLVERS)


def plan_correction(scene: Scene):
    o = scene.operators
    constrain = scene.correction.constrain
    work = [cloud_stage(scene), operator_stage(o.gradient, o.volumes)]
    solver = scene.correction.solver
    work.append(correction_stage(constrain, solver))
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


def write_vtk(scene: Scene, result: dict, kept: dict):
    """The finest cloud with the corrected ∇^c*1 as ``defect_corrected``, a VTK series
    ``PREFIX.pvd`` (:func:`compatcloud.io.write_vtk_series` measures ∇*1 and V_i of the
    scene's operators on it)."""
    from ...io import write_vtk_series

    prefix = scene.output_path("vtk")
    fields = kept["fields"]
    corrected = {
        "defect_corrected": fields["defect_after"],
        "defect_corrected_norm": np.linalg.norm(fields["defect_after"], axis=1),
    }
    options = {"name": prefix.name, **scene.operator_options()}
    return write_vtk_series(prefix.parent, [fields["cloud"]], [0.0], [corrected], **options)


TASK = Task(
    name="correction",
    spec=CorrectionSpec,
    plan=plan_correction,
    table=report.format_defects,
    vtk="the finest cloud with ∇^c*1 as defect_corrected",
    write_vtk=write_vtk,
)
