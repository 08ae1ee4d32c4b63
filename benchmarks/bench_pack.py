"""compatcloud pack against PySPH's particle packer on the same geometry and dx: the time
each takes to a packed cloud, and the quality of both.

The geometry is a disc of radius ``--radius`` (its boundary polygon at spacing dx, the
curve both pack against). PySPH: ``pysph.tools.packer.Packer`` (the hybrid packing of
Negi & Ramachandran 2022, shipped with PySPH 1.0b2, its defaults: tolerance 10⁻²,
h = 1.2 dx), the whole run timed (its Cython equations compiled beforehand by a first
run); its particles inside the curve, at least dx/2 from it, become the interior nodes
of a cloud whose boundary nodes and Γ are compatcloud's on the same curve. compatcloud:
``compatcloud.workflow.packing.pack`` (generate + adapt with the SPH residual) from a grid and
from a Halton start, to PySPH's ‖∇^{SPH*}1‖ and to TOLERANCES, timed; the verdict is the
fastest run at least as good as PySPH's in both ‖∇^{SPH*}1‖ and spacing CV. Quality of
both: ‖∇^{SPH*}1‖ (interior RMS, Wendland C2, h = 1.3 dx, Shepard volumes), the spread
of the Shepard volumes and of the nearest-neighbour distances. PySPH packs the whole
box around the body (inside and outside, about four times the particles inside).

Run in the environment that has PySPH (benchmarks/README.md, "PySPH baseline"):
    OMP_NUM_THREADS=2 PYTHONPATH=python /work/venv-pysph/bin/python benchmarks/bench_pack.py \\
        [--dx 0.02] [--radius 0.25]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import tempfile
import time

import meshio
import numpy as np

import compatcloud as cc
from compatcloud.workflow.packing import pack, quality

TOLERANCES = (1.0, 0.5, 0.2, 0.13, 0.1)
"""The tolerances compatcloud packs to besides PySPH's ‖∇^SPH*1‖."""


def pysph_pack(boundary: np.ndarray, dx: float, workdir: str) -> tuple[np.ndarray, float]:
    """PySPH's packed particles inside the closed curve ``boundary`` (V, 2), and the
    seconds of the packing run."""
    from pysph.tools.packer import Packer

    out, result = os.path.join(workdir, "packed"), os.path.join(workdir, "result.npz")
    app = Packer(
        "packer",
        out,
        None,
        lambda group: None,  # no extra options
        dx,
        result,
        x=boundary[:, 0].copy(),
        y=boundary[:, 1].copy(),
    )
    start = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()):
        app.run(["-d", out, "--openmp"])
        app.post_process(app.info_filename)
    seconds = time.perf_counter() - start
    data = np.load(result)
    return np.column_stack([data["xs"], data["ys"]]), seconds


def cloud_from(inner: np.ndarray, frame: cc.Cloud) -> cc.Cloud:
    """``frame``'s boundary nodes and Γ with the points ``inner`` that lie at least dx/2
    inside its facets as interior nodes."""
    from compatcloud.domains import Polygon

    ring = frame.points[frame.boundary]
    keep = Polygon(ring).distance_to_boundary(inner) >= 0.5 * frame.dx
    points = np.vstack([ring, inner[keep]])
    boundary = np.arange(len(points)) < len(ring)
    surface = np.vstack([frame.surface[frame.boundary], np.zeros((keep.sum(), 2))])
    return cc.Cloud(points, boundary, surface, frame.dx, frame.measure, "pysph", frame.facets)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--dx", type=float, default=0.02)
    parser.add_argument("--radius", type=float, default=0.25)
    parser.add_argument(
        "--skip-warmup",
        action="store_true",
        help="no first PySPH run (its equations are already compiled in ~/.pysph)",
    )
    args = parser.parse_args()
    frame = cc.disc(center=(0.0, 0.0), radius=args.radius, dx=args.dx)
    ring = frame.points[frame.boundary]
    with tempfile.TemporaryDirectory() as workdir:
        if not args.skip_warmup:
            pysph_pack(ring, args.dx, workdir)  # compiles the equations
        inner, pysph_seconds = pysph_pack(ring, args.dx, workdir)
    theirs = quality(cloud_from(inner, frame), "sph")
    rows = [("PySPH", "lattice", None, pysph_seconds, theirs)]
    with tempfile.TemporaryDirectory() as workdir:
        curve = os.path.join(workdir, "disc.vtu")  # the same polygon, as a line mesh
        segments = np.stack([np.arange(len(ring)), np.roll(np.arange(len(ring)), -1)], 1)
        flat = np.column_stack([ring, np.zeros(len(ring))])
        meshio.Mesh(flat, [("line", segments)]).write(curve)
        for interior in ("grid", "halton"):
            for tol in (theirs["defect_after"], *TOLERANCES):
                _, ours = pack(
                    curve,
                    os.path.join(workdir, "disc.npz"),
                    dx=args.dx,
                    gradient="sph",
                    tol=tol,
                    interior=interior,
                    max_iter=5000,
                    progress=False,
                )
                seconds = ours["seconds"]["generate"] + ours["seconds"]["pack"]
                rows.append(("compatcloud", interior, tol, seconds, ours))
    print(f"# bench_pack {time.strftime('%Y-%m-%d')}  cpus={os.cpu_count()}  dx={args.dx}")
    print(
        "| packer | start | tol | nodes | seconds | ‖∇^SPH*1‖ | volume CV | "
        "spacing min/dx | spacing CV |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for name, start, tol, seconds, q in rows:
        print(
            f"| {name} | {start} | {'–' if tol is None else f'{tol:.3g}'} | {q['N']:,} | "
            f"{seconds:.2f} | {q['defect_after']:.3g} | {q['volume_cv']:.3f} | "
            f"{q['spacing_min']:.3f} | {q['spacing_cv']:.4f} |"
        )
    as_good = [
        r
        for r in rows[1:]
        if r[4]["defect_after"] <= theirs["defect_after"]
        and r[4]["spacing_cv"] <= theirs["spacing_cv"]
    ]
    if not as_good:
        print("no compatcloud run reached PySPH's ‖∇^SPH*1‖ and spacing CV together")
        return
    best = min(as_good, key=lambda r: r[3])
    print(
        f"compatcloud ({best[1]} start, tol {best[2]:.3g}) reaches ‖∇^SPH*1‖ "
        f"{best[4]['defect_after']:.3g} ≤ {theirs['defect_after']:.3g} and spacing CV "
        f"{best[4]['spacing_cv']:.4f} ≤ {theirs['spacing_cv']:.4f} "
        f"{pysph_seconds / best[3]:.0f}× faster ({best[3]:.2f} s against {pysph_seconds:.1f} s)"
    )


if __name__ == "__main__":
    main()
