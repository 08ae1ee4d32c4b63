"""Option groups: the settings of :func:`compatcloud.adapt`, :func:`compatcloud.advect`
and :func:`compatcloud.workflow.study.diffusion_run` that belong together, each a small
frozen dataclass with defaults, checked when it is made (InputError naming the field).

A function takes each group as one keyword (``adapt(cloud, stop=Stopping(tol=0.5))``)
and, as before, each field of a group as a loose keyword of its own
(``adapt(cloud, tol=0.5)``: the same call, the same bits), through its ``**loose``
catch-all: :func:`gather` turns the loose keywords into the groups, refuses an unknown
keyword (naming it and listing the accepted ones) and a group given together with one
of its own fields as a loose keyword (naming both: no silent precedence).

The groups two functions share live here (:class:`Discretisation`, the operator of
:func:`~compatcloud.adapt` and :func:`~compatcloud.workflow.study.diffusion_run`); the
others beside their function (:class:`~compatcloud.motion.adapt.Stopping`,
:class:`~compatcloud.motion.adapt.AdaptSteps`, :class:`~compatcloud.motion.adapt.Gaps` in
:mod:`compatcloud.motion.adapt`; :class:`~compatcloud.motion.advect.AleVelocity`,
:class:`~compatcloud.motion.advect.AdvectSteps`, :class:`~compatcloud.motion.advect.Output` in
:mod:`compatcloud.motion.advect`).
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import numbers
from dataclasses import dataclass
from functools import cache

from .errors import InputError, check_choice, check_positive
from .operators.kernels import DEFAULT_KERNEL, check_kernel
from .operators.nodal import DEFAULT_HFAC, DEFAULT_MAX_CONDITION, VOLUMES, check_gradient

__all__ = [
    "Discretisation",
    "OptionGroup",
    "check_count",
    "check_non_negative",
    "check_optional_positive",
    "gather",
    "loose_defaults",
    "settle",
]


class OptionGroup:
    """The base of every option group (what :func:`gather` and
    :func:`compatcloud.workflow.schema.default_of` recognise in a signature)."""

    __slots__ = ()


def check_non_negative(value, argument: str) -> float:
    """``value`` as a finite float ≥ 0, or InputError naming ``argument``."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{argument} must be a number, got {value!r}", argument=argument) from None
    if not (math.isfinite(number) and number >= 0.0):
        raise InputError(f"{argument} must be finite and ≥ 0, got {value!r}", argument=argument)
    return number


def check_optional_positive(value, argument: str) -> float | None:
    """None, or ``value`` as a positive finite float (:func:`errors.check_positive`)."""
    return None if value is None else check_positive(value, argument)


def check_count(value, argument: str, low: int) -> int:
    """``value`` as an int ≥ ``low`` (an integral number, not a bool), or InputError."""
    whole = isinstance(value, numbers.Integral) and not isinstance(value, bool)
    if not whole and isinstance(value, numbers.Real) and not isinstance(value, bool):
        whole = float(value).is_integer()
    if not (whole and value >= low):
        raise InputError(f"{argument} must be an integer ≥ {low}, got {value!r}", argument=argument)
    return int(value)


@dataclass(frozen=True)
class Discretisation(OptionGroup):
    """The operator: what :func:`compatcloud.operators` takes (theory §2–§4).

    ``gradient``: the gradient family (:data:`~compatcloud.operators.nodal.GRADIENTS`; "r1",
    the renormalised SPH gradient, by default); ``kernel``: the kernel W
    (:data:`~compatcloud.operators.kernels.KERNELS`); ``hfac``: the smoothing length in spacings,
    h = hfac·dx (the support radius is 2h); ``volumes``: the nodal volumes V_i,
    "shepard" (V_i = 1/Σ_j W_ij) or "uniform" (the domain's measure / N);
    ``max_condition``: the largest condition number of a node's renormalisation matrix
    B_i (R1) or moment matrix (MLS) before the node is refused as degenerate.
    """

    gradient: str = "r1"
    kernel: str = DEFAULT_KERNEL
    hfac: float = DEFAULT_HFAC
    volumes: str = "shepard"
    max_condition: float = DEFAULT_MAX_CONDITION

    def __post_init__(self) -> None:
        check_gradient(self.gradient)
        check_kernel(self.kernel)
        settle(self, hfac=check_positive(self.hfac, "hfac"))
        check_choice(self.volumes, VOLUMES, "volumes")
        settle(self, max_condition=check_positive(self.max_condition, "max_condition"))


def settle(group: OptionGroup, **checked) -> None:
    """Stores the checked values of fields of the frozen ``group`` (in its
    ``__post_init__``): a group holds floats and ints, whatever numbers it was given."""
    for name, value in checked.items():
        object.__setattr__(group, name, value)


@cache
def _signature(function) -> tuple[dict[str, OptionGroup], dict[str, str], tuple[str, ...]]:
    """(group parameter → its default, loose keyword → its group parameter, the other
    named parameters) of ``function``: its groups are the parameters whose default is an
    option group, its loose keywords their fields."""
    parameters = inspect.signature(function).parameters
    groups = {
        name: p.default for name, p in parameters.items() if isinstance(p.default, OptionGroup)
    }
    fields = {f.name: name for name, group in groups.items() for f in dataclasses.fields(group)}
    named = tuple(
        name for name, p in parameters.items() if p.kind is not inspect.Parameter.VAR_KEYWORD
    )
    return groups, fields, named


def loose_defaults(function) -> dict[str, object]:
    """The loose keywords of ``function`` → their defaults (the fields of the defaults of
    its group parameters)."""
    groups, fields, _ = _signature(function)
    return {key: getattr(groups[group], key) for key, group in fields.items()}


def gather(function, loose: dict, **given: OptionGroup) -> list[OptionGroup]:
    """The option groups of a call of ``function`` (one per keyword of ``given``, in its
    order): each group as given, or its default with the fields given as ``loose``
    keywords replaced (``dataclasses.replace``: checked as the group is). InputError for
    a loose keyword that is no field of a group of ``function`` (naming it, listing what
    ``function`` takes), for a group given together with one of its fields as a loose
    keyword (naming both), and for a group of the wrong type."""
    groups, fields, named = _signature(function)
    title = f"{function.__name__}()"
    for key in loose:
        if key not in fields:
            raise InputError(
                f"{title} got an unknown keyword {key!r}; it takes {', '.join(named)} and "
                f"the loose keywords {', '.join(fields)}",
                argument=key,
            )
    out = []
    for name, value in given.items():
        default = groups[name]
        mine = {key: v for key, v in loose.items() if fields[key] == name}
        cls = type(default)
        if value is default:
            value = dataclasses.replace(default, **mine) if mine else default
        elif not isinstance(value, cls):
            raise InputError(f"{name} must be a {cls.__name__}, got {value!r}", argument=name)
        elif mine:
            keys = ", ".join(f"{key}=" for key in mine)
            raise InputError(
                f"{title} got both {name}= and {keys}, a field of it: give {name}="
                f"{cls.__name__}({', '.join(f'{key}=...' for key in mine)}) or the loose "
                "keyword, not both",
                argument=next(iter(mine)),
            )
        out.append(value)
    return out
