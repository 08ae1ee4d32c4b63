"""compatcloud pack against PySPH's particle packer on the same geometry and dx: the time
each takes to a packed cloud, and the quality of both, measured two ways.

Geometries (``--geometries``): in 2D a disc of radius ``--radius`` and a square of side
1 with a circular hole of radius 0.25 (``--dx``); in 3D a ball of radius ``--radius``
and a torus (radii 0.3 and 0.15), both as STL surfaces (``--dx3``). Each is written to
a surface file (2D: a VTU line mesh of its rings at spacing dx; 3D: an STL of
trimesh's), which both packers read.

PySPH: ``pysph.tools.packer.Packer`` (the hybrid packing of Negi & Ramachandran 2022,
PySPH 1.0b2: h = 1.2 dx, its quintic spline, support 3h = 3.6 dx), run twice: with its
default ``tol=1e-2`` and with ``tol=0.1``. Its tolerance is a velocity criterion
(max |v| dt / h, in %) checked only after its boundary-projection phase: with 0.1 it
stops at the end of that phase, which is the matched tolerance. Two workarounds, kept
here and nowhere else (:class:`BenchPacker`): ``Packer._get_bound`` takes the min and
max of the (n, 3) arrays numpy-stl gives for an STL with Python's ``max`` and fails, so
the subclass computes the bounding box from the file's vertices; and the packer builds
its boundary nodes from one closed curve, so for the square with a hole the subclass
builds them ring by ring (the hole clockwise: its normals point out of the domain) and
joins them. The STLs are written in ASCII: PySPH reads them through meshio (5.3), whose
binary STL reader keeps no facet normals, which the packer needs. The whole run
(``app.run`` + ``post_process``) is timed, its Cython equations compiled beforehand by
a first run (``--skip-warmup``: already compiled).
Its particles inside the surface, at least dx/2 from it, become the interior nodes of a
cloud whose boundary nodes and Γ are compatcloud's on the same surface.

compatcloud: ``compatcloud.workflow.packing.pack(file, dx=dx, gradient="sph", ...)``
(generate + adapt; timed without the write) at its defaults (grid start, both
PACK_KERNELS, tol DEFAULT_TOL) and the variants of RUNS.

Quality of every cloud (``packing.quality``): ‖∇^{SPH*}1‖ (interior RMS, Shepard
volumes) with compatcloud's kernel and support (Wendland C2, h = 1.3 dx: support 2.6 dx)
and with PySPH's (quintic spline, support 3.6 dx: compatcloud's ``quintic_spline`` at
h = 1.8 dx), the spread (CV) of the Shepard volumes in the wall layers (interior nodes
closer than 2 dx to the facets) and beyond, the smallest distance between two nodes
(boundary nodes included; and from an interior node) and the nearest-neighbour
spacing's CV over the interior and beyond the wall layers. The verdict for each PySPH
run sets pack at its defaults against it, criterion by criterion (CRITERIA), with the
ratio of the times.

Timing: every run of a geometry goes once per round, in turn, for ``--repeat`` rounds
(the first measures the quality as well; the others are timing.best_of_alternating's):
min and median of each. ``--threads`` (default ``all``;
``all,1`` for thread-for-thread rows) runs each thread count in a fresh interpreter
(RAYON_NUM_THREADS and OMP_NUM_THREADS set to it).

Run in the environment that has PySPH (benchmarks/README.md, "PySPH baseline"):
    OMP_NUM_THREADS=2 PYTHONPATH=python .venv-pysph/bin/python benchmarks/bench_pack.py \\
        [--dx 0.02] [--dx3 0.05] [--geometries disc,square_hole,ball,torus] [--repeat 3]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import shutil
import tempfile
import time

import meshio
import numpy as np
from timing import (
    add_repeat_option,
    add_thread_options,
    best_of_alternating,
    print_rows,
    row,
    rows_per_thread_count,
    threads_here,
)

import compatcloud as cc
from compatcloud.geometry.surfaces import Surface, read_surface
from compatcloud.workflow import packing
from compatcloud.workflow.packing import pack, quality

PYSPH_TOLERANCES = (1e-2, 0.1)
"""PySPH's default tolerance, and the matched one (the end of its projection phase)."""

