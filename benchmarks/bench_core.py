"""Benchmark of the Rust core against the NumPy/SciPy reference, side by side in one process.

Cases (N points, h = 1.3 dx, dx = N^(−1/d), support radius 2h):

(a) neighbour search on uniform random points in the unit square and the unit cube:
    ``scipy.spatial.cKDTree`` build + ``query_pairs(2h, output_type="ndarray")`` (and the
    full directed CSR of ``compatcloud.reference.pairs``) against
    ``compatcloud._core.neighbours``; and, when ``pysph`` imports (the optional ``bench``
    extra), PySPH's OpenMP ``LinkedListNNPS``: its build alone (binning, no lists), then
    build + ``NeighborCache.find_all_neighbors()`` (every particle's directed neighbour
    list, self included, stored per thread, not joined into one CSR), on the points in
    input order and after PySPH's own spatial reordering (reorder + re-bin timed). Both
    list variants are checked against scipy's pair set; the like-for-like Rust row is
    ``sort=False`` (directed CSR, rows unordered within). The ParticleArray copy of the
    coordinates is set-up, untimed (see ``pysph_baseline.py``); a PySPH variant slower
    than 5 s (input order at 10^6 in 3D: cache misses) is timed by its checked run alone;
(b) the R1 defect ∇*1 with Shepard volumes from positions on a 2D jittered unit-square
    cloud: ``reference.defect_r1_from_positions`` against
    ``compatcloud._core.defect_from_positions(..., gradient="r1", volumes="shepard")``;
(c) the same for the SPH residual (gradient="sph").

Each Rust result is checked against the reference before its time counts; every Rust
measurement is skipped, with a message, when ``compatcloud._core`` (or the function) is
missing. After the checks, every variant of a case runs once per round, in turn, for
``--repeat`` rounds (timing.best_of_alternating); each row gives its threads, its exact
call and output, and the min and median of its rounds, and each baseline row its ratio
(min and median) to the compatcloud row it is compared with: query_pairs and
reference.pairs against the sorted CSR (reference.pairs produces the same output),
PySPH's lists against ``sort=False``.

Threads: the core's rayon pool is sized once per process, so every thread count of
``--threads`` (default ``all,1``) runs in a fresh interpreter with RAYON_NUM_THREADS,
OMP_NUM_THREADS (PySPH) and OPENBLAS_NUM_THREADS set to it (``all``: the usable CPUs
for rayon and OpenMP). cKDTree's ``query_pairs`` and the NumPy references run on one
thread in both.

Run (after `pip install .`):  python benchmarks/bench_core.py --n 1000000 --repeat 5
"""

from __future__ import annotations

import argparse
import datetime
import gc
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pysph_baseline  # the optional PySPH baseline (this folder); imports without pysph
import scipy
from scipy.spatial import cKDTree
from timing import (
    add_repeat_option,
    add_thread_options,
    best_of_alternating,
    print_rows,
    row,
    rows_per_thread_count,
    threads_here,
)

from compatcloud import reference

HFAC = 1.3
PAIR_TOLERANCE = 1e-12  # pairs this close to the radius may differ between implementations
DEFECT_TOLERANCE = 1e-10  # relative to the max norm


def load_core() -> tuple[ModuleType | None, str]:
    """The Rust extension module, or None and the reason it is missing."""
    try:
        from compatcloud import _core
    except ImportError as error:
        return None, f"compatcloud._core is not importable ({error}); Rust measurements skipped"
    return _core, ""


def core_function(core: ModuleType | None, name: str) -> Callable[..., Any] | None:
    """``core.name`` or None (with a message) when the extension or the function is missing."""
    if core is None:
        return None
    function = getattr(core, name, None)
    if function is None:
        print(f"  compatcloud._core has no {name}(): skipped")
    return function


def machine_info() -> str:
    """Date, CPU, cores and library versions, one per line."""
    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    threads = os.environ.get("RAYON_NUM_THREADS", "unset")
    pools = threads_here()
    return "\n".join(
        [
            f"date      {datetime.datetime.now().isoformat(timespec='seconds')}",
            f"machine   {platform.platform()}; {cpu}",
            f"cpus      os.cpu_count() = {os.cpu_count()}, usable = {usable}, "
            f"RAYON_NUM_THREADS = {threads}; threads: rayon {pools['rayon']}, OpenMP "
            f"{pools['omp']}, BLAS {pools['blas']}",
            f"python    {platform.python_version()}, numpy {np.__version__}, "
            f"scipy {scipy.__version__}",
        ]
    )


# ---------------------------------------------------------------------- (a) neighbours


def scipy_half_pairs(points: np.ndarray, radius: float) -> np.ndarray:
    """cKDTree build + query_pairs(radius): the (m, 2) pairs i < j with |x_i − x_j| <= radius."""
    return cKDTree(points).query_pairs(radius, output_type="ndarray")


