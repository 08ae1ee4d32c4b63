"""Dynamics: advecting a cloud with an ALE compatibility source term (theory §8).

Interior nodes follow dx_i/dt = v(x_i, t) − c_i, boundary nodes stay fixed, with the
ALE velocity

* ``shift="ale"`` (default): c_i = γ ∇*_i 1 for the dual of ``residual`` (SPH by
  default; R0, R1, Adami too), the talk's correction;
* ``shift="fickian"``: Lind et al. (2012) Fickian shifting written as a velocity,
  c_i = A h |v_i| ∇C_i with ∇C_i = Σ_j V_j ∇W_ij the SPH gradient of the Shepard
  concentration (the displacement per step is δr_i = −A h |v_i| dt ∇C_i);
* ``shift="transport"``: Adami et al. (2013) transport-velocity background pressure,
  c_i = γ ∇^{Adami*}_i 1 = (γ/V_i) Σ_j (V_i² + V_j²) ∇W_ij with Shepard volumes.

The time step obeys both explicit limits: advective dt ≤ cfl · dx / max|v| and
diffusive dt ≤ 1 / (γ ρ), half the real-axis stability limit 2/(γ ρ) of Heun's method
(RK4's is 2.79/(γ ρ)), where ρ is the spectral radius of ∂∇*_i 1/∂x_j on the interior
nodes (units 1/length²), estimated at t = 0 by power iteration on finite-difference
products (:func:`ale_stiffness`; for the Wendland C2 kernel at h = 1.3 dx it comes out
ρ h² ≈ 3.2 for the SPH residual, 6.5 for Adami's, 8–10 for R1). For the Fickian shift γ
is A h max|v|. ``diffusion_number=ν`` replaces the estimate by the fixed limit
dt ≤ ν h²/γ. A user ``dt`` above either limit is refused (InputError naming the
limit); "above" means by more than 10⁻⁶ relative, the accuracy of the estimate of ρ
(its finite-difference products amplify rounding: the same cloud in another node order
gives ρ to about 10⁻⁹). RK2 (Heun) and
RK4; the velocity callable is evaluated once per stage for all nodes, everything else
(neighbours, ∇*1, the wall-respecting update) runs in the Rust core. For a
:class:`TaylorGreen` field object (``taylor_green``, ``taylor_green_3d``,
``TaylorGreen(cells=2)``) a whole stage is one call of the core
(``MovingState.rate``: the stage's positions, the field, ∇*1 and the rate), with the
same bits as the NumPy stages any other callable goes through.
"""

from __future__ import annotations

import math
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple, TypedDict

import numpy as np
from tqdm.auto import tqdm

from .. import _core
from ..errors import InputError, check_choice, check_positive
from ..geometry.cloud import Cloud
from ..operators.kernels import DEFAULT_KERNEL, check_kernel
from ..operators.nodal import DEFAULT_HFAC, GRADIENTS, check_gradient, check_hfac
from ..operators.norms import interior_rms
from ..options import (
    OptionGroup,
    check_count,
    check_non_negative,
    check_optional_positive,
    gather,
    settle,
)

if sys.version_info >= (3, 11):  # resolvable by typing.get_type_hints
    from typing import Unpack
elif TYPE_CHECKING:
    from typing_extensions import Unpack

MANY_STEPS = 100_000
"""advect warns when a run needs more steps than this (a stiff ALE term, γρ large)."""

__all__ = [
    "INTEGRATORS",
    "ale_stiffness",
    "SHIFTS",
    "TANGENT_SHAPES",
    "VELOCITIES",
    "AdvectFields",
    "AdvectResult",
    "AdvectSteps",
    "AleVelocity",
    "Output",
    "ScaledGamma",
    "advect",
    "default_velocity",
    "hill_vortex",
    "rigid_rotation",
    "swirl",
    "taylor_green",
    "taylor_green_3d",
]

INTEGRATORS = ("rk2", "rk4")

SKIN = 0.4
"""Neighbour lists are built at 2h + SKIN·h and reused until a node moved SKIN·h/2."""
SHIFTS = ("ale", "fickian", "transport")
#: A user dt may exceed a step limit by this much (relative) before it is refused: the
#: accuracy of the stiffness estimate ρ (see :mod:`compatcloud.motion.advect`).
LIMIT_TOLERANCE = 1e-6

Velocity = Callable[[np.ndarray, float], np.ndarray]


