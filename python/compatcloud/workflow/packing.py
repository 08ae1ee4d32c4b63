"""Packing: a cloud for a geometry at a spacing dx, adapted until its dual defect is
small, with a report of its quality (what ``compatcloud pack`` prints).

The quality of a packed cloud, all over the interior nodes unless said otherwise:

* ``defect_before``, ``defect_after``: ‖∇*1‖ (the interior RMS of the packing
  gradient's dual of 1, 1/length) of the generated and of the packed cloud;
* ``volume_cv``, ``volume_min``, ``volume_max``: the spread of the Shepard volumes V_i,
  std/mean, and min and max over the mean;
* ``spacing_min``, ``spacing_mean``, ``spacing_cv``: the distance from each node to its
  nearest other node, in units of dx (min, mean) and std/mean;
* ``boundary_gap``: the largest distance from a boundary node to the geometry's own
  surface, the file's facets, in units of dx (a shape's boundary nodes are placed on
  its facets: 0);
* ``seconds``: generating, packing, writing.
"""

from __future__ import annotations

import time
import warnings
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from .. import _core
from ..adapt import adapt
from ..cloud import Cloud
from ..clouds import SHAPES, domain_cloud
from ..errors import InputError
from ..io import save_cloud, write_vtk
from ..operators import Operators
from .paths import check_output

__all__ = ["DEFAULT_TOL", "OUTPUT_FORMATS", "format_report", "pack", "quality"]

DEFAULT_TOL = 0.2
"""The default target ‖∇*1‖ of pack. Measured on a disc from a grid start (dx = 0.02 and
0.01, benchmarks/bench_pack.py): the nearest-neighbour spacing is most even near
‖∇^{SPH*}1‖ ≈ 0.1–0.2 (CV 0.025–0.03); beyond, the start's irregularity remains, and
below, compatibility pulls the spacing near the walls apart (CV 0.04 at 0.05)."""

OUTPUT_FORMATS = (".vtu", ".vtk", ".csv", ".npz")
"""What ``pack`` writes (each keeps dx, |Ω|, the name and the facets)."""

VTK_FORMATS = (".vtu", ".vtk")
"""The formats of :data:`OUTPUT_FORMATS` written by :func:`compatcloud.io.write_vtk`."""


def _generate(geometry, dx: float, interior: str, seed: int | None):
    """The cloud of ``geometry`` (a shape name or a surface file) at spacing dx, and the
    signed distance of points to the geometry's own boundary."""
    if isinstance(geometry, str) and geometry in SHAPES and not SHAPES[geometry].needs:
        cloud = domain_cloud(geometry, dx=dx, interior=interior, seed=seed)
        return cloud, None
    path = _surface_file(geometry)
    from ..surfaces import Surface, cloud_inside, read_surface

    vertices, facets, _ = read_surface(path)
    try:
        surface = Surface(vertices, facets)  # read and checked once
    except InputError as error:
        raise InputError(f"{path}: {error}", argument="geometry") from None
    cloud = cloud_inside(surface, dx=dx, interior=interior, seed=seed)
    return cloud, np.ascontiguousarray(surface.vertices[surface.facets])


def _surface_file(geometry) -> Path:
    """The path of the surface file ``geometry``, or InputError saying what it is not: a
    file that does not exist, a directory, or a name that is no shape pack generates."""
    path = Path(geometry)
    if path.is_file():
        return path
    plain = [name for name, shape in SHAPES.items() if not shape.needs]
    if path.is_dir():
        raise InputError(f"{geometry}: a directory, not a surface file", argument="geometry")
    if isinstance(geometry, str) and geometry in SHAPES:  # a shape that needs parameters
        needs = " and ".join(SHAPES[geometry].needs)
        raise InputError(
            f"{geometry}: a {geometry} needs its {needs}, which pack cannot take; pack "
            f"generates {', '.join(plain)} or reads a surface file",
            argument="geometry",
        )
    if path.suffix or path.parent != Path():
        raise InputError(f"{geometry}: no such file", argument="geometry")
    raise InputError(
        f"{geometry}: no such file, and no shape of that name ({', '.join(plain)})",
        argument="geometry",
    )