def _pair_keys_off_radius(
    points: np.ndarray, i: np.ndarray, j: np.ndarray, radius: float
) -> np.ndarray:
    """Sorted keys i·N + j of the pairs whose distance is not within PAIR_TOLERANCE of radius."""
    d = np.sqrt(np.sum((points[i] - points[j]) ** 2, axis=1))
    keep = np.abs(d - radius) > PAIR_TOLERANCE
    keys = i[keep].astype(np.int64) * len(points) + j[keep]
    keys.sort()
    return keys


def check_neighbours(
    points: np.ndarray,
    radius: float,
    half: np.ndarray,
    csr: tuple[np.ndarray, np.ndarray],
    sorted_rows: bool = True,
) -> str:
    """'' when the Rust CSR is the directed pair set of ``half`` plus self pairs, rows sorted
    when ``sorted_rows`` (pairs within PAIR_TOLERANCE of the radius ignored); otherwise what
    is wrong."""
    offsets, indices = csr
    n = len(points)
    offsets = np.asarray(offsets)
    if offsets.shape != (n + 1,) or offsets[0] != 0 or offsets[-1] != len(indices):
        return f"bad offsets: shape {offsets.shape}, first {offsets[:1]}, last {offsets[-1:]}"
    rows = np.repeat(np.arange(n, dtype=np.int64), np.diff(offsets.astype(np.int64)))
    cols = np.asarray(indices).astype(np.int64)
    keys = rows * n + cols
    if not sorted_rows:
        order = np.argsort(keys, kind="stable")
        rows, cols, keys = rows[order], cols[order], keys[order]
    if np.any(np.diff(keys) <= 0):
        return "rows are not sorted ascending (or hold repeated entries)"
    del keys
    if np.count_nonzero(rows == cols) != n:
        return f"{np.count_nonzero(rows == cols)} self pairs instead of {n}"
    upper = cols > rows
    lower = cols < rows
    rust_upper = _pair_keys_off_radius(points, rows[upper], cols[upper], radius)
    rust_lower = _pair_keys_off_radius(points, cols[lower], rows[lower], radius)
    del rows, cols, upper, lower
    if not np.array_equal(rust_upper, rust_lower):
        return "the pair set is not symmetric"
    del rust_lower
    i, j = np.minimum(half[:, 0], half[:, 1]), np.maximum(half[:, 0], half[:, 1])
    expected = _pair_keys_off_radius(points, i, j, radius)
    if not np.array_equal(rust_upper, expected):
        missing = np.setdiff1d(expected, rust_upper).size
        extra = np.setdiff1d(rust_upper, expected).size
        return f"pair sets differ: {missing} pairs missing, {extra} extra"
    return ""


PYSPH_LONG_RUN = 5.0  # seconds: a PySPH variant slower than this is timed once (its check)
RUST_SORTED = "_core.neighbours(points, r)"
RUST_UNSORTED = "_core.neighbours(points, r, sort=False)"
OUTPUT_SORTED = "directed CSR (offsets, indices), self included, rows sorted"
OUTPUT_UNSORTED = "directed CSR, self included, rows in kd-tree order"
PYSPH_LISTS = (  # the PySPH rows that produce every neighbour list: input order, reordered
    "LinkedListNNPS(dim, [pa], radius_scale=2, cache=True) + cache[0].find_all_neighbors()",
    "the same after nnps.spatially_order_particles(0) + nnps.update()",
)


def pysph_neighbour_entries(
    points: np.ndarray, h: float, half: np.ndarray
) -> tuple[list[tuple], list[dict]]:
    """PySPH's LinkedListNNPS (OpenMP), see pysph_baseline: the binning alone, then the
    build + every particle's neighbour list, in input order and after PySPH's spatial
    reordering (timed). Each list variant is checked against scipy's pair set (its first
    run); one slower than PYSPH_LONG_RUN is a row of that run alone, the others are
    entries (call, output, threads, function, setup) for the alternating rounds. The
    ParticleArray (a copy of the coordinates) is built fresh for each run, untimed."""
    dim = points.shape[1]
    radius = 2.0 * h
    threads = f"{threads_here()['omp']} (OpenMP)"
    entries: list[tuple] = []
    single: list[dict] = []

    def fresh() -> Any:
        return pysph_baseline.particles(points, h)

    try:
        entries.append(
            (
                "LinkedListNNPS(dim, [pa], radius_scale=2)",
                "cell binning only, no lists",
                threads,
                lambda a: pysph_baseline.binning(a, dim),
                fresh,
            )
        )
        for ordered, call, output in (
            (False, PYSPH_LISTS[0], "per-thread directed lists, self included, input order"),
            (True, PYSPH_LISTS[1], "the same lists, particles reordered (timed)"),
        ):
            array = fresh()
            gc.collect()
            start = time.perf_counter()
            nnps = pysph_baseline.all_neighbours(array, dim, ordered)
            first = time.perf_counter() - start
            csr = pysph_baseline.neighbour_csr(nnps, array)
            problem = check_neighbours(points, radius, half, csr, sorted_rows=False)
            del csr, nnps, array
            if problem:
                print(f"  PySPH neighbours ({call}) DISAGREE with scipy: {problem}")
                single.append(row("", threads, call, output, None, note=f"MISMATCH: {problem}"))
            elif first > PYSPH_LONG_RUN:
                single.append(row("", threads, call, output, [first], RUST_UNSORTED, "1 run"))
            else:
                entries.append(
                    (
                        call,
                        output,
                        threads,
                        lambda a, o=ordered: pysph_baseline.all_neighbours(a, dim, o),
                        fresh,
                    )
                )
        print("  PySPH pair sets checked against scipy")
    except Exception as error:  # optional comparison: report and go on
        print(f"  pysph failed: {error!r}")
    return entries, single


