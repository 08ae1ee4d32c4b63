"""Dynamics: advecting a cloud with an ALE compatibility source term (SPEC §8).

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
limit). RK2 (Heun) and
RK4; the velocity callable is evaluated once per stage for all nodes, everything else
(neighbours, ∇*1, the wall-respecting update) runs in the Rust core.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from tqdm.auto import tqdm

from . import _core
from .cloud import Cloud
from .errors import InputError
from .kernels import DEFAULT_KERNEL, check_kernel
from .norms import interior_rms
from .operators import DEFAULT_HFAC, check_gradient, check_hfac

__all__ = [
    "INTEGRATORS",
    "ale_stiffness",
    "SHIFTS",
    "VELOCITIES",
    "AdvectResult",
    "ScaledGamma",
    "advect",
    "rigid_rotation",
    "taylor_green",
]

INTEGRATORS = ("rk2", "rk4")

SKIN = 0.4
"""Neighbour lists are built at 2h + SKIN·h and reused until a node moved SKIN·h/2."""
SHIFTS = ("ale", "fickian", "transport")

Velocity = Callable[[np.ndarray, float], np.ndarray]


def taylor_green(points: np.ndarray, t: float = 0.0) -> np.ndarray:
    """The Taylor–Green field on the unit square: v = (sin πx cos πy, −cos πx sin πy).

    Divergence-free, v·n = 0 on the walls of [0, 1]²; steady (``t`` is ignored).
    """
    x, y = points[:, 0], points[:, 1]
    return np.stack(
        [np.sin(np.pi * x) * np.cos(np.pi * y), -np.cos(np.pi * x) * np.sin(np.pi * y)], axis=1
    )


def rigid_rotation(center=(0.5, 0.5), omega: float = 2 * np.pi) -> Velocity:
    """v = ω e_z × (x − c): a rigid rotation about ``center`` (2D) at ``omega`` rad/s."""
    c = np.asarray(center, dtype=np.float64)

    def velocity(points: np.ndarray, t: float = 0.0) -> np.ndarray:
        r = points[:, :2] - c
        return omega * np.stack([-r[:, 1], r[:, 0]], axis=1)

    return velocity


VELOCITIES: dict[str, Velocity] = {
    "taylor_green": taylor_green,
    "rigid_rotation": rigid_rotation(),
}
"""The velocity fields by name (what a scene's ``advection.velocity`` names):
``taylor_green`` on the unit square, ``rigid_rotation`` about (0.5, 0.5) at 2π rad/s
(v·n = 0 on the disc centred there)."""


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


def _velocity_of(velocity, points, t, n, d) -> np.ndarray:
    values = np.asarray(velocity(points, t), dtype=np.float64)
    if values.shape != (n, d):
        raise InputError(
            f"the velocity must return an array of shape ({n}, {d}), got {values.shape}",
            argument="velocity",
        )
    if not np.all(np.isfinite(values)):
        node = int(np.argwhere(~np.isfinite(values))[0, 0])
        raise InputError(
            f"the velocity is not finite at node {node}", argument="velocity", node=node
        )
    return values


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
    size = np.linalg.norm(vector)
    if size == 0.0:
        return 0.0
    vector /= size
    eps = 1e-6 * dx
    rho = 0.0
    for _ in range(iterations):
        product = (evaluate(points + eps * vector) - base) / eps
        product[~movable] = 0.0
        rho = float(np.linalg.norm(product))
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

    ``velocity(points (N, d), t) -> (N, d)``: any vectorised callable (see
    :func:`taylor_green`, :func:`rigid_rotation`). ``gamma``: a float or a
    :class:`ScaledGamma`. ``shift``: "ale", "fickian" or "transport" (module docstring);
    ``residual``: the gradient whose dual drives "ale". ``integrator``: "rk2" or "rk4".
    ``dt``: the step (default: the largest both limits allow, see ``cfl`` and
    ``diffusion_number``, and the module docstring). ``samples``: number of history
    samples; ``snapshots``: keep the positions at those times. ``min_gap``: interior
    nodes never come closer than min_gap·dx to the boundary facets (nor closer than they
    are). Returns :class:`AdvectResult`.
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
    movable = np.ascontiguousarray(cloud.interior)
    facets = np.ascontiguousarray(cloud.points[cloud.facets])
    probe = 2.0 * cloud.dx
    wall = _core.wall_distances(cloud.points, facets, probe)

    v0 = _velocity_of(velocity, cloud.points, 0.0, n, d)
    vmax = float(np.sqrt(np.einsum("ij,ij->i", v0, v0)[movable].max(initial=0.0)))
    strength = fickian_a * h * vmax if shift == "fickian" else g_value
    lists = _core.MovingState(cloud.surface, kernel, h, residual, "shepard", skin=SKIN * h)
    if strength == 0.0:
        diffusive, rule = math.inf, "none (γ = 0)"
    elif diffusion_number is None:
        rho = ale_stiffness(lambda x: lists.evaluate(x)[0], cloud.points, movable, cloud.dx)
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
            if not (dt > 0.0) or dt > limit * (1 + 1e-12):
                raise InputError(
                    f"dt = {dt:g} breaks the {name} limit {limit:.3g} "
                    f"(advective cfl·dx/max|v| = {limits['advective']:.3g}, diffusive "
                    f"{rule} = {limits['diffusive']:.3g})",
                    argument="dt",
                )
        steps = max(1, math.ceil(t_end / dt - 1e-9))
    step = t_end / steps

    # with no ALE term (γ = 0) the stages need the velocity only; ∇*1 is evaluated at
    # the sample times, for the history
    needs_defect = strength > 0.0

    def state(x: np.ndarray, v: np.ndarray):
        """(∇*1 (N, d), volumes, c (N, d)) at positions x with velocities v."""
        g, vol, _ = lists.evaluate(x)
        if shift == "fickian":
            speed = np.sqrt(np.einsum("ij,ij->i", v, v))
            c = (fickian_a * h * speed)[:, None] * g
        else:
            c = g_value * g
        return g, vol, c

    def rate(x: np.ndarray, t: float, sampled: bool = False):
        """(dx/dt (N, d), and (∇*1, volumes, c) when computed or ``sampled``) at x, t."""
        v = _velocity_of(velocity, x, t, n, d)
        extra = state(x, v) if needs_defect or sampled else None
        k = v - extra[2] if needs_defect else v.copy()
        k[~movable] = 0.0
        return k, extra

    sample_every = max(1, steps // max(1, samples))
    times, defects, c_norms, snaps = [], [], [], [] if snapshots else None

    def record(t, extra, x):
        g, vol, c = extra
        times.append(t)
        defects.append(interior_rms(g, vol, cloud.interior))
        c_norms.append(interior_rms(c, vol, cloud.interior))
        if snaps is not None:
            snaps.append(x.copy())

    x = np.array(cloud.points)
    t = 0.0
    bar = tqdm(
        total=steps, desc="advect", unit="step", disable=None if progress is None else not progress
    )
    k1, extra = rate(x, t, sampled=True)
    record(t, extra, x)
    for index in range(1, steps + 1):
        if integrator == "rk2":
            k2 = rate(x + step * k1, t + step)[0]
            increment = 0.5 * step * (k1 + k2)
        else:
            k2 = rate(x + 0.5 * step * k1, t + 0.5 * step)[0]
            k3 = rate(x + 0.5 * step * k2, t + 0.5 * step)[0]
            k4 = rate(x + step * k3, t + step)[0]
            increment = step / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        x, wall, _ = _core.capped_move(
            x,
            movable,
            np.ascontiguousarray(increment),
            np.full(n, cloud.dx),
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
        cloud=cloud.with_points(x),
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