PYSPH_HFAC = 1.8
"""compatcloud's quintic spline (support 2h) at h = 1.8 dx: PySPH's support 3 · 1.2 dx."""

WENDLAND = (packing.PACK_KERNELS[0],)
"""compatcloud's kernel alone (Wendland C2, h = 1.3 dx)."""

RUNS = (
    ("defaults", {}),
    ("Halton start", {"interior": "halton"}),
    ("tol 1", {"tol": 1.0}),
    ("Wendland C2 only, tol 0.2", {"kernels": WENDLAND, "tol": 0.2}),
)
"""compatcloud's runs: pack at its defaults (grid start, both PACK_KERNELS, tol
DEFAULT_TOL), and beside it a Halton start, a looser tolerance, and the one-kernel pack."""

GEOMETRIES = ("disc", "square_hole", "ball", "torus")


# ------------------------------------------------------------------------- geometry


def _ring(center, radius: float, dx: float, clockwise: bool = False) -> np.ndarray:
    """A circle's vertices at spacing about dx (counterclockwise unless ``clockwise``)."""
    count = max(int(np.ceil(2 * np.pi * radius / dx)), 8)
    angle = 2 * np.pi * np.arange(count) / count
    if clockwise:
        angle = -angle
    return np.column_stack([center[0] + radius * np.cos(angle), center[1] + radius * np.sin(angle)])


def _square(side: float, dx: float) -> np.ndarray:
    """The square [−side/2, side/2]² counterclockwise, vertices at spacing about dx."""
    count = max(int(np.ceil(side / dx)), 1)
    t = np.arange(count) / count * side - side / 2
    half = side / 2
    return np.concatenate(
        [
            np.column_stack([t, np.full(count, -half)]),
            np.column_stack([np.full(count, half), t]),
            np.column_stack([-t, np.full(count, half)]),
            np.column_stack([np.full(count, -half), -t]),
        ]
    )


def write_rings(rings: list[np.ndarray], path: str) -> None:
    """Closed 2D rings (each (M, 2), in order) as a VTU line mesh."""
    points, segments, first = [], [], 0
    for ring in rings:
        k = np.arange(len(ring))
        segments.append(np.column_stack([first + k, first + np.roll(k, -1)]))
        points.append(ring)
        first += len(ring)
    flat = np.column_stack([np.concatenate(points), np.zeros(first)])
    meshio.Mesh(flat, [("line", np.concatenate(segments))]).write(path)


def geometry_file(name: str, dx: float, radius: float, folder: str) -> tuple[str, list]:
    """The surface file of ``name`` in ``folder``, and (2D) its rings for PySPH."""
    if name in ("disc", "square_hole"):
        rings = (
            [_ring((0.0, 0.0), radius, dx)]
            if name == "disc"
            else [_square(1.0, dx), _ring((0.0, 0.0), 0.25, dx, clockwise=True)]
        )
        path = os.path.join(folder, f"{name}.vtu")
        write_rings(rings, path)
        return path, rings
    import trimesh

    # triangles of about dx² (PySPH's surface nodes are their centroids; compatcloud
    # refines the edges to dx)
    if name == "ball":
        subdivisions = max(int(round(np.log2(1.05 * radius / dx))), 1)  # edge ≈ 1.05 r / 2^s
        mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    else:
        mesh = trimesh.creation.torus(
            major_radius=0.3,
            minor_radius=0.15,
            major_sections=int(np.ceil(2 * np.pi * 0.3 / (np.sqrt(2) * dx))),
            minor_sections=int(np.ceil(2 * np.pi * 0.15 / (np.sqrt(2) * dx))),
        )
    path = os.path.join(folder, f"{name}.stl")
    # ASCII: PySPH reads the STL through meshio, whose binary reader keeps no normals
    triangles = meshio.Mesh(np.asarray(mesh.vertices), [("triangle", np.asarray(mesh.faces))])
    meshio.write(path, triangles, file_format="stl", binary=False)
    return path, []