def bench_neighbours(
    n: int, dim: int, repeat: int, core: ModuleType | None, pysph: bool
) -> list[dict]:
    """Case (a) in dimension ``dim``; the PySPH rows when ``pysph``. Every variant is
    checked first, then all alternate round by round."""
    case = f"neighbours {dim}D N={n:,}"
    print(f"\n[{case}] uniform random points, h = {HFAC} dx, r = 2h")
    points = np.random.default_rng(2024 + dim).random((n, dim))
    h = HFAC * n ** (-1.0 / dim)
    radius = 2.0 * h
    here = threads_here()
    half = scipy_half_pairs(points, radius)
    print(f"  {len(half):,} undirected pairs (scipy, <= r)")
    # (call, output, threads, function, setup, against)
    entries: list[tuple] = [
        (
            'cKDTree(points).query_pairs(r, output_type="ndarray")',
            "(m, 2) pairs i < j, unordered; no self pairs",
            "1",
            lambda: scipy_half_pairs(points, radius),
            None,
            RUST_SORTED,
        ),
        (
            "reference.pairs(points, r)",
            f"{OUTPUT_SORTED} (query_pairs + sort)",
            "1",
            lambda: reference.pairs(points, radius),
            None,
            RUST_SORTED,
        ),
    ]
    rows: list[dict] = []
    neighbours = core_function(core, "neighbours")
    if neighbours is not None:
        rust_threads = f"{here['rayon']} (rayon)"
        for call, output, sort in (
            (RUST_SORTED, OUTPUT_SORTED, True),
            (RUST_UNSORTED, OUTPUT_UNSORTED, False),
        ):
            csr = neighbours(points, radius, sort=sort)
            problem = check_neighbours(points, radius, half, csr, sorted_rows=sort)
            del csr
            if problem:
                print(f"  Rust neighbours ({call}) DISAGREE with scipy: {problem}")
                rows.append(
                    row(case, rust_threads, call, output, None, note=f"MISMATCH: {problem}")
                )
            else:
                entries.append(
                    (
                        call,
                        output,
                        rust_threads,
                        lambda s=sort: neighbours(points, radius, sort=s),
                        None,
                        None,
                    )
                )
        print("  Rust pair sets agree with scipy")
    if pysph:
        more, single = pysph_neighbour_entries(points, h, half)
        entries += [(*e, RUST_UNSORTED) for e in more]
        rows += [{**r, "case": case} for r in single]
    del half
    print(f"  {repeat} alternating rounds of {len(entries)} variants")
    rounds = best_of_alternating(
        [e[3] for e in entries], repeat, setups=[e[4] for e in entries], keep_values=False
    )
    for (call, output, threads, _, _, against), times in zip(entries, rounds.times):
        if call.startswith("LinkedListNNPS(dim, [pa], radius_scale=2)"):
            against = None  # binning alone: no output to compare
        rows.append(row(case, threads, call, output, times, against))
    return rows


# --------------------------------------------------------------------- (b), (c) defects