@dataclass(frozen=True)
class TaylorGreen:
    """The Taylor–Green field, k = cells·π, as a field object: ``field(points, t)``
    evaluates it, and :func:`advect` recognises it and evaluates it inside the core's
    fused stages (one call of the core per stage instead of a call of the field, the
    same bits).

    In 2D (``dim=2``): v = (sin kx cos ky, −cos kx sin ky). Divergence-free, |v| ≤ 1;
    v·n = 0 on every line x = m/cells, y = m/cells, hence on the walls of [0, 1]²
    (``cells=1``, the talk's field) and, with ``cells=2``, of the L-shape
    [0, 1]² ∖ [1/2, 1]².

    In 3D (``dim=3``): v = (sin kx cos ky cos kz, cos kx sin ky cos kz,
    −2 cos kx cos ky sin kz). ∇·v = k cos kx cos ky cos kz (1 + 1 − 2) = 0, and each
    component vanishes on the walls normal to it, so v·n = 0 on the walls of [0, 1]³;
    |v| ≤ 2.

    Steady (``t`` is ignored). Lengths in domain units, v in lengths per unit time.
    Evaluated by the core, in parallel and vectorised: its sines and cosines are within
    1 ulp of libm's for |kx| ≤ 100 (2 ulp to 10⁵, libm's beyond), so v is within a few
    ulp of the NumPy expression. ``cells=`` in a call evaluates the field of that many
    cells instead.
    """

    cells: int = 1
    dim: int = 2

    def __post_init__(self) -> None:
        object.__setattr__(self, "cells", _cells(self.cells))
        if self.dim not in (2, 3):
            raise InputError(f"dim must be 2 or 3, got {self.dim!r}", argument="dim")

    def __call__(self, points: np.ndarray, t: float = 0.0, *, cells: int | None = None):
        name = "taylor_green" if self.dim == 2 else "taylor_green_3d"
        cells = self.cells if cells is None else _cells(cells)
        return _core.taylor_green(_field_points(points, self.dim, name), cells)


def _field_points(points, dim: int, field: str) -> np.ndarray:
    """``points`` as a C-contiguous float64 (N, dim) array for the core's fields."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != dim:
        raise InputError(
            f"{field} takes points of shape (N, {dim}), got {points.shape}", argument="points"
        )
    return points


def _cells(cells) -> int:
    """The number of Taylor–Green cells per unit length, a positive integer."""
    try:
        whole = not isinstance(cells, bool) and float(cells).is_integer()
    except (TypeError, ValueError):
        whole = False
    if not (whole and 0 < cells < 2**31):
        raise InputError(f"cells must be a positive integer, got {cells!r}", argument="cells")
    return int(cells)


taylor_green = TaylorGreen(cells=1, dim=2)
"""The talk's Taylor–Green field on the unit square (one cell): :class:`TaylorGreen`."""

taylor_green_3d = TaylorGreen(cells=1, dim=3)
"""The 3D Taylor–Green field on the unit cube (one cell): :class:`TaylorGreen`."""


def rigid_rotation(center=(0.5, 0.5), omega: float = 2 * np.pi) -> Velocity:
    """v = ω e_z × (x − c): a rigid rotation about ``center`` (2D) at ``omega`` rad/s."""
    c = np.asarray(center, dtype=np.float64)

    def velocity(points: np.ndarray, t: float = 0.0) -> np.ndarray:
        r = points[:, :2] - c
        return omega * np.stack([-r[:, 1], r[:, 0]], axis=1)

    return velocity


def swirl(center=(0.5, 0.5), radius: float = 0.5, omega: float = 2 * np.pi) -> Velocity:
    """A differential rotation in the disc |x − c| < R (2D):

        v = ω (1 − |r|²/R²) e_z × r,   r = x − c.

    Azimuthal, hence divergence-free and tangent to every circle about c (v·n = 0 on the
    rim, where v = 0); the angular speed falls from ω at c to 0 at the rim, so the flow
    shears the cloud (a rigid rotation would not). ω in rad per unit time.
    """
    c = np.asarray(center, dtype=np.float64)

    def velocity(points: np.ndarray, t: float = 0.0) -> np.ndarray:
        r = points[:, :2] - c
        rate = omega * (1.0 - np.einsum("ij,ij->i", r, r) / radius**2)
        return rate[:, None] * np.stack([-r[:, 1], r[:, 0]], axis=1)

    return velocity


