"""The schema of a scene's tables: every key's default, type and range, declared once
on the dataclass field of its table (:func:`setting`)."""

from __future__ import annotations

import inspect
from dataclasses import dataclass, field

from ..options import loose_defaults

__all__ = ["Rule", "case_setting", "default_of", "setting", "stabilisation_setting"]


@dataclass(frozen=True)
class Rule:
    """The type and range of one key. ``kind``: int, float, bool, str, ints, floats, strs,
    point, points, output (a path or false; ``ints`` also takes one int); ``low``/``high``:
    bounds (strict when ``strict``); ``choices``: the allowed names; ``lower``: compared in
    lower case; ``nonempty``: a list needs an item."""

    kind: str
    doc: str
    low: float | None = None
    high: float | None = None
    strict: bool = False
    choices: tuple[str, ...] | None = None
    lower: bool = False
    nonempty: bool = True


def setting(default, kind: str, doc: str, **rule):
    """A schema field: the default and the :class:`Rule` of the key."""
    return field(default=default, metadata={"rule": Rule(kind, doc, **rule)})


def default_of(function, name: str):
    """The default of ``function``'s argument ``name`` (one source for the defaults): of
    its parameter ``name``, or of the field ``name`` of the default of one of its option
    groups (:mod:`compatcloud.options`: ``default_of(adapt, "tol")`` is
    ``Stopping().tol``); KeyError for a name it has neither of."""
    parameters = inspect.signature(function).parameters
    if name in parameters:
        return parameters[name].default
    return loose_defaults(function)[name]


def case_setting():
    """The ``case`` key of the tasks that solve the manufactured diffusion problem."""
    return setting(
        None,
        "str",
        "manufactured solution: a case name or a formula in x, y, z (default: talk "
        "in 2D, cube in 3D)",
    )


def stabilisation_setting():
    """The ``stabilisation`` key of the tasks that solve the diffusion problem."""
    return setting(
        None, "float", "pair stabilisation α (default: 1 for adapted, 0 otherwise)", low=0.0
    )
