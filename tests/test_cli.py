"""The main job: `compatcloud diffusion`, its table, JSON and plot."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from compatcloud.workflow.cli import PARTIAL_EXIT, main


def test_diffusion_command_writes_table_json_and_plot(tmp_path, capsys):
    out_json = tmp_path / "runs.json"
    out_png = tmp_path / "conv.png"
    argv = ["diffusion", "--n", "12,16,20", "--json", str(out_json), "--plot", str(out_png)]
    code = main([*argv, "--scheduler", "none"])  # the local cluster: test_sweep.py
    assert code == 0
    table = capsys.readouterr().out
    assert "fitted order (uncorrected)" in table
    data = json.loads(out_json.read_text())
    assert set(data) >= {"runs", "orders"}
    assert len(data["runs"]) == 3
    run = data["runs"][0]
    for key in ("method", "gradient", "n", "N", "h", "defect_norm", "error", "seconds"):
        assert key in run
    assert run["method"] == "uncorrected" and run["gradient"] == "r1" and run["n"] == 12
    assert set(run["seconds"]) >= {"neighbours", "operators", "solve"}
    assert isinstance(data["orders"]["uncorrected"], float)
    assert out_png.stat().st_size > 10_000
    assert out_png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_module_entry_point_and_options():
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "compatcloud",
            "diffusion",
            "--n",
            "10,14",
            "--gradient",
            "MLS",
            "--kernel",
            "quintic_spline",
            "--volumes",
            "uniform",
            "--cloud",
            "jittered",
            "--seed",
            "3",
            "--scheduler",
            "none",
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    assert "fitted order" in result.stdout
    assert result.stderr == ""  # no progress bar when not on a terminal


def test_bad_arguments_exit_with_a_message():
    result = subprocess.run(
        [sys.executable, "-m", "compatcloud", "diffusion", "--n", "ten"],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 2 and "comma-separated integers" in result.stderr
    result = subprocess.run(
        [sys.executable, "-m", "compatcloud", "diffusion", "--hfac", "-1", "--n", "8"],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 2 and "hfac" in result.stderr


def test_diffusion_methods_and_tradeoff_command(tmp_path, capsys):
    out_json = tmp_path / "methods.json"
    assert (
        main(
            [
                "diffusion",
                "--n",
                "12,16",
                "--method",
                "uncorrected,corrected,adapted",
                "--tol",
                "2",
                "--json",
                str(out_json),
                "--quiet",
                "--scheduler",
                "none",
            ]
        )
        == 0
    )
    data = json.loads(out_json.read_text())
    assert set(data["orders"]) == {"uncorrected", "corrected", "adapted"}
    adapted = [r for r in data["runs"] if r["method"] == "adapted"]
    assert all(r["tol"] == 2.0 and "adapt_iterations" in r for r in adapted)
    capsys.readouterr()
    trade_json = tmp_path / "trade.json"
    trade_png = tmp_path / "trade.png"
    assert (
        main(
            [
                "tradeoff",
                "--n",
                "12,16",
                "--tol",
                "3,1",
                "--json",
                str(trade_json),
                "--plot",
                str(trade_png),
                "--quiet",
                "--scheduler",
                "none",
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    assert "fastest way to reach a given error" in printed
    trade = json.loads(trade_json.read_text())
    labels = {r["label"] for r in trade["runs"]}
    assert labels == {
        "uncorrected",
        "corrected",
        "corrected2",
        "local1",
        "local2",
        "adapted tol=3",
        "adapted tol=1",
    }
    assert len(trade["runs"]) == 2 * 7
    assert all("total_seconds" in r and "error" in r and "defect_norm" in r for r in trade["runs"])
    front = [trade["runs"][i] for i in trade["front"]]
    for r in front:  # nobody beats a front run on both axes
        assert not any(
            o["error"] < r["error"] and o["total_seconds"] < r["total_seconds"]
            for o in trade["runs"]
        )
    assert trade["verdict"] and trade_png.stat().st_size > 10_000


def test_the_table_says_what_it_cannot_fit_and_prints_on_an_ascii_terminal(tmp_path):
    """One resolution has no order (not h^nan); the uncorrected row has no "after"; the
    command prints on a terminal that cannot encode ‖∇*1‖."""
    import os

    import compatcloud

    # the compatcloud under test, wherever the suite imports it from
    package_root = str(Path(compatcloud.__file__).resolve().parent.parent)
    environment = dict(os.environ, PYTHONIOENCODING="ascii", PYTHONPATH=package_root)
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "compatcloud",
            "diffusion",
            "--n",
            "10",
            "--quiet",
            "--scheduler",
            "none",
        ],
        capture_output=True,
        text=True,
        env=environment,
        check=False,
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr
    assert "needs two resolutions or more" in done.stdout and "nan" not in done.stdout
    assert "\\u2016\\u2207*1\\u2016" in done.stdout  # escaped, not a crash
    row = next(line for line in done.stdout.splitlines() if line.startswith("uncorrected"))
    assert "\\u2013" in row.split()[5]


def test_the_results_print_in_a_line_and_have_a_summary():
    import dataclasses

    import compatcloud as cc

    cloud = cc.unit_square(n=10)
    result = cc.adapt(cloud, tol=3.0, progress=False)
    text = repr(result)
    assert len(text) < 400 and "history=[" in text and result.reason in text
    assert result.summary().startswith(f"{result.reason}: ‖∇*1‖ {result.initial_norm:.4g} → ")
    moved = cc.advect(cloud, t_end=0.05, gamma=0.01, snapshots=True, progress=False)
    text = repr(moved)
    assert len(text) < 400 and "\n" not in text and f"{moved.steps} steps" in text
    assert f"{len(moved.snapshots)} snapshots" in text
    # results are records, not sequences: no count() or index() on them
    for value in (result, moved):
        assert dataclasses.is_dataclass(value) and not hasattr(value, "count")


def test_version_help_defaults_and_errors_in_the_flags_typed(tmp_path, capsys):
    import pytest

    import compatcloud as cc

    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert (
        done.value.code == 0 and capsys.readouterr().out.strip() == f"compatcloud {cc.__version__}"
    )
    with pytest.raises(SystemExit):
        main(["diffusion", "--help"])
    text = " ".join(capsys.readouterr().out.split())  # the help, unwrapped
    for default in ("(default r1)", "(default wendland_c2)", "(default 1.3)", "(default shepard)"):
        assert default in text
    with pytest.raises(SystemExit):
        main(["advect", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--hfac" not in text and "final time (default 1.0)" in text
    # an error about a scene key names the option typed
    assert main(["diffusion", "--n", "2", "--quiet", "--scheduler", "none"]) == 2
    assert "--n: must be ≥ 3" in capsys.readouterr().err
    assert main(["advect", "--gamma", "-1", "--n", "8", "--quiet", "--scheduler", "none"]) == 2
    assert "--gamma: must be ≥ 0" in capsys.readouterr().err
    # every file written is said, and so is a directory made for it
    out = tmp_path / "new" / "runs.json"
    argv = ["diffusion", "--n", "8,10", "--json", str(out), "--quiet", "--scheduler", "none"]
    assert main(argv) == 0
    said = capsys.readouterr().out
    assert f"created the directory {out.parent}" in said and f"wrote {out}" in said


def test_a_study_with_failed_runs_exits_non_zero_unless_partial_is_allowed(tmp_path, capsys):
    """With h = dx this random cloud at n = 10 has nodes where R1 cannot be built: the
    n = 12 runs are written, the failures listed, and the exit status says the study is
    incomplete unless --allow-partial."""
    out = tmp_path / "runs.json"
    argv = ["diffusion", "--n", "10,12", "--cloud", "random", "--seed", "2", "--hfac", "1.0"]
    argv += ["--json", str(out), "--quiet", "--scheduler", "none"]
    assert main(argv) == PARTIAL_EXIT
    captured = capsys.readouterr()
    assert "failed run 0 (method=uncorrected n=10)" in captured.out
    assert "compatcloud: error: 1 run failed (listed above)" in captured.err
    assert [run["n"] for run in json.loads(out.read_text())["runs"]] == [12]
    assert main([*argv, "--allow-partial"]) == 0
    assert "compatcloud: warning: 1 run failed" in capsys.readouterr().err
