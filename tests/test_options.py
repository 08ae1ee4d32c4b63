"""The option groups of adapt, advect and diffusion_run: every loose keyword of the
earlier signatures still works, with its default, and gives the bits of the grouped
form; a group with one of its own fields, an unknown keyword and a bad field are
InputErrors naming them; the scene specs read the groups' defaults."""

from __future__ import annotations

import dataclasses
import inspect
import warnings

import numpy as np
import pytest

import compatcloud as cc
from compatcloud.motion.adapt import AdaptFields
from compatcloud.motion.advect import AdvectFields
from compatcloud.operators.kernels import DEFAULT_KERNEL
from compatcloud.operators.nodal import DEFAULT_HFAC, DEFAULT_MAX_CONDITION
from compatcloud.options import loose_defaults
from compatcloud.workflow.schema import default_of
from compatcloud.workflow.study import (
    DiffusionRunFields,
    Nodes,
    Problem,
    advect_run,
    diffusion_run,
)

# the keyword-only parameters of the signatures before the groups, with their defaults
ADAPT_KEYWORDS = {
    "gradient": "r1",
    "kernel": DEFAULT_KERNEL,
    "hfac": DEFAULT_HFAC,
    "volumes": "shepard",
    "max_condition": DEFAULT_MAX_CONDITION,
    "tol": 1.0,
    "max_iter": 500,
    "patience": 200,
    "gamma": 1.0,
    "dt": None,
    "alpha": None,
    "max_move": 0.2,
    "min_gap": 0.25,
    "pair_gap": 0.1,
    "reach": None,
    "method": "fire",
    "also": (),
    "progress": None,
}
ADVECT_KEYWORDS = {
    "shift": "ale",
    "residual": "sph",
    "fickian_a": 2.0,
    "kernel": DEFAULT_KERNEL,
    "hfac": DEFAULT_HFAC,
    "integrator": "rk2",
    "dt": None,
    "cfl": 0.25,
    "diffusion_number": None,
    "samples": 20,
    "snapshots": False,
    "progress": None,
    "gamma": 0.0,
    "min_gap": 1e-3,
    "t_end": 1.0,
}
DIFFUSION_RUN_KEYWORDS = {
    "method": "uncorrected",
    "domain": "unit_square",
    "case": None,
    "gradient": "r1",
    "kernel": DEFAULT_KERNEL,
    "hfac": DEFAULT_HFAC,
    "volumes": "shepard",
    "interior": "halton",
    "seed": None,
    "solver": "auto",
    "tol": 1.0,
    "adapt_options": None,
    "stabilisation": None,
    "progress": False,
}

# loose keyword -> (group parameter, group class), as documented
ADAPT_GROUPS = {
    **dict.fromkeys(
        ("gradient", "kernel", "hfac", "volumes", "max_condition"),
        ("discretisation", cc.Discretisation),
    ),
    **dict.fromkeys(("tol", "max_iter", "patience"), ("stop", cc.Stopping)),
    **dict.fromkeys(("gamma", "dt", "alpha", "max_move"), ("steps", cc.AdaptSteps)),
    **dict.fromkeys(("min_gap", "pair_gap", "reach"), ("gaps", cc.Gaps)),
}
ADVECT_GROUPS = {
    **dict.fromkeys(("shift", "residual", "kernel", "hfac", "fickian_a"), ("ale", cc.AleVelocity)),
    **dict.fromkeys(("integrator", "dt", "cfl", "diffusion_number"), ("steps", cc.AdvectSteps)),
    **dict.fromkeys(("samples", "snapshots", "progress"), ("output", cc.Output)),
}
DIFFUSION_RUN_GROUPS = {
    **dict.fromkeys(
        ("gradient", "kernel", "hfac", "volumes", "max_condition"),
        ("discretisation", cc.Discretisation),
    ),
    **dict.fromkeys(("interior", "seed"), ("nodes", Nodes)),
    **dict.fromkeys(("case", "solver", "stabilisation"), ("problem", Problem)),
    **dict.fromkeys(("tol", "max_iter", "patience"), ("stop", cc.Stopping)),
}


def _grouped(keywords: dict, groups: dict) -> dict:
    """``keywords`` with the loose ones gathered into their groups."""
    out, fields = {}, {}
    for key, value in keywords.items():
        if key in groups:
            fields.setdefault(groups[key], {})[key] = value
        else:
            out[key] = value
    for (name, cls), values in fields.items():
        out[name] = cls(**values)
    return out


