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
    """A missing file is said to be missing; a name that is no file and no shape says
    both; a shape that needs parameters says which; a bad output suffix lists the
    formats."""
    out = ["--dx", "0.1", "-o", str(tmp_path / "a.vtu")]
    assert main(["pack", str(tmp_path / "nowhere.stl"), *out]) == 2
    assert capsys.readouterr().err.strip().endswith("nowhere.stl: no such file")
    assert main(["pack", "dsic", *out]) == 2
    assert "dsic: no such file, and no shape of that name (unit_square" in capsys.readouterr().err
    assert main(["pack", "polygon", *out]) == 2
    assert "a polygon needs its vertices" in capsys.readouterr().err
    assert main(["pack", str(tmp_path), *out]) == 2
    assert "a directory, not a surface file" in capsys.readouterr().err
    assert main(["pack", "disc", "--dx", "0.1", "-o", str(tmp_path / "a.txt")]) == 2
    assert "--output" in (err := capsys.readouterr().err)
    assert "a packed cloud is written as .vtu, .vtk, .csv, .npz" in err
    with pytest.raises(cc.InputError, match="written as .vtu, .vtk, .csv, .npz") as caught:
        pack("disc", tmp_path / "a.txt", dx=0.1)
    assert caught.value.argument == "output"


def test_pack_writes_legacy_vtk_that_loads_back(tmp_path, capsys):
    out = tmp_path / "disc.vtk"
    argv = ["pack", "disc", "--dx", "0.1", "--tol", "3", "-o", str(out), "--quiet"]
    assert main(argv) == 0
    loaded = cc.load_cloud(out)
    assert loaded.facets is not None and loaded.name.startswith("disc")
    assert f"written: {out}" in capsys.readouterr().out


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
