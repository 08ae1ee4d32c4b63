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
(neighbours, ∇*1, the wall-respecting update) runs in the Rust core. For the built-in
Taylor–Green fields (:func:`taylor_green`, :func:`taylor_green_3d`, also as a
``functools.partial`` fixing ``cells``) a whole stage is one call of the core
(``MovingState.rate``: the stage's positions, the field, ∇*1 and the rate), with the
same bits as the NumPy stages any other callable goes through.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable
from functools import partial
from typing import NamedTuple

import numpy as np
from tqdm.auto import tqdm

from . import _core
from .cloud import Cloud
from .errors import InputError
from .kernels import DEFAULT_KERNEL, check_kernel
from .norms import interior_rms
from .operators import DEFAULT_HFAC, check_gradient, check_hfac

MANY_STEPS = 100_000
"""advect warns when a run needs more steps than this (a stiff ALE term, γρ large)."""

__all__ = [
    "INTEGRATORS",
    "ale_stiffness",
    "SHIFTS",
    "TANGENT_SHAPES",
    "VELOCITIES",
    "AdvectResult",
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
#: accuracy of the stiffness estimate ρ (see the module docstring).
LIMIT_TOLERANCE = 1e-6

Velocity = Callable[[np.ndarray, float], np.ndarray]


def taylor_green(points: np.ndarray, t: float = 0.0, *, cells: int = 1) -> np.ndarray:
    """The Taylor–Green field v = (sin kx cos ky, −cos kx sin ky), k = cells·π.

    Divergence-free, |v| ≤ 1; v·n = 0 on every line x = m/cells, y = m/cells, hence on
    the walls of [0, 1]² (``cells=1``, the talk's field) and, with ``cells=2``, of the
    L-shape [0, 1]² ∖ [1/2, 1]². Steady (``t`` is ignored). Lengths in domain units,
    v in lengths per unit time. Evaluated by the core, in parallel and vectorised: its
    sines and cosines are within 1 ulp of libm's for |kx| ≤ 100 (2 ulp to 10⁵, libm's
    beyond), so v is within a few ulp of the NumPy expression.
    """
    return _core.taylor_green(_field_points(points, 2, "taylor_green"), _cells(cells))


def taylor_green_3d(points: np.ndarray, t: float = 0.0, *, cells: int = 1) -> np.ndarray:
    """A 3D Taylor–Green field on the unit cube, k = cells·π:

        v = (sin kx cos ky cos kz, cos kx sin ky cos kz, −2 cos kx cos ky sin kz).

    ∇·v = k cos kx cos ky cos kz (1 + 1 − 2) = 0, and each component vanishes on the
    walls normal to it (sin kx = 0 at x = 0, 1/cells, …), so v·n = 0 on the walls of
    [0, 1]³. |v| ≤ 2, reached in z on the cell edges x, y ∈ {0, 1/cells, …}, z = 1/(2
    cells). Steady; units as :func:`taylor_green`.
    """
    return _core.taylor_green(_field_points(points, 3, "taylor_green_3d"), _cells(cells))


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
    "taylor_green_2x2": partial(taylor_green, cells=2),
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
"""The domain shapes (:data:`compatcloud.clouds.SHAPES`, at their default geometry)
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


class AdvectResult(NamedTuple):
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


def _core_field(velocity, dim: int) -> int | None:
    """The number of cells when ``velocity`` is the Taylor–Green field of the cloud's
    dimension (:func:`taylor_green` in 2D, :func:`taylor_green_3d` in 3D, or a
    ``functools.partial`` of it that fixes ``cells`` only), which the core then evaluates
    inside its fused stages (:meth:`compatcloud._core.MovingState.rate`, the same bits);
    None for any other callable, which is called once per stage."""
    func, keywords = velocity, {}
    if isinstance(velocity, partial) and not velocity.args:
        func, keywords = velocity.func, velocity.keywords
    fits = (func is taylor_green and dim == 2) or (func is taylor_green_3d and dim == 3)
    if not fits or set(keywords) - {"cells"}:
        return None
    return _cells(keywords.get("cells", 1))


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
    caller's order and scatters back to it run through memory almost in sequence (at
    10⁵ Halton nodes an evaluation of ∇*1 took 11.5 ms in the cloud's order, 8.8 ms in
    this one; see benchmarks/README.md, fifth round)."""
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
    shift: str = "ale",
    residual: str = "sph",
    fickian_a: float = 2.0,
    kernel: str = DEFAULT_KERNEL,
    hfac: float = DEFAULT_HFAC,
    integrator: str = "rk2",
    dt: float | None = None,
    cfl: float = 0.25,
    diffusion_number: float | None = None,
    samples: int = 20,
    snapshots: bool = False,
    min_gap: float = 1e-3,
    progress: bool | None = None,
) -> AdvectResult:
    """Advects the interior nodes of ``cloud`` with ``velocity`` until ``t_end``.

    ``velocity(points (N, d), t) -> (N, d)``: any vectorised callable of the positions
    (see :func:`taylor_green`, :func:`rigid_rotation`); it is called with the nodes in
    an internal, spatially sorted order, and the result comes back in the cloud's order.
    ``gamma``: a float or a :class:`ScaledGamma`. ``shift``: "ale", "fickian" or
    "transport" (module docstring); ``residual``: the gradient whose dual drives "ale".
    ``integrator``: "rk2" or "rk4". ``dt``: the step (default: the largest both limits
    allow, see ``cfl`` and ``diffusion_number``, and the module docstring). ``samples``:
    number of history samples; ``snapshots``: keep the positions at those times.
    ``min_gap``: interior nodes never come closer than min_gap·dx to the boundary facets
    (nor closer than they are). Returns :class:`AdvectResult`.
    """
    if not isinstance(cloud, Cloud):
        raise InputError("cloud must be a compatcloud.Cloud", argument="cloud")
    if not callable(velocity):
        raise InputError("velocity must be a callable of (points, t)", argument="velocity")
    t_end = float(t_end)
    if not (np.isfinite(t_end) and t_end > 0.0):
        raise InputError(f"t_end must be positive and finite, got {t_end}", argument="t_end")
    if shift not in SHIFTS:
        raise InputError(
            f"unknown shift {shift!r}; expected one of {', '.join(SHIFTS)}", argument="shift"
        )
    if integrator not in INTEGRATORS:
        raise InputError(
            f"unknown integrator {integrator!r}; expected one of {', '.join(INTEGRATORS)}",
            argument="integrator",
        )
    residual = (
        "adami"
        if shift == "transport"
        else ("sph" if shift == "fickian" else check_gradient(residual))
    )
    kernel = check_kernel(kernel)
    h = check_hfac(hfac) * cloud.dx
    g_value = gamma.value(h) if isinstance(gamma, ScaledGamma) else float(gamma)
    if not (np.isfinite(g_value) and g_value >= 0.0):
        raise InputError(f"gamma must be finite and ≥ 0, got {g_value}", argument="gamma")
    if cloud.facets is None:
        raise InputError(
            "the cloud has no boundary facets: pass facets= to Cloud", argument="cloud"
        )
    start = time.perf_counter()
    n, d = cloud.points.shape
    # the loop runs in cell order (see _cell_order); `order[k]` is the node of row k
    order = _cell_order(cloud.points, h)
    restore = np.empty_like(order)
    restore[order] = np.arange(n)
    movable = cloud.interior[order]  # (fancy indexing: fresh, contiguous copies)
    facets = np.ascontiguousarray(cloud.points[cloud.facets])
    probe = 2.0 * cloud.dx
    wall = _core.wall_distances(cloud.points, facets, probe)[order]

    x = cloud.points[order]
    v0 = _velocity_of(velocity, x, 0.0, n, d, order)
    vmax = float(np.sqrt(np.einsum("ij,ij->i", v0, v0)[movable].max(initial=0.0)))
    strength = fickian_a * h * vmax if shift == "fickian" else g_value
    lists = _core.MovingState(cloud.surface[order], kernel, h, residual, "shepard", skin=SKIN * h)
    if strength == 0.0:
        diffusive, rule = math.inf, "none (γ = 0)"
    elif diffusion_number is None:
        # (in the cloud's order, so that ρ does not depend on the loop's)
        rho = ale_stiffness(
            lambda y: lists.evaluate(y[order])[0][restore],
            cloud.points,
            cloud.interior,
            cloud.dx,
        )
        diffusive, rule = 1.0 / (strength * rho), f"1/(γρ), ρh² = {rho * h * h:.3g}"
    else:
        if not (np.isfinite(diffusion_number) and diffusion_number > 0):
            raise InputError(
                f"diffusion_number must be positive, got {diffusion_number}",
                argument="diffusion_number",
            )
        diffusive, rule = diffusion_number * h**2 / strength, f"{diffusion_number:g}·h²/γ"
    limits = {
        "advective": cfl * cloud.dx / vmax if vmax > 0 else math.inf,
        "diffusive": diffusive,
    }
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
            stacklevel=2,
        )

    # with no ALE term (γ = 0) the stages need the velocity only; ∇*1 is evaluated at
    # the sample times, for the history
    needs_defect = strength > 0.0
    # the Taylor–Green field: each stage is one call of the core (y = x + dt·k, v(y),
    # ∇*1(y), k = v − c), with c = scale·∇*1, or scale·|v|·∇*1 for the Fickian shift
    cells = _core_field(velocity, d)
    scale = (fickian_a * h if shift == "fickian" else g_value) if needs_defect else 0.0

    def state(x: np.ndarray, v: np.ndarray):
        """(∇*1 (N, d), volumes, c (N, d)) at positions x with velocities v."""
        g, vol, _ = lists.evaluate(x)
        if shift == "fickian":
            speed = np.sqrt(np.einsum("ij,ij->i", v, v))
            c = (fickian_a * h * speed)[:, None] * g
        else:
            c = g_value * g
        return g, vol, c

    def rate(
        x: np.ndarray,
        t: float,
        sampled: bool = False,
        offset=None,
        dt: float = 0.0,
        heun: float | None = None,
    ):
        """(dx/dt (N, d), and (∇*1, volumes, c) when computed or ``sampled``) at
        y = x + dt·offset (y = x without offset), time t; with ``heun`` = w the increment
        w·(offset + dx/dt) in place of dx/dt."""
        if cells is not None:
            out = lists.rate(
                x,
                movable,
                "taylor_green",
                cells,
                scale,
                shift == "fickian",
                offset,
                dt,
                sampled,
                heun,
            )
            return (out[0], out[1:]) if sampled else (out, None)
        if offset is not None:
            x = x + dt * offset
        v = _velocity_of(velocity, x, t, n, d, order)
        extra = state(x, v) if needs_defect or sampled else None
        k = v - extra[2] if needs_defect else v.copy()
        k[fixed] = 0.0
        if heun is not None:
            k = heun * (offset + k)
        return k, extra

    sample_every = max(1, steps // max(1, samples))
    times, defects, c_norms, snaps = [], [], [], [] if snapshots else None

    def record(t, extra, x):
        g, vol, c = extra
        times.append(t)
        defects.append(interior_rms(g, vol, movable))
        c_norms.append(interior_rms(c, vol, movable))
        if snaps is not None:
            snaps.append(x[restore])

    t = 0.0
    fixed = ~movable
    spacing = np.full(n, cloud.dx)
    bar = tqdm(
        total=steps, desc="advect", unit="step", disable=None if progress is None else not progress
    )
    k1, extra = rate(x, t, sampled=True)
    record(t, extra, x)
    for index in range(1, steps + 1):
        if integrator == "rk2":
            # (step/2)·(k1 + k2), with the second stage
            increment = rate(x, t + step, offset=k1, dt=step, heun=0.5 * step)[0]
        else:
            half = 0.5 * step
            k2 = rate(x, t + half, offset=k1, dt=half)[0]
            k3 = rate(x, t + half, offset=k2, dt=half)[0]
            k4 = rate(x, t + step, offset=k3, dt=step)[0]
            increment = step / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        x, wall, _ = _core.capped_move(
            x,
            movable,
            np.ascontiguousarray(increment),
            spacing,
            facets,
            wall,
            1e300,
            min_gap * cloud.dx,
            probe,
            True,
        )
        t = index * step
        sampled = index % sample_every == 0 or index == steps
        k1, extra = rate(x, t, sampled)
        if sampled:
            record(t, extra, x)
        bar.update(1)
    bar.close()
    return AdvectResult(
        cloud=cloud.with_points(x[restore]),
        times=np.array(times),
        defect_norms=np.array(defects),
        c_norms=np.array(c_norms),
        snapshots=snaps,
        steps=steps,
        dt=step,
        gamma=g_value,
        seconds=time.perf_counter() - start,
        shift=shift,
        residual=residual,
        kernel=kernel,
        hfac=float(hfac),
    )
