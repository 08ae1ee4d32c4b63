"""Exceptions raised by compatcloud.

Bad input raises :class:`InputError` (a :class:`ValueError`) whose message names the
argument and, where it applies, the node (:class:`SceneError` for scene files: the key
and the line); numerical failures raise :class:`ConvergenceError` (a
:class:`RuntimeError`), a sweep whose every run failed :class:`SweepError`. The Rust core
maps its own errors onto these classes, so no panic or silent NaN crosses into Python.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class CompatCloudError(Exception):
    """Base class of every error raised by compatcloud."""


class InputError(CompatCloudError, ValueError):
    """Bad input: a wrong shape, a non-finite value, an unknown name, a value out of range.

    ``argument`` names the offending argument (or ``None``); ``node`` is the index of the
    offending node when one node is to blame.
    """

    def __init__(self, message: str, *, argument: str | None = None, node: int | None = None):
        super().__init__(message)
        self.argument = argument
        self.node = node


class DegenerateNodesError(InputError):
    """Nodes where an operator cannot be built: too few neighbours, or a singular or
    badly conditioned renormalisation (R1 ``B_i``) or moment (MLS) matrix.

    ``nodes`` holds the indices of every offending node, in increasing order.
    """

    def __init__(self, message: str, *, nodes: Sequence[int], argument: str | None = None):
        nodes = [int(i) for i in nodes]
        super().__init__(message, argument=argument, node=nodes[0] if nodes else None)
        self.nodes = nodes

    def __reduce__(self):
        # pickle (multiprocessing, Dask) calls cls(*args) then restores __dict__: nodes is
        # keyword-only, so it has to be passed explicitly
        return _rebuild, (type(self), self.args[0], {"nodes": self.nodes}, self.__dict__)


class ConvergenceError(CompatCloudError, RuntimeError):
    """An iterative computation stopped before reaching its tolerance.

    ``residual`` is the relative residual reached.
    """

    def __init__(self, message: str, *, residual: float | None = None):
        super().__init__(message)
        self.residual = residual


class SceneError(InputError):
    """A scene file (or an override of it) that cannot be run: a syntax error, an unknown
    key, a wrong type, a value out of range, a setting the scene's task does not use.

    ``key`` is the dotted key (``"cloud.n"``), ``source`` the file (or ``"--set"``) and
    ``line`` the 1-based line of the key in that file, when known.
    """

    def __init__(self, message: str, *, key: str | None, source: str | None, line: int | None):
        where = source or "scene"
        if line is not None:
            where += f", line {line}"
        super().__init__(f"{where}: {key + ': ' if key else ''}{message}", argument=key)
        self.key = key
        self.source = source
        self.line = line


class SweepError(CompatCloudError, RuntimeError):
    """Every run of a sweep failed (:func:`compatcloud.workflow.sweep.run_sweep`).

    ``failures`` holds one dict per run: its parameters, the error and where it ran.
    """

    def __init__(self, message: str, *, failures: Sequence[dict] = ()):
        super().__init__(message)
        self.failures = list(failures)


def _rebuild(cls, message: str, required: dict, state: dict) -> Exception:
    """Unpickles an error whose constructor has required keyword arguments."""
    error = cls(message, **required)
    error.__dict__.update(state)
    return error


def check_choice(value, choices, argument: str, *, what: str | None = None, also: str = ""):
    """``value`` if it is one of ``choices``, else an InputError naming ``argument``:
    "unknown WHAT 'value'; expected one of a, b, c" (WHAT: the argument's name unless
    given; ``also``: what else is accepted, e.g. " or an array of N volumes")."""
    try:
        known = value in choices
    except TypeError:  # an unhashable value is not a name
        known = False
    if known:
        return value
    listed = ", ".join(map(str, choices))
    raise InputError(
        f"unknown {what or argument} {value!r}; expected one of {listed}{also}", argument=argument
    )


def float_array(value, argument: str) -> np.ndarray:
    """``value`` as a new float64 array, or InputError naming ``argument``."""
    try:
        return np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(
            f"{argument} must be an array of numbers, got {value!r}", argument=argument
        ) from None


def check_positive(value, argument: str) -> float:
    """``value`` as a positive finite float."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{argument} must be a number, got {value!r}", argument=argument) from None
    if not np.isfinite(number) or number <= 0.0:
        raise InputError(
            f"{argument} must be positive and finite, got {value!r}", argument=argument
        )
    return number
