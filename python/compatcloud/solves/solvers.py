"""The linear solvers, in one place: which systems each solves and what ``auto`` picks.

The library solves four kinds of system (:data:`SYSTEMS`):

* ``spd``: the diffusion matrix K_II of operators with one gradient, symmetric positive
  definite (:func:`compatcloud.solves.diffusion.solve_spd`);
* ``general``: K_II of operators with a test gradient (the local corrections), not
  symmetric (:func:`compatcloud.solves.diffusion.solve_general`);
* ``correction1``: the order-1 correction's M Mᵀ y = r, symmetric positive definite
  on the constrained nodes (:func:`compatcloud.correct`);
* ``correction2``: the order-2 correction's system S y = r, symmetric positive
  semi-definite, consistent (:mod:`compatcloud.corrections.order2`).

:data:`REGISTRY` names each solver once with the systems it solves; :func:`resolve`
turns a request (a name or ``auto``) into the solver that runs on a given system, or
an InputError that says which solvers apply. A new solver is one entry here plus its
branch where the system is solved. The limits where ``auto`` changes solver were
measured; the figures are in the benchmarks' README (the diffusion solve, the local
corrections, the order-2 correction).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from ..errors import InputError, check_choice

__all__ = [
    "AUTO",
    "AUTO_DIRECT_LIMITS",
    "CORRECTION_SOLVERS",
    "GENERAL_DIRECT_LIMITS",
    "ORDER1_SOLVERS",
    "REGISTRY",
    "SOLVERS",
    "SYSTEMS",
    "AutoRule",
    "Solver",
    "auto_rule",
    "resolve",
    "solvers_for",
]

SYSTEMS = {
    "spd": "the diffusion matrix K_II, symmetric positive definite",
    "general": "the diffusion matrix K_II of operators with a test gradient, not symmetric",
    "correction1": "the order-1 correction's M Mᵀ, symmetric positive definite",
    "correction2": "the order-2 correction's S, symmetric positive semi-definite",
}
"""The kinds of linear system the library solves (:mod:`compatcloud.solves.solvers`)."""


class Solver(NamedTuple):
    """A solver of :data:`REGISTRY`: its ``name``, the ``systems`` of :data:`SYSTEMS`
    it solves, whether it is ``direct`` (a factorisation) and what it is."""

    name: str
    systems: frozenset[str]
    direct: bool
    summary: str


REGISTRY = {
    solver.name: solver
    for solver in (
        Solver(
            "auto",
            frozenset(SYSTEMS),
            False,
            "the choice of its rule in :data:`AUTO` for the system and its size",
        ),
        Solver(
            "cholesky",
            frozenset({"spd", "correction1", "correction2"}),
            True,
            "the core's supernodal Cholesky L Lᵀ (faer; AMD or METIS ordering: "
            ":mod:`compatcloud.solves.linalg`)",
        ),
        Solver(
            "superlu",
            frozenset({"spd", "general", "correction1", "correction2"}),
            True,
            "SciPy's sparse LU, in symmetric mode (minimum degree on AᵀA + A, diagonal pivots)",
        ),
        Solver(
            "direct",
            frozenset({"spd", "general"}),
            True,
            "the default factorisation of the system: cholesky when it is symmetric, "
            "superlu when not",
        ),
        Solver(
            "cg",
            frozenset({"spd"}),
            False,
            "conjugate gradients preconditioned by smoothed-aggregation algebraic "
            "multigrid (pyamg)",
        ),
        Solver(
            "gmres",
            frozenset({"general"}),
            False,
            "restarted GMRES, right-preconditioned by the multigrid of the compact Laplacian",
        ),
        Solver(
            "pcg",
            frozenset({"correction2"}),
            False,
            "conjugate gradients on the order-2 system, never assembled, preconditioned "
            "by the factor of one component's row block",
        ),
    )
}
"""Every solver by name (:class:`Solver`), in the order the choices are listed."""

AUTO_DIRECT_LIMITS = {2: 300_000, 3: 30_000}
"""Up to how many unknowns ``auto`` factors a symmetric K_II (cholesky), by space
dimension; multigrid cg beyond."""

GENERAL_DIRECT_LIMITS = {2: 10_000, 3: 2_000}
"""Up to how many unknowns ``auto`` factors a non-symmetric K_II (superlu), by space
dimension; GMRES preconditioned by the multigrid of the compact Laplacian beyond."""


def solvers_for(*systems: str) -> tuple[str, ...]:
    """The names of the solvers that solve one of ``systems`` (``auto`` first)."""
    return tuple(name for name, s in REGISTRY.items() if s.systems & set(systems))


SOLVERS = solvers_for("spd", "general")
"""The choices of the diffusion solve (``compatcloud.SOLVERS``): auto, cholesky,
superlu, direct, cg, gmres (:data:`REGISTRY`)."""

CORRECTION_SOLVERS = solvers_for("correction1", "correction2")
"""The choices of the global corrections' solve: auto, cholesky, superlu, pcg."""

