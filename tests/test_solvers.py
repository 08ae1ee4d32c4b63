"""The solver registry: every solver solves the systems it names, to a direct solve's
answer, and refuses the others with an InputError that says why."""

from __future__ import annotations

import numpy as np
import pytest

import compatcloud as cc
from compatcloud.solves import solvers
from compatcloud.solves.diffusion import manufactured_case


@pytest.fixture(scope="module")
def diffusion_operators():
    """Operators of a symmetric K (R1) and of a non-symmetric one (local order 1)."""
    cloud = cc.unit_square(n=14, seed=0)
    ops = cc.operators(cloud, "r1")
    return {"spd": ops, "general": cc.correct(ops, local=True)}


def _solve(ops, solver):
    case = manufactured_case(None, ops.cloud.dim)
    return cc.solve_diffusion(ops, case.source, case.exact, solver=solver)


@pytest.mark.parametrize("name", list(solvers.REGISTRY))
def test_each_solver_solves_its_diffusion_systems_and_refuses_the_others(name, diffusion_operators):
    for system, ops in diffusion_operators.items():
        if system in solvers.REGISTRY[name].systems:
            reference = _solve(ops, "superlu")
            np.testing.assert_allclose(_solve(ops, name), reference, atol=1e-8)
        else:
            with pytest.raises(cc.InputError) as error:
                _solve(ops, name)
            assert error.value.argument == "solver" and name in str(error.value)


@pytest.mark.parametrize("name", list(solvers.REGISTRY))
def test_each_solver_solves_its_correction_systems_and_refuses_the_others(name):
    ops = cc.operators(cc.unit_square(n=10, seed=0), "r1")
    for order, system in ((1, "correction1"), (2, "correction2")):
        if system in solvers.REGISTRY[name].systems:
            corrected = cc.correct(ops, order=order, solver=name)
            reference = cc.correct(ops, order=order, solver="superlu")
            np.testing.assert_allclose(corrected.coefficients, reference.coefficients, atol=1e-9)
            assert corrected.defect_norm() < 1e-8
        else:
            with pytest.raises(cc.InputError) as error:
                cc.correct(ops, order=order, solver=name)
            assert error.value.argument == "solver" and name in str(error.value)


def test_auto_picks_by_system_size_and_dimension():
    resolve = solvers.resolve
    for dim in (2, 3):
        spd, general = solvers.AUTO_DIRECT_LIMITS[dim], solvers.GENERAL_DIRECT_LIMITS[dim]
        assert resolve("auto", "spd", spd, dim) == "cholesky"
        assert resolve("auto", "spd", spd + 1, dim) == "cg"
        assert resolve("auto", "general", general, dim) == "superlu"
        assert resolve("auto", "general", general + 1, dim) == "gmres"
        assert resolve("auto", "correction1", 10**7, dim) == "cholesky"
    assert resolve("auto", "correction2", dim=2) == "cholesky"
    assert resolve("auto", "correction2", dim=3) == "pcg"
    assert resolve("direct", "spd") == "cholesky" and resolve("direct", "general") == "superlu"
    with pytest.raises(cc.InputError, match="unknown solver 'lu'"):
        resolve("lu", "spd")
    assert solvers.auto_rule("spd").startswith("cholesky up to 300,000 unknowns in 2D")


def test_every_auto_choice_solves_its_system_and_its_words_name_it():
    """The rules of ``auto`` (one table, :data:`solvers.AUTO`) pick, for every system, a
    solver of the registry that solves it, and the help text names what they pick."""
    assert set(solvers.AUTO) == set(solvers.SYSTEMS)
    for system, rule in solvers.AUTO.items():
        words = solvers.auto_rule(system)
        for dim in (2, 3):
            for unknowns in (1, 2_000, 30_001, 10**7):
                picked = solvers.resolve("auto", system, unknowns, dim)
                assert picked == rule.pick(unknowns, dim)
                assert system in solvers.REGISTRY[picked].systems, (system, picked)
                assert not solvers.REGISTRY[picked].name == "auto"
                assert picked in words, (system, words)


def test_the_choice_lists_come_from_the_registry():
    assert cc.SOLVERS == ("auto", "cholesky", "superlu", "direct", "cg", "gmres")
    assert solvers.CORRECTION_SOLVERS == ("auto", "cholesky", "superlu", "pcg")
    assert solvers.ORDER1_SOLVERS == ("auto", "cholesky", "superlu")
    assert cc.solves.linalg.FACTORISATIONS == ("cholesky", "superlu")
    for solver in solvers.REGISTRY.values():
        assert solver.systems <= set(solvers.SYSTEMS) and solver.summary
