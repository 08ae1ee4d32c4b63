"""VTK output (meshio round trip, the ParaView .pvd series) and clouds loaded from files."""

from __future__ import annotations

import csv
import dataclasses
import os
import shutil
import subprocess
import xml.etree.ElementTree as ElementTree

import meshio
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import compatcloud as cc
from compatcloud.workflow.cli import main


@pytest.fixture(scope="module")
def square():
    return cc.unit_square(n=12, interior="halton")


@pytest.fixture(scope="module")
def cube():
    return cc.unit_cube(n=5, interior="jittered", seed=2)


def _series(pvd):
    """[(time, path)] of a .pvd collection, parsed here independently of the writer."""
    root = ElementTree.parse(pvd).getroot()
    assert root.tag == "VTKFile" and root.get("type") == "Collection"
    return [(float(d.get("timestep")), pvd.parent / d.get("file")) for d in root.iter("DataSet")]


def _assert_same_cloud(loaded, cloud, *, exact_dx=True):
    np.testing.assert_array_equal(loaded.points, cloud.points)
    np.testing.assert_array_equal(loaded.boundary, cloud.boundary)
    np.testing.assert_array_equal(loaded.surface, cloud.surface)
    np.testing.assert_allclose(loaded.measure, cloud.measure, rtol=1e-12)
    assert loaded.adapted == cloud.adapted
    if exact_dx:
        assert loaded.dx == cloud.dx


# --- VTK output -------------------------------------------------------------------------


@pytest.mark.parametrize("which", ["square", "cube"])
def test_vtk_round_trip_through_meshio(which, request, tmp_path):
    cloud = request.getfixturevalue(which)
    ops = cc.operators(cloud, gradient="r1")
    u = np.sin(cloud.points[:, 0])
    velocity = cloud.points[:, ::-1].copy()
    path = cc.write_vtk(
        tmp_path / "cloud.vtu", cloud, {"solution": u, "error": u - 1.0, "velocity": velocity}
    )
    mesh = meshio.read(path)
    d = cloud.dim
    np.testing.assert_array_equal(mesh.points[:, :d], cloud.points)
    assert not np.any(mesh.points[:, d:])  # 2D points get z = 0
    data = mesh.point_data
    np.testing.assert_array_equal(data["boundary"], cloud.boundary.astype(np.uint8))
    for name, expected in (("surface", cloud.surface), ("defect", ops.defect())):
        assert data[name].shape == (cloud.n_nodes, 3)  # ParaView vectors
        np.testing.assert_array_equal(data[name][:, :d], expected)
        assert not np.any(data[name][:, d:])
    np.testing.assert_array_equal(data["volume"], ops.volumes)
    np.testing.assert_array_equal(data["defect_norm"], np.linalg.norm(ops.defect(), axis=1))
    np.testing.assert_array_equal(data["solution"], u)
    np.testing.assert_array_equal(data["error"], u - 1.0)
    np.testing.assert_array_equal(data["velocity"][:, :d], velocity)
    cells = {block.type: block.data for block in mesh.cells}
    np.testing.assert_array_equal(cells["vertex"][:, 0], np.arange(cloud.n_nodes))
    np.testing.assert_array_equal(cells["line" if d == 2 else "triangle"], cloud.facets)


@pytest.mark.parametrize("which", ["square", "cube"])
def test_legacy_vtk_holds_what_the_vtu_holds(which, request, tmp_path):
    """A .vtk is legacy VTK (what the suffix names, not VTU XML under that name) with the
    same points, cells, point data and field data as the .vtu of the same cloud."""
    cloud = request.getfixturevalue(which)
    fields = {"solution": np.sin(cloud.points[:, 0]), "velocity": cloud.points[:, ::-1].copy()}
    vtu = meshio.read(cc.write_vtk(tmp_path / "cloud.vtu", cloud, fields))
    path = cc.write_vtk(tmp_path / "cloud.vtk", cloud, fields)
    assert path.read_bytes().startswith(b"# vtk DataFile Version ")
    vtk = meshio.read(path, file_format="vtk")
    np.testing.assert_array_equal(vtk.points, vtu.points)
    assert set(vtk.point_data) == set(vtu.point_data)
    for key, values in vtu.point_data.items():
        np.testing.assert_array_equal(vtk.point_data[key], values)
    assert [(b.type, b.data.tolist()) for b in vtk.cells] == [
        (b.type, b.data.tolist()) for b in vtu.cells
    ]
    assert set(vtk.field_data) == {"dx", "measure", "name", "adapted"} == set(vtu.field_data)
    for key in ("dx", "measure", "name", "adapted"):
        np.testing.assert_array_equal(
            np.ravel(vtk.field_data[key]), np.ravel(vtu.field_data[key]).astype(float)
        )