# --------------------------------------------------------------------------- PySPH


def bench_packer_class():
    """PySPH's Packer with the two workarounds of this benchmark (see the module doc)."""
    from pysph.base.utils import get_particle_array
    from pysph.tools.packer import Packer
    from pysph.tools.particle_packing import get_bounding_box

    class BenchPacker(Packer):
        def __init__(self, *args, rings=None, **kwargs):
            self.rings = rings or []
            super().__init__(*args, **kwargs)

        def _get_bound(self):
            if self.filename is not None and self.filename.endswith(".stl"):
                # Packer's own code takes max() of numpy-stl's (n, 3) arrays and fails
                vertices = meshio.read(self.filename, file_format="stl").points * self.scale
                self.dim = 3
                self.x, self.y, self.z = (vertices[:, k].copy() for k in range(3))
                return get_bounding_box(self.dx, self.x, self.y, self.z, self.L, self.B, self.H)
            return super()._get_bound()

        def create_particles(self):
            if len(self.rings) < 2:
                return super().create_particles()
            s = self.scheme
            free = s.create_free_particles(self.bound, name="free")
            frozen = s.create_frozen_container(self.bound, name="frozen")
            nodes, count = None, 0.0
            for ring in self.rings:  # one closed curve each, joined
                part = s.create_boundary_node(
                    None,
                    [ring[:, 0].copy(), ring[:, 1].copy()],
                    scale=self.scale,
                    shift=self.shift,
                    invert=self.invert_normal,
                    name="nodes",
                )
                count += float(part.n_pnts[0])
                if nodes is None:
                    nodes = part
                else:
                    nodes.append_parray(part)
            nodes.n_pnts[0] = count
            particles = [free, frozen, get_particle_array(name="boundary"), nodes]
            s.setup_properties(particles)
            for pa in particles:
                pa.dt_adapt[:] = 1e20
            return particles

    return BenchPacker


def pysph_pack(
    path: str, rings: list, dx: float, tol: float, workdir: str
) -> tuple[np.ndarray, int]:
    """PySPH's packed body particles (inside the surface and its boundary layer) for the
    surface file ``path`` (2D: from ``rings``; 3D: the STL), tolerance ``tol``, and the
    number of its time steps."""
    packer = bench_packer_class()
    # a fresh output folder: post_process reads the folder's last file, which would be
    # an earlier run's had it taken more steps
    out = tempfile.mkdtemp(prefix="packed", dir=workdir)
    result = os.path.join(out, "result.npz")
    if rings:
        ring = np.concatenate(rings)
        geometry = {"x": ring[:, 0].copy(), "y": ring[:, 1].copy(), "rings": rings}
    else:
        geometry = {"filename": path}
    with contextlib.redirect_stdout(io.StringIO()):
        app = packer("packer", out, None, lambda group: None, dx, result, tol=tol, **geometry)
        app.run(["-d", out, "--openmp"])
        app.post_process(app.info_filename)
    with np.load(result) as data:
        columns = [data["xs"], data["ys"]] + ([data["zs"]] if not rings else [])
        packed = np.column_stack(columns)
    shutil.rmtree(out)
    return packed, int(app.solver.count)


