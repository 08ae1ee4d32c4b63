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
missing. Times are the best of ``--repeat`` runs after one checked warm-up run.

Run (after `pip install .`):  python benchmarks/bench_core.py --n 1000000 --repeat 3
(PySPH uses OMP_NUM_THREADS threads, or all usable CPUs when it is unset.)
"""

from __future__ import annotations

import argparse
import datetime
import gc
import os
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pysph_baseline  # the optional PySPH baseline (this folder); imports without pysph
import scipy
from scipy.spatial import cKDTree

from compatcloud import reference

HFAC = 1.3
PAIR_TOLERANCE = 1e-12  # pairs this close to the radius may differ between implementations
DEFECT_TOLERANCE = 1e-10  # relative to the max norm


@dataclass
class Row:
    """One line of the result table."""

    case: str
    implementation: str
    seconds: float | None  # None: skipped or failed its check
    note: str = ""


# ------------------------------------------------------------------------------ helpers


def best_time(function: Callable[[], Any], repeat: int) -> float:
    """The best wall-clock time of ``repeat`` calls of ``function`` (results discarded)."""
    best = float("inf")
    for _ in range(repeat):
        gc.collect()
        start = time.perf_counter()
        result = function()
        best = min(best, time.perf_counter() - start)
        del result
    return best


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
    return "\n".join(
        [
            f"date      {datetime.datetime.now().isoformat(timespec='seconds')}",
            f"machine   {platform.platform()}; {cpu}",
            f"cpus      os.cpu_count() = {os.cpu_count()}, usable = {usable}, "
            f"RAYON_NUM_THREADS = {threads}",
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
PYSPH_LISTS = (  # the PySPH rows that produce every neighbour list: input order, reordered
    "pysph LinkedListNNPS + find_all_neighbors",
    "pysph spatial order + LinkedList + all",
)


def pysph_neighbour_rows(
    case: str, points: np.ndarray, h: float, half: np.ndarray, repeat: int
) -> list[Row]:
    """PySPH's LinkedListNNPS (OpenMP), see pysph_baseline: the binning alone, then the
    build + every particle's neighbour list, in input order and after PySPH's spatial
    reordering (timed). Each list variant is checked against scipy's pair set (its first,
    timed run: the best of it and ``repeat`` more, or it alone when slower than
    PYSPH_LONG_RUN); the ParticleArray (a copy of the coordinates) is built fresh for
    each run, untimed."""
    dim = points.shape[1]
    radius = 2.0 * h
    rows: list[Row] = []

    def fresh() -> Any:
        return pysph_baseline.particles(points, h)

    try:
        seconds = pysph_baseline.timed(fresh, lambda a: pysph_baseline.binning(a, dim), repeat)
        rows.append(Row(case, "pysph LinkedListNNPS build", seconds, "binning only, no lists"))
        for ordered, label, note in (
            (False, PYSPH_LISTS[0], "lists, input order"),
            (True, PYSPH_LISTS[1], "reorder + re-bin + lists"),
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
                print(f"  PySPH neighbours ({label}) DISAGREE with scipy: {problem}")
                rows.append(Row(case, label, None, f"MISMATCH: {problem}"))
                continue
            if first > PYSPH_LONG_RUN:
                rows.append(Row(case, label, first, f"{note}; 1 run"))
                continue
            seconds = pysph_baseline.timed(
                fresh, lambda a, o=ordered: pysph_baseline.all_neighbours(a, dim, o), repeat
            )
            rows.append(Row(case, label, min(first, seconds), note))
        print("  PySPH pair sets agree with scipy")
    except Exception as error:  # optional comparison: report and go on
        print(f"  pysph failed: {error!r}")
    return rows


def against_pysph(rows: list[Row]) -> None:
    """One line: the unsorted Rust search against PySPH's fastest list variant."""
    lists = [r for r in rows if r.implementation in PYSPH_LISTS]
    rust = [r for r in rows if r.implementation == "rust _core.neighbours(sort=False)"]
    timed_lists = [r.seconds for r in lists if r.seconds is not None]
    if timed_lists and rust and rust[0].seconds is not None:
        best = min(timed_lists)
        print(
            f"  rust sort=False {rust[0].seconds:.3f} s against PySPH's fastest lists "
            f"{best:.3f} s: {best / rust[0].seconds:.2f}x"
        )