ORDER1_SOLVERS = solvers_for("correction1")
"""The choices of the order-1 correction's solve: auto, cholesky, superlu."""


class AutoRule(NamedTuple):
    """What ``auto`` picks for one system: ``small`` up to ``limits[dim]`` unknowns and
    ``large`` beyond (a limit of ``math.inf``: always ``small``; ``-math.inf``: always
    ``large``; no ``limits``: always ``small``). A dimension beyond 3 takes the 3D limit."""

    small: str
    large: str | None = None
    limits: dict[int, float] | None = None

    def pick(self, unknowns: int, dim: int) -> str:
        """The solver for ``unknowns`` unknowns from a cloud of dimension ``dim``."""
        if self.limits is None:
            return self.small
        return self.small if unknowns <= self.limits.get(dim, self.limits[3]) else self.large

    def words(self) -> str:
        """The rule in words (the command line's help)."""
        if self.limits is None:
            return self.small
        two, three = self.limits[2], self.limits[3]
        if not (math.isinf(two) or math.isinf(three)):
            return (
                f"{self.small} up to {two:,} unknowns in 2D ({three:,} in 3D), {self.large} beyond"
            )

        def in_dim(limit: float) -> str:
            if math.isinf(limit):
                return self.small if limit > 0 else self.large
            return f"{self.small} up to {limit:,} unknowns, {self.large} beyond"

        return f"{in_dim(two)} in 2D, {in_dim(three)} in 3D"


AUTO = {
    "spd": AutoRule("cholesky", "cg", AUTO_DIRECT_LIMITS),
    "general": AutoRule("superlu", "gmres", GENERAL_DIRECT_LIMITS),
    "correction1": AutoRule("cholesky"),
    "correction2": AutoRule("cholesky", "pcg", {2: math.inf, 3: -math.inf}),
}
"""What ``auto`` picks for each system of :data:`SYSTEMS` (:class:`AutoRule`): the one
place of these rules, which :func:`resolve` applies and :func:`auto_rule` states."""


def auto_rule(system: str) -> str:
    """What ``auto`` picks for ``system``, in words (the command line's help)."""
    return AUTO[system].words()


def _why_not(solver: str, system: str) -> str:
    """Why ``solver`` of :data:`REGISTRY` does not solve ``system``."""
    solves = REGISTRY[solver].systems
    if system == "spd" and "general" in solves:
        return f"{solver} is for non-symmetric matrices: solve_general"
    if system == "general" and "spd" in solves:
        return (
            f"solver={solver!r} needs a symmetric K, and the operators' test gradient makes "
            "it non-symmetric: use superlu, gmres or auto"
        )
    if system == "correction1" and "correction2" in solves:
        return f"solver={solver!r} applies to order=2 only"
    choices = ", ".join(solvers_for(system))
    return f"solver={solver!r} does not solve {SYSTEMS[system]}: use {choices}"


def resolve(solver: str, system: str, unknowns: int = 0, dim: int = 2) -> str:
    """The solver that runs on ``system`` (a key of :data:`SYSTEMS`) of ``unknowns``
    unknowns from a cloud of dimension ``dim`` when ``solver`` is asked for: ``auto``
    by its rule in :data:`AUTO`, ``direct`` as the system's factorisation, any other name as
    itself; InputError (argument "solver") for an unknown name or one that does not
    solve the system."""
    check_choice(solver, tuple(REGISTRY), "solver")
    if system not in REGISTRY[solver].systems:
        raise InputError(_why_not(solver, system), argument="solver")
    if solver == "auto":
        return AUTO[system].pick(unknowns, dim)
    if solver == "direct":
        return "cholesky" if system == "spd" else "superlu"
    return solver
