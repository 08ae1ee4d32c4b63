"""How regular a packed cloud is, and whether a regular cloud helps the corrected solves.

Part 1 (``--part quality``): ``compatcloud pack`` (:func:`packing.packed_cloud`, SPH dual,
grid start) on the shapes and on surface files, at its defaults (both PACK_KERNELS, tol
DEFAULT_TOL, start MARGIN·dx off the wall, pair floor PAIR_GAP·dx) beside the one-kernel
pack (Wendland C2, tol 0.2) with that start and floor and with a start 0.5 dx off the
wall and a floor of 0.1 dx (SETTINGS): ‖∇^SPH*1‖ with compatcloud's kernel (Wendland C2, support
2.6 dx) and with PySPH's (quintic spline, support 3.6 dx), the spacing CV beyond the
wall layers (interior nodes ≥ 2 dx from the facets) and over every interior node, the
smallest distance of two nodes and of an interior node to another, the volume CV in
the wall layers and beyond, the iterations, why it stopped and the seconds.

Part 2 (``--part diffusion``): the diffusion error (interior RMS against the exact
solution, manufactured cases of :func:`compatcloud.solves.diffusion.manufactured_case`) of the
corrected methods (``corrected``, ``corrected2``, ``local1``, ``local2``; R1 operators,
each with the stabilisation its study uses) on the generator's cloud (Halton interior,
margin 0.5 dx: what the studies run on) and on the packed cloud of the same domain and
n, with the fitted orders.

Run (2 cores: about 10 min):

    PYTHONPATH=python python benchmarks/pack_regular.py

``--quick`` runs reduced sizes (a smoke test of the script).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np

import compatcloud as cc
from compatcloud.geometry.generators import domain_cloud
from compatcloud.solves.diffusion import fitted_order, manufactured_case
from compatcloud.workflow import packing
from compatcloud.workflow.study import CORRECTIONS, method_stabilisation

GEOMETRIES = {
    2: (("disc", 0.02), ("l_shape", 0.02), ("square_hole.vtu", 0.02)),
    3: (("ball", 0.05), ("unit_cube", 0.05), ("ball", 0.025), ("sphere.stl", 0.05)),
}
"""The geometries and spacings of part 1: shapes, and files written by :func:`geometry_file`."""

WENDLAND = packing.PACK_KERNELS[:1]
SETTINGS = (
    (
        "Wendland C2, tol 0.2, margin 0.5, floor 0.1",
        dict(kernels=WENDLAND, tol=0.2, margin=0.5, pair_gap=0.1),
    ),
    ("Wendland C2, tol 0.2", dict(kernels=WENDLAND, tol=0.2)),
    ("defaults", {}),
)
"""pack's settings compared: the one-kernel pack of a start 0.5 dx off the wall with a
pair floor of 0.1 dx; the one-kernel pack with the default start and floor; the defaults."""

DIFFUSION = {"disc": (24, 34, 48, 68), "ball": (8, 10, 12, 14)}
"""The domains and resolutions n (dx = 1/n) of part 2."""

QUICK_DIFFUSION = {"disc": (12, 16), "ball": (5, 6)}

METHODS = tuple(CORRECTIONS)
CASES = ("exp", "cosh")


def geometry_file(name: str, folder: str) -> str:
    """A surface file: a unit square with a hole of radius 0.2 (a VTU line mesh at
    spacing 0.01), or an icosphere of radius 0.25 with edges of about 0.4 dx at dx = 0.05
    (a fine STL, coarsened to dx when read)."""
    path = os.path.join(folder, name)
    if name == "square_hole.vtu":
        from bench_pack import write_rings

        side = np.linspace(0.0, 1.0, 100, endpoint=False)
        outer = np.concatenate(
            [
                np.column_stack([side, np.zeros(100)]),
                np.column_stack([np.ones(100), side]),
                np.column_stack([1.0 - side, np.ones(100)]),
                np.column_stack([np.zeros(100), 1.0 - side]),
            ]
        )
        angle = -2 * np.pi * np.arange(126) / 126  # clockwise: the hole
        hole = np.column_stack([0.5 + 0.2 * np.cos(angle), 0.5 + 0.2 * np.sin(angle)])
        write_rings([outer, hole], path)
    else:
        import trimesh

        trimesh.creation.icosphere(subdivisions=4, radius=0.25).export(path)
    return path


def quality_rows(dims, folder: str) -> list[str]:
    rows = []
    for dim in dims:
        for name, dx in GEOMETRIES[dim]:
            geometry = geometry_file(name, folder) if "." in name else name
            for label, options in SETTINGS:
                start = time.perf_counter()
                packed = packing.packed_cloud(
                    geometry, dx=dx, max_iter=1000, progress=False, **options
                )
                seconds = time.perf_counter() - start
                cloud = packed.result.cloud
                q = packing.quality(cloud, "sph", packed.surface_corners)
                wendland, quintic = q["defects"].values()
                rows.append(
                    f"| {name} | {dx:g} | {cloud.n_nodes:,} | {label} | "
                    f"{wendland:.3f} | {quintic:.3f} | "
                    f"{q['spacing_cv_far']:.4f} ({q['far_nodes']:,}) | {q['spacing_cv']:.4f} | "
                    f"{q['spacing_min']:.3f} / {q['spacing_min_interior']:.3f} | "
                    f"{q['volume_cv_wall']:.3f} / {q['volume_cv_far']:.3f} | "
                    f"{packed.result.iterations} ({packed.result.reason}) | {seconds:.2f} |"
                )
                print(rows[-1], file=sys.stderr, flush=True)
    return rows


def diffusion_errors(domain: str, ns) -> list[dict]:
    """One record per (cloud, n, method, case): the error and h."""
    runs = []
    for n in ns:
        clouds = {
            "generated": domain_cloud(domain, n),
            "packed": packing.packed_cloud(domain, dx=1.0 / n, progress=False).result.cloud,
        }
        for kind, cloud in clouds.items():
            base = cc.operators(cloud, "r1")
            for method in METHODS:
                order, local = CORRECTIONS[method]
                ops = cc.correct(base, order=order, local=local)
                matrix = cc.diffusion_matrix(ops, method_stabilisation(method, None))
                for name in CASES:
                    case = manufactured_case(name, cloud.dim)
                    u = cc.solve_diffusion(ops, case.source, case.exact, matrix=matrix)
                    error = cc.interior_rms(
                        u - case.exact(cloud.points), ops.volumes, cloud.interior
                    )
                    runs.append(
                        {"cloud": kind, "n": n, "N": cloud.n_nodes, "h": ops.h,
                         "method": method, "case": name, "error": error}
                    )  # fmt: skip
            print(f"{domain} n = {n} {kind}: done", file=sys.stderr, flush=True)
    return runs


def diffusion_rows(domain: str, runs: list[dict]) -> list[str]:
    """Per case and method: generated and packed — the order fitted over n and the error
    at each n, and the ratio packed/generated at the finest n."""
    rows = []
    for name in CASES:
        for method in METHODS:
            cells = []
            finest = {}
            for kind in ("generated", "packed"):
                mine = sorted(
                    (
                        r
                        for r in runs
                        if (r["cloud"], r["method"], r["case"]) == (kind, method, name)
                    ),
                    key=lambda r: r["n"],
                )
                h, e = [r["h"] for r in mine], [r["error"] for r in mine]
                finest[kind] = e[-1]
                cells.append(f"{fitted_order(h, e):.2f}: " + ", ".join(f"{x:.2e}" for x in e))
            ratio = finest["packed"] / finest["generated"]
            rows.append(
                f"| {domain} | {name} | {method} | " + " | ".join(cells) + f" | {ratio:.2f} |"
            )
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--part", choices=("quality", "diffusion", "both"), default="both")
    parser.add_argument("--dims", default="2,3", help="the dimensions of part 1")
    parser.add_argument("--quick", action="store_true", help="reduced sizes")
    args = parser.parse_args(argv)
    if args.part in ("quality", "both"):
        dims = [int(d) for d in args.dims.split(",")]
        with tempfile.TemporaryDirectory() as folder:
            rows = quality_rows(dims, folder)
        print(
            "| geometry | dx | N | start, pair floor | ‖∇^SPH*1‖ W C2 2.6 dx | quintic 3.6 dx | "
            "spacing CV beyond 2 dx (nodes) | spacing CV | spacing min / from interior (dx) | "
            "volume CV wall / beyond | iterations | s |"
        )
        print("|---|---|---|---|---|---|---|---|---|---|---|---|")
        print("\n".join(rows))
        print()
    if args.part in ("diffusion", "both"):
        sizes = QUICK_DIFFUSION if args.quick else DIFFUSION
        print(
            "| domain | u | method | generated: order: errors over n | packed: order: errors | "
            "packed / generated at the finest n |"
        )
        print("|---|---|---|---|---|---|")
        for domain, ns in sizes.items():
            print("\n".join(diffusion_rows(domain, diffusion_errors(domain, ns))), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
