"""The ``tradeoff`` task: the sweep method × n × adaptation tolerance, the errors
against the wall time, the Pareto front and the verdict."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from ...solves.solvers import SOLVERS
from .. import report
from .. import study as studies
from ..schema import case_setting, setting, stabilisation_setting
from ..stages import Stage, adapt_arguments, diffusion_work
from ..study import DEFAULT_TOLERANCES, METHODS
from .diffusion import complete_case
from .task import Task

if TYPE_CHECKING:
    from ..scene import Scene

__all__ = ["TASK", "TradeoffSpec", "plan_tradeoff"]


@dataclass(frozen=True)
class TradeoffSpec:
    """``[tradeoff]``: the sweep method × n × adaptation tolerance."""

    methods: tuple = setting(METHODS, "strs", "methods", choices=METHODS)
    tolerances: tuple = setting(DEFAULT_TOLERANCES, "floats", "adaptation tolerances", low=0)
    solver: str = setting("auto", "str", "linear solver", choices=SOLVERS)
    case: str | None = case_setting()
    stabilisation: float | None = stabilisation_setting()


def plan_tradeoff(scene: Scene):
    t = scene.tradeoff
    arguments = {
        "methods": list(t.methods),
        "tolerances": list(t.tolerances),
        "solver": t.solver,
        "case": t.case,
        "stabilisation": t.stabilisation,
        **adapt_arguments(scene),
    }
    arguments.pop("tol", None)
    work = diffusion_work(scene, t.methods, t.solver, t.stabilisation, adapt_target="tol")
    work.append(Stage("front", "Pareto front (error, seconds), verdict, fitted orders"))
    labels = sum(len(t.tolerances) if m == "adapted" else 1 for m in t.methods)
    return studies.tradeoff_study, arguments, labels * len(scene.ns), work


def _table(result: dict) -> str:
    return report.format_table(result) + "\n" + report.format_verdict(result)


def _check(scene: Scene, where) -> None:
    if "adaptation.tol" in scene.given:
        raise where.error(("adaptation", "tol"), "a trade-off sweeps tradeoff.tolerances")


def _draw(scene: Scene, result: dict, kept: dict, path: str) -> None:
    from ..plots import tradeoff_plot

    tradeoff_plot(result, path)


TASK = Task(
    name="tradeoff",
    spec=TradeoffSpec,
    plan=plan_tradeoff,
    table=_table,
    reads_adaptation=True,
    plot="error against wall time with the Pareto front",
    draw=_draw,
    check=_check,
    complete=complete_case,
)