def test_write_vtk_refuses_a_suffix_it_does_not_write(square, tmp_path):
    """Another suffix (.xdmf, .txt, none) is an InputError before anything is computed or
    written; so is a field name a legacy file cannot hold."""
    for name in ("cloud.xdmf", "cloud.txt", "cloud"):
        with pytest.raises(cc.InputError, match="write_vtk writes .vtu and .vtk") as caught:
            cc.write_vtk(tmp_path / name, square, operators=object())  # not looked at
        assert caught.value.argument == "path"
    with pytest.raises(cc.InputError, match="white space"):
        cc.write_vtk(tmp_path / "cloud.vtk", square, {"my field": square.points[:, 0]})
    assert list(tmp_path.iterdir()) == []
    cc.write_vtk(tmp_path / "cloud.vtu", square, {"my field": square.points[:, 0]})


def test_vtk_fields_follow_the_given_operators(square, tmp_path):
    ops = cc.operators(square, gradient="sph", volumes="uniform")
    mesh = meshio.read(cc.write_vtk(tmp_path / "sph.vtu", square, operators=ops))
    np.testing.assert_array_equal(mesh.point_data["defect"][:, :2], ops.defect())
    np.testing.assert_array_equal(mesh.point_data["volume"], ops.volumes)
    bare = meshio.read(cc.write_vtk(tmp_path / "bare.vtu", square, compatibility=False))
    assert set(bare.point_data) == {"boundary", "surface"}


def test_vtk_bad_fields_are_refused(square, tmp_path):
    other = cc.operators(cc.unit_square(n=10))
    cases = [
        ({"u": np.zeros(3)}, "rows"),
        ({"defect": np.zeros(square.n_nodes)}, "taken"),
        ({"u": np.array(["a"] * square.n_nodes)}, "numeric"),
        ([np.zeros(square.n_nodes)], "map names"),
    ]
    for fields, message in cases:
        with pytest.raises(cc.InputError, match=message):
            cc.write_vtk(tmp_path / "bad.vtu", square, fields)
    with pytest.raises(cc.InputError, match="another cloud"):
        cc.write_vtk(tmp_path / "bad.vtu", square, operators=other)


def test_series_index_lists_every_snapshot_with_its_time(square, tmp_path):
    rng = np.random.default_rng(5)
    snapshots, times = [], [0.0, 0.5, 1.25]
    for _ in times:
        moved = square.points + np.where(square.interior[:, None], 1e-3, 0.0) * rng.random(
            square.points.shape
        )
        snapshots.append(square.with_points(moved))
    fields = [{"t": np.full(square.n_nodes, t)} for t in times]
    pvd = cc.write_vtk_series(tmp_path / "run", snapshots, times, fields, name="sq", gradient="r0")
    assert pvd == tmp_path / "run" / "sq.pvd"
    series = _series(pvd)
    assert [t for t, _ in series] == times
    for (t, file), cloud in zip(series, snapshots):
        assert file.parent == tmp_path / "run" / "sq" and file.suffix == ".vtu"
        mesh = meshio.read(file)
        np.testing.assert_array_equal(mesh.points[:, :2], cloud.points)
        np.testing.assert_array_equal(mesh.point_data["t"], t)
        expected = cc.operators(cloud, gradient="r0").defect()
        np.testing.assert_array_equal(mesh.point_data["defect"][:, :2], expected)


def test_series_refuses_bad_times_and_names(square, tmp_path):
    for times, message in (([0.0], "one time per snapshot"), ([1.0, 1.0], "increasing")):
        with pytest.raises(cc.InputError, match=message):
            cc.write_vtk_series(tmp_path, [square, square], times)
    with pytest.raises(cc.InputError, match="name"):
        cc.write_vtk_series(tmp_path, [square], [0.0], name="../up")


