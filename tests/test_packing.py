"""compatcloud pack: generate, adapt to the tolerance, write, report."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial import cKDTree

import compatcloud as cc
from compatcloud.workflow.cli import PARTIAL_EXIT, main
from compatcloud.workflow.packing import (
    FAR_FROM_WALL,
    PACK_KERNELS,
    PAIR_GAP,
    pack,
    packed_cloud,
    quality,
)


def _distance_to_segments(points: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Brute force: the distance of each point (N, 2) to the nearest segment (F, 2, 2)."""
    a, b = corners[None, :, 0], corners[None, :, 1]
    ab = b - a
    t = np.clip(
        np.einsum("nfk,nfk->nf", points[:, None] - a, ab) / np.einsum("nfk,nfk->nf", ab, ab), 0, 1
    )
    nearest = a + t[..., None] * ab
    return np.linalg.norm(points[:, None] - nearest, axis=2).min(axis=1)


def test_the_report_is_what_an_independent_computation_gives(tmp_path):
    cloud, report = pack("disc", tmp_path / "disc.npz", dx=0.05)
    assert report["reached"] and report["reason"] == "stagnation" and report["tol"] is None
    loaded = cc.load_cloud(tmp_path / "disc.npz")
    np.testing.assert_array_equal(loaded.points, cloud.points)
    assert loaded.dx == cloud.dx
    # one ‖∇*1‖ per kernel of PACK_KERNELS; the report's is the largest, below the start's
    defects = [
        cc.operators(loaded, "sph", kernel=k, hfac=hfac).defect_norm() for k, hfac in PACK_KERNELS
    ]
    assert list(report["defects"].values()) == pytest.approx(defects, rel=1e-12)
    assert report["defect_after"] == max(report["defects"].values()) < report["defect_before"]
    # volumes and spacings, in the wall layers (closer than 2 dx to the facets) and beyond
    inner = loaded.interior
    volumes = cc.operators(loaded, "sph").volumes[inner]
    corners = loaded.points[loaded.facets]
    far = _distance_to_segments(loaded.points[inner], corners) >= FAR_FROM_WALL * loaded.dx
    assert 0 < far.sum() == report["far_nodes"] < inner.sum()
    for key, values in (("volume_cv", volumes), ("volume_cv_wall", volumes[~far]),
                        ("volume_cv_far", volumes[far])):  # fmt: skip
        assert report[key] == pytest.approx(values.std() / values.mean(), rel=1e-12)
    nearest = cKDTree(loaded.points).query(loaded.points, k=2)[0][:, 1] / loaded.dx
    assert report["spacing_min"] == pytest.approx(nearest.min(), rel=1e-12)
    assert report["spacing_min_interior"] == pytest.approx(nearest[inner].min(), rel=1e-12)
    spacing = nearest[inner]
    assert report["spacing_cv"] == pytest.approx(spacing.std() / spacing.mean(), rel=1e-12)
    far_spacing = spacing[far]
    assert report["spacing_cv_far"] == pytest.approx(
        far_spacing.std() / far_spacing.mean(), rel=1e-12
    )
    assert report["boundary_gap"] == 0.0


@pytest.mark.parametrize(("shape", "dx"), [("disc", 0.025), ("ball", 0.1)])
def test_the_default_pack_is_compatible_for_both_kernels_and_keeps_its_pairs_apart(shape, dx):
    """A cloud packed for one kernel keeps a defect of about 1 for the other; the default
    pack drives both below either one-kernel pack's other defect, and no two nodes come
    closer than PAIR_GAP·dx (the shapes' boundary nodes are farther apart than that)."""
    both = packed_cloud(shape, dx=dx).result.cloud
    assert cKDTree(both.points).query(both.points, k=2)[0][:, 1].min() >= PAIR_GAP * dx * (
        1 - 1e-12
    )
    both_defects = quality(both)["defects"]
    for k in range(2):
        alone = packed_cloud(shape, dx=dx, kernels=PACK_KERNELS[k : k + 1], tol=0.2)
        own, other = np.roll(list(quality(alone.result.cloud)["defects"].values()), -k)
        assert own < 0.3 and max(both_defects.values()) < 0.8 * other


def test_a_packed_surface_file_keeps_its_boundary_pairs_at_the_pair_floor(tmp_path):
    """A sphere whose edges are 1.38–1.62 dx: refined for a plain cloud (edges bisected
    above 1.5 dx), two boundary nodes are 0.78 dx apart; pack refines it with
    refine_floor = PAIR_GAP (only edges above 1.7 dx split), so no two nodes of the
    packed cloud come closer than PAIR_GAP·dx."""
    trimesh = pytest.importorskip("trimesh")
    dx = 0.05
    trimesh.creation.icosphere(subdivisions=2, radius=0.25).export(tmp_path / "ball.stl")
    plain = cc.surface_cloud(tmp_path / "ball.stl", dx=dx, interior="grid")
    assert quality(plain)["spacing_min"] < PAIR_GAP
    packed = packed_cloud(tmp_path / "ball.stl", dx=dx)
    report = quality(packed.result.cloud, "sph", packed.surface_corners)
    assert report["spacing_min"] >= PAIR_GAP * (1 - 1e-12)
    assert report["boundary_gap"] < 1e-9


def test_pack_kernels_are_checked_and_named(tmp_path, capsys):
    with pytest.raises(cc.InputError, match=r"kernels\[1\] = \('quintic', 1.8\): unknown kernel"):
        packed_cloud("disc", dx=0.1, kernels=[("wendland_c2", 1.3), ("quintic", 1.8)])
    with pytest.raises(cc.InputError, match="not a \\(kernel, hfac\\) pair"):
        packed_cloud("disc", dx=0.1, kernels=["wendland_c2"])
    with pytest.raises(cc.InputError, match="at least one"):
        packed_cloud("disc", dx=0.1, kernels=[])
    out = ["-o", str(tmp_path / "a.npz"), "--quiet"]
    for kernels, said in (("wendland:1.3", "'wendland:1.3' is not KERNEL:HFAC"),
                          ("cubic_spline:x", "HFAC 'x' is not a number")):  # fmt: skip
        with pytest.raises(SystemExit) as stopped:
            main(["pack", "disc", "--dx", "0.1", "--kernels", kernels, *out])
        assert stopped.value.code == 2 and said in capsys.readouterr().err
    assert main(["pack", "disc", "--dx", "0.1", "--kernels", "cubic_spline:2", *out, "--json",
                 str(tmp_path / "r.json")]) == 0  # fmt: skip
    report = json.loads((tmp_path / "r.json").read_text())
    assert list(report["defects"]) == ["cubic_spline h=2dx"]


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