def cloud_from(inner: np.ndarray, frame: cc.Cloud, surface: Surface) -> cc.Cloud:
    """``frame``'s boundary nodes and Γ with the points ``inner`` that lie at least dx/2
    inside ``surface`` as interior nodes."""
    ring = frame.points[frame.boundary]
    keep = surface.distance_to_boundary(inner) >= 0.5 * frame.dx
    points = np.vstack([ring, inner[keep]])
    boundary = np.arange(len(points)) < len(ring)
    surface_vectors = np.vstack(
        [frame.surface[frame.boundary], np.zeros((int(keep.sum()), frame.dim))]
    )
    return cc.Cloud(
        points, boundary, surface_vectors, frame.dx, frame.measure, "pysph", frame.facets
    )


def both_qualities(cloud: cc.Cloud) -> dict:
    """compatcloud's quality report (both PACK_KERNELS), with ‖∇^SPH*1‖ under compatcloud's
    kernel as ``defect_wendland`` and under PySPH's as ``defect_pysph_kernel``."""
    q = quality(cloud, "sph", kernels=packing.PACK_KERNELS)
    labels = [packing.kernel_label(k, hfac) for k, hfac in packing.PACK_KERNELS]
    q["defect_wendland"], q["defect_pysph_kernel"] = (q["defects"][label] for label in labels)
    return q


# ---------------------------------------------------------------------------- runs


def bench_geometry(name: str, dx: float, args, workdir: str) -> list[dict]:
    """Every run on one geometry: checked first (quality), then alternating rounds."""
    pools = threads_here()
    radius = args.radius
    tolerances = [float(t) for t in args.pysph_tolerances.split(",")]
    path, rings = geometry_file(name, dx, radius, workdir)
    vertices, facets, _ = read_surface(path, dim=2 if rings else None)
    surface = Surface(vertices, facets, refine_floor=packing.PAIR_GAP)
    frame, _ = packing._generate(
        path, dx, "grid", None, packing.MARGIN, packing.PAIR_GAP
    )  # compatcloud's boundary nodes
    case = f"{name} dx={dx:g}"
    print(f"\n[{case}] {path}", flush=True)
    if not args.skip_warmup:
        start = time.perf_counter()
        pysph_pack(path, rings, dx, tolerances[-1], workdir)  # compiles its equations
        print(f"  PySPH warm-up (compiling) {time.perf_counter() - start:.1f} s", flush=True)
    entries = []  # (call, output, threads, function, note, quality, what)
    pysph_threads = f"{pools['omp']} (OpenMP)"
    first = []  # the first pass, entry by entry in the rounds' order: round 1
    for tol in tolerances:
        start = time.perf_counter()
        inner, steps = pysph_pack(path, rings, dx, tol, workdir)
        first.append(time.perf_counter() - start)
        q = both_qualities(cloud_from(inner, frame, surface))
        print(f"  PySPH tol={tol:g}: {first[-1]:.1f} s, {steps} steps, N={q['N']:,}")
        entries.append(
            (
                f"BenchPacker(..., dx, tol={tol:g}).run(['--openmp']) + post_process",
                "packed body particles (box around it packed too)",
                pysph_threads,
                lambda t=tol: pysph_pack(path, rings, dx, t, workdir),
                f"{steps} time steps",
                q,
                {"packer": "PySPH", "run": f"tol {tol:g}", "start": "lattice", "tol": tol},
            )
        )
    matched = [
        (f"to PySPH tol {e[-1]['tol']:g}'s ‖∇*1‖", {"tol": _pysph_level(e[5])}) for e in entries
    ]
    for label, options in (*RUNS, *matched):

        def run(options=options):
            return pack(
                path,
                os.path.join(workdir, "packed.npz"),
                dx=dx,
                gradient="sph",
                max_iter=5000,
                progress=False,
                **options,
            )

        start = time.perf_counter()
        packed, report = run()
        first.append(time.perf_counter() - start)
        q = both_qualities(packed)
        seconds = report["seconds"]["generate"] + report["seconds"]["pack"]
        print(
            f"  compatcloud {label}: {seconds:.2f} s, N={q['N']:,}, {report['reason']}",
            flush=True,
        )
        call = ", ".join(f"{key}={value!r}" for key, value in options.items())
        entries.append(
            (
                f'pack(file, dx=dx, gradient="sph"{", " + call if call else ""})',
                "packed cloud (written to .npz)",
                f"{pools['rayon']} (rayon)",
                run,
                f"{report['iterations']} iterations ({report['reason']})",
                q,
                {
                    "packer": "compatcloud",
                    "run": label,
                    "start": options.get("interior", "grid"),
                    "tol": report["tol"],
                },
            )
        )
    more = [[] for _ in entries]
    if args.repeat > 1:
        functions = [e[3] for e in entries]
        more = best_of_alternating(functions, args.repeat - 1, keep_values=False).times
    rows = []
    for (call, output, threads, _, note, q, what), once, times in zip(entries, first, more):
        r = row(case, threads, call, output, [once, *times], note=note)
        r.update(quality=q, **what)
        rows.append(r)
    return rows


