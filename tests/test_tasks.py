"""The task registry: every task of :data:`compatcloud.workflow.tasks.TASKS` is whole —
its table is a scene section, its scene plans and runs at a small size and prints its
table, its outputs are offered exactly where it has them — and a scene refuses the
outputs its task does not have, naming the key."""

from __future__ import annotations

import dataclasses

import pytest

from compatcloud.errors import SceneError
from compatcloud.workflow.runner import plan_scene, run_plan
from compatcloud.workflow.scene import SECTIONS, TASKS, scene_from_dict
from compatcloud.workflow.tasks import TASKS as REGISTRY

SMALL = {
    "diffusion": {"diffusion": {"methods": ["uncorrected", "corrected"]}},
    "correction": {},
    "adaptation": {"adaptation": {"tol": 3.0, "max_iter": 20}},
    "advection": {"advection": {"t_end": 0.05, "gammas": [0.0, 0.01], "scaled": []}},
    "tradeoff": {"tradeoff": {"methods": ["uncorrected", "adapted"], "tolerances": [3.0]}},
}
"""A small scene of each task (on the unit square at n = 10, 12)."""


def _scene(name: str, **outputs):
    data = {"task": name, "cloud": {"n": [10, 12], "seed": 0}, **SMALL[name]}
    data["outputs"] = {"table": True, **outputs}
    return scene_from_dict(data)


def test_every_task_is_registered_once_with_its_table():
    assert TASKS == tuple(REGISTRY) == tuple(SMALL)
    for name, task in REGISTRY.items():
        assert task.name == name and SECTIONS[name] is task.spec
        assert dataclasses.is_dataclass(task.spec)
        assert (task.plot is None) == (task.draw is None)
        assert task.write_vtk is None or task.vtk is not None


@pytest.mark.parametrize("name", list(REGISTRY))
def test_every_task_plans_runs_and_prints_its_table(name):
    scene = _scene(name)
    plan = plan_scene(scene)
    assert plan.describe().startswith(f"scene: {name}")
    printed = []
    result = run_plan(plan, progress=False, echo=printed.append)
    assert len(result["runs"]) == plan.jobs and not result["failures"]
    assert printed and printed[0] == REGISTRY[name].table(result)


@pytest.mark.parametrize("name", list(REGISTRY))
def test_a_scene_refuses_the_outputs_its_task_does_not_have(name, tmp_path):
    task = REGISTRY[name]
    for key, offered in (("plot", task.plot), ("vtk", task.vtk), ("cloud_plot", task.draw_clouds)):
        value = "out.png" if key != "vtk" else "out"
        if offered is None:
            with pytest.raises(SceneError) as error:
                _scene(name, **{key: str(tmp_path / value)})
            assert f"outputs.{key}" in str(error.value)
        else:
            _scene(name, **{key: str(tmp_path / value)})