def bench_neighbours(
    n: int, dim: int, repeat: int, core: ModuleType | None, pysph: bool
) -> list[Row]:
    """Case (a) in dimension ``dim``; the PySPH rows when ``pysph``."""
    case = f"neighbours {dim}D N={n:,}"
    print(f"\n[{case}] uniform random points, h = {HFAC} dx, radius 2h")
    points = np.random.default_rng(2024 + dim).random((n, dim))
    h = HFAC * n ** (-1.0 / dim)
    radius = 2.0 * h
    rows: list[Row] = []

    half = scipy_half_pairs(points, radius)
    print(f"  {len(half):,} undirected pairs (scipy, <= radius)")
    seconds = best_time(lambda: scipy_half_pairs(points, radius), repeat)
    rows.append(Row(case, "scipy cKDTree + query_pairs", seconds, "baseline, i<j pairs"))
    seconds = best_time(lambda: reference.pairs(points, radius), repeat)
    rows.append(Row(case, "reference.pairs (directed CSR)", seconds, "query_pairs + sort"))

    if pysph:
        rows += pysph_neighbour_rows(case, points, h, half, repeat)

    neighbours = core_function(core, "neighbours")
    if neighbours is not None:
        csr = neighbours(points, radius)
        problem = check_neighbours(points, radius, half, csr)
        del csr
        if problem:
            print(f"  Rust neighbours DISAGREE with scipy: {problem}")
            rows.append(Row(case, "rust _core.neighbours", None, f"MISMATCH: {problem}"))
        else:
            print("  Rust pair set agrees with scipy")
            seconds = best_time(lambda: neighbours(points, radius), repeat)
            rows.append(Row(case, "rust _core.neighbours", seconds, "directed CSR, rows sorted"))
            # the same pair set with the rows in kd-tree order, as unordered as query_pairs'
            csr = neighbours(points, radius, sort=False)
            problem = check_neighbours(points, radius, half, csr, sorted_rows=False)
            del csr
            if problem:
                rows.append(Row(case, "rust _core.neighbours(sort=False)", None, problem))
            else:
                seconds = best_time(lambda: neighbours(points, radius, sort=False), repeat)
                rows.append(Row(case, "rust _core.neighbours(sort=False)", seconds, "directed CSR"))
    against_pysph(rows)
    del half
    return rows


# --------------------------------------------------------------------- (b), (c) defects


def jittered_square(n: int) -> tuple[np.ndarray, np.ndarray, float, str]:
    """About n nodes on the unit square: (points, surface Γ, dx, description)."""
    side = max(int(round(np.sqrt(n))), 3)
    try:
        from compatcloud import clouds

        dx = 1.0 / (side - 1)  # 4m boundary + (m−1)² interior nodes, m = 1/dx
        cloud = clouds.unit_square(dx=dx, interior="jittered")
        return np.asarray(cloud.points), np.asarray(cloud.surface), cloud.dx, repr(cloud)
    except (ImportError, AttributeError, TypeError) as error:
        print(f"  compatcloud.clouds.unit_square unavailable ({error!r}): plain jittered lattice")
    dx = 1.0 / side
    rng = np.random.default_rng(7)
    ticks = np.arange(side, dtype=np.float64)
    lattice = np.stack(np.meshgrid(ticks, ticks, indexing="ij"), axis=-1).reshape(-1, 2)
    points = (lattice + 0.5 + rng.uniform(-0.25, 0.25, lattice.shape)) * dx
    return points, np.zeros_like(points), dx, f"jittered lattice {side}×{side}, Γ = 0"