def quality(cloud: Cloud, gradient: str = "sph", surface_corners: np.ndarray | None = None) -> dict:
    """The quality of ``cloud`` (:mod:`compatcloud.workflow.packing`; ``defect_before`` excepted):
    ``surface_corners`` (F, d, d) are the facets boundary_gap is measured to (None: the
    cloud's own facets)."""
    ops = Operators(cloud, gradient)
    inner = cloud.interior
    volumes = ops.volumes[inner]
    distance, _ = cKDTree(cloud.points).query(cloud.points, k=2)
    spacing = distance[inner, 1] / cloud.dx
    corners = (
        np.ascontiguousarray(cloud.points[cloud.facets])
        if surface_corners is None
        else surface_corners
    )
    on_wall = np.ascontiguousarray(cloud.points[cloud.boundary])
    gap = _core.wall_distances(on_wall, corners, cloud.dx) if cloud.facets is not None else [0.0]
    return {
        "N": cloud.n_nodes,
        "boundary_nodes": int(cloud.boundary.sum()),
        "dx": cloud.dx,
        "defect_after": ops.defect_norm(),
        "volume_cv": float(volumes.std() / volumes.mean()),
        "volume_min": float(volumes.min() / volumes.mean()),
        "volume_max": float(volumes.max() / volumes.mean()),
        "spacing_min": float(spacing.min()),
        "spacing_mean": float(spacing.mean()),
        "spacing_cv": float(spacing.std() / spacing.mean()),
        "boundary_gap": float(np.max(gap) / cloud.dx),
    }


def pack(
    geometry,
    output,
    *,
    dx: float,
    gradient: str = "sph",
    tol: float = DEFAULT_TOL,
    interior: str = "grid",
    seed: int | None = None,
    max_iter: int = 500,
    progress: bool | None = None,
) -> tuple[Cloud, dict]:
    """Generates the cloud of ``geometry`` (a shape name of :data:`compatcloud.SHAPES`
    that needs no parameter, or a surface file :func:`compatcloud.surface_cloud`
    reads) at spacing ``dx`` from the start nodes ``interior`` (a grid by default, as
    packers start from a lattice), adapts it until the ``gradient``'s ‖∇*1‖ ≤ ``tol``
    (:func:`compatcloud.adapt`; DEFAULT_TOL), writes it to ``output`` (.vtu, .vtk, .csv or
    .npz; checked before any work: :func:`compatcloud.workflow.paths.check_output`) and
    returns the packed cloud and its report (:mod:`compatcloud.workflow.packing`; ``reason`` and
    ``iterations`` of the adaptation too)."""
    output = check_output(output, "output", suffixes=OUTPUT_FORMATS, what="a packed cloud")
    seconds = {}
    start = time.perf_counter()
    cloud, surface_corners = _generate(geometry, dx, interior, seed)
    seconds["generate"] = time.perf_counter() - start
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the reason is reported instead
        result = adapt(cloud, gradient=gradient, tol=tol, max_iter=max_iter, progress=progress)
    seconds["pack"] = time.perf_counter() - start
    start = time.perf_counter()
    if output.suffix.lower() in VTK_FORMATS:
        write_vtk(output, result.cloud, gradient=gradient)
    else:
        save_cloud(output, result.cloud)
    seconds["write"] = time.perf_counter() - start
    report = {
        "geometry": str(geometry),
        "gradient": gradient,
        "tol": tol,
        "defect_before": result.initial_norm,
        **quality(result.cloud, gradient, surface_corners),
        "reason": result.reason,
        "iterations": result.iterations,
        "seconds": seconds,
        "output": str(output),
    }
    return result.cloud, report


def format_report(report: dict) -> str:
    """The report as the lines ``compatcloud pack`` prints."""
    s = report["seconds"]
    return "\n".join(
        [
            f"{report['geometry']}: {report['N']:,} nodes ({report['boundary_nodes']:,} on "
            f"the boundary), dx = {report['dx']:.4g}",
            f"‖∇^{report['gradient'].upper()}*1‖ {report['defect_before']:.3g} → "
            f"{report['defect_after']:.3g} (tol {report['tol']:g}: {report['reason']}, "
            f"{report['iterations']} iterations)",
            f"Shepard volumes: CV {report['volume_cv']:.3f}, min/mean "
            f"{report['volume_min']:.3f}, max/mean {report['volume_max']:.3f}",
            f"nearest-neighbour distance / dx: min {report['spacing_min']:.3f}, mean "
            f"{report['spacing_mean']:.3f}, CV {report['spacing_cv']:.3f}",
            f"boundary nodes off the surface: at most {report['boundary_gap']:.2g} dx",
            f"seconds: generate {s['generate']:.2f}, pack {s['pack']:.2f}, write {s['write']:.2f}",
            f"written: {report['output']}",
        ]
    )