def test_advect_snapshots_carry_the_defect_advect_measured(tmp_path):
    cloud = cc.unit_square(n=12)
    result = cc.advect(cloud, t_end=0.1, gamma=0.01, samples=4, snapshots=True, progress=False)
    series = _series(cc.write_advect_vtk(tmp_path, result, name="tg"))
    assert len(series) == len(result.times) == len(result.snapshots) >= 4
    assert [t for t, _ in series] == result.times.tolist()
    for k, (_, file) in enumerate(series):
        mesh = meshio.read(file)
        np.testing.assert_array_equal(mesh.points[:, :2], result.snapshots[k])
        g, volumes = mesh.point_data["defect"], mesh.point_data["volume"]
        norm = cc.interior_rms(g, volumes, mesh.point_data["boundary"] == 0)
        np.testing.assert_allclose(norm, result.defect_norms[k], rtol=1e-9)
        np.testing.assert_allclose(mesh.point_data["ale"], result.gamma * g, rtol=1e-15)
    assert not np.array_equal(meshio.read(series[0][1]).points, meshio.read(series[-1][1]).points)
    without = cc.advect(cloud, t_end=0.05, progress=False)
    with pytest.raises(cc.InputError, match="snapshots=True"):
        cc.write_advect_vtk(tmp_path, without)


def test_advect_command_writes_one_series_per_run(tmp_path, capsys):
    out = tmp_path / "vtk"
    args = ["advect", "--n", "10,12", "--gamma", "0.01", "--scaled", "0.1", "--t-end", "0.05"]
    assert main([*args, "--vtk", str(out), "--quiet", "--scheduler", "none"]) == 0
    capsys.readouterr()
    indexes = sorted(p.name for p in out.glob("*.pvd"))
    assert indexes == [
        "advect_n10_gamma0.01.pvd",
        "advect_n10_gamma0.1sqrth.pvd",
        "advect_n12_gamma0.01.pvd",
        "advect_n12_gamma0.1sqrth.pvd",
    ]
    for pvd in out.glob("*.pvd"):
        series = _series(pvd)
        assert series[0][0] == 0.0 and series[-1][0] == pytest.approx(0.05)
        assert all(file.is_file() for _, file in series)


@pytest.mark.skipif(shutil.which("pvbatch") is None, reason="ParaView (pvbatch) not installed")
def test_paraview_opens_the_series_as_an_animation(square, tmp_path):
    times = [0.0, 0.5, 1.0]
    pvd = cc.write_vtk_series(tmp_path, [square] * 3, times, gradient="sph")
    script = tmp_path / "check.py"
    script.write_text(
        "from paraview.simple import OpenDataFile, UpdatePipeline, servermanager\n"
        f"reader = OpenDataFile({str(pvd)!r})\n"
        "print(reader.GetXMLName(), list(reader.TimestepValues))\n"
        "UpdatePipeline(time=1.0, proxy=reader)\n"
        "data = servermanager.Fetch(reader)\n"
        "print(data.GetNumberOfPoints(), data.GetPointData().GetArray('defect')"
        ".GetNumberOfComponents())\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    result = subprocess.run(
        ["pvbatch", str(script)], capture_output=True, text=True, timeout=300, env=env
    )
    lines = result.stdout.strip().splitlines()
    assert lines[-2] == f"PVDReader {times}", result.stdout + result.stderr
    assert lines[-1] == f"{square.n_nodes} 3"


# --- loading a user's cloud -------------------------------------------------------------


def _write_csv(path, columns: dict, comment: str | None = None):
    with open(path, "w", newline="", encoding="utf-8") as out:
        if comment:
            out.write(f"# {comment}\n")
        writer = csv.writer(out)
        writer.writerow(columns)
        for row in zip(*columns.values()):
            writer.writerow([repr(float(v)) for v in row])


def _columns_of(cloud) -> dict:
    axes = "xyz"[: cloud.dim]
    columns = {a: cloud.points[:, k] for k, a in enumerate(axes)}
    columns["boundary"] = cloud.boundary.astype(int)
    columns.update({f"surface_{a}": cloud.surface[:, k] for k, a in enumerate(axes)})
    return columns