def bench_defect(
    n: int, gradient: str, repeat: int, core: ModuleType | None, cloud: tuple
) -> list[Row]:
    """Case (b) (gradient = "r1") or (c) (gradient = "sph") on the 2D jittered cloud."""
    points, surface, dx, description = cloud
    h = HFAC * dx
    case = f"defect {gradient.upper()}/shepard 2D N={len(points):,}"
    print(f"\n[{case}] {description}, h = {HFAC} dx")
    numpy_function = {
        "r1": reference.defect_r1_from_positions,
        "sph": reference.defect_sph_shepard_from_positions,
    }[gradient]
    expected = numpy_function(points, surface, h)
    seconds = best_time(lambda: numpy_function(points, surface, h), repeat)
    rows = [Row(case, f"numpy {numpy_function.__name__}", seconds, "baseline")]

    rust = core_function(core, "defect_from_positions")
    if rust is not None:

        def run() -> np.ndarray:
            return rust(
                points, surface, kernel="wendland_c2", h=h, gradient=gradient, volumes="shepard"
            )

        label = f"rust _core.defect_from_positions({gradient})"
        try:
            got = np.asarray(run())
        except Exception as error:  # report the Rust error instead of aborting the table
            print(f"  Rust defect_from_positions failed: {error!r}")
            return [*rows, Row(case, label, None, f"FAILED: {type(error).__name__}")]
        scale = float(np.max(np.abs(expected)))
        error = (
            float(np.max(np.abs(got - expected))) / scale if got.shape == expected.shape else 1.0
        )
        if not error <= DEFECT_TOLERANCE:
            print(f"  Rust defect DISAGREES: shape {got.shape}, relative max error {error:.3e}")
            rows.append(Row(case, label, None, f"MISMATCH {error:.1e}"))
        else:
            print(
                f"  Rust agrees with NumPy: relative max error {error:.2e} (max |∇*1| {scale:.4g})"
            )
            rows.append(Row(case, label, best_time(run, repeat), f"max rel err {error:.1e}"))
    return rows


# -------------------------------------------------------------------------------- table


def print_table(rows: list[Row]) -> None:
    """Times and speed-ups relative to the first row of each case."""
    print(f"\n{'case':<34} {'implementation':<44} {'best [s]':>9} {'speed-up':>9}  note")
    print("-" * 122)
    baseline: dict[str, float] = {}
    for row in rows:
        if row.seconds is None:
            print(f"{row.case:<34} {row.implementation:<44} {'-':>9} {'-':>9}  {row.note}")
            continue
        base = baseline.setdefault(row.case, row.seconds)
        ratio = base / row.seconds
        print(
            f"{row.case:<34} {row.implementation:<44} {row.seconds:>9.3f} {ratio:>8.2f}x  "
            f"{row.note}"
        )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1_000_000, help="number of points")
    parser.add_argument("--repeat", type=int, default=3, help="runs per measurement (best)")
    parser.add_argument(
        "--cases",
        default="neighbours,defect",
        help="comma-separated subset of neighbours,defect (default both)",
    )
    args = parser.parse_args(argv)
    cases = set(args.cases.split(","))
    if not cases or cases - {"neighbours", "defect"}:
        parser.error(f"--cases takes neighbours and/or defect, got {args.cases!r}")
    if args.n < 16 or args.repeat < 1:
        parser.error("--n must be at least 16 and --repeat at least 1")

    print(machine_info())
    core, reason = load_core()
    print(f"rust      {reason or 'compatcloud._core loaded from ' + str(core.__file__)}")

    pysph_reason = pysph_baseline.load()
    print(f"pysph     {pysph_reason or pysph_baseline.describe()}")

    rows: list[Row] = []
    if "neighbours" in cases:
        for dim in (2, 3):
            rows += bench_neighbours(args.n, dim, args.repeat, core, not pysph_reason)
    if "defect" in cases:
        cloud = jittered_square(args.n)
        for gradient in ("r1", "sph"):
            rows += bench_defect(args.n, gradient, args.repeat, core, cloud)
    print_table(rows)


if __name__ == "__main__":
    main()
