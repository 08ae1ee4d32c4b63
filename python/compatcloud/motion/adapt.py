"""Approximate compatibility by moving the nodes (theory §7): no global system.

The interior nodes follow the defect of a gradient's dual until ‖∇*1‖ ≤ tol:

* ``method="flow"`` — the first-order ALE flow dx_i/dt = −γ V_i ∇*_i 1 (a gradient
  descent of V_tot for SPH with uniform volumes, an ascent of Σ V_k for Adami's form
  with Shepard volumes: both push nodes away from crowded regions);
* ``method="damped"`` — the background-pressure dynamics dv_i/dt = −α v_i − γ V_i ∇*_i 1,
  dx_i/dt = v_i.

The explicit flow is diffusion-like and blows up when its step is too large, so the
step is controlled: every displacement is capped at ``max_move`` times the local
spacing s_i = V_i^(1/d); the two nodes of a pair that the step would bring closer than
the pair floor — ``pair_gap``·dx, or the closest two boundary nodes if they are closer,
or the closest pair already if it is closer — are held in place for that step; a step
that increases ‖∇*1‖ is rejected and dt halved, an accepted one lets dt grow.
Boundary nodes stay fixed; interior nodes never leave the domain and never come closer
than ``min_gap``·dx to its boundary facets (see ``rust/core/src/motion/adapt.rs``).
All per-iteration work — neighbours, volumes, B_i, ∇*1, the move — runs in the Rust core.
"""

from __future__ import annotations

import sys
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple, TypedDict

import numpy as np
from scipy.spatial import cKDTree
from tqdm.auto import tqdm