@pytest.mark.parametrize("which", ["square", "cube"])
def test_load_csv_with_named_columns_in_any_order(which, request, tmp_path):
    cloud = request.getfixturevalue(which)
    columns = _columns_of(cloud)
    columns = {k: columns[k] for k in reversed(list(columns))}  # another order
    columns["label"] = np.arange(cloud.n_nodes)  # an extra column, ignored
    _write_csv(tmp_path / "mine.csv", columns, comment="my cloud")
    loaded = cc.load_cloud(tmp_path / "mine.csv", dx=cloud.dx)
    _assert_same_cloud(loaded, cloud)
    assert loaded.facets is None and loaded.name == "mine.csv"


def test_load_numpy_plain_structured_and_npz(square, tmp_path):
    plain = np.column_stack([square.points, square.boundary, square.surface])
    np.save(tmp_path / "plain.npy", plain)
    _assert_same_cloud(cc.load_cloud(tmp_path / "plain.npy", dx=square.dx), square)
    columns = _columns_of(square)
    records = np.empty(square.n_nodes, dtype=[(c, np.float64) for c in columns])
    for c, values in columns.items():
        records[c] = values
    np.save(tmp_path / "records.npy", records)
    loaded = cc.load_cloud(tmp_path / "records.npy")
    _assert_same_cloud(loaded, square, exact_dx=False)
    # dx defaults as in from_arrays: (|Ω| / (N_interior + N_boundary / 2))^(1/d)
    share = square.interior.sum() + 0.5 * square.boundary.sum()
    assert loaded.dx == pytest.approx((square.measure / share) ** 0.5, rel=1e-14)
    assert loaded.dx == pytest.approx(square.dx, rel=0.02)
    np.savez(
        tmp_path / "cloud.npz",
        points=square.points,
        boundary=square.boundary.astype(np.int8),
        surface=square.surface,
        facets=square.facets,
        dx=square.dx,
    )
    loaded = cc.load_cloud(tmp_path / "cloud.npz")
    _assert_same_cloud(loaded, square)
    np.testing.assert_array_equal(loaded.facets, square.facets)


@pytest.mark.parametrize("which", ["square", "cube"])
def test_load_mesh_file_written_by_meshio(which, request, tmp_path):
    cloud = request.getfixturevalue(which)
    points = np.column_stack([cloud.points, np.zeros((cloud.n_nodes, 3 - cloud.dim))])
    facet_cells = "line" if cloud.dim == 2 else "triangle"
    mesh = meshio.Mesh(
        points,
        [(facet_cells, cloud.facets)],
        point_data={"boundary": cloud.boundary.astype(np.float64), "surface": cloud.surface},
    )
    for suffix in (".vtu", ".vtk"):
        meshio.write(tmp_path / f"mesh{suffix}", mesh)
        loaded = cc.load_cloud(tmp_path / f"mesh{suffix}", dx=cloud.dx)
        _assert_same_cloud(loaded, cloud)
        np.testing.assert_array_equal(loaded.facets, cloud.facets)


def test_written_vtk_and_saved_clouds_load_back(square, cube, tmp_path):
    for cloud in (square, cube):
        vtu = cc.write_vtk(tmp_path / f"{cloud.dim}d.vtu", cloud)
        loaded = cc.load_cloud(vtu, dx=cloud.dx)
        _assert_same_cloud(loaded, cloud)
        np.testing.assert_array_equal(loaded.facets, cloud.facets)
        for suffix in (".csv", ".npz"):
            path = cc.save_cloud(tmp_path / f"{cloud.dim}d{suffix}", cloud)
            _assert_same_cloud(cc.load_cloud(path, dx=cloud.dx), cloud)
    npz = cc.load_cloud(tmp_path / "2d.npz")
    assert (npz.name, npz.measure) == (square.name, square.measure)
    np.testing.assert_array_equal(npz.facets, square.facets)
    assert cc.adapt(npz, tol=1e9, progress=False).reason == "tolerance"  # has facets
    with pytest.raises(cc.InputError, match="writes .csv or .npz"):
        cc.save_cloud(tmp_path / "cloud.vtu", square)
    with pytest.raises(cc.InputError, match="would lose dx.*save as .npz"):
        cc.save_cloud(tmp_path / "cloud.npy", square)