def hill_vortex(center=(0.5, 0.5, 0.5), radius: float = 0.5, speed: float = 1.0) -> Velocity:
    """Hill's spherical vortex inside the ball |x − c| < a, axis z, in its own frame.

    Stokes stream function ψ = (3U/4) ϖ² (1 − (ϖ² + z²)/a²) (ϖ the distance to the axis,
    z along it, from c), i.e. with r = x − c:

        v = (3U/2a²) (r_x r_z, r_y r_z, a² − 2(r_x² + r_y²) − r_z²).

    ∇·v = (3U/2a²)(r_z + r_z − 2 r_z) = 0, and r·v = (3U/2) r_z (1 − |r|²/a²) = 0 on
    the sphere (ψ = 0 there): v·n = 0. The core is a vortex ring; on the axis at c the
    speed is 3U/2. U = ``speed`` in lengths per unit time.
    """
    c = np.asarray(center, dtype=np.float64)
    scale = 1.5 * speed / radius**2

    def velocity(points: np.ndarray, t: float = 0.0) -> np.ndarray:
        r = points - c
        axial = radius**2 - 2.0 * (r[:, 0] ** 2 + r[:, 1] ** 2) - r[:, 2] ** 2
        return scale * np.stack([r[:, 0] * r[:, 2], r[:, 1] * r[:, 2], axial], axis=1)

    return velocity


VELOCITIES: dict[str, Velocity] = {
    "taylor_green": taylor_green,
    "taylor_green_2x2": TaylorGreen(cells=2),
    "swirl": swirl(),
    "rigid_rotation": rigid_rotation(),
    "taylor_green_3d": taylor_green_3d,
    "hill_vortex": hill_vortex(),
}
"""The velocity fields by name (what a scene's ``advection.velocity`` names), each at
its defaults: ``taylor_green`` (the talk's, one cell), ``taylor_green_2x2`` (2 × 2
cells), ``swirl`` and ``rigid_rotation`` about (0.5, 0.5) at 2π rad per unit time,
``taylor_green_3d`` (one cell) and ``hill_vortex`` about (0.5, 0.5, 0.5), a = 0.5,
U = 1. Every one is steady and divergence-free."""

TANGENT_SHAPES: dict[str, tuple[str, ...]] = {
    "taylor_green": ("unit_square",),
    "taylor_green_2x2": ("unit_square", "l_shape"),
    "swirl": ("disc",),
    "rigid_rotation": ("disc",),
    "taylor_green_3d": ("unit_cube",),
    "hill_vortex": ("ball",),
}
"""The domain shapes (:data:`compatcloud.geometry.generators.SHAPES`, at their default geometry)
whose walls each field of :data:`VELOCITIES` is tangent to (v·n = 0)."""


def default_velocity(shape: str) -> str:
    """The name of the vortex field an advection on ``shape`` uses by default: the first
    field of :data:`VELOCITIES` tangent to its walls (unit_square: ``taylor_green``,
    l_shape: ``taylor_green_2x2``, disc: ``swirl``, unit_cube: ``taylor_green_3d``,
    ball: ``hill_vortex``); InputError for a shape no field is tangent to."""
    for name, shapes in TANGENT_SHAPES.items():
        if shape in shapes:
            return name
    fits = sorted({s for shapes in TANGENT_SHAPES.values() for s in shapes})
    raise InputError(
        f"no velocity field is tangent to the walls of {shape!r}; the advection runs on "
        f"{', '.join(fits)}",
        argument="domain",
    )


class ScaledGamma(NamedTuple):
    """γ = coefficient · h^power (the talk's scaling is power 1/2)."""

    coefficient: float
    power: float = 0.5

    def value(self, h: float) -> float:
        return self.coefficient * h**self.power


@dataclass(frozen=True)
class AleVelocity(OptionGroup):
    """The ALE velocity c_i of :func:`advect` but for its strength γ (theory §8; see
    :mod:`compatcloud.motion.advect`).

    ``shift``: "ale" (c_i = γ ∇*_i 1), "fickian" (Lind et al.'s Fickian shifting,
    c_i = A h |v_i| ∇C_i) or "transport" (Adami et al.'s background pressure,
    c_i = γ ∇^{Adami*}_i 1) (:data:`SHIFTS`). ``residual``: the gradient whose dual ∇*1
    drives "ale" and is measured (:data:`~compatcloud.operators.nodal.GRADIENTS`; "transport"
    uses "adami", "fickian" "sph", whatever is given). ``kernel`` and ``hfac``: the
    kernel W and the smoothing length h = hfac·dx of that dual, with Shepard volumes.
    ``fickian_a``: Lind's dimensionless A ≥ 0 of "fickian".
    """

    shift: str = "ale"
    residual: str = "sph"
    kernel: str = DEFAULT_KERNEL
    hfac: float = DEFAULT_HFAC
    fickian_a: float = 2.0

    def __post_init__(self) -> None:
        check_choice(self.shift, SHIFTS, "shift")
        if str(self.residual).lower() not in GRADIENTS:  # check_gradient, naming residual
            check_choice(self.residual, GRADIENTS, "residual", what="residual gradient")
        check_kernel(self.kernel)
        settle(
            self,
            hfac=check_positive(self.hfac, "hfac"),
            fickian_a=check_non_negative(self.fickian_a, "fickian_a"),
        )


