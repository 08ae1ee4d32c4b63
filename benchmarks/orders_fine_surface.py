"""corrected2's convergence order on a capsule from a fine STL (edges 10× finer than dx,
coarsened to dx by surface_cloud) beside the same capsule from a coarse STL (edges about
the coarsest dx, refined by bisection), and the boundary nodes and the remeshing's
Hausdorff distance, volume change and seconds at each n.

Run: ``PYTHONPATH=python python3 benchmarks/orders_fine_surface.py [n ...]`` (default
6 8 10; a few minutes on 2 cores).
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

import compatcloud as cc
from compatcloud.solves.diffusion import fitted_order, manufactured_case

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_surfaces import _capsule  # noqa: E402

CASE = "exp"


def main(ns: list[int]) -> None:
    folder = Path(tempfile.mkdtemp())
    shape = dict(radius=0.5, height=0.5)
    trimesh.Trimesh(*_capsule(**shape, spacing=1.0 / ns[0])).export(folder / "coarse.stl")
    trimesh.Trimesh(*_capsule(**shape, spacing=0.1 / ns[-1])).export(folder / "fine.stl")
    errors: dict[str, list[float]] = {"coarse": [], "fine": []}
    case = manufactured_case(CASE, 3)
    for n in ns:
        for name in errors:
            start = time.perf_counter()
            cloud = cc.surface_cloud(folder / f"{name}.stl", n, seed=0)
            made = time.perf_counter() - start
            report = cc.geometry.surfaces.surface_remesh_report(folder / f"{name}.stl", n)
            ops = cc.correct(cc.operators(cloud, "r1"), order=2)
            u = cc.solve_diffusion(ops, case.source, case.exact, solver="direct")
            error = cc.interior_rms(u - case.exact(cloud.points), ops.volumes, cloud.interior)
            errors[name].append(error)
            print(
                f"n={n:3d} {name:6s} nodes {cloud.n_nodes:6d}"
                f" boundary {int(cloud.boundary.sum()):5d}"
                f" file vertices {report.file_vertices:7d} coarsened {report.coarsened!s:5s}"
                f" Hausdorff {report.hausdorff / cloud.dx:.3f} dx volume change"
                f" {report.volume_change:+.2e} remesh {report.seconds:.2f} s (cloud {made:.2f} s)"
                f" error {error:.3e}",
                flush=True,
            )
    h = 1.0 / np.array(ns, dtype=float)
    for name, e in errors.items():
        print(f"{name}: corrected2 order {fitted_order(h, np.array(e)):.2f} ({CASE}, n = {ns})")


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1:]] or [6, 8, 10])