from .. import _core
from ..errors import InputError, check_choice, check_positive
from ..geometry.cloud import Cloud
from ..geometry.facets import check_nodes_inside
from ..operators.kernels import check_kernel
from ..operators.nodal import check_gradient, check_hfac, check_kernel_pair, uniform_volumes
from ..operators.norms import interior_rms
from ..options import (
    Discretisation,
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

__all__ = [
    "ADAPT_METHODS",
    "AdaptFields",
    "AdaptResult",
    "AdaptSteps",
    "Gaps",
    "Stopping",
    "adapt",
]

ADAPT_METHODS = ("fire", "flow", "damped")
"""The ways of moving the nodes: FIRE (the default), the first-order flow, the damped
second-order flow (theory §7)."""

SKIN = 0.4
"""Neighbour lists are built at 2h + SKIN·h and reused until a node moved SKIN·h/2."""


@dataclass(frozen=True)
class Stopping(OptionGroup):
    """When :func:`adapt` stops (theory §7).

    ``tol``: the target ‖∇*1‖ (the interior volume-weighted RMS of ∇*_i 1, units
    1/length), ≥ 0; it stops, "tolerance", as soon as ‖∇*1‖ ≤ tol. ``max_iter``: at most
    this many iterations (an integer ≥ 0), then "iterations". ``patience``: after this
    many iterations (≥ 1) without a new best ‖∇*1‖ (one 0.1 % below the best so far), or
    when the step has shrunk below 10⁻¹² of its start, "stagnation".
    """

    tol: float = 1.0
    max_iter: int = 500
    patience: int = 200

    def __post_init__(self) -> None:
        settle(
            self,
            tol=check_non_negative(self.tol, "tol"),
            max_iter=check_count(self.max_iter, "max_iter", 0),
            patience=check_count(self.patience, "patience", 1),
        )


@dataclass(frozen=True)
class AdaptSteps(OptionGroup):
    """The steps of :func:`adapt`'s mover along the push F_i = −γ V_i ∇*_i 1.

    ``gamma``: the rate γ > 0 (dx_i/dt = −γ V_i ∇*_i 1 for the flow). ``dt``: the first
    step in the flow's pseudo-time (> 0; None: dt₀ = 0.1 h²/(γ V̄), V̄ the mean volume,
    the explicit limit of the flow); the step then adapts (halved after a rejected step,
    grown after an accepted one, FIRE's rules for "fire"). ``alpha``: the damping α > 0
    of "damped", dv/dt = −α v + F, in 1/time (None: 1/(4 dt)). ``max_move``: the cap of
    a node's displacement per iteration (> 0), as a fraction of its local spacing
    s_i = V_i^(1/d).
    """

    gamma: float = 1.0
    dt: float | None = None
    alpha: float | None = None
    max_move: float = 0.2

    def __post_init__(self) -> None:
        settle(
            self,
            gamma=check_positive(self.gamma, "gamma"),
            dt=check_optional_positive(self.dt, "dt"),
            alpha=check_optional_positive(self.alpha, "alpha"),
            max_move=check_positive(self.max_move, "max_move"),
        )


@dataclass(frozen=True)
class Gaps(OptionGroup):
    """How close :func:`adapt` lets the interior nodes come to the walls and to each
    other, and how far from their start, all in units of the cloud's spacing dx.

    ``min_gap`` (> 0): an interior node never comes closer than min_gap·dx to the
    boundary facets (nor leaves the domain). ``pair_gap`` (> 0): the floor of the
    distance between two nodes, min(pair_gap·dx, the closest two boundary nodes, the
    start's closest pair until its nodes part); the two nodes of a pair a step would
    bring closer are held in place for that step. ``reach`` (≥ 0, or None: no bound): a
    node is held where it is rather than moved farther than reach·dx from its start.
    """

    min_gap: float = 0.25
    pair_gap: float = 0.1
    reach: float | None = None

    def __post_init__(self) -> None:
        settle(
            self,
            min_gap=check_positive(self.min_gap, "min_gap"),
            pair_gap=check_positive(self.pair_gap, "pair_gap"),
            reach=None if self.reach is None else check_non_negative(self.reach, "reach"),
        )


class AdaptFields(TypedDict, total=False):
    """The fields of :func:`adapt`'s groups, as loose keywords (the type of its
    ``**fields``): ``adapt(cloud, tol=0.5)`` is ``adapt(cloud, stop=Stopping(tol=0.5))``."""

    gradient: str
    kernel: str
    hfac: float
    volumes: str
    max_condition: float
    tol: float
    max_iter: int
    patience: int
    gamma: float
    dt: float | None
    alpha: float | None
    max_move: float
    min_gap: float
    pair_gap: float
    reach: float | None


@dataclass(frozen=True, repr=False)
class AdaptResult:
    """The adapted cloud and how it got there.

    ``history``: one dict per iteration with ``iteration``, ``defect_norm`` (after the
    iteration), ``max_move`` (largest displacement, in units of dx), ``dt`` (the step
    tried), ``accepted``. ``reason``: "tolerance", "iterations" or "stagnation".
    ``initial_norm``/``defect_norm``: ‖∇*1‖ before and after.
    """

    cloud: Cloud
    history: list
    reason: str
    initial_norm: float
    defect_norm: float
    iterations: int
    seconds: float

    def summary(self) -> str:
        """One line: why it stopped, ‖∇*1‖ before → after, iterations, seconds."""
        return (
            f"{self.reason}: ‖∇*1‖ {self.initial_norm:.4g} → {self.defect_norm:.4g} in "
            f"{self.iterations} iterations, {self.seconds:.3g} s"
        )

    def __repr__(self) -> str:
        return (
            f"AdaptResult(reason={self.reason!r}, ‖∇*1‖ {self.initial_norm:.4g} → "
            f"{self.defect_norm:.4g}, iterations={self.iterations}, "
            f"seconds={self.seconds:.3g}, cloud={self.cloud!r}, "
            f"history=[{len(self.history)} entries])"
        )


class _State(NamedTuple):
    points: np.ndarray
    defect: np.ndarray
    volumes: np.ndarray
    norm: float
    min_pair: float


class _Flow:
    """First-order ALE flow: δ = dt·F, F = −γ V ∇*1. A step may raise ‖∇*1‖ by 1 %
    (the flow is no exact descent of it); dt grows by 10 % after a decrease, halves
    after a rejection."""

    slack = 0.01

    def __init__(self, step: float, alpha: float | None, movable: np.ndarray):
        self.step = step

    def propose(self, force: np.ndarray) -> np.ndarray:
        return self.step * force

    def accepted(self, velocity: np.ndarray, decreased: bool) -> None:
        if decreased:
            self.step *= 1.1

    def rejected(self) -> None:
        self.step *= 0.5


class _Damped(_Flow):
    """Background-pressure dynamics dv/dt = −α v + F, dx/dt = v (semi-implicit in the
    damping); α defaults to 1/(4 dt₀). The velocity is dropped after a rejection."""

    def __init__(self, step: float, alpha: float | None, movable: np.ndarray):
        super().__init__(step, alpha, movable)
        self.alpha = 1.0 / (4.0 * step) if alpha is None else alpha
        self.velocity = np.zeros((movable.size, 0))

    def propose(self, force: np.ndarray) -> np.ndarray:
        if self.velocity.shape != force.shape:
            self.velocity = np.zeros_like(force)
        trial = (self.velocity + self.step * force) / (1.0 + self.alpha * self.step)
        return self.step * trial

    def accepted(self, velocity: np.ndarray, decreased: bool) -> None:
        self.velocity = velocity
        super().accepted(velocity, decreased)

    def rejected(self) -> None:
        self.velocity[:] = 0.0
        super().rejected()


class _Fire(_Flow):
    """FIRE (Bitzek et al. 2006): damped dynamics whose damping adapts. The velocity is
    turned towards the force by the mixing α; after 5 steps with F·v > 0, dt grows by
    10 % (up to 10 dt₀) and α decays; when F·v ≤ 0 the velocity is dropped, dt halves,
    α resets. Only blow-ups (‖∇*1‖ up by 50 %) are rejected."""

    slack = 0.5
    _ALPHA = 0.1

    def __init__(self, step: float, alpha: float | None, movable: np.ndarray):
        super().__init__(step, alpha, movable)
        self.max_step = 10.0 * step
        self.mix = self._ALPHA
        self.since_reset = 0
        self.velocity: np.ndarray | None = None

    def propose(self, force: np.ndarray) -> np.ndarray:
        if self.velocity is None:
            self.velocity = np.zeros_like(force)
        power = float(np.einsum("ij,ij->", force, self.velocity))
        if power > 0.0:
            scale = np.sqrt(_sum_sq(self.velocity) / max(_sum_sq(force), 1e-300))
            self.velocity = (1.0 - self.mix) * self.velocity + self.mix * scale * force
            self.since_reset += 1
            if self.since_reset > 5:
                self.step = min(self.step * 1.1, self.max_step)
                self.mix *= 0.99
        else:
            self.velocity = np.zeros_like(force)
            self.step *= 0.5
            self.mix = self._ALPHA
            self.since_reset = 0
        return self.step * (self.velocity + self.step * force)

    def accepted(self, velocity: np.ndarray, decreased: bool) -> None:
        self.velocity = velocity

    def rejected(self) -> None:
        self.velocity = None
        self.step *= 0.5
        self.mix = self._ALPHA
        self.since_reset = 0


_STEPPERS = {"flow": _Flow, "damped": _Damped, "fire": _Fire}


def _sum_sq(values: np.ndarray) -> float:
    """Σ v² (einsum: no BLAS call, whose threads fight the core's for 2 cores)."""
    return float(np.einsum("ij,ij->", values, values))


def _facet_vertices(cloud: Cloud) -> np.ndarray:
    if cloud.facets is None:
        raise InputError(
            "the cloud has no boundary facets, so its interior nodes cannot be kept inside: "
            "build it with a generator or pass facets= to Cloud",
            argument="cloud",
        )
    check_nodes_inside(cloud.points, cloud.interior, cloud.facets, cloud.dx)
    return np.ascontiguousarray(cloud.points[cloud.facets])


def _hold_close_pairs(
    old: np.ndarray, new: np.ndarray, wall_old: np.ndarray, wall_new: np.ndarray, floor: float
) -> int:
    """Puts back (in place) the nodes of every pair closer than ``floor`` after a move.

    ``old`` has no such pair, so putting back both nodes of each offending pair, and
    repeating for the pairs this creates, ends with none: a step that would squeeze two
    nodes together no longer stalls the whole cloud (rejecting the step would), it only
    holds those nodes for one step. ``wall_new`` gets their old wall distances back.
    Returns the number of nodes held.
    """
    held = np.zeros(len(new), bool)
    while True:
        pairs = cKDTree(new).query_pairs(floor, output_type="ndarray")
        if len(pairs):
            gaps = np.linalg.norm(new[pairs[:, 0]] - new[pairs[:, 1]], axis=1)
            pairs = pairs[gaps < floor]
        close = np.unique(pairs)
        close = close[~held[close]]
        if close.size == 0:
            return int(held.sum())
        held[close] = True
        new[close] = old[close]
        wall_new[close] = wall_old[close]


def _hold_beyond_reach(start, old, new, wall_old, wall_new, reach: float) -> None:
    """Puts back (in place) the nodes that a move takes farther than ``reach`` from
    their start (and farther than they were)."""
    far = np.einsum("ij,ij->i", new - start, new - start)
    was = np.einsum("ij,ij->i", old - start, old - start)
    out = np.flatnonzero((far > reach**2) & (far > was))
    new[out] = old[out]
    wall_new[out] = wall_old[out]


def adapt(
    cloud: Cloud,
    *,
    method: str = "fire",
    discretisation: Discretisation = Discretisation(),
    also: Sequence[tuple[str, float]] = (),
    stop: Stopping = Stopping(),
    steps: AdaptSteps = AdaptSteps(),
    gaps: Gaps = Gaps(),
    progress: bool | None = None,
    **fields: Unpack[AdaptFields],
) -> AdaptResult:
    """Moves the interior nodes of ``cloud`` until ‖∇*1‖ ≤ ``stop.tol`` (theory §7).

    ``method``: "fire", "flow" or "damped" (:data:`ADAPT_METHODS`). ``discretisation``
    (:class:`~compatcloud.options.Discretisation`): the operator whose dual defect is
    driven to zero (gradient, kernel, hfac, volumes "shepard" or "uniform",
    max_condition). ``also``: more (kernel, hfac) of the same gradient whose defects are
    driven down with it — a cloud compatible for one kernel is not for another — the
    nodes then follow the mean of the kernels' V_i ∇*_i 1, and ‖∇*1‖ (what ``tol``
    bounds) is the largest of the kernels'. ``stop`` (:class:`Stopping`): it stops at
    ``tol``, after ``max_iter`` iterations, or after ``patience`` iterations without a
    new best ‖∇*1‖ (stagnation, which includes a step that shrank to nothing); the last
    two warn. ``steps`` (:class:`AdaptSteps`): the rate γ, the first step ``dt``
    (default 0.1 h²/(γ V̄), the explicit limit of the flow), the damping ``alpha`` of
    "damped" (default 1/(4 dt)) and the cap ``max_move`` of a displacement per
    iteration, in local spacings. ``gaps`` (:class:`Gaps`): ``min_gap``, the smallest
    distance to the boundary facets, in dx; ``pair_gap``, the smallest distance between
    two nodes, in dx, unless two boundary nodes are closer (then theirs) or the start's
    closest pair is (then it, until they part): the nodes of a pair a step would bring
    closer are held for that step; ``reach``, how far (in dx) a node may stray from its
    start (None: any distance). ``progress``: a progress bar on stderr (None: only on a
    terminal).

    ``fields`` (:class:`AdaptFields`): each field of a group may be given as a keyword
    of its own instead, as in earlier versions, with the same meaning and default —
    ``adapt(cloud, gradient="sph", tol=0.5, max_iter=20)`` is
    ``adapt(cloud, discretisation=Discretisation(gradient="sph"),
    stop=Stopping(tol=0.5, max_iter=20))``: gradient, kernel, hfac, volumes,
    max_condition (``discretisation``); tol, max_iter, patience (``stop``); gamma, dt,
    alpha, max_move (``steps``); min_gap, pair_gap, reach (``gaps``). A group and one of
    its fields together, or an unknown keyword, is an InputError.

    The result's cloud is adapted (:attr:`Cloud.adapted <compatcloud.geometry.cloud.Cloud>`):
    ``cc.operators(result.cloud)`` solves with the pair stabilisation that such clouds
    need (:data:`~compatcloud.operators.nodal.ADAPTED_STABILISATION`).
    """
    discretisation, stop, steps, gaps = gather(
        adapt, fields, discretisation=discretisation, stop=stop, steps=steps, gaps=gaps
    )
    gradient, kernels = _checked(cloud, discretisation, also, method)
    tol, gamma, max_iter = stop.tol, steps.gamma, stop.max_iter
    start = time.perf_counter()
    points = np.array(cloud.points)
    given = uniform_volumes(cloud) if discretisation.volumes == "uniform" else "shepard"
    lists = [
        _core.MovingState(
            cloud.surface,
            _core.Operator(name, h, gradient, given, discretisation.max_condition),
            skin=SKIN * h,
        )
        for name, h in kernels
    ]
    h = kernels[0][1]
    mover = _Mover(cloud, lists, points, steps.max_move, gaps)
    state = mover.evaluate(points)
    initial = state.norm
    dt0 = 0.1 * h**2 / (gamma * float(np.mean(state.volumes)))
    first_step = dt0 if steps.dt is None else steps.dt
    stepper = _STEPPERS[method](first_step, steps.alpha, mover.movable)
    bar = tqdm(
        total=max_iter,
        desc="adapt",
        unit="it",
        disable=None if progress is None else not progress,
        leave=None,  # under a sweep's bar (position > 0) it goes when done
    )
    state, history, reason, iteration = _iterate(
        mover, stepper, state, gamma, tol, max_iter, stop.patience, 1e-12 * dt0, bar
    )
    bar.total = bar.n  # done, at whatever iteration it stopped
    bar.set_postfix_str(f"‖∇*1‖={state.norm:.3g} ({reason})")
    bar.close()
    if reason != "tolerance":
        warnings.warn(
            f"adaptation stopped ({reason}) after {iteration} iterations at ‖∇*1‖ = "
            f"{state.norm:.4g} > tol = {tol:g} (from {initial:.4g})",
            stacklevel=2,
        )
    return AdaptResult(
        cloud=cloud.with_points(state.points, adapted=True),
        history=history,
        reason=reason,
        initial_norm=initial,
        defect_norm=state.norm,
        iterations=iteration,
        seconds=time.perf_counter() - start,
    )


def _checked(cloud, discretisation: Discretisation, also, method):
    """The checked settings of :func:`adapt` its groups do not check: (gradient,
    [(kernel, h), ...]), or InputError naming the argument."""
    if not isinstance(cloud, Cloud):
        raise InputError("cloud must be a compatcloud.Cloud", argument="cloud")
    gradient = check_gradient(discretisation.gradient)
    pairs = [(check_kernel(discretisation.kernel), check_hfac(discretisation.hfac))]
    pairs += [check_kernel_pair(entry, f"also[{k}]", "also") for k, entry in enumerate(also)]
    kernels = [(name, hfac * cloud.dx) for name, hfac in pairs]
    check_choice(method, ADAPT_METHODS, "method")
    return gradient, kernels


class _Mover:
    """One trial move of the interior nodes and its evaluation: the proposed
    displacement capped at ``max_move`` local spacings and kept ``min_gap``·dx off the
    walls (the core's capped move), held within ``reach``·dx of the start, the pairs a
    move would bring closer than ``pair_gap``·dx held; ∇*1 and ‖∇*1‖ of the result."""

    def __init__(self, cloud, lists, start, max_move: float, gaps: Gaps):
        self.cloud, self.lists, self.start = cloud, lists, start
        self.movable = np.ascontiguousarray(cloud.interior)
        self.facets = _facet_vertices(cloud)
        self.max_move, self.gap = max_move, gaps.min_gap * cloud.dx
        # the floor min(pair_gap·dx, closest pair) never exceeds the closest pair of two
        # boundary nodes, which no move changes
        self.pair_gap, self.reach = gaps.pair_gap * cloud.dx, gaps.reach
        self.probe = (gaps.min_gap + 4.0 * max_move) * cloud.dx * 2.0
        self.wall = _core.wall_distances(start, self.facets, self.probe)

    def evaluate(self, x: np.ndarray) -> _State:
        """∇*1, the volumes and ‖∇*1‖ at ``x``; with several kernels, the ∇*1 whose push
        V ∇*1 is the mean of theirs, the first kernel's volumes and the largest ‖∇*1‖."""
        g, v, closest = self.lists[0].evaluate(x)
        norm = interior_rms(g, v, self.cloud.interior)
        if len(self.lists) > 1:
            push = v[:, None] * g
            for other in self.lists[1:]:
                g_k, v_k, _ = other.evaluate(x)
                push += v_k[:, None] * g_k
                norm = max(norm, interior_rms(g_k, v_k, self.cloud.interior))
            g = push / (len(self.lists) * v[:, None])
        return _State(x, g, v, norm, closest)

    def trial(self, state: _State, proposed: np.ndarray):
        """(the trial state, its wall distances, the largest displacement, the closest
        pair allowed) for the displacement ``proposed`` from ``state``."""
        spacing = state.volumes ** (1.0 / self.cloud.dim)
        moved, moved_wall, (largest, _, _) = _core.capped_move(
            state.points,
            (self.movable, np.ascontiguousarray(proposed), spacing),
            (self.facets, self.wall),
            (self.max_move, self.gap, self.probe, False),
        )
        if self.reach is not None:
            reach = self.reach * self.cloud.dx
            _hold_beyond_reach(self.start, state.points, moved, self.wall, moved_wall, reach)
        pair_floor = min(self.pair_gap, state.min_pair)
        trial = self.evaluate(moved)
        # the evaluation gives the closest pair: only a move that squeezed two nodes
        # closer than the floor needs the search for them (and a second evaluation)
        if trial.min_pair < pair_floor:
            _hold_close_pairs(state.points, moved, self.wall, moved_wall, pair_floor)
            trial = self.evaluate(moved)
        return trial, moved_wall, largest, pair_floor


def _iterate(mover, stepper, state, gamma, tol, max_iter, patience, smallest_step, bar):
    """The loop of :func:`adapt`: steps along −γ V ∇*1, each accepted when it does not
    raise ‖∇*1‖ (beyond the stepper's slack) nor squeeze a pair; stops at ``tol``, after
    ``max_iter`` iterations or ``patience`` iterations without a new best, or when the
    step falls below ``smallest_step``. Returns (the best state seen, the history, the
    reason, the iterations)."""
    dx = mover.cloud.dx
    history, best, since_best = [], state.norm, 0
    best_state = state
    reason = "iterations"
    iteration = 0
    for iteration in range(1, max_iter + 1):
        if state.norm <= tol:
            iteration -= 1
            reason = "tolerance"
            break
        push = -gamma * state.volumes[:, None] * state.defect
        step = stepper.step
        trial, moved_wall, largest, pair_floor = mover.trial(state, stepper.propose(push))
        accepted = bool(
            np.isfinite(trial.norm)
            and trial.norm <= state.norm * (1.0 + stepper.slack)
            and trial.min_pair >= pair_floor
        )
        history.append(
            {
                "iteration": iteration,
                "defect_norm": trial.norm if accepted else state.norm,
                "max_move": largest / dx,
                "dt": step,
                "accepted": accepted,
            }
        )
        if accepted:
            stepper.accepted((trial.points - state.points) / step, trial.norm <= state.norm)
            state, mover.wall = trial, moved_wall
            if state.norm < best_state.norm:
                best_state = state
        else:
            stepper.rejected()
        if state.norm < best * (1.0 - 1e-3):
            best, since_best = state.norm, 0
        else:
            since_best += 1
        bar.update(1)
        bar.set_postfix_str(f"‖∇*1‖={state.norm:.3g}")
        if since_best >= patience or stepper.step < smallest_step:
            reason = "stagnation"
            break
    else:
        if state.norm <= tol:
            reason = "tolerance"
    # the flow is not monotone: keep the best cloud seen
    return best_state, history, reason, iteration