@dataclass(frozen=True)
class AdvectSteps(OptionGroup):
    """The time steps of :func:`advect`.

    ``integrator``: "rk2" (Heun) or "rk4" (:data:`INTEGRATORS`). ``dt``: the step, in
    the velocity's time unit (> 0; None: the largest both limits allow; a given dt
    above a limit is refused). ``cfl``: the advective limit dt ≤ cfl·dx/max|v| (> 0).
    ``diffusion_number``: ν > 0 fixes the diffusive limit at dt ≤ ν h²/γ (None: dt ≤
    1/(γρ), ρ the stiffness of ∇*1 measured at t = 0, :func:`ale_stiffness`).
    """

    integrator: str = "rk2"
    dt: float | None = None
    cfl: float = 0.25
    diffusion_number: float | None = None

    def __post_init__(self) -> None:
        check_choice(self.integrator, INTEGRATORS, "integrator")
        settle(
            self,
            dt=check_optional_positive(self.dt, "dt"),
            cfl=check_positive(self.cfl, "cfl"),
            diffusion_number=check_optional_positive(self.diffusion_number, "diffusion_number"),
        )


@dataclass(frozen=True)
class Output(OptionGroup):
    """What :func:`advect` records and shows.

    ``samples``: about this many history samples (an integer ≥ 0; one every
    max(1, steps // max(1, samples)) steps, and the last); ``snapshots``: keep the
    positions at those times (:attr:`AdvectResult.snapshots`, for
    :func:`compatcloud.write_advect_vtk`); ``progress``: a progress bar on stderr (None:
    only on a terminal).
    """

    samples: int = 20
    snapshots: bool = False
    progress: bool | None = None

    def __post_init__(self) -> None:
        settle(self, samples=check_count(self.samples, "samples", 0))
        for name in ("snapshots", "progress"):
            value = getattr(self, name)
            flag = isinstance(value, (bool, np.bool_, int)) and value in (0, 1)
            if not (flag or (name == "progress" and value is None)):
                allowed = "True or False" + " or None" * (name == "progress")
                raise InputError(f"{name} must be {allowed}, got {value!r}", argument=name)


class AdvectFields(TypedDict, total=False):
    """The fields of :func:`advect`'s groups, as loose keywords (the type of its
    ``**fields``): ``advect(cloud, shift="fickian")`` is
    ``advect(cloud, ale=AleVelocity(shift="fickian"))``."""

    shift: str
    residual: str
    kernel: str
    hfac: float
    fickian_a: float
    integrator: str
    dt: float | None
    cfl: float
    diffusion_number: float | None
    samples: int
    snapshots: bool
    progress: bool | None


@dataclass(frozen=True, repr=False)
class AdvectResult:
    """The advected cloud and its history.

    ``times``, ``defect_norms`` (‖∇*1‖ of the residual), ``c_norms`` (‖c‖): sampled
    histories (interior volume-weighted RMS); ``snapshots``: positions at the sample
    times when asked for; ``dt``: the step; ``gamma``: the γ used; ``shift``,
    ``residual`` (the gradient whose dual ∇*1 was measured), ``kernel`` and ``hfac``: the
    run's settings, so that its snapshots can be measured again (``cc.io``).
    """

    cloud: Cloud
    times: np.ndarray
    defect_norms: np.ndarray
    c_norms: np.ndarray
    snapshots: list | None
    steps: int
    dt: float
    gamma: float
    seconds: float
    shift: str = "ale"
    residual: str = "sph"
    kernel: str = DEFAULT_KERNEL
    hfac: float = DEFAULT_HFAC

    def summary(self) -> str:
        """One line: the time reached, the steps, ‖∇*1‖ first → last, ‖c‖ last, seconds."""
        return (
            f"t = {self.times[-1]:.4g} in {self.steps} steps of {self.dt:.3g}: "
            f"‖∇*1‖ {self.defect_norms[0]:.4g} → {self.defect_norms[-1]:.4g}, "
            f"‖c‖ {self.c_norms[-1]:.3g}, {self.seconds:.3g} s"
        )

    def __repr__(self) -> str:
        kept = "no snapshots" if self.snapshots is None else f"{len(self.snapshots)} snapshots"
        return (
            f"AdvectResult({self.summary()}, γ={self.gamma:.3g}, shift={self.shift!r}, "
            f"residual={self.residual!r}, cloud={self.cloud!r}, {kept})"
        )