@pytest.mark.parametrize("which", ["square", "cube", "disc"])
@pytest.mark.parametrize("suffix", [".csv", ".npz", ".vtu", ".vtk", ".VTK"])
@pytest.mark.parametrize("name", ["{} — ünïcode, = sign", ""])
@pytest.mark.parametrize("adapted", [False, True])
def test_every_written_format_loads_back_with_the_same_numbers(
    which, suffix, name, adapted, request, tmp_path
):
    """dx, |Ω|, the name (an empty one too), the adapted flag and the facets survive
    every format save_cloud and write_vtk write, so the loaded cloud gives the same ‖∇*1‖
    to 1e-12 without being told dx, and solves with the same default stabilisation."""
    cloud = request.getfixturevalue(which) if which != "disc" else cc.disc(n=13, seed=4)
    cloud = dataclasses.replace(cloud, name=name.format(cloud.name), adapted=adapted)
    path = tmp_path / f"cloud{suffix}"
    if suffix.lower() in cc.io.VTK_SUFFIXES:
        cc.write_vtk(path, cloud)
    else:
        cc.save_cloud(path, cloud)
    loaded = cc.load_cloud(path)
    _assert_same_cloud(loaded, cloud)
    assert loaded.name == cloud.name and loaded.measure == cloud.measure
    np.testing.assert_array_equal(loaded.facets, cloud.facets)
    before = cc.operators(cloud, "r1").defect_norm()
    assert cc.operators(loaded, "r1").defect_norm() == pytest.approx(before, rel=1e-12)
    assert cc.operators(loaded, "r1").stabilisation == cc.operators(cloud, "r1").stabilisation


def test_a_bad_adapted_flag_names_the_file_and_the_line(square, tmp_path):
    path = cc.save_cloud(tmp_path / "square.csv", square)
    text = path.read_text().replace("# adapted = false", "# adapted = maybe")
    path.write_text(text)
    line = text.splitlines().index("# adapted = maybe") + 1
    with pytest.raises(cc.InputError, match=f"line {line}.*adapted must be true or false"):
        cc.load_cloud(path)


def test_csv_comments_give_the_spacing_and_bad_ones_name_the_line(square, tmp_path):
    path = cc.save_cloud(tmp_path / "square.csv", square)
    text = path.read_text()
    assert text.startswith("# compatcloud cloud\n# dx = ")
    (tmp_path / "edited.csv").write_text(text.replace(f"# dx = {square.dx!r}", "# dx = 0.05"))
    assert cc.load_cloud(tmp_path / "edited.csv").dx == 0.05
    assert cc.load_cloud(tmp_path / "edited.csv", dx=0.07).dx == 0.07  # the argument wins
    (tmp_path / "bad.csv").write_text(text.replace(f"# dx = {square.dx!r}", "# dx = fast"))
    message = _message(tmp_path / "bad.csv")
    assert "line 2" in message and "dx must be numbers" in message
    (tmp_path / "facet.csv").write_text(text.replace("# facet = 0 ", "# facet = -1 ", 1))
    assert "a facet is 2 (2D) or 3 (3D) node rows" in _message(tmp_path / "facet.csv")


def _message(path, **kwargs) -> str:
    with pytest.raises(cc.InputError) as caught:
        cc.load_cloud(path, **kwargs)
    assert str(path) in str(caught.value)  # every error names the file
    return str(caught.value)


