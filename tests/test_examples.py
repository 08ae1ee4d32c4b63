"""Every scene in examples/ runs on its reduced sizes, and its result says what it should.

The scenes are run as a user runs them, ``compatcloud run SCENE --reduced --out DIR``; the
assertions read the JSON the run wrote.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from compatcloud.workflow.cli import main
from compatcloud.workflow.runner import plan_scene
from compatcloud.workflow.scene import load_scene

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
SCENES = sorted(p.stem for p in EXAMPLES.glob("*.toml"))
TALK_STUDIES = {"diffusion", "correction", "adaptation", "tradeoff", "taylor_green"}


def _by(runs, key):
    groups = {}
    for run in runs:
        groups.setdefault(run[key], []).append(run)
    return groups


def _check_diffusion(data):
    (runs,) = _by(data["runs"], "method").values()
    assert all(np.isfinite(r["error"]) for r in runs)
    # the talk's point: ‖∇*1‖ of the uncorrected R1 grows like 1/h
    assert data["defect_orders"]["uncorrected"] < -0.5
    assert runs[-1]["error"] < runs[0]["error"]


def _check_correction(data):
    for run in data["runs"]:
        assert run["defect_norm"] < 1e-10 * run["defect_before"]
        assert run["residual"] < 1e-10
        assert run["constrained"] == run["N"] - 4 * run["n"]  # the interior nodes


def _check_adaptation(data, tol=1.0):
    for run in data["runs"]:
        assert run["reason"] == "tolerance"
        assert run["defect_norm"] <= tol < run["defect_before"]
        # the best cloud of the history is the one returned
        assert min(run["history"], default=run["defect_before"]) == pytest.approx(
            run["defect_norm"]
        )
        assert run["computed"] == []  # not one operator stage: no matrix, no B_i


def _check_tradeoff(data):
    runs = data["runs"]
    assert {r["label"] for r in runs} == {"uncorrected", "corrected", "adapted tol=3"}
    for r in (runs[i] for i in data["front"]):
        assert not any(
            o["error"] < r["error"] and o["total_seconds"] < r["total_seconds"] for o in runs
        )
    errors = {(r["label"], r["n"]): r["error"] for r in runs}
    for n in data["options"]["ns"]:
        assert errors["corrected", n] < errors["uncorrected", n]


def _check_taylor_green(data):
    fixed = [r for r in data["runs"] if r["gamma_rule"] is None]
    for runs in _by(fixed, "n").values():
        defects = [r["defect_norm"] for r in sorted(runs, key=lambda r: r["gamma"])]
        assert defects == sorted(defects, reverse=True)  # a larger γ, a smaller ‖∇*1‖
    assert data["fit"]["defect"]["b"] < -0.3 and data["fit"]["c"]["b"] > 0.3
    assert data["scaled"]["0.1"]["defect_spread"] < 1.5  # γ = C√h keeps ‖∇*1‖ level


def _check_box(data):
    methods = _by(data["runs"], "method")
    for run in methods["corrected"]:
        assert run["defect_norm"] < 1e-10 * run["defect_before"]
    errors = [r["error"] for r in methods["corrected"]]
    assert errors == sorted(errors, reverse=True)
    assert data["scene"]["domain"]["shape"] == "box"


def _check_ball(data):
    _check_adaptation(data, tol=0.5)
    assert data["scene"]["operators"]["gradient"] == "sph"


def _check_disc(data):
    methods = _by(data["runs"], "method")
    for plain, corrected in zip(methods["uncorrected"], methods["corrected"]):
        assert corrected["error"] < plain["error"]
        assert corrected["defect_norm"] < 1e-10 * corrected["defect_before"]
    assert data["orders"]["corrected"] > 1.5 > data["orders"]["uncorrected"]


def _check_l_shape(data):
    methods = _by(data["runs"], "method")
    for run in methods["adapted"]:
        assert run["adapt_reason"] == "tolerance" and run["defect_norm"] <= 1.0
        assert run["defect_norm"] < run["defect_before"] / 5
    assert methods["adapted"][-1]["error"] < methods["uncorrected"][-1]["error"]


def _check_cube_vortex(data):
    assert {r["domain"] for r in data["runs"]} == {"unit_cube"}
    assert {r["velocity"] for r in data["runs"]} == {"taylor_green_3d"}
    for runs in _by(data["runs"], "n").values():
        defects = [r["defect_norm"] for r in sorted(runs, key=lambda r: r["gamma"])]
        assert defects == sorted(defects, reverse=True)  # a larger γ, a smaller ‖∇*1‖
        assert all(np.isfinite(defects)) and all(r["steps"] >= 1 for r in runs)
    assert data["scene"]["advection"]["velocity"] == "taylor_green_3d"


def _check_smooth(data):
    runs = _by(data["runs"], "method")
    finest = {method: group[-1]["error"] for method, group in runs.items()}
    # on exp(x + y) the order-2 correction is second order and far below the others
    assert data["orders"]["corrected2"] > 1.8
    assert data["orders"]["corrected"] < 1.6
    assert finest["corrected2"] < finest["corrected"] / 5
    assert all(r["stabilisation"] == 1.0 for r in runs["adapted"])


CHECKS = {name[len("_check_") :]: f for name, f in dict(globals()).items() if name[:7] == "_check_"}


def test_every_talk_study_and_domain_has_an_example():
    assert TALK_STUDIES <= set(SCENES)
    shapes = {load_scene(EXAMPLES / f"{name}.toml").domain.shape for name in SCENES}
    assert {"box", "ball", "disc", "l_shape", "unit_cube"} <= shapes
    assert set(SCENES) == set(CHECKS)


@pytest.mark.parametrize("name", SCENES)
def test_example_runs_reduced(name, tmp_path, capsys):
    path = EXAMPLES / f"{name}.toml"
    argv = ["run", str(path), "--reduced", "--out", str(tmp_path), "--quiet"]
    assert main([*argv, "--scheduler", "none"]) == 0  # scenes on Dask: test_sweep.py
    printed = capsys.readouterr().out
    assert printed.strip()  # the table
    scene = load_scene(path, reduced=True, out_dir=tmp_path)
    data = json.loads(scene.output_path("json").read_text())
    # the JSON's documented shape: the study, the scene it ran, the plan it followed
    assert {"runs", "options", "scene", "plan"} <= set(data)
    assert data["scene"]["task"] == scene.task
    plan = plan_scene(scene)
    assert data["plan"] == plan.as_list()
    assert [r["n"] for r in data["runs"]][: len(scene.ns)] == list(scene.ns)
    for run in data["runs"]:  # each run built exactly the operator stages planned
        if "computed" in run:
            assert set(run["computed"]) == plan.run_stages(run.get("method"))
    for key in ("plot", "cloud_plot"):
        if getattr(scene.outputs, key):
            assert scene.output_path(key).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    CHECKS[name](data)


GALLERY = sorted(EXAMPLES.glob("plot_*.py"))


def _gallery_check(name: str, run: dict) -> None:
    """What each gallery script shows, asserted on the names it leaves behind."""
    if name == "plot_1_defect":
        assert run["result"].reason == "tolerance"
        assert run["adapted"].defect_norm() <= 1.0 and run["ops"].defect_norm() > 10.0
    elif name == "plot_2_convergence":
        orders = {m: run["cc"].fitted_order(run["h"], v) for m, v in run["errors"].items()}
        assert orders["uncorrected"] < 1.0 < 1.7 < orders["corrected"]
        assert orders["adapted"] > 1.5
    elif name == "plot_3_own_points":
        rms = {
            label: run["cc"].interior_rms(e, run["ops"].volumes, run["cloud"].interior)
            for label, e in run["errors"].items()
        }
        assert rms["order 2"] < rms["order 1"] / 10 < rms["uncorrected"] / 100
        assert abs(run["cloud"].surface.sum(axis=0)).max() < 1e-12
    elif name == "plot_4_advection":
        pure, ale = run["runs"].values()
        assert ale.defect_norms[-1] < pure.defect_norms[-1] / 2
    else:
        raise AssertionError(f"{name}: add what this gallery script should show")


@pytest.mark.parametrize("script", GALLERY, ids=[p.stem for p in GALLERY])
def test_gallery_scripts_run_and_show_what_they_say(script, monkeypatch):
    import runpy

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    monkeypatch.setattr(plt, "show", lambda *a, **k: None)
    try:
        run = runpy.run_path(str(script), run_name="__main__")
    finally:
        plt.close("all")
    _gallery_check(script.stem, run)