def _core_field(velocity, dim: int) -> int | None:
    """The number of cells when ``velocity`` is a :class:`TaylorGreen` field of the
    cloud's dimension, which the core then evaluates inside its fused stages
    (:meth:`compatcloud._core.MovingState.rate`, the same bits); None for any other
    callable, which is called once per stage."""
    if isinstance(velocity, TaylorGreen) and velocity.dim == dim:
        return velocity.cells
    return None


def _velocity_of(velocity, points, t, n, d, order=None) -> np.ndarray:
    """velocity(points, t), checked; ``order``: the cloud's node of each row of
    ``points`` (None: row k is node k), for the error message."""
    values = np.asarray(velocity(points, t), dtype=np.float64)
    if values.shape != (n, d):
        raise InputError(
            f"the velocity must return an array of shape ({n}, {d}), got {values.shape}",
            argument="velocity",
        )
    if not np.all(np.isfinite(values)):
        node = int(np.argwhere(~np.isfinite(values))[0, 0])
        node = node if order is None else int(order[node])
        raise InputError(
            f"the velocity is not finite at node {node}", argument="velocity", node=node
        )
    return values


def _cell_order(points: np.ndarray, cell: float) -> np.ndarray:
    """The nodes sorted by the cells of side ``cell`` (a length) they lie in, row-major
    with x fastest (the order of the core's cell grid, stable in the node index): the
    stage loop keeps its arrays in this order, so that the pair passes' gathers from the
    caller's order and scatters back to it run through memory almost in sequence (an
    evaluation of ∇*1 on a Halton cloud is faster in this order than in the cloud's)."""
    cells = np.floor((points - points.min(axis=0)) / cell).astype(np.int64)
    return np.lexsort(cells.T)


def _frobenius(values: np.ndarray) -> float:
    """√(Σ values²), without BLAS: np.linalg.norm of a whole array calls BLAS's dot, and
    OpenBLAS's threads then spin for a while, taking a core from the core's threads."""
    return math.sqrt(float(np.square(values).sum()))


def ale_stiffness(
    evaluate: Callable[[np.ndarray], np.ndarray],
    points: np.ndarray,
    movable: np.ndarray,
    dx: float,
    iterations: int = 30,
    seed: int = 0,
) -> float:
    """ρ ≈ the spectral radius of the Jacobian J = ∂g_i/∂x_j of a residual g(x) (here
    ∇*1) over the movable nodes, units 1/length² for g in 1/length.

    Power iteration on the finite-difference products J v ≈ (g(x + εv) − g(x))/ε with
    ε = 10⁻⁶ dx, ``iterations`` times from a seeded random start; returns ‖J v‖ for the
    last unit vector v (it approaches ρ from below for a normal J, and may exceed it for
    a non-normal one, which errs on the safe side for a step limit).
    """
    rng = np.random.default_rng(seed)
    base = evaluate(points)
    vector = rng.standard_normal(points.shape)
    vector[~movable] = 0.0
    size = _frobenius(vector)
    if size == 0.0:
        return 0.0
    vector /= size
    eps = 1e-6 * dx
    rho = 0.0
    for _ in range(iterations):
        product = (evaluate(points + eps * vector) - base) / eps
        product[~movable] = 0.0
        rho = _frobenius(product)
        if rho == 0.0:
            return 0.0
        vector = product / rho
    return rho