def test_bad_files_say_which_file_and_what_is_missing(square, tmp_path):
    columns = _columns_of(square)
    partial = {k: v for k, v in columns.items() if k != "surface_y"}
    _write_csv(tmp_path / "partial.csv", partial)
    assert "no column surface_y" in _message(tmp_path / "partial.csv")

    flags = dict(columns, boundary=np.where(square.boundary, 2, 0))
    _write_csv(tmp_path / "flags.csv", flags)
    message = _message(tmp_path / "flags.csv")
    assert "column 'boundary' must be 0 or 1" in message and "node 0" in message

    (tmp_path / "text.csv").write_text("x,y,boundary,surface_x,surface_y\n0,0,1,oops,0\n")
    assert "not a table of numbers" in _message(tmp_path / "text.csv")
    (tmp_path / "ragged.csv").write_text("x,y,boundary,surface_x,surface_y\n0,0,1,1\n")
    assert "the header names 5 columns, the rows have 4" in _message(tmp_path / "ragged.csv")
    (tmp_path / "empty.csv").write_text("# nothing\n")
    assert "empty" in _message(tmp_path / "empty.csv")
    (tmp_path / "header.csv").write_text("x,y,boundary,surface_x,surface_y\n")
    assert "no rows" in _message(tmp_path / "header.csv")

    np.savez(tmp_path / "nosurface.npz", points=square.points, boundary=square.boundary)
    message = _message(tmp_path / "nosurface.npz")
    assert "no array surface" in message and "found: points, boundary" in message
    np.save(tmp_path / "four.npy", np.zeros((5, 4)))
    assert "(N, 5)" in _message(tmp_path / "four.npy")
    (tmp_path / "junk.npy").write_bytes(b"not numpy")
    assert "not a NumPy file" in _message(tmp_path / "junk.npy")

    mesh = meshio.Mesh(
        np.column_stack([square.points, np.zeros(square.n_nodes)]),
        [("vertex", np.arange(square.n_nodes)[:, None])],
        point_data={"boundary": square.boundary.astype(np.uint8)},
    )
    meshio.write(tmp_path / "nosurface.vtu", mesh)
    message = _message(tmp_path / "nosurface.vtu")
    assert "no point data 'surface'" in message and "found: boundary" in message
    (tmp_path / "broken.vtu").write_text("<VTKFile type='UnstructuredGrid'><oops/></VTKFile>")
    assert "meshio cannot" in _message(tmp_path / "broken.vtu")
    (tmp_path / "cloud.xyz").write_text("1 2 3\n")
    assert "meshio" in _message(tmp_path / "cloud.xyz")
    assert "no such file" in _message(tmp_path / "missing.csv")


def test_cloud_errors_from_a_file_name_the_file_and_node(square, cube, tmp_path):
    columns = _columns_of(square)
    columns["surface_x"] = np.where(np.arange(square.n_nodes) == 3, 0.0, columns["surface_x"])
    columns["surface_y"] = np.where(np.arange(square.n_nodes) == 3, 0.0, columns["surface_y"])
    _write_csv(tmp_path / "gamma.csv", columns)
    with pytest.raises(cc.InputError, match="boundary node 3 has no boundary quadrature") as e:
        cc.load_cloud(tmp_path / "gamma.csv")
    assert str(tmp_path / "gamma.csv") in str(e.value) and e.value.node == 3
    cc.save_cloud(tmp_path / "cube.npz", cube)
    assert "the cloud is 3D, dim=2" in _message(tmp_path / "cube.npz", dim=2)
    lifted = meshio.Mesh(
        np.column_stack([square.points, np.zeros(square.n_nodes)]),
        [("vertex", np.arange(square.n_nodes)[:, None])],
        point_data={
            "boundary": square.boundary.astype(np.uint8),
            "surface": np.column_stack([square.surface, np.ones(square.n_nodes)]),
        },
    )
    meshio.write(tmp_path / "lifted.vtu", lifted)
    assert "nonzero component beyond the 2D" in _message(tmp_path / "lifted.vtu", dim=2)


@settings(max_examples=25, deadline=None)
@given(
    shape=st.sampled_from(["unit_square", "disc", "l_shape", "unit_cube", "ball"]),
    n=st.integers(4, 12),
    interior=st.sampled_from(["halton", "grid", "jittered", "random"]),
    seed=st.integers(0, 2**16),
    suffix=st.sampled_from([".csv", ".npz", ".vtu", ".vtk"]),
    adapted=st.booleans(),
)
def test_any_cloud_survives_any_format(tmp_path_factory, shape, n, interior, seed, suffix, adapted):
    """Points, flags, Γ, dx, |Ω|, the name, the adapted flag and the facets come back
    from every format."""
    from compatcloud.geometry.generators import domain_cloud

    try:
        cloud = domain_cloud(shape, n, interior=interior, seed=seed)
    except cc.InputError:  # too coarse an n for the shape
        return
    cloud = dataclasses.replace(cloud, adapted=adapted)
    path = tmp_path_factory.mktemp("round") / f"cloud{suffix}"
    if suffix in (".vtu", ".vtk"):
        cc.write_vtk(path, cloud, compatibility=False)
    else:
        cc.save_cloud(path, cloud)
    loaded = cc.load_cloud(path)
    _assert_same_cloud(loaded, cloud)
    assert (loaded.name, loaded.measure) == (cloud.name, cloud.measure)
    np.testing.assert_array_equal(loaded.facets, cloud.facets)
