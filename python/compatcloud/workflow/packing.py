"""Packing: a cloud for a geometry at a spacing dx, adapted until its dual defect is
small, with a report of its quality (what ``compatcloud pack`` prints).

The quality of a packed cloud, all over the interior nodes unless said otherwise:

* ``defects``: ‖∇*1‖ (the interior RMS of the packing gradient's dual of 1, 1/length) of
  the packed cloud for each kernel, labelled "kernel h=hfac·dx"; ``defect_after``: the
  largest of them (what the tolerance bounds), ``defect_before``: the same of the
  generated cloud;
* ``volume_cv``, ``volume_min``, ``volume_max``: the spread of the Shepard volumes V_i,
  std/mean, and min and max over the mean; ``volume_cv_wall`` and ``volume_cv_far``: the
  spread in the wall layers (interior nodes closer than FAR_FROM_WALL·dx to the
  boundary facets) and beyond them (``far_nodes`` of them), where compatibility and an
  even spacing agree;
* ``spacing_min``: the smallest distance between two nodes, boundary nodes included, in
  units of dx; ``spacing_min_interior``: the smallest distance from an interior node to
  another node; ``spacing_mean``, ``spacing_cv``: mean (in dx) and std/mean of each
  interior node's distance to its nearest node; ``spacing_cv_far``: the std/mean of the
  interior nodes beyond the wall layers;
* ``boundary_gap``: the largest distance from a boundary node to the geometry's own
  surface, the file's facets, in units of dx (a shape's boundary nodes are placed on
  its facets: 0);
* ``seconds``: generating, packing, writing.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
from scipy.spatial import cKDTree

from .. import _core
from ..errors import InputError, check_positive
from ..geometry.cloud import Cloud
from ..geometry.generators import SHAPES, domain_cloud
from ..io import save_cloud, write_vtk
from ..motion.adapt import AdaptResult, adapt
from ..operators.kernels import DEFAULT_KERNEL
from ..operators.nodal import DEFAULT_HFAC, Operators, check_kernel_pair
from .paths import check_output

__all__ = [
    "DEFAULT_TOL",
    "FAR_FROM_WALL",
    "MARGIN",
    "OUTPUT_FORMATS",
    "PACK_KERNELS",
    "PACK_PATIENCE",
    "PAIR_GAP",
    "Packed",
    "format_report",
    "kernel_label",
    "pack",
    "packed_cloud",
    "quality",
]

PACK_KERNELS = ((DEFAULT_KERNEL, DEFAULT_HFAC), ("quintic_spline", 1.8))
"""The (kernel, hfac) pairs pack makes the cloud compatible for: compatcloud's Wendland C2
(support 2.6 dx) and the quintic spline at PySPH's support (3.6 dx = 3 · 1.2 dx). A cloud
adapted for one kernel is far from compatible for another of a different width, so pack
drives both (:func:`compatcloud.adapt`'s ``also``; figures in benchmarks/README.md)."""

DEFAULT_TOL = None
"""The default target of pack: none — the adaptation runs until PACK_PATIENCE iterations
bring no new best of the largest of the kernels' ‖∇*1‖. That level is no constant: the
kernels ask for different positions in the wall layers, and the residual of a layer one
spacing thick has an interior RMS growing like dx^(-1/2), and with the wall's curvature."""

PACK_PATIENCE = 30
"""Iterations without a new best ‖∇*1‖ (by 0.1 %) after which pack stops when it has no
tolerance (:func:`compatcloud.adapt`'s ``patience``)."""

MARGIN = 1.0
"""The start's interior nodes keep MARGIN·dx from the boundary facets, as a lattice packer
starts: no start node crowds the first layer, so the spacing beyond the wall layers stays
close to the lattice's and every pair starts at PAIR_GAP·dx or more."""

PAIR_GAP = 0.85
"""No step brings two nodes closer than PAIR_GAP·dx unless two boundary nodes already are
(then no closer than they are; :func:`compatcloud.adapt`'s ``pair_gap``)."""

FAR_FROM_WALL = 2.0
"""The wall layers of the report: interior nodes closer than FAR_FROM_WALL·dx to the
boundary facets."""

OUTPUT_FORMATS = (".vtu", ".vtk", ".csv", ".npz")
"""What ``pack`` writes (each keeps dx, |Ω|, the name and the facets)."""

VTK_FORMATS = (".vtu", ".vtk")
"""The formats of :data:`OUTPUT_FORMATS` written by :func:`compatcloud.io.write_vtk`."""


def _generate(geometry, dx: float, interior: str, seed: int | None, margin: float, pair_gap: float):
    """The cloud of ``geometry`` (a shape name or a surface file) at spacing dx, its
    interior nodes at least margin·dx from the facets, and the facets of the file
    (F, d, d; None for a shape, whose facets are the cloud's). A file's surface is
    refined with no piece shorter than min(pair_gap, 1)·dx
    (:class:`~compatcloud.geometry.surfaces.Surface`'s ``refine_floor``): its refinement puts no
    two boundary nodes closer than the pair floor."""
    if isinstance(geometry, str) and geometry in SHAPES and not SHAPES[geometry].needs:
        cloud = domain_cloud(geometry, dx=dx, interior=interior, seed=seed, margin=margin)
        return cloud, None
    path = _surface_file(geometry)
    from ..geometry.surfaces import Surface, cloud_inside, read_surface

    vertices, facets, _ = read_surface(path)
    try:
        surface = Surface(vertices, facets, refine_floor=min(pair_gap, 1.0))  # read once
    except InputError as error:
        raise InputError(f"{path}: {error}", argument="geometry") from None
    cloud = cloud_inside(surface, dx=dx, interior=interior, seed=seed, margin=margin)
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


def quality(
    cloud: Cloud,
    gradient: str = "sph",
    surface_corners: np.ndarray | None = None,
    kernels: Sequence[tuple[str, float]] = PACK_KERNELS,
) -> dict:
    """The quality of ``cloud`` (:mod:`compatcloud.workflow.packing`; ``defect_before`` excepted)
    for the ``gradient`` with each of the ``kernels`` ((kernel, hfac) pairs; the volumes
    are the first's): ``surface_corners`` (F, d, d) are the facets boundary_gap is
    measured to (None: the cloud's own facets)."""
    operators = [Operators(cloud, gradient, kernel=k, hfac=hfac) for k, hfac in kernels]
    defects = {
        kernel_label(k, hfac): ops.defect_norm() for (k, hfac), ops in zip(kernels, operators)
    }
    ops = operators[0]
    inner = cloud.interior
    distance, _ = cKDTree(cloud.points).query(cloud.points, k=2)
    nearest = distance[:, 1] / cloud.dx
    spacing = nearest[inner]
    own_corners = None if cloud.facets is None else np.ascontiguousarray(cloud.points[cloud.facets])
    corners = own_corners if surface_corners is None else surface_corners
    on_wall = np.ascontiguousarray(cloud.points[cloud.boundary])
    gap = _core.wall_distances(on_wall, corners, cloud.dx) if corners is not None else [0.0]
    far = _beyond_the_wall_layers(cloud, own_corners)
    volumes = ops.volumes[inner]
    return {
        "N": cloud.n_nodes,
        "boundary_nodes": int(cloud.boundary.sum()),
        "dx": cloud.dx,
        "defects": defects,
        "defect_after": max(defects.values()),
        "volume_cv": _cv(volumes),
        "volume_min": float(volumes.min() / volumes.mean()),
        "volume_max": float(volumes.max() / volumes.mean()),
        "volume_cv_wall": _cv(volumes[~far]),
        "volume_cv_far": _cv(volumes[far]),
        "far_nodes": int(far.sum()),
        "spacing_min": float(nearest.min()),
        "spacing_min_interior": float(spacing.min()),
        "spacing_mean": float(spacing.mean()),
        "spacing_cv": _cv(spacing),
        "spacing_cv_far": _cv(spacing[far]),
        "boundary_gap": float(np.max(gap) / cloud.dx),
    }


def _checked_kernels(kernels) -> list[tuple[str, float]]:
    """``kernels`` as checked (kernel, hfac) pairs, or InputError naming the entry."""
    pairs = list(kernels) if not isinstance(kernels, str) else [kernels]
    if not pairs:
        raise InputError("kernels must name at least one (kernel, hfac) pair", argument="kernels")
    return [check_kernel_pair(entry, f"kernels[{k}]", "kernels") for k, entry in enumerate(pairs)]


def kernel_label(kernel: str, hfac: float) -> str:
    """How the report names a (kernel, hfac) pair: "wendland_c2 h=1.3dx"."""
    return f"{kernel} h={hfac:g}dx"


def _beyond_the_wall_layers(cloud: Cloud, corners: np.ndarray | None) -> np.ndarray:
    """Which interior nodes (a mask over them) lie at least FAR_FROM_WALL·dx from the
    facets ``corners`` (F, d, d) (none without facets)."""
    inner = np.ascontiguousarray(cloud.points[cloud.interior])
    if corners is None:
        return np.zeros(len(inner), bool)
    reach = FAR_FROM_WALL * cloud.dx
    return _core.wall_distances(inner, corners, reach) >= reach


def _cv(values: np.ndarray) -> float:
    """std/mean of ``values`` (NaN when empty)."""
    return float(values.std() / values.mean()) if values.size else float("nan")


class Packed(NamedTuple):
    """What :func:`packed_cloud` returns: the adaptation's result (its cloud is the packed
    cloud), the facets of the geometry's own surface (F, d, d; None for a shape), the
    seconds of generating and of packing, and the checked kernels and tolerance it
    packed for."""

    result: AdaptResult
    surface_corners: np.ndarray | None
    seconds: dict
    kernels: list[tuple[str, float]]
    tol: float | None

    @property
    def reached(self) -> bool:
        """Whether the adaptation did what was asked: reach ``tol``, or without one,
        level off (stagnation) before max_iter."""
        reason = self.result.reason
        return reason == "tolerance" or (self.tol is None and reason == "stagnation")


def packed_cloud(
    geometry,
    *,
    dx: float,
    gradient: str = "sph",
    kernels: Sequence[tuple[str, float]] = PACK_KERNELS,
    tol: float | None = DEFAULT_TOL,
    interior: str = "grid",
    seed: int | None = None,
    margin: float = MARGIN,
    pair_gap: float = PAIR_GAP,
    max_iter: int = 500,
    progress: bool | None = None,
) -> Packed:
    """The cloud of ``geometry`` (a shape name of :data:`compatcloud.SHAPES` that needs
    no parameter, or a surface file :func:`compatcloud.surface_cloud` reads) at spacing
    ``dx`` from the start nodes ``interior`` (a grid by default, as packers start from a
    lattice) kept ``margin``·dx off the facets (MARGIN), adapted until the
    ``gradient``'s ‖∇*1‖ ≤ ``tol`` for each of the ``kernels`` ((kernel, hfac) pairs;
    PACK_KERNELS) (:func:`compatcloud.adapt`), or with ``tol`` None (DEFAULT_TOL) until
    PACK_PATIENCE iterations bring no new best, with no pair of an interior node closer
    than ``pair_gap``·dx (PAIR_GAP) unless two boundary nodes are."""
    kernels = _checked_kernels(kernels)
    pair_gap = check_positive(pair_gap, "pair_gap")
    (kernel, hfac), *also = kernels
    seconds = {}
    start = time.perf_counter()
    cloud, surface_corners = _generate(geometry, dx, interior, seed, margin, pair_gap)
    seconds["generate"] = time.perf_counter() - start
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the reason is reported instead
        result = adapt(
            cloud, gradient=gradient, kernel=kernel, hfac=hfac, also=also,
            pair_gap=pair_gap, max_iter=max_iter, progress=progress,
            **({"tol": 0.0, "patience": PACK_PATIENCE} if tol is None else {"tol": tol}),
        )  # fmt: skip
    seconds["pack"] = time.perf_counter() - start
    return Packed(result, surface_corners, seconds, kernels, tol)


def pack(geometry, output, *, dx: float, gradient: str = "sph", **options) -> tuple[Cloud, dict]:
    """:func:`packed_cloud` of ``geometry`` at spacing ``dx`` with ``options`` (its
    keywords), written to ``output`` (.vtu, .vtk, .csv or .npz; checked before any work:
    :func:`compatcloud.workflow.paths.check_output`); returns the packed cloud and its
    report (:mod:`compatcloud.workflow.packing`; the ``tol``, ``reason`` and
    ``iterations`` of the adaptation too)."""
    output = check_output(output, "output", suffixes=OUTPUT_FORMATS, what="a packed cloud")
    packed = packed_cloud(geometry, dx=dx, gradient=gradient, **options)
    result, seconds = packed.result, dict(packed.seconds)
    start = time.perf_counter()
    if output.suffix.lower() in VTK_FORMATS:
        write_vtk(output, result.cloud, gradient=gradient)
    else:
        save_cloud(output, result.cloud)
    seconds["write"] = time.perf_counter() - start
    report = {
        "geometry": str(geometry),
        "gradient": gradient,
        "tol": packed.tol,
        "reached": packed.reached,
        "defect_before": result.initial_norm,
        **quality(result.cloud, gradient, packed.surface_corners, packed.kernels),
        "reason": result.reason,
        "iterations": result.iterations,
        "seconds": seconds,
        "output": str(output),
    }
    return result.cloud, report


def _stopped(report: dict) -> str:
    """Why the adaptation stopped, as the report line says it."""
    if report["tol"] is None and report["reason"] == "stagnation":
        return "levelled off"
    return report["reason"]


def format_report(report: dict) -> str:
    """The report as the lines ``compatcloud pack`` prints."""
    s = report["seconds"]
    return "\n".join(
        [
            f"{report['geometry']}: {report['N']:,} nodes ({report['boundary_nodes']:,} on "
            f"the boundary), dx = {report['dx']:.4g}",
            f"‖∇^{report['gradient'].upper()}*1‖ {report['defect_before']:.3g} → "
            f"{report['defect_after']:.3g} ("
            + ("no tol" if report["tol"] is None else f"tol {report['tol']:g}")
            + f": {_stopped(report)}, "
            f"{report['iterations']} iterations); by kernel: "
            + ", ".join(f"{label} {value:.3g}" for label, value in report["defects"].items()),
            f"Shepard volumes: CV {report['volume_cv']:.3f} (wall layers "
            f"{report['volume_cv_wall']:.3f}, beyond {report['volume_cv_far']:.3f}), "
            f"min/mean {report['volume_min']:.3f}, max/mean {report['volume_max']:.3f}",
            f"nearest-neighbour distance / dx: min {report['spacing_min']:.3f} (from an "
            f"interior node {report['spacing_min_interior']:.3f}), mean "
            f"{report['spacing_mean']:.3f}, CV {report['spacing_cv']:.3f} (beyond the wall "
            f"layers {report['spacing_cv_far']:.3f}, {report['far_nodes']:,} nodes)",
            f"boundary nodes off the surface: at most {report['boundary_gap']:.2g} dx",
            f"seconds: generate {s['generate']:.2f}, pack {s['pack']:.2f}, write {s['write']:.2f}",
            f"written: {report['output']}",
        ]
    )