def jittered_square(n: int) -> tuple[np.ndarray, np.ndarray, float, str]:
    """About n nodes on the unit square: (points, surface Γ, dx, description)."""
    side = max(int(round(np.sqrt(n))), 3)
    try:
        from compatcloud.geometry import generators as clouds

        dx = 1.0 / (side - 1)  # 4m boundary + (m−1)² interior nodes, m = 1/dx
        cloud = clouds.unit_square(dx=dx, interior="jittered")
        return np.asarray(cloud.points), np.asarray(cloud.surface), cloud.dx, repr(cloud)
    except (ImportError, AttributeError, TypeError) as error:
        print(
            f"  compatcloud.geometry.generators.unit_square unavailable ({error!r}): "
            "plain jittered lattice"
        )
    dx = 1.0 / side
    rng = np.random.default_rng(7)
    ticks = np.arange(side, dtype=np.float64)
    lattice = np.stack(np.meshgrid(ticks, ticks, indexing="ij"), axis=-1).reshape(-1, 2)
    points = (lattice + 0.5 + rng.uniform(-0.25, 0.25, lattice.shape)) * dx
    return points, np.zeros_like(points), dx, f"jittered lattice {side}×{side}, Γ = 0"


def bench_defect(
    n: int, gradient: str, repeat: int, core: ModuleType | None, cloud: tuple
) -> list[dict]:
    """Case (b) (gradient = "r1") or (c) (gradient = "sph") on the 2D jittered cloud: the
    Rust result checked first, then both alternate round by round."""
    points, surface, dx, description = cloud
    h = HFAC * dx
    case = f"defect {gradient.upper()}/shepard 2D N={len(points):,}"
    print(f"\n[{case}] {description}, h = {HFAC} dx")
    numpy_function = {
        "r1": reference.defect_r1_from_positions,
        "sph": reference.defect_sph_shepard_from_positions,
    }[gradient]
    numpy_call = f"reference.{numpy_function.__name__}(points, surface, h)"
    output = "∇*1 (N, 2)"
    expected = numpy_function(points, surface, h)
    functions = [lambda: numpy_function(points, surface, h)]
    rust = core_function(core, "defect_from_positions")
    call = (
        f'_core.defect_from_positions(points, surface, _core.Operator("wendland_c2", h, '
        f'"{gradient}", "shepard"))'
    )
    threads = f"{threads_here()['rayon']} (rayon)"
    rows: list[dict] = []
    note = ""
    if rust is not None:
        operator = core.Operator("wendland_c2", h, gradient, "shepard")

        def run() -> np.ndarray:
            return rust(points, surface, operator)

        try:
            got = np.asarray(run())
        except Exception as error:  # report the Rust error instead of aborting the table
            print(f"  Rust defect_from_positions failed: {error!r}")
            got = None
            rows.append(row(case, threads, call, output, None, note=f"FAILED: {error!r}"))
        if got is not None:
            scale = float(np.max(np.abs(expected)))
            error = (
                float(np.max(np.abs(got - expected))) / scale
                if got.shape == expected.shape
                else 1.0
            )
            if not error <= DEFECT_TOLERANCE:
                print(f"  Rust defect DISAGREES: shape {got.shape}, relative max error {error:.3e}")
                rows.append(row(case, threads, call, output, None, note=f"MISMATCH {error:.1e}"))
            else:
                print(f"  Rust agrees with NumPy: relative max error {error:.2e}")
                functions.append(run)
                note = f"max rel err {error:.1e}"
    rounds = best_of_alternating(functions, repeat, keep_values=False)
    against = call if len(functions) == 2 else None
    rows.insert(0, row(case, "1 (NumPy)", numpy_call, output, rounds.times[0], against))
    if len(functions) == 2:
        rows.append(row(case, threads, call, output, rounds.times[1], note=note))
    return rows


# -------------------------------------------------------------------------------- main


def run_all(args: argparse.Namespace, cases: set[str]) -> list[dict]:
    """Every case of ``cases`` in this process (its thread pools as they are)."""
    print(machine_info())
    core, reason = load_core()
    print(f"rust      {reason or 'compatcloud._core loaded from ' + str(core.__file__)}")
    pysph_reason = pysph_baseline.load()
    print(f"pysph     {pysph_reason or pysph_baseline.describe()}")
    rows: list[dict] = []
    if "neighbours" in cases:
        for dim in (2, 3):
            rows += bench_neighbours(args.n, dim, args.repeat, core, not pysph_reason)
    if "defect" in cases:
        cloud = jittered_square(args.n)
        for gradient in ("r1", "sph"):
            rows += bench_defect(args.n, gradient, args.repeat, core, cloud)
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1_000_000, help="number of points")
    add_repeat_option(parser, 5)
    parser.add_argument(
        "--cases",
        default="neighbours,defect",
        help="comma-separated subset of neighbours,defect (default both)",
    )
    add_thread_options(parser)
    args = parser.parse_args(argv)
    cases = set(args.cases.split(","))
    if not cases or cases - {"neighbours", "defect"}:
        parser.error(f"--cases takes neighbours and/or defect, got {args.cases!r}")
    if args.n < 16:
        parser.error("--n must be at least 16")
    rows = rows_per_thread_count(parser, args, lambda: run_all(args, cases))
    if rows is not None:
        print_rows(rows)


if __name__ == "__main__":
    main()