def _same(a, b) -> None:
    """Equal to the bit (arrays, floats, nested records), the wall times left out."""
    if isinstance(a, dict):
        skip = {"seconds", "total_seconds", "peak_memory", "peak_memory_bytes"}
        assert a.keys() == b.keys()
        for key in a.keys() - skip:
            _same(a[key], b[key])
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            _same(x, y)
    elif isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, b)
    elif isinstance(a, cc.Cloud):
        np.testing.assert_array_equal(a.points, b.points)
    else:
        assert a == b or (a != a and b != b), (a, b)


@pytest.fixture(scope="module")
def cloud():
    return cc.unit_square(n=10)


ADAPT_CASES = [
    ("gradient", "sph", {}),
    ("kernel", "cubic_spline", {}),
    ("hfac", 1.5, {}),
    ("volumes", "uniform", {}),
    ("max_condition", 1e9, {}),
    ("tol", 4.0, {}),
    ("max_iter", 7, {}),
    ("patience", 2, {}),
    ("gamma", 2.0, {}),
    ("dt", 1e-4, {}),
    ("alpha", 3.0, {"method": "damped"}),
    ("max_move", 0.1, {}),
    ("min_gap", 0.3, {}),
    ("pair_gap", 0.2, {}),
    ("reach", 0.05, {}),
]


@pytest.mark.parametrize(("key", "value", "extra"), ADAPT_CASES, ids=[c[0] for c in ADAPT_CASES])
def test_each_loose_keyword_of_adapt_gives_the_bits_of_its_group(cloud, key, value, extra):
    keywords = {"max_iter": 15, **extra, key: value}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # stopped by max_iter
        loose = cc.adapt(cloud, progress=False, **keywords)
        grouped = cc.adapt(cloud, progress=False, **_grouped(keywords, ADAPT_GROUPS))
    np.testing.assert_array_equal(loose.cloud.points, grouped.cloud.points)
    assert loose.history == grouped.history and loose.reason == grouped.reason


def test_the_issue_example_of_adapt():
    cloud = cc.unit_square(12)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = cc.adapt(cloud, tol=0.5, max_iter=20, progress=False)
        b = cc.adapt(cloud, stop=cc.Stopping(tol=0.5, max_iter=20), progress=False)
    np.testing.assert_array_equal(a.cloud.points, b.cloud.points)
    assert a.iterations == b.iterations == 20


ADVECT_CASES = [
    ("shift", "transport", {}),
    ("residual", "r1", {}),
    ("kernel", "quintic_spline", {}),
    ("hfac", 1.5, {}),
    ("fickian_a", 1.0, {"shift": "fickian"}),
    ("integrator", "rk4", {}),
    ("dt", 0.004, {}),
    ("cfl", 0.1, {}),
    ("diffusion_number", 0.05, {}),
    ("samples", 3, {}),
    ("snapshots", True, {}),
    ("progress", False, {}),
]


@pytest.mark.parametrize(("key", "value", "extra"), ADVECT_CASES, ids=[c[0] for c in ADVECT_CASES])
def test_each_loose_keyword_of_advect_gives_the_bits_of_its_group(cloud, key, value, extra):
    keywords = {"gamma": 0.01, **extra, key: value}
    if key != "progress":
        keywords["progress"] = False
    loose = cc.advect(cloud, cc.taylor_green, 0.02, **keywords)
    grouped = cc.advect(cloud, cc.taylor_green, 0.02, **_grouped(keywords, ADVECT_GROUPS))
    np.testing.assert_array_equal(loose.cloud.points, grouped.cloud.points)
    for name in ("times", "defect_norms", "c_norms"):
        np.testing.assert_array_equal(getattr(loose, name), getattr(grouped, name))
    assert (loose.steps, loose.dt, loose.shift, loose.residual, loose.hfac) == (
        grouped.steps,
        grouped.dt,
        grouped.shift,
        grouped.residual,
        grouped.hfac,
    )
    _same(loose.snapshots, grouped.snapshots)


DIFFUSION_RUN_CASES = [
    ("gradient", "sph", {}),
    ("kernel", "cubic_spline", {}),
    ("hfac", 1.5, {}),
    ("volumes", "uniform", {}),
    ("max_condition", 1e9, {}),
    ("interior", "random", {"seed": 1}),
    ("seed", 4, {"interior": "jittered"}),
    ("case", "quadratic", {}),
    ("solver", "cg", {}),
    ("stabilisation", 0.5, {}),
    ("tol", 6.0, {"method": "adapted"}),
    ("max_iter", 3, {"method": "adapted"}),
    ("patience", 2, {"method": "adapted"}),
]


