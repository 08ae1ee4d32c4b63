"""compatcloud: meshless operators on point clouds whose differentiation and integration
are compatible.

A whole diffusion study in a few lines (SPEC.md fixes the notation)::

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

from __future__ import annotations

from .adapt import ADAPT_METHODS, AdaptResult, adapt
from .cloud import Cloud
from .clouds import (
    INTERIOR_KINDS,
    ball,
    box,
    disc,
    from_arrays,
    l_shape,
    polygon,
    rectangle,
    unit_cube,
    unit_square,
)
from .correction import CorrectionReport, correct, correction_system
from .diffusion import (
    SOLVERS,
    ManufacturedCase,
    cube_case,
    default_case,
    diffusion_matrix,
    fitted_order,
    sine_case,
    solve_diffusion,
    solve_spd,
    talk_case,
)
from .errors import CompatCloudError, ConvergenceError, DegenerateNodesError, InputError
from .kernels import KERNELS, kernel
from .neighbours import Neighbours, neighbours
from .norms import interior_rms
from .operators import GRADIENTS, VOLUMES, Operators, defect, operators, uniform_volumes

__version__ = "0.1.0"

__all__ = [
    "ADAPT_METHODS",
    "AdaptResult",
    "CorrectionReport",
    "adapt",
    "correct",
    "correction_system",
    "GRADIENTS",
    "INTERIOR_KINDS",
    "KERNELS",
    "SOLVERS",
    "VOLUMES",
    "Cloud",
    "CompatCloudError",
    "ConvergenceError",
    "DegenerateNodesError",
    "InputError",
    "ManufacturedCase",
    "Neighbours",
    "Operators",
    "ball",
    "box",
    "cube_case",
    "default_case",
    "defect",
    "diffusion_matrix",
    "disc",
    "fitted_order",
    "from_arrays",
    "interior_rms",
    "kernel",
    "l_shape",
    "neighbours",
    "operators",
    "polygon",
    "rectangle",
    "sine_case",
    "solve_diffusion",
    "solve_spd",
    "talk_case",
    "unit_cube",
    "unit_square",
    "uniform_volumes",
]
