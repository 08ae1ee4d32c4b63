"""Timing helpers shared by the benchmark scripts of this folder."""

from __future__ import annotations

import json
import subprocess
import sys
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


def best_of_alternating(
    functions: list[Callable[[], T]], repeat: int
) -> tuple[list[float], list[list[float]], list[T]]:
    """``repeat`` rounds, each calling every function of ``functions`` once in turn, so
    that all of them meet the same phases of a noisy host: the best wall-clock time (s)
    of each, all the times (one list per function, round by round) and the value of each
    function's last call."""
    times: list[list[float]] = [[] for _ in functions]
    values: list = [None] * len(functions)
    for _ in range(repeat):
        for k, function in enumerate(functions):
            start = time.perf_counter()
            values[k] = function()
            times[k].append(time.perf_counter() - start)
    return [min(t) for t in times], times, values


def in_fresh_process(script: str, arguments: list[str], timeout: float) -> dict:
    """``python -c script *arguments`` in a fresh interpreter (so that its peak memory is
    its own): the dict of its last line of JSON, or ``{"failed": reason}`` (the last line
    of its error output, or the timeout)."""
    try:
        done = subprocess.run(
            [sys.executable, "-c", script, *arguments],
            capture_output=True,
            text=True,
            timeout=timeout,
            check=False,
        )
    except subprocess.TimeoutExpired:
        return {"failed": f"longer than {timeout:g} s"}
    if done.returncode != 0:
        lines = done.stderr.strip().splitlines()
        return {"failed": lines[-1] if lines else f"exit status {done.returncode}"}
    return json.loads(done.stdout.strip().splitlines()[-1])