@pytest.mark.parametrize(
    ("key", "value", "extra"), DIFFUSION_RUN_CASES, ids=[c[0] for c in DIFFUSION_RUN_CASES]
)
def test_each_loose_keyword_of_diffusion_run_gives_the_bits_of_its_group(key, value, extra):
    keywords = {**extra, key: value}
    loose = diffusion_run(10, **keywords)
    _same(loose, diffusion_run(10, **_grouped(keywords, DIFFUSION_RUN_GROUPS)))


def test_the_stopping_of_diffusion_run_may_come_in_its_adapt_options():
    """The scene's form (tol, the rest of [adaptation] in adapt_options) and the
    grouped form give the same run."""
    loose = diffusion_run(10, method="adapted", tol=6.0, adapt_options={"max_iter": 3, "gamma": 2})
    _same(
        loose,
        diffusion_run(
            10,
            method="adapted",
            stop=cc.Stopping(tol=6.0, max_iter=3),
            adapt_options={"steps": cc.AdaptSteps(gamma=2)},
        ),
    )
    stop = cc.Stopping(tol=6.0, max_iter=3)
    _same(loose, diffusion_run(10, method="adapted", adapt_options={"stop": stop, "gamma": 2}))
    assert loose["tol"] == 6.0


def test_advect_run_takes_an_output_group():
    loose = advect_run(10, 0.01, t_end=0.02, samples=2)
    grouped = advect_run(10, 0.01, t_end=0.02, output=cc.Output(samples=2, progress=True))
    del loose["result"], grouped["result"]
    _same(loose, grouped)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda c: cc.adapt(c, stop=cc.Stopping(), tol=0.5), ("stop=", "tol=")),
        (lambda c: cc.adapt(c, gaps=cc.Gaps(), reach=1.0), ("gaps=", "reach=")),
        (
            lambda c: cc.adapt(c, discretisation=cc.Discretisation(), gradient="sph"),
            ("discretisation=", "gradient="),
        ),
        (lambda c: cc.advect(c, ale=cc.AleVelocity(), shift="fickian"), ("ale=", "shift=")),
        (lambda c: cc.advect(c, output=cc.Output(), progress=False), ("output=", "progress=")),
        (lambda c: cc.advect(c, steps=cc.AdvectSteps(), dt=0.1), ("steps=", "dt=")),
        (lambda c: diffusion_run(8, problem=Problem(), solver="cg"), ("problem=", "solver=")),
        (lambda c: diffusion_run(8, nodes=Nodes(), seed=1), ("nodes=", "seed=")),
        (
            lambda c: diffusion_run(8, tol=2.0, adapt_options={"tol": 3.0}),
            ("tol=", "adapt_options"),
        ),
        (
            lambda c: diffusion_run(8, stop=cc.Stopping(), adapt_options={"stop": cc.Stopping()}),
            ("stop=", "adapt_options"),
        ),
        (
            lambda c: diffusion_run(8, stop=cc.Stopping(), adapt_options={"max_iter": 3}),
            ("stop=", "max_iter="),
        ),
    ],
)
def test_a_group_and_one_of_its_fields_is_refused_naming_both(cloud, call, message):
    with pytest.raises(cc.InputError) as caught:
        call(cloud)
    for part in message:
        assert part in str(caught.value)


@pytest.mark.parametrize(
    ("call", "accepted"),
    [
        (lambda c: cc.adapt(c, tolerance=0.5), "max_iter"),
        (lambda c: cc.advect(c, sample=3), "samples"),
        (lambda c: diffusion_run(8, solvr="cg"), "solver"),
    ],
)
def test_an_unknown_keyword_is_refused_naming_it_and_the_accepted_ones(cloud, call, accepted):
    with pytest.raises(cc.InputError, match="unknown keyword") as caught:
        call(cloud)
    wrong = caught.value.argument
    assert wrong in ("tolerance", "sample", "solvr") and repr(wrong) in str(caught.value)
    assert accepted in str(caught.value)


def test_a_group_of_the_wrong_type_is_refused(cloud):
    with pytest.raises(cc.InputError, match="must be a Stopping") as caught:
        cc.adapt(cloud, stop={"tol": 0.5})
    assert caught.value.argument == "stop"
    with pytest.raises(cc.InputError, match="must be a AdvectSteps"):
        cc.advect(cloud, steps=cc.AdaptSteps())