def advect(
    cloud: Cloud,
    velocity: Velocity = taylor_green,
    t_end: float = 1.0,
    *,
    gamma: float | ScaledGamma = 0.0,
    ale: AleVelocity = AleVelocity(),
    steps: AdvectSteps = AdvectSteps(),
    output: Output = Output(),
    min_gap: float = 1e-3,
    **fields: Unpack[AdvectFields],
) -> AdvectResult:
    """Advects the interior nodes of ``cloud`` with ``velocity`` until ``t_end``.

    ``velocity(points (N, d), t) -> (N, d)``: any vectorised callable of the positions
    (see :class:`TaylorGreen`, :func:`rigid_rotation`); it is called with the nodes in
    an internal, spatially sorted order, and the result comes back in the cloud's order.
    ``gamma``: the strength γ of the ALE term, a float or a :class:`ScaledGamma`.
    ``ale`` (:class:`AleVelocity`): the ``shift`` ("ale", "fickian" or "transport",
    :mod:`compatcloud.motion.advect`), the ``residual`` gradient whose dual drives "ale", the
    ``kernel`` and ``hfac`` of that dual, and ``fickian_a``. ``steps``
    (:class:`AdvectSteps`): the ``integrator`` ("rk2" or "rk4") and the step ``dt``
    (default: the largest both limits allow, see ``cfl`` and ``diffusion_number``, and
    :mod:`compatcloud.motion.advect`). ``output`` (:class:`Output`): the number of history
    ``samples``, ``snapshots`` (keep the positions at those times) and ``progress``.
    ``min_gap``: interior nodes never come closer than min_gap·dx to the boundary facets
    (nor closer than they are).

    ``fields`` (:class:`AdvectFields`): each field of a group may be given as a keyword
    of its own instead, as in earlier versions, with the same meaning and default —
    ``advect(cloud, taylor_green, 1.0, gamma=0.01, shift="fickian", snapshots=True)``
    is ``advect(cloud, taylor_green, 1.0, gamma=0.01,
    ale=AleVelocity(shift="fickian"), output=Output(snapshots=True))``: shift,
    residual, kernel, hfac, fickian_a (``ale``); integrator, dt, cfl, diffusion_number
    (``steps``); samples, snapshots, progress (``output``). A group and one of its
    fields together, or an unknown keyword, is an InputError.

    Returns :class:`AdvectResult`, whose cloud is adapted
    (:attr:`Cloud.adapted <compatcloud.geometry.cloud.Cloud>`) when a shift moved its nodes.
    """
    ale, steps, output = gather(advect, fields, ale=ale, steps=steps, output=output)
    shift, hfac = ale.shift, ale.hfac
    residual, kernel, h, g_value = _checked(cloud, velocity, t_end, gamma, ale)
    t_end = float(t_end)
    start = time.perf_counter()
    stages = _Stages(cloud, velocity, shift, residual, kernel, h, g_value, ale.fickian_a, min_gap)
    count, step = _step_count(stages, t_end, steps.dt, steps.cfl, steps.diffusion_number)
    history = _History(stages, count, output.samples, output.snapshots)
    progress = output.progress
    bar = tqdm(
        total=count, desc="advect", unit="step", disable=None if progress is None else not progress
    )
    x = _integrate(stages, history, steps.integrator, count, step, bar)
    bar.close()
    return AdvectResult(
        cloud=cloud.with_points(x[stages.restore], adapted=stages.scale > 0.0),
        times=np.array(history.times),
        defect_norms=np.array(history.defects),
        c_norms=np.array(history.c_norms),
        snapshots=history.snaps,
        steps=count,
        dt=step,
        gamma=g_value,
        seconds=time.perf_counter() - start,
        shift=shift,
        residual=residual,
        kernel=kernel,
        hfac=float(hfac),
    )


def _checked(cloud, velocity, t_end, gamma, ale: AleVelocity):
    """The checked settings of :func:`advect`: (the residual's gradient, the kernel, h,
    γ), or InputError naming the argument."""
    if not isinstance(cloud, Cloud):
        raise InputError("cloud must be a compatcloud.Cloud", argument="cloud")
    if not callable(velocity):
        raise InputError("velocity must be a callable of (points, t)", argument="velocity")
    t_end = float(t_end)
    if not (np.isfinite(t_end) and t_end > 0.0):
        raise InputError(f"t_end must be positive and finite, got {t_end}", argument="t_end")
    shift = ale.shift
    residual = (
        "adami"
        if shift == "transport"
        else ("sph" if shift == "fickian" else check_gradient(ale.residual))
    )
    kernel = check_kernel(ale.kernel)
    h = check_hfac(ale.hfac) * cloud.dx
    g_value = gamma.value(h) if isinstance(gamma, ScaledGamma) else float(gamma)
    if not (np.isfinite(g_value) and g_value >= 0.0):
        raise InputError(f"gamma must be finite and ≥ 0, got {g_value}", argument="gamma")
    if cloud.facets is None:
        raise InputError(
            "the cloud has no boundary facets: pass facets= to Cloud", argument="cloud"
        )
    return residual, kernel, h, g_value


