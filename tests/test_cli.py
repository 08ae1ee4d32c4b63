"""The main job: `compatcloud diffusion`, its table, JSON and plot."""

from __future__ import annotations

import json
import subprocess
import sys

from compatcloud.cli import main


def test_diffusion_command_writes_table_json_and_plot(tmp_path, capsys):
    out_json = tmp_path / "runs.json"
    out_png = tmp_path / "conv.png"
    code = main(["diffusion", "--n", "12,16,20", "--json", str(out_json), "--plot", str(out_png)])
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
