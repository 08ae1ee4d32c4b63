"""compatcloud: meshless operators on point clouds whose differentiation and integration
are compatible.

A whole diffusion study in a few lines (docs/theory.md sets out the notation)::

    >>> import compatcloud as cc
    >>> cloud = cc.unit_square(n=32, interior="halton")
    >>> ops = cc.operators(cloud, gradient="r1", kernel="wendland_c2", hfac=1.3)
    >>> g = ops.defect()                       # ∇*1, shape (N, 2)
    >>> ops.defect_norm() > 1.0                # O(1/h) on a Halton cloud
    True
    >>> case = cc.talk_case()
    >>> u = cc.solve_diffusion(ops, source=case.source, dirichlet=case.exact)
    >>> err = cc.interior_rms(u - case.exact(cloud.points), ops.volumes, cloud.interior)
    >>> bool(err < 1.0)
    True
"""

import importlib as _importlib
from importlib import metadata as _metadata
from types import ModuleType as _ModuleType

from .corrections.order1 import CorrectionReport, correct, correction_system
from .errors import (
    CompatCloudError,
    ConvergenceError,
    DegenerateNodesError,
    InputError,
    SceneError,
    SweepError,
)
from .geometry.cloud import Cloud
from .geometry.facets import boundary_quadrature
from .geometry.generators import (
    INTERIOR_KINDS,
    SHAPES,
    ball,
    box,
    disc,
    from_arrays,
    l_shape,
    polygon,
    rectangle,
    surface,
    unit_cube,
    unit_square,
)
from .geometry.surfaces import surface_cloud, surface_remesh_report
from .io import load_cloud, save_cloud, write_advect_vtk, write_vtk, write_vtk_series
from .motion.adapt import ADAPT_METHODS, AdaptResult, AdaptSteps, Gaps, Stopping, adapt
from .motion.advect import (
    VELOCITIES,
    AdvectResult,
    AdvectSteps,
    AleVelocity,
    Output,
    ScaledGamma,
    TaylorGreen,
    advect,
    hill_vortex,
    rigid_rotation,
    swirl,
    taylor_green,
    taylor_green_3d,
)
from .operators.kernels import KERNELS, kernel
from .operators.neighbours import Neighbours, neighbours
from .operators.nodal import (
    GRADIENTS,
    VOLUMES,
    Operators,
    defect,
    operators,
    uniform_volumes,
    voronoi_volumes,
)
from .operators.norms import interior_rms
from .options import Discretisation
from .solves.diffusion import (
    ManufacturedCase,
    compact_laplacian,
    cube_case,
    default_case,
    diffusion_matrix,
    fit_stabilisation_degrees,
    fit_stabilisation_matrix,
    fitted_order,
    sine_case,
    solve_diffusion,
    solve_general,
    solve_spd,
    talk_case,
)
from .solves.solvers import SOLVERS
from .solves.stabilisation import stabilisation_matrix

_LAZY = {
    "Plan": ("workflow.runner", "Plan"),
    "plan_scene": ("workflow.runner", "plan_scene"),
    "run_plan": ("workflow.runner", "run_plan"),
    "Scene": ("workflow.scene", "Scene"),
    "load_scene": ("workflow.scene", "load_scene"),
    "plots": ("workflow.plots", None),
    "workflow": ("workflow", None),
}
"""Names of the orchestration layer (:mod:`compatcloud.workflow`), imported on first use
so that ``import compatcloud`` loads no scene, study, sweep or plotting code (they are
left out of ``__all__``, so that ``from compatcloud import *`` does not load them
either)."""


def __getattr__(name: str):
    """The lazily imported names of :data:`_LAZY`: ``module.attribute`` (or the module)."""
    if name not in _LAZY:
        raise AttributeError(f"module 'compatcloud' has no attribute {name!r}")
    module_name, attribute = _LAZY[name]
    module = _importlib.import_module(f"{__name__}.{module_name}")
    value = module if attribute is None else getattr(module, attribute)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    """The public names (:data:`__all__` and the orchestration layer's) and the modules."""
    modules = {name for name, value in globals().items() if isinstance(value, _ModuleType)}
    return sorted(set(__all__) | set(_LAZY) | {m for m in modules if not m.startswith("_")})


try:
    # the installed distribution's metadata, whose version maturin takes from Cargo.toml
    __version__ = _metadata.version("compatcloud")
except _metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

__all__ = [
    # clouds and domains
    "Cloud",
    "unit_square",
    "rectangle",
    "disc",
    "polygon",
    "l_shape",
    "box",
    "unit_cube",
    "ball",
    "from_arrays",
    "surface",
    "surface_cloud",
    "surface_remesh_report",
    "boundary_quadrature",
    "SHAPES",
    "INTERIOR_KINDS",
    # neighbours, kernels, volumes
    "neighbours",
    "Neighbours",
    "kernel",
    "KERNELS",
    "uniform_volumes",
    "voronoi_volumes",
    "VOLUMES",
    # operators and the defect
    "operators",
    "Operators",
    "Discretisation",
    "defect",
    "interior_rms",
    "GRADIENTS",
    # diffusion
    "solve_diffusion",
    "diffusion_matrix",
    "solve_spd",
    "solve_general",
    "stabilisation_matrix",
    "fit_stabilisation_matrix",
    "fit_stabilisation_degrees",
    "compact_laplacian",
    "SOLVERS",
    "ManufacturedCase",
    "talk_case",
    "cube_case",
    "sine_case",
    "default_case",
    "fitted_order",
    # corrections
    "correct",
    "CorrectionReport",
    "correction_system",
    # adaptation
    "adapt",
    "AdaptResult",
    "Stopping",
    "AdaptSteps",
    "Gaps",
    "ADAPT_METHODS",
    # dynamics
    "advect",
    "AdvectResult",
    "AleVelocity",
    "AdvectSteps",
    "Output",
    "ScaledGamma",
    "TaylorGreen",
    "taylor_green",
    "taylor_green_3d",
    "swirl",
    "rigid_rotation",
    "hill_vortex",
    "VELOCITIES",
    # files
    "save_cloud",
    "load_cloud",
    "write_vtk",
    "write_vtk_series",
    "write_advect_vtk",
    # errors
    "CompatCloudError",
    "InputError",
    "DegenerateNodesError",
    "ConvergenceError",
    "SceneError",
    "SweepError",
]