class _Stages:
    """The stage function of the integrator, dx/dt = v − c at the interior nodes (0 at
    the others), on the nodes in cell order (:func:`_cell_order`: ``order[k]`` is the
    node of row k, ``restore`` its inverse), with c = γ∇*1, or A h |v| ∇*1 for the
    Fickian shift, or nothing at γ = 0."""

    def __init__(self, cloud, velocity, shift, residual, kernel, h, g_value, fickian_a, gap):
        n, d = cloud.points.shape
        self.cloud, self.velocity, self.shift, self.h = cloud, velocity, shift, h
        self.g_value, self.fickian_a, self.n, self.d = g_value, fickian_a, n, d
        self.order = _cell_order(cloud.points, h)
        self.restore = np.empty_like(self.order)
        self.restore[self.order] = np.arange(n)
        self.movable = cloud.interior[self.order]  # (fancy indexing: fresh, contiguous)
        self.fixed = ~self.movable
        self.facets = np.ascontiguousarray(cloud.points[cloud.facets])
        self.probe = 2.0 * cloud.dx
        self.gap = gap * cloud.dx
        self.wall = _core.wall_distances(cloud.points, self.facets, self.probe)[self.order]
        self.x0 = cloud.points[self.order]
        v0 = _velocity_of(velocity, self.x0, 0.0, n, d, self.order)
        speeds = np.einsum("ij,ij->i", v0, v0)[self.movable]
        self.vmax = float(np.sqrt(speeds.max(initial=0.0)))
        self.strength = fickian_a * h * self.vmax if shift == "fickian" else g_value
        self.lists = _core.MovingState(
            cloud.surface[self.order], _core.Operator(kernel, h, residual), skin=SKIN * h
        )
        # with no ALE term (γ = 0) the stages need the velocity only; ∇*1 is evaluated
        # at the sample times, for the history
        self.needs_defect = self.strength > 0.0
        # the Taylor–Green field: each stage is one call of the core (y = x + dt·k, v(y),
        # ∇*1(y), k = v − c), with c = scale·∇*1, or scale·|v|·∇*1 for the Fickian shift
        self.cells = _core_field(velocity, d)
        fickian_scale = fickian_a * h if shift == "fickian" else g_value
        self.scale = fickian_scale if self.needs_defect else 0.0

    def stiffness(self) -> float:
        """ρ of ∇*1 at the start (:func:`ale_stiffness`), in the cloud's order, so that ρ
        does not depend on the loop's."""
        cloud, order, restore = self.cloud, self.order, self.restore
        return ale_stiffness(
            lambda y: self.lists.evaluate(y[order])[0][restore],
            cloud.points,
            cloud.interior,
            cloud.dx,
        )

    def state(self, x: np.ndarray, v: np.ndarray):
        """(∇*1 (N, d), volumes, c (N, d)) at positions x with velocities v."""
        g, vol, _ = self.lists.evaluate(x)
        if self.shift == "fickian":
            speed = np.sqrt(np.einsum("ij,ij->i", v, v))
            c = (self.fickian_a * self.h * speed)[:, None] * g
        else:
            c = self.g_value * g
        return g, vol, c

    def rate(self, x, t, sampled=False, offset=None, dt=0.0, heun=None):
        """(dx/dt (N, d), and (∇*1, volumes, c) when computed or ``sampled``) at
        y = x + dt·offset (y = x without offset), time t; with ``heun`` = w the increment
        w·(offset + dx/dt) in place of dx/dt."""
        if self.cells is not None:
            advection = (
                self.movable,
                ("taylor_green", self.cells),
                (self.scale, self.shift == "fickian"),
            )
            stage = None if offset is None else (offset, dt, heun)
            if sampled:
                rate, *parts = self.lists.rate_parts(x, advection, stage)
                return rate, tuple(parts)
            return self.lists.rate(x, advection, stage), None
        if offset is not None:
            x = x + dt * offset
        v = _velocity_of(self.velocity, x, t, self.n, self.d, self.order)
        extra = self.state(x, v) if self.needs_defect or sampled else None
        k = v - extra[2] if self.needs_defect else v.copy()
        k[self.fixed] = 0.0
        if heun is not None:
            k = heun * (offset + k)
        return k, extra

    def move(self, x: np.ndarray, increment: np.ndarray, spacing: np.ndarray) -> np.ndarray:
        """x + increment at the interior nodes, kept off the walls (the core's capped,
        wall-respecting move, no cap on the length)."""
        x, self.wall, _ = _core.capped_move(
            x,
            (self.movable, np.ascontiguousarray(increment), spacing),
            (self.facets, self.wall),
            (1e300, self.gap, self.probe, True),
        )
        return x


