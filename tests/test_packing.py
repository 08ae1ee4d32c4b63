"""compatcloud pack: generate, adapt to the tolerance, write, report."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial import cKDTree

import compatcloud as cc
from compatcloud.workflow.cli import PARTIAL_EXIT, main
from compatcloud.workflow.packing import pack, quality


def test_the_report_is_what_an_independent_computation_gives(tmp_path):
    cloud, report = pack("disc", tmp_path / "disc.npz", dx=0.05, gradient="r1", tol=2.0)
    assert report["defect_after"] <= 2.0 < report["defect_before"]
    assert report["reason"] == "tolerance"
    loaded = cc.load_cloud(tmp_path / "disc.npz")
    np.testing.assert_array_equal(loaded.points, cloud.points)
    assert loaded.dx == cloud.dx
    volumes = cc.operators(loaded, "r1").volumes[loaded.interior]
    assert report["volume_cv"] == pytest.approx(volumes.std() / volumes.mean(), rel=1e-12)
    nearest = cKDTree(loaded.points).query(loaded.points, k=2)[0][loaded.interior, 1]
    assert report["spacing_min"] == pytest.approx(nearest.min() / loaded.dx, rel=1e-12)
    assert report["spacing_cv"] == pytest.approx(nearest.std() / nearest.mean(), rel=1e-12)
    assert report["defect_after"] == pytest.approx(cc.operators(loaded, "r1").defect_norm())
    assert report["boundary_gap"] == 0.0


def test_pack_command_on_a_surface_file(tmp_path, capsys):
    trimesh = pytest.importorskip("trimesh")
    trimesh.creation.icosphere(subdivisions=2, radius=0.5).export(tmp_path / "sphere.stl")
    out = tmp_path / "sphere.vtu"
    code = main(
        [
            "pack",
            str(tmp_path / "sphere.stl"),
            "--dx",
            "0.1",
            "--tol",
            "3",
            "-o",
            str(out),
            "--quiet",
            "--json",
            str(tmp_path / "report.json"),
        ]
    )
    assert code == 0
    printed = capsys.readouterr().out
    assert "‖∇^SPH*1‖" in printed and "Shepard volumes: CV" in printed and str(out) in printed
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["defect_after"] <= 3.0 and report["boundary_gap"] < 1e-9
    loaded = cc.load_cloud(out)
    assert loaded.n_nodes == report["N"] and loaded.facets is not None
    assert quality(loaded, "sph")["defect_after"] == pytest.approx(report["defect_after"], rel=1e-9)


def test_pack_errors_name_the_argument(tmp_path, capsys):
    assert main(["pack", "nowhere.stl", "--dx", "0.1", "-o", str(tmp_path / "a.vtu")]) == 2
    assert "neither a surface file nor a shape" in capsys.readouterr().err
    assert main(["pack", "disc", "--dx", "0.1", "-o", str(tmp_path / "a.txt")]) == 2
    assert "pack writes .vtu, .csv, .npz" in capsys.readouterr().err


def test_a_pack_above_its_tolerance_says_so_and_exits_non_zero(tmp_path, capsys):
    """Five iterations cannot reach ‖∇*1‖ ≤ 10⁻⁶: the cloud is written as it is, stderr
    says what was not reached, and the exit status is PARTIAL_EXIT unless
    --allow-partial."""
    out = tmp_path / "disc.npz"
    argv = ["pack", "disc", "--dx", "0.1", "--tol", "1e-6", "--max-iter", "5", "-o", str(out)]
    assert main([*argv, "--quiet"]) == PARTIAL_EXIT
    err = capsys.readouterr().err
    assert "error: ‖∇*1‖ =" in err and "above --tol 1e-06 (iterations after 5" in err
    assert cc.load_cloud(out).n_nodes > 0
    out.unlink()
    assert main([*argv, "--quiet", "--allow-partial"]) == 0
    assert "warning: ‖∇*1‖ =" in capsys.readouterr().err and out.is_file()