@pytest.mark.parametrize(
    ("cls", "field", "value"),
    [
        (cc.Stopping, "tol", -1.0),
        (cc.Stopping, "tol", "x"),
        (cc.Stopping, "max_iter", -1),
        (cc.Stopping, "max_iter", 2.5),
        (cc.Stopping, "patience", 0),
        (cc.AdaptSteps, "gamma", 0.0),
        (cc.AdaptSteps, "dt", -1.0),
        (cc.AdaptSteps, "alpha", float("nan")),
        (cc.AdaptSteps, "max_move", 0.0),
        (cc.Gaps, "min_gap", -0.1),
        (cc.Gaps, "pair_gap", 0.0),
        (cc.Gaps, "reach", -1.0),
        (cc.Discretisation, "gradient", "r2"),
        (cc.Discretisation, "kernel", "gauss"),
        (cc.Discretisation, "hfac", 0.0),
        (cc.Discretisation, "volumes", "voronoi"),
        (cc.Discretisation, "max_condition", -1.0),
        (cc.AleVelocity, "shift", "xsph"),
        (cc.AleVelocity, "residual", "r9"),
        (cc.AleVelocity, "kernel", "gauss"),
        (cc.AleVelocity, "hfac", float("inf")),
        (cc.AleVelocity, "fickian_a", -1.0),
        (cc.AdvectSteps, "integrator", "euler"),
        (cc.AdvectSteps, "dt", 0.0),
        (cc.AdvectSteps, "cfl", -0.25),
        (cc.AdvectSteps, "diffusion_number", -1.0),
        (cc.Output, "samples", -1),
        (cc.Output, "snapshots", "yes"),
        (cc.Output, "progress", "no"),
        (Nodes, "interior", "sobol"),
        (Nodes, "seed", -1),
        (Nodes, "seed", 1.5),
        (Problem, "case", 3),
        (Problem, "solver", "lu"),
        (Problem, "stabilisation", -1.0),
    ],
)
def test_a_bad_field_is_an_input_error_naming_it(cls, field, value):
    with pytest.raises(cc.InputError) as caught:
        cls(**{field: value})
    assert caught.value.argument == field and field in str(caught.value)


def test_a_bad_loose_keyword_is_named_too(cloud):
    with pytest.raises(cc.InputError) as caught:
        cc.adapt(cloud, max_iter=-1)
    assert caught.value.argument == "max_iter"
    with pytest.raises(cc.InputError) as caught:
        cc.advect(cloud, cfl=0.0)
    assert caught.value.argument == "cfl"


def test_the_groups_hold_numbers_of_one_type_and_are_frozen():
    stop = cc.Stopping(tol=1, max_iter=20.0)
    assert type(stop.tol) is float and type(stop.max_iter) is int and stop.max_iter == 20
    with pytest.raises(dataclasses.FrozenInstanceError):
        stop.tol = 2.0  # type: ignore[misc]
    assert cc.Stopping(tol=0.5) == cc.Stopping(tol=0.5)


@pytest.mark.parametrize(
    ("function", "before", "fields"),
    [
        (cc.adapt, ADAPT_KEYWORDS, AdaptFields),
        (cc.advect, ADVECT_KEYWORDS, AdvectFields),
        (diffusion_run, DIFFUSION_RUN_KEYWORDS, DiffusionRunFields),
    ],
    ids=["adapt", "advect", "diffusion_run"],
)
def test_every_earlier_keyword_keeps_its_default_and_few_are_named(function, before, fields):
    """default_of finds each earlier keyword's default (in the signature or in a group's
    default) and it is the earlier one; the typed loose keywords are the groups' fields;
    the signature names at most 9 parameters and its docstring every loose keyword."""
    for key, default in before.items():
        assert default_of(function, key) == default, key
    assert set(fields.__annotations__) == set(loose_defaults(function))
    parameters = inspect.signature(function).parameters
    named = [p for p in parameters.values() if p.kind is not inspect.Parameter.VAR_KEYWORD]
    assert len(named) <= 9
    for key in loose_defaults(function):
        assert key in function.__doc__


def test_the_scene_specs_read_the_group_defaults():
    from compatcloud.workflow.tasks.adaptation import AdaptationSpec
    from compatcloud.workflow.tasks.advection import AdvectionSpec

    adaptation = AdaptationSpec()
    for key in ("tol", "max_iter", "patience", "gamma", "max_move", "min_gap", "pair_gap"):
        assert getattr(adaptation, key) == ADAPT_KEYWORDS[key], key
    assert adaptation.method == "fire" and adaptation.reach is None
    advection = AdvectionSpec()
    for key in ("t_end", "integrator", "shift", "residual", "cfl", "diffusion_number"):
        assert getattr(advection, key) == ADVECT_KEYWORDS[key], key
    with pytest.raises(KeyError):
        default_of(cc.adapt, "nonexistent")
