"""Timing helpers shared by the benchmark scripts of this folder.

Two things a sceptical reader asks of a side-by-side time, and where they are answered:

- the two sides meet the same phases of a noisy, shared host: :func:`best_of_alternating`
  calls the project and its baseline in turn, round by round, and reports the minimum
  and the median of each side's rounds;
- the two sides run on the same number of threads: the core's rayon pool is sized by
  ``RAYON_NUM_THREADS`` at its first parallel call and cannot be resized in a process,
  so :func:`for_each_thread_count` runs the script once per thread count in a fresh
  interpreter (:func:`thread_environment`: rayon, OpenMP and BLAS limited alike) and
  gathers the rows each run writes as JSON.

Rows are dicts (see :func:`row`) printed by :func:`print_rows`: each says its threads,
its exact call and output, and min and median of its rounds; a baseline row names the
project row it is compared with (``against``) and carries the ratio of both statistics.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

T = TypeVar("T")

THREAD_VARIABLES = (
    "RAYON_NUM_THREADS",
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
)
"""What sizes the thread pools: the core's (rayon), PySPH's (OpenMP) and BLAS's."""


def best_of(function: Callable[[], T], repeat: int) -> tuple[float, T]:
    """The best wall-clock time (s) of ``repeat`` calls of ``function``, and the value of
    the last call."""
    best, value = float("inf"), None
    for _ in range(repeat):
        start = time.perf_counter()
        value = function()
        best = min(best, time.perf_counter() - start)
    return best, value


@dataclass
class Rounds:
    """The wall-clock times of alternating rounds: ``times[k]`` holds function k's time of
    every round (in order), ``values[k]`` the value of its last call."""

    times: list[list[float]]
    values: list[Any] = field(default_factory=list)

    @property
    def mins(self) -> list[float]:
        """The best time of each function."""
        return [min(t) for t in self.times]

    @property
    def medians(self) -> list[float]:
        """The median time of each function (the mean of the middle two for an even
        number of rounds)."""
        return [statistics.median(t) for t in self.times]


def best_of_alternating(
    functions: Sequence[Callable[..., Any]],
    repeat: int,
    setups: Sequence[Callable[[], Any] | None] | None = None,
    collect: bool = True,
    keep_values: bool = True,
) -> Rounds:
    """``repeat`` rounds, each calling every function of ``functions`` once in turn, so
    that all of them meet the same phases of a noisy host: every time of every round and
    the value of each function's last call (:class:`Rounds`: ``mins``, ``medians``).

    ``setups[k]``, when given and not None, is called untimed before each call of
    function k, which then receives its value (a fresh input the function consumes);
    ``collect``: a garbage collection before each timed call, untimed; ``keep_values``
    False: each value is dropped once timed (``values`` stays all None), which bounds
    the memory of large outputs.
    """
    if repeat < 1:
        raise ValueError(f"repeat must be at least 1, got {repeat}")
    setups = list(setups) if setups is not None else [None] * len(functions)
    if len(setups) != len(functions):
        raise ValueError(f"{len(setups)} setups for {len(functions)} functions")
    times: list[list[float]] = [[] for _ in functions]
    values: list[Any] = [None] * len(functions)
    for _ in range(repeat):
        for k, function in enumerate(functions):
            arguments = () if setups[k] is None else (setups[k](),)
            values[k] = None  # the previous value's memory is freed before the call
            if collect:
                gc.collect()
            start = time.perf_counter()
            value = function(*arguments)
            times[k].append(time.perf_counter() - start)
            if keep_values:
                values[k] = value
            del value
    return Rounds(times, values)


# ---------------------------------------------------------------------------- threads