def _step_count(stages: _Stages, t_end, dt, cfl, diffusion_number) -> tuple[int, float]:
    """(steps, step) to t_end: the given ``dt`` if both limits allow it (else
    InputError), or the largest step both allow, the advective cfl·dx/max|v| and the
    diffusive 1/(γρ) (or diffusion_number·h²/γ); a warning above MANY_STEPS steps."""
    h, strength = stages.h, stages.strength
    if strength == 0.0:
        diffusive, rule = math.inf, "none (γ = 0)"
    elif diffusion_number is None:
        rho = stages.stiffness()
        diffusive, rule = 1.0 / (strength * rho), f"1/(γρ), ρh² = {rho * h * h:.3g}"
    else:
        if not (np.isfinite(diffusion_number) and diffusion_number > 0):
            raise InputError(
                f"diffusion_number must be positive, got {diffusion_number}",
                argument="diffusion_number",
            )
        diffusive, rule = diffusion_number * h**2 / strength, f"{diffusion_number:g}·h²/γ"
    vmax, dx = stages.vmax, stages.cloud.dx
    limits = {"advective": cfl * dx / vmax if vmax > 0 else math.inf, "diffusive": diffusive}
    allowed = min(limits.values())
    if dt is None:
        if not math.isfinite(allowed):
            allowed = t_end
        steps = max(1, math.ceil(t_end / allowed))
    else:
        dt = float(dt)
        for name, limit in limits.items():
            if not (dt > 0.0) or dt > limit * (1 + LIMIT_TOLERANCE):
                raise InputError(
                    f"dt = {dt:g} breaks the {name} limit {limit:.3g} "
                    f"(advective cfl·dx/max|v| = {limits['advective']:.3g}, diffusive "
                    f"{rule} = {limits['diffusive']:.3g})",
                    argument="dt",
                )
        steps = max(1, math.ceil(t_end / dt - 1e-9))
    step = t_end / steps
    if steps > MANY_STEPS:
        binding = min(limits, key=limits.get) if dt is None else "given"
        warnings.warn(
            f"advect takes {steps:,} steps of dt = {step:.3g} to t_end = {t_end:g} (the "
            f"{binding} limit: advective {limits['advective']:.3g}, diffusive {rule} = "
            f"{limits['diffusive']:.3g}); a smaller gamma or a larger diffusion_number "
            "takes fewer",
            stacklevel=3,
        )
    return steps, step


class _History:
    """The sampled history of a run: times, ‖∇*1‖, ‖c‖ and (if kept) the positions, in
    the cloud's order, every ``every`` steps and at the last."""

    def __init__(self, stages: _Stages, steps: int, samples: int, snapshots: bool):
        self.stages, self.steps = stages, steps
        self.every = max(1, steps // max(1, samples))
        self.times, self.defects, self.c_norms = [], [], []
        self.snaps = [] if snapshots else None

    def wants(self, index: int) -> bool:
        return index % self.every == 0 or index == self.steps

    def record(self, t: float, extra, x: np.ndarray) -> None:
        g, vol, c = extra
        movable = self.stages.movable
        self.times.append(t)
        self.defects.append(interior_rms(g, vol, movable))
        self.c_norms.append(interior_rms(c, vol, movable))
        if self.snaps is not None:
            self.snaps.append(x[self.stages.restore])


def _integrate(stages: _Stages, history: _History, integrator, steps, step, bar) -> np.ndarray:
    """The loop: ``steps`` steps of RK2 (Heun) or RK4 from the start positions, each
    ending with the wall-respecting move; returns the positions in cell order."""
    x, t = stages.x0, 0.0
    spacing = np.full(stages.n, stages.cloud.dx)
    k1, extra = stages.rate(x, t, sampled=True)
    history.record(t, extra, x)
    for index in range(1, steps + 1):
        if integrator == "rk2":
            # (step/2)·(k1 + k2), with the second stage
            increment = stages.rate(x, t + step, offset=k1, dt=step, heun=0.5 * step)[0]
        else:
            half = 0.5 * step
            k2 = stages.rate(x, t + half, offset=k1, dt=half)[0]
            k3 = stages.rate(x, t + half, offset=k2, dt=half)[0]
            k4 = stages.rate(x, t + step, offset=k3, dt=step)[0]
            increment = step / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        x = stages.move(x, increment, spacing)
        t = index * step
        sampled = history.wants(index)
        k1, extra = stages.rate(x, t, sampled)
        if sampled:
            history.record(t, extra, x)
        bar.update(1)
    return x
