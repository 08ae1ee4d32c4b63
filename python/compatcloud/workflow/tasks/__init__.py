"""The tasks a scene can do, one module each (its table, its plan, its outputs),
registered once in :data:`TASKS`."""

from __future__ import annotations

from . import adaptation, advection, correction, diffusion, tradeoff
from .task import Task

__all__ = ["TASKS", "Task"]

TASKS: dict[str, Task] = {
    module.TASK.name: module.TASK
    for module in (diffusion, correction, adaptation, advection, tradeoff)
}
"""The tasks by name, in the order the documentation lists them."""