def usable_cpus() -> int:
    """The CPUs this process may run on (what rayon and OpenMP use when unset)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def parse_threads(spec: str) -> list[int | None]:
    """``"all,1"`` → ``[None, 1]``: the thread counts of a ``--threads`` option (None: all
    usable CPUs)."""
    counts: list[int | None] = []
    for item in (s.strip() for s in spec.split(",")):
        if item == "all":
            counts.append(None)
        elif item.isdigit() and int(item) >= 1:
            counts.append(int(item))
        else:
            raise ValueError(f"thread counts are 'all' or positive integers, got {item!r}")
    if not counts:
        raise ValueError("no thread count given")
    return counts


def thread_environment(threads: int | None, base: dict[str, str] | None = None) -> dict:
    """``base`` (default os.environ) with the thread pools sized for ``threads``: an
    integer sets every THREAD_VARIABLES to it; None (all) sets rayon and OpenMP to the
    usable CPUs and leaves BLAS's own default (all CPUs, unless the environment says
    otherwise)."""
    env = dict(os.environ if base is None else base)
    if threads is None:
        env["RAYON_NUM_THREADS"] = env["OMP_NUM_THREADS"] = str(usable_cpus())
    else:
        for name in THREAD_VARIABLES:
            env[name] = str(threads)
    return env


def has_threads(threads: int | None, env: dict[str, str] | None = None) -> bool:
    """Whether ``env`` (default os.environ) already is :func:`thread_environment`'s for
    ``threads``."""
    env = dict(os.environ if env is None else env)
    wanted = thread_environment(threads, env)
    return all(env.get(name) == wanted.get(name) for name in THREAD_VARIABLES)


def threads_here() -> dict[str, int]:
    """The thread counts of this process's pools: ``rayon`` (the core), ``omp`` (PySPH),
    ``blas`` (threadpoolctl's report when it is installed, else the environment)."""
    usable = usable_cpus()

    def count(name: str) -> int:
        value = os.environ.get(name, "")
        return int(value) if value.isdigit() else usable

    blas = count("OPENBLAS_NUM_THREADS")
    try:
        from threadpoolctl import threadpool_info

        reported = [p["num_threads"] for p in threadpool_info() if p.get("user_api") == "blas"]
        if reported:
            blas = max(reported)
    except ImportError:
        pass
    return {"rayon": count("RAYON_NUM_THREADS"), "omp": count("OMP_NUM_THREADS"), "blas": blas}


def for_each_thread_count(
    spec: str, run: Callable[[], list[dict]], json_path: str | None, timeout: float | None = None
) -> list[dict]:
    """The rows of ``run`` for every thread count of ``spec`` (see parse_threads).

    When ``spec`` is one count that this process already has, ``run`` runs here (and its
    rows are written to ``json_path`` when given: this is how a child reports). Otherwise
    this script (``sys.argv``) runs again in a fresh interpreter per count, with
    ``--threads COUNT --json FILE`` appended and :func:`thread_environment`'s variables,
    its output shown as it goes; a child that fails gives one row saying so.
    """
    counts = parse_threads(spec)
    if len(counts) == 1 and has_threads(counts[0]):
        pool = "all" if counts[0] is None else str(counts[0])
        rows = [{**r, "pool": pool} for r in run()]
        if json_path:
            with open(json_path, "w") as stream:
                json.dump(rows, stream)
        return rows
    rows: list[dict] = []
    for threads in counts:
        label = "all" if threads is None else str(threads)
        print(f"\n## threads: {label} (a fresh interpreter)", flush=True)
        with tempfile.TemporaryDirectory() as folder:
            path = os.path.join(folder, "rows.json")
            command = [sys.executable, *sys.argv, "--threads", label, "--json", path]
            try:
                done = subprocess.run(
                    command, env=thread_environment(threads), timeout=timeout, check=False
                )
                failed = "" if done.returncode == 0 else f"exit status {done.returncode}"
            except subprocess.TimeoutExpired:
                failed = f"longer than {timeout:g} s"
            if not failed and os.path.exists(path):
                with open(path) as stream:
                    rows += json.load(stream)
            else:
                failed = failed or "no rows written"
                rows.append(
                    {**row("threads " + label, label, "-", "-", None, note=failed), "pool": label}
                )
    return rows


def add_repeat_option(parser: argparse.ArgumentParser, default: int) -> None:
    """``--repeat``: the alternating rounds, at least one."""
    parser.add_argument("--repeat", type=_rounds, default=default, help="alternating rounds")


def _rounds(text: str) -> int:
    count = int(text)
    if count < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {count}")
    return count


def add_thread_options(parser: argparse.ArgumentParser, default: str = "all,1") -> None:
    """``--threads`` (the counts :func:`for_each_thread_count` runs) and the hidden
    ``--json`` through which a child interpreter reports its rows."""
    parser.add_argument(
        "--threads",
        default=default,
        help="comma-separated thread counts ('all' or integers), each run in a fresh "
        f"interpreter with rayon, OpenMP and BLAS sized alike (default {default})",
    )
    parser.add_argument("--json", default=None, help=argparse.SUPPRESS)  # a child's rows


def rows_per_thread_count(
    parser: argparse.ArgumentParser, args: argparse.Namespace, run: Callable[[], list[dict]]
) -> list[dict] | None:
    """The rows of ``run`` for every count of ``args.threads`` (a bad count is the
    parser's error), or None in a child interpreter, whose rows go to ``args.json``."""
    try:
        parse_threads(args.threads)
    except ValueError as error:
        parser.error(str(error))
    rows = for_each_thread_count(args.threads, run, args.json)
    return None if args.json else rows


# ------------------------------------------------------------------------------- rows


def row(
    case: str,
    threads: str,
    call: str,
    output: str,
    rounds: list[float] | None,
    against: str | None = None,
    note: str = "",
) -> dict:
    """One line of a table: ``case``, the ``threads`` it ran on, its exact ``call`` and
    ``output``, the times of its rounds (None: not timed; ``note`` says why);
    ``against``: for a baseline, the call of the project row it is compared with."""
    timed = bool(rounds)
    return {
        "case": case,
        "threads": threads,
        "call": call,
        "output": output,
        "min": min(rounds) if timed else None,
        "median": statistics.median(rounds) if timed else None,
        "rounds": len(rounds) if timed else 0,
        "against": against,
        "note": note,
    }


def ratios(rows: list[dict]) -> list[dict]:
    """``rows`` with, on each baseline row, ``ratio_min`` and ``ratio_median``: its time
    over that of the project row named by its ``against`` in the same case and the same
    run (``pool``: the run's thread count) (> 1: the project is faster)."""
    out = []
    for r in rows:
        r = dict(r)
        r["ratio_min"] = r["ratio_median"] = None
        if r.get("against") and r["min"] is not None:
            mates = [
                m
                for m in rows
                if m["case"] == r["case"]
                and m["call"] == r["against"]
                and m.get("pool") == r.get("pool")
                and m["min"] is not None
            ]
            if mates:
                r["ratio_min"] = r["min"] / mates[0]["min"]
                r["ratio_median"] = r["median"] / mates[0]["median"]
        out.append(r)
    return out


def _seconds(value: float | None) -> str:
    if value is None:
        return "–"
    return f"{value:.3f}" if value < 10 else f"{value:.1f}"


def print_rows(rows: list[dict]) -> None:
    """The rows as a Markdown table, each case's runs together: case, the run's thread
    count (``run``), the row's own threads, call, output, min and median seconds,
    rounds, and for a baseline the ratio (its min / the project's min, and the same for
    the medians) and the project call it is compared with."""
    print()
    print(
        "| case | run | threads | call | output | min s | median s | rounds | "
        "× (min / median) | against | note |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    cases = list(dict.fromkeys(r["case"] for r in rows))  # each case's runs side by side
    for r in sorted(ratios(rows), key=lambda r: cases.index(r["case"])):
        ratio = (
            f"{r['ratio_min']:.2f}× / {r['ratio_median']:.2f}×"
            if r["ratio_min"] is not None
            else ""
        )
        print(
            f"| {r['case']} | {r.get('pool', '')} | {r['threads']} | `{r['call']}` | "
            f"{r['output']} | "
            f"{_seconds(r['min'])} | {_seconds(r['median'])} | {r['rounds']} | {ratio} | "
            f"{'`' + r['against'] + '`' if r.get('against') else ''} | {r['note']} |",
            flush=True,
        )


# ---------------------------------------------------------------------- fresh process


def in_fresh_process(
    script: str, arguments: list[str], timeout: float, env: dict[str, str] | None = None
) -> dict:
    """``python -c script *arguments`` in a fresh interpreter (so that its peak memory and
    its thread pools are its own; ``env``: its environment, default this one's): the dict
    of its last line of JSON, or ``{"failed": reason}`` (the last line of its error
    output, or the timeout)."""
    try:
        done = subprocess.run(
            [sys.executable, "-c", script, *arguments],
            capture_output=True,
            text=True,
            timeout=timeout,
            check=False,
            env=env,
        )
    except subprocess.TimeoutExpired:
        return {"failed": f"longer than {timeout:g} s"}
    if done.returncode != 0:
        lines = done.stderr.strip().splitlines()
        return {"failed": lines[-1] if lines else f"exit status {done.returncode}"}
    return json.loads(done.stdout.strip().splitlines()[-1])
