"""Timing helper shared by the benchmark scripts of this folder."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def best_of(function: Callable[[], T], repeat: int) -> tuple[float, T]:
    """The best wall-clock time (s) of ``repeat`` calls of ``function``, and the value of
    the last call."""
    best, value = float("inf"), None
    for _ in range(repeat):
        start = time.perf_counter()
        value = function()
        best = min(best, time.perf_counter() - start)
    return best, value