CRITERIA = (
    ("‖∇^SPH*1‖ (Wendland C2)", "defect_wendland", "≤", None),
    ("‖∇^SPH*1‖ (quintic, PySPH's support)", "defect_pysph_kernel", "≤", None),
    ("spacing CV beyond the wall layers", "spacing_cv_far", "≤", None),
    ("minimum spacing / dx", "spacing_min", "≥", packing.PAIR_GAP),
)
"""What the verdict compares: (name, quality key, how compatcloud's must compare, with
what: None for PySPH's figure, else that bound — PySPH's figure is printed beside it)."""


def _tol(tol: float | None) -> str:
    return "none" if tol is None else f"{tol:.3g}"


def _faster(theirs: dict, ours: dict) -> str:
    """ "a× / b×": their time over ours, by the minimum and by the median of the rounds."""
    return f"{theirs['min'] / ours['min']:.0f}× / {theirs['median'] / ours['median']:.0f}×"


def _pysph_level(q: dict) -> float:
    """The tolerance that matches a PySPH cloud of quality ``q``: the smaller of its two
    ‖∇^SPH*1‖ (pack's tol bounds the largest of its kernels', so both of pack's come out
    at or below PySPH's own)."""
    return float(f"{min(q['defect_wendland'], q['defect_pysph_kernel']):.3g}")


def verdicts(rows: list[dict]) -> list[str]:
    """For each PySPH run: compatcloud's pack at its defaults against it, criterion by
    criterion (CRITERIA; the volume CV beside them, in the wall layers and beyond), and
    how many times faster, by the minimum and by the median of the rounds."""
    lines = []
    for case in dict.fromkeys(r["case"] for r in rows):
        for pool in dict.fromkeys(r.get("pool") for r in rows if r["case"] == case):
            here = [r for r in rows if r["case"] == case and r.get("pool") == pool]
            ours = next(r for r in here if r.get("run") == "defaults")
            q = ours["quality"]
            for theirs in (r for r in here if r.get("packer") == "PySPH" and r["min"]):
                t = theirs["quality"]
                parts = []
                for name, key, sense, bound in CRITERIA:
                    limit = t[key] if bound is None else bound
                    holds = q[key] <= limit if sense == "≤" else q[key] >= limit
                    mark = sense if holds else {"≤": ">", "≥": "<"}[sense]
                    beside = "" if bound is None else f" (PySPH {t[key]:.3g})"
                    parts.append(f"{name} {q[key]:.3g} {mark} {limit:.3g}{beside}")
                parts.append(
                    f"volume CV wall layers {q['volume_cv_wall']:.3f} (PySPH "
                    f"{t['volume_cv_wall']:.3f}), beyond {q['volume_cv_far']:.3f} (PySPH "
                    f"{t['volume_cv_far']:.3f})"
                )
                same = next(
                    r for r in here if r.get("run") == f"to PySPH tol {theirs['tol']:g}'s ‖∇*1‖"
                )
                lines.append(
                    f"{case}, threads {pool}, pack at its defaults against PySPH "
                    f"tol={theirs['tol']:g}: " + "; ".join(parts) + "; "
                    f"{_faster(theirs, ours)} faster (min / median: {ours['min']:.2f} s "
                    f"against {theirs['min']:.1f} s); to PySPH's ‖∇*1‖ (tol {same['tol']:g}, "
                    f"{same['note']}): {_faster(theirs, same)} ({same['min']:.3f} s)"
                )
    return lines


def print_quality(rows: list[dict]) -> None:
    """The quality table: every run with its time (min / median) and both metrics."""
    print()
    print(
        "| geometry | thread run | threads | packer | run | tol | nodes | min s | median s | "
        "‖∇^SPH*1‖ (W C2, 2.6 dx) | ‖∇^SPH*1‖ (quintic, 3.6 dx) | volume CV (wall / "
        "beyond) | spacing min/dx (all / interior) | spacing CV (all / beyond) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        if "quality" not in r:
            print(
                f"| {r['case']} | {r.get('pool', '')} | – | – | – | – | – | – | – | {r['note']} |"
            )
            continue
        q = r["quality"]
        print(
            f"| {r['case']} | {r.get('pool', '')} | {r['threads']} | {r['packer']} | "
            f"{r['run']} | {_tol(r['tol'])} | {q['N']:,} | {r['min']:.2f} | "
            f"{r['median']:.2f} | {q['defect_wendland']:.3g} | {q['defect_pysph_kernel']:.3g} | "
            f"{q['volume_cv']:.3f} ({q['volume_cv_wall']:.3f} / {q['volume_cv_far']:.3f}) | "
            f"{q['spacing_min']:.3f} / {q['spacing_min_interior']:.3f} | "
            f"{q['spacing_cv']:.4f} / {q['spacing_cv_far']:.4f} |"
        )


def run_all(args) -> list[dict]:
    from timing import usable_cpus

    print(
        f"# bench_pack {time.strftime('%Y-%m-%d')}  cpus={usable_cpus()}  dx={args.dx} "
        f"dx3={args.dx3}  threads {threads_here()}",
        flush=True,
    )
    try:
        import pysph
        import stl  # noqa: F401  (numpy-stl: PySPH's packer imports it)
    except ImportError as error:
        message = f"PySPH's packer is not importable ({error}): pip install '.[bench]'"
        raise SystemExit(message) from None
    print(f"pysph {pysph.__version__}")
    rows = []
    for name in args.geometries.split(","):
        dx = args.dx3 if name in ("ball", "torus") else args.dx
        with tempfile.TemporaryDirectory() as workdir:
            rows += bench_geometry(name, dx, args, workdir)
    return rows


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--dx", type=float, default=0.02, help="spacing in 2D")
    parser.add_argument("--dx3", type=float, default=0.05, help="spacing in 3D")
    parser.add_argument("--radius", type=float, default=0.25, help="of the disc and ball")
    parser.add_argument(
        "--geometries", default=",".join(GEOMETRIES), help=f"of {', '.join(GEOMETRIES)}"
    )
    add_repeat_option(parser, 3)
    parser.add_argument(
        "--pysph-tolerances",
        default=",".join(f"{t:g}" for t in PYSPH_TOLERANCES),
        help="PySPH's runs (its default 0.01; 0.1: the matched one)",
    )
    parser.add_argument(
        "--skip-warmup",
        action="store_true",
        help="no first PySPH run (its equations are already compiled in ~/.pysph)",
    )
    add_thread_options(parser, default="all")
    args = parser.parse_args(argv)
    unknown = set(args.geometries.split(",")) - set(GEOMETRIES)
    if unknown:
        parser.error(f"unknown geometries {sorted(unknown)}")
    rows = rows_per_thread_count(parser, args, lambda: run_all(args))
    if rows is not None:
        print_rows(rows)
        print_quality(rows)
        print()
        for line in verdicts(rows):
            print(line)


if __name__ == "__main__":
    main()
