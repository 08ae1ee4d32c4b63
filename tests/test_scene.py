"""Scene files: validation before any work (key and line), overrides, the plan that
builds only what the outputs need, the runner that follows it, points files."""

from __future__ import annotations

import json
import textwrap
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import meshio
import numpy as np
import pytest

import compatcloud as cc
from compatcloud import _core
from compatcloud.errors import SceneError
from compatcloud.operators.nodal import Operators
from compatcloud.workflow import cli
from compatcloud.workflow import study as studies
from compatcloud.workflow.runner import plan_scene, run_plan
from compatcloud.workflow.scene import KeyLines, load_scene, parse_override, scene_from_dict

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"

SMALL = """\
task = "correction"

[cloud]
generator = "halton"
n = [12, 16]

[operators]
gradient = "r1"

[outputs]
json = "out.json"

[reduced]
cloud.n = [10]
"""


def _write(tmp_path, text, name="scene.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def _error(tmp_path, text, **options) -> SceneError:
    with pytest.raises(SceneError) as info:
        load_scene(_write(tmp_path, text), out_dir=tmp_path, **options)
    return info.value


def _line_of(text: str, fragment: str) -> int:
    return next(i for i, line in enumerate(text.splitlines(), 1) if fragment in line)


# --- validation: the key and the line ---------------------------------------------------


@pytest.mark.parametrize(
    ("old", "new", "key", "words"),
    [
        ("n = [12, 16]", "nn = [12, 16]", "cloud.nn", "did you mean 'n'"),
        ("n = [12, 16]", "n = [2, 16]", "cloud.n", "≥ 3"),
        ("n = [12, 16]", "n = [12.5]", "cloud.n", "integer"),
        ('gradient = "r1"', 'gradient = "R1x"', "operators.gradient", "did you mean 'r1'"),
        ('gradient = "r1"', "hfac = -1.3", "operators.hfac", "> 0"),
        ('gradient = "r1"', 'hfac = "big"', "operators.hfac", "number"),
        ('generator = "halton"', "jitter = 0.7", "cloud.jitter", "≤ 0.5"),
        ("[outputs]", "[outputz]", "outputz", "did you mean 'outputs'"),
        ('json = "out.json"', "table = 1", "outputs.table", "true or false"),
        ('task = "correction"', 'task = "corection"', "task", "did you mean 'correction'"),
        ("cloud.n = [10]", "cloud.nn = [10]", "cloud.nn", "unknown key"),
    ],
)
def test_a_bad_key_is_named_with_its_line(tmp_path, old, new, key, words):
    text = SMALL.replace(old, new)
    error = _error(tmp_path, text)
    assert error.key == key and words in str(error)
    assert error.line == _line_of(text, new)
    assert f"scene.toml, line {error.line}: {key}" in str(error)
    assert isinstance(error, cc.InputError) and error.argument == key


@pytest.mark.parametrize(
    ("extra", "key", "words", "fragment"),
    [
        ("[advection]\nt_end = 0.5\n", "advection", "task is 'correction'", "[advection]"),
        ("[domain]\nradius = 0.5\n", "domain.radius", "only disc, ball", "radius"),
        ('[domain]\nshape = "box"\nlower = [0, 0]\n', "domain.lower", "3 coordinates", "lower"),
        ('[domain]\nshape = "polygon"\n', "domain.vertices", "its vertices", "[domain]"),
        ('[domain]\nshape = "rectangle"\nupper = [0, 1]\n', "domain.upper", "lower <", "upper"),
        ('[correction]\nconstrain = "some"\n', "correction.constrain", "interior, all", "some"),
        ('[correction]\nsolver = "lu"\n', "correction.solver", "cholesky, superlu", "lu"),
    ],
)
def test_settings_the_task_or_shape_cannot_use_are_refused(tmp_path, extra, key, words, fragment):
    text = SMALL.replace("[reduced]\ncloud.n = [10]\n", "") + extra
    error = _error(tmp_path, text)
    assert error.key == key and words in str(error)
    assert error.line == _line_of(text, fragment)


def test_adaptation_options_only_where_an_adapted_method_reads_them(tmp_path):
    text = 'task = "diffusion"\n[cloud]\nn = [12]\n[adaptation]\ntol = 2\n'
    error = _error(tmp_path, text)
    assert error.key == "adaptation" and error.line == 4 and "'adapted' method" in str(error)
    scene = load_scene(_write(tmp_path, text), overrides=['diffusion.methods=["adapted"]'])
    assert plan_scene(scene).arguments["tol"] == 2.0
    text = text.replace("diffusion", "tradeoff")
    error = _error(tmp_path, text, overrides=["tradeoff.methods=adapted"])
    assert error.key == "adaptation.tol" and error.line == 5 and "tolerances" in str(error)


def test_a_scene_without_sizes_takes_the_defaults_of_its_dimension(tmp_path):
    text = SMALL.replace("n = [12, 16]\n", "").replace("[reduced]\ncloud.n = [10]\n", "")
    scene = load_scene(_write(tmp_path, text + '[domain]\nshape = "ball"\n'))
    assert scene.ns == studies.DEFAULT_NS_3D == (14, 17, 20, 24, 28)
    assert plan_scene(scene).arguments["ns"] == list(studies.DEFAULT_NS_3D)
    assert load_scene(_write(tmp_path, text)).ns == studies.DEFAULT_NS
    advection = 'task = "advection"\n[domain]\nshape = "unit_cube"\n'
    assert load_scene(_write(tmp_path, advection)).ns == studies.DEFAULT_ADVECT_NS_3D


def test_outputs_the_task_has_not_are_refused(tmp_path):
    error = _error(tmp_path, SMALL.replace('json = "out.json"', 'plot = "c.png"'))
    assert error.key == "outputs.plot" and "has no plot" in str(error)
    error = _error(tmp_path, SMALL.replace('json = "out.json"', 'cloud_plot = "c.png"'))
    assert error.key == "outputs.cloud_plot"
    text = SMALL.replace('json = "out.json"', 'json = "same"\nplot = "same"')
    text = text.replace('task = "correction"', 'task = "diffusion"')
    assert _error(tmp_path, text).key == "outputs.plot"


def test_a_task_is_needed_and_toml_errors_have_their_line(tmp_path):
    assert _error(tmp_path, SMALL.replace('task = "correction"', "")).key == "task"
    error = _error(tmp_path, SMALL.replace("n = [12, 16]", "n = [12, 16"))
    assert "not valid TOML" in str(error) and error.line is not None
    with pytest.raises(SceneError, match="cannot read"):
        load_scene(tmp_path / "missing.toml")


def test_key_lines_follow_tables_dotted_keys_inline_tables_and_long_arrays():
    text = textwrap.dedent(
        """\
        task = "tradeoff"   # a comment with = and [brackets]
        cloud = { n = [12,
                       16] }
        [tradeoff]
        methods = [
          "corrected",   # n = 3 here is no key
        ]
        tolerances = [3.0]
        [reduced.cloud]
        n = [8]
        [reduced]
        "operators".hfac = 1.2
        """
    )
    lines = KeyLines(text)
    assert lines.line(["task"]) == 1
    assert lines.line(["cloud", "n"]) == 2  # inside an inline table: the table's line
    assert lines.line(["tradeoff", "methods"]) == 5
    assert lines.line(["tradeoff", "tolerances"]) == 8
    assert lines.line(["tradeoff", "solver"]) == 4  # not given: its table's header
    assert lines.line(["reduced", "cloud", "n"]) == 10
    assert lines.line(["reduced", "operators", "hfac"]) == 12
    assert lines.line(["nowhere"]) is None


# --- overrides and the reduced table ------------------------------------------------


def test_overrides_are_toml_values_checked_like_the_file(tmp_path):
    path = _write(tmp_path, SMALL)
    scene = load_scene(path, overrides=["cloud.n=[20,24]", "operators.gradient=mls"])
    assert scene.cloud.n == (20, 24) and scene.operators.gradient == "mls"
    assert load_scene(path, reduced=True).cloud.n == (10,)
    assert load_scene(path, reduced=True, overrides=["cloud.n=9"]).cloud.n == (9,)
    with pytest.raises(SceneError) as info:
        load_scene(path, overrides=["cloud.n=[1]"])
    assert info.value.key == "cloud.n" and info.value.source == "--set cloud.n=[1]"
    assert "≥ 3" in str(info.value) and info.value.line is None
    with pytest.raises(SceneError, match="unknown key 'm'"):
        load_scene(path, overrides=["cloud.m=3"])
    with pytest.raises(SceneError, match="KEY=VALUE"):
        parse_override("cloud.n")
    assert parse_override('domain.shape="disc"') == (("domain", "shape"), "disc")


def test_the_reduced_table_is_checked_even_when_not_used(tmp_path):
    text = SMALL.replace("cloud.n = [10]", "cloud.n = [1]")
    error = _error(tmp_path, text)
    assert error.key == "cloud.n" and error.line == _line_of(text, "cloud.n = [1]")
    error = _error(tmp_path, SMALL.replace("[reduced]\ncloud.n = [10]\n", ""), reduced=True)
    assert error.key == "reduced" and "[reduced]" in str(error)


def test_a_bad_scene_writes_nothing_and_exits_2(tmp_path, capsys, monkeypatch):
    (tmp_path / "in").mkdir()
    path = _write(tmp_path / "in", SMALL.replace("n = [12, 16]", "n = 2"))
    out = tmp_path / "out"
    monkeypatch.setattr(studies, "correction_run", _fail)
    assert cli.main(["run", str(path), "--out", str(out)]) == 2
    assert "cloud.n" in capsys.readouterr().err and not out.exists()


def _fail(*args, **kwargs):
    raise AssertionError("work started")


def _stencil_without(stencil_class, *refused: str):
    """A stand-in for ``_core.Stencil`` whose stencils fail on the methods ``refused``."""

    class Refusing:
        def __init__(self, inner):
            self._inner = inner

        def __getattr__(self, name):
            if name in refused:
                return _fail
            if name == "with_volumes":
                return lambda volumes: Refusing(self._inner.with_volumes(volumes))
            return getattr(self._inner, name)

    return lambda *args, **kwargs: Refusing(stencil_class(*args, **kwargs))


# --- the plan and the runner --------------------------------------------------------


def test_an_sph_adaptation_builds_no_operator_at_all(tmp_path, monkeypatch, capsys):
    text = """\
        task = "adaptation"
        [cloud]
        n = [12, 16]
        [operators]
        gradient = "sph"
        [adaptation]
        tol = 1.0
        [outputs]
        json = "adapt.json"
        """
    path = _write(tmp_path, text)
    assert cli.main(["run", str(path), "--dry-run", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    never = printed.split("never builds:")[1]
    assert "sparse matrices" in never and "B_i" in never and "boundary quadrature" in never
    plan = plan_scene(load_scene(path, out_dir=tmp_path))
    assert plan.builds() == {"neighbours", "volumes", "defect"}
    assert plan.run_stages() == set()  # inside the core's moving state, no Operators
    assert not (tmp_path / "adapt.json").exists()  # the dry run wrote nothing
    # the run never assembles a matrix, never builds B_i, never makes an Operators
    # (every operator on neighbour lists goes through a _core.Stencil)
    monkeypatch.setattr(_core, "Stencil", _fail)
    monkeypatch.setattr(Operators, "__init__", _fail)
    result = run_plan(plan, progress=False, echo=lambda text: None)
    assert all(r["reason"] == "tolerance" and r["computed"] == [] for r in result["runs"])
    assert json.loads((tmp_path / "adapt.json").read_text())["runs"][0]["n"] == 12


def test_b_i_only_for_r1_and_the_boundary_term_only_where_integrated(tmp_path, monkeypatch):
    path = _write(tmp_path, SMALL)
    r0 = plan_scene(load_scene(path, overrides=['operators.gradient="r0"'], out_dir=tmp_path))
    assert "node_matrices" not in r0.builds() and "boundary" not in r0.builds()
    assert "assembly" in r0.builds()  # the dual of the corrected gradient is a matrix one
    monkeypatch.setattr(_core, "Stencil", _stencil_without(_core.Stencil, "node_matrices"))
    result = run_plan(r0, progress=False, echo=lambda text: None)
    assert all("node_matrices" not in r["computed"] for r in result["runs"])
    assert all(r["defect_norm"] < 1e-10 for r in result["runs"])
    stokes = plan_scene(load_scene(path, overrides=['correction.constrain="all"']))
    assert "boundary" in stokes.builds() and "node_matrices" in stokes.builds()
    uncorrected = plan_scene(
        scene_from_dict(
            {"task": "diffusion", "cloud": {"n": [12]}, "operators": {"gradient": "mls"}}
        )
    )
    assert (
        "boundary" not in uncorrected.builds() and "correction_system" not in uncorrected.builds()
    )
    assert "MLS moment matrices" in uncorrected.describe()


def test_the_correction_solver_of_a_scene_reaches_the_runs(tmp_path):
    path = _write(tmp_path, SMALL)
    assert "supernodal Cholesky" in plan_scene(load_scene(path, out_dir=tmp_path)).describe()
    superlu = plan_scene(
        load_scene(path, overrides=['correction.solver="superlu"'], out_dir=tmp_path)
    )
    assert "SuperLU" in superlu.describe()
    result = run_plan(superlu, progress=False, echo=lambda text: None)
    assert all(r["solver"] == "superlu" and r["defect_norm"] < 1e-10 for r in result["runs"])


def test_the_runner_refuses_runs_that_computed_more_than_planned(tmp_path):
    plan = plan_scene(load_scene(_write(tmp_path, SMALL)))
    plan.check([{"n": 12, "computed": sorted(plan.run_stages())}])
    with pytest.raises(RuntimeError, match="computed assembly"):
        plan_scene(load_scene(_write(tmp_path, SMALL.replace("correction", "adaptation")))).check(
            [{"n": 12, "computed": ["assembly"]}]
        )


def test_shortcuts_build_the_scene_of_the_same_file(tmp_path):
    args = cli.build_parser().parse_args(
        ["diffusion", "--n", "12,16", "--method", "corrected,adapted", "--tol", "2", "--json", "x"]
    )
    shortcut = scene_from_dict(cli._SHORTCUTS["diffusion"](args))
    text = """\
        task = "diffusion"
        [cloud]
        generator = "halton"
        n = [12, 16]
        [operators]
        gradient = "r1"
        kernel = "wendland_c2"
        hfac = 1.3
        volumes = "shepard"
        [diffusion]
        methods = ["corrected", "adapted"]
        solver = "auto"
        [adaptation]
        tol = 2.0
        [outputs]
        table = true
        json = "x"
        """
    from_file = load_scene(_write(tmp_path, text))
    assert shortcut.as_dict() == from_file.as_dict()
    assert plan_scene(shortcut).arguments == plan_scene(from_file).arguments
    args = cli.build_parser().parse_args(
        ["advect", "--n", "12,16", "--gamma", "0,0.1", "--scaled", ""]
    )
    scene = scene_from_dict(cli._SHORTCUTS["advect"](args))
    assert scene.task == "advection" and scene.advection.scaled == ()


def _series(pvd: Path) -> list[tuple[float, Path]]:
    """[(time, .vtu path)] of a ParaView collection."""
    root = ElementTree.parse(pvd).getroot()
    return [(float(d.get("timestep")), pvd.parent / d.get("file")) for d in root.iter("DataSet")]


def test_vtk_of_a_correction_holds_the_defect_before_and_after(tmp_path):
    text = SMALL.replace('json = "out.json"', 'vtk = "snap/cloud"')
    scene = load_scene(_write(tmp_path, text), reduced=True, out_dir=tmp_path)
    plan = plan_scene(scene)
    assert "boundary" in plan.builds()  # Γ_i is written, though the correction never needs it
    run_plan(plan, progress=False, echo=lambda text: None)
    ((time, vtu),) = _series(tmp_path / "snap" / "cloud.pvd")
    assert time == 0.0 and vtu.parent == tmp_path / "snap" / "cloud"
    mesh = meshio.read(vtu)
    cloud = cc.unit_square(n=10)  # the reduced scene's cloud
    np.testing.assert_array_equal(mesh.points[:, :2], cloud.points)
    np.testing.assert_array_equal(mesh.point_data["boundary"], cloud.boundary)
    defect = cc.defect(cloud, "r1")  # the uncorrected ∇*1, from positions
    np.testing.assert_allclose(mesh.point_data["defect"][:, :2], defect, rtol=1e-12, atol=1e-12)
    corrected = mesh.point_data["defect_corrected"][cloud.interior]
    assert np.abs(corrected).max() < 1e-10
    np.testing.assert_allclose(
        mesh.point_data["defect_corrected_norm"],
        np.linalg.norm(mesh.point_data["defect_corrected"], axis=1),
    )


# --- points files -------------------------------------------------------------------


def test_a_cloud_from_a_points_file_gives_the_generated_cloud_result(tmp_path):
    cloud = cc.unit_square(n=14)
    cc.save_cloud(tmp_path / "pts.npz", cloud)  # with dx and the facets
    cc.save_cloud(tmp_path / "pts.csv", cloud)
    cc.write_vtk(tmp_path / "pts.vtu", cloud, compatibility=False)
    text = 'task = "correction"\n[cloud]\nfile = "pts.npz"\n[outputs]\ntable = false\n'
    scene = load_scene(_write(tmp_path, text))
    assert scene.ns == (14,) and scene.interior == "file"
    from_file = run_plan(plan_scene(scene), progress=False)["runs"][0]
    generated = studies.correction_run(14)
    assert from_file["defect_before"] == pytest.approx(generated["defect_before"], rel=1e-12)
    assert from_file["N"] == cloud.n_nodes
    # the CSV and VTK files carry dx as well: the same runs as the generated cloud's
    runs = [
        run_plan(
            plan_scene(load_scene(_write(tmp_path, text.replace("pts.npz", name)))), progress=False
        )
        for name in ("pts.csv", "pts.vtu")
    ]
    (csv_run,), (vtk_run,) = (r["runs"] for r in runs)
    assert csv_run["defect_before"] == vtk_run["defect_before"] and csv_run["N"] == cloud.n_nodes
    assert csv_run["defect_before"] == pytest.approx(generated["defect_before"], rel=1e-12)
    assert csv_run["n"] == vtk_run["n"] == 14
    given = text.replace('file = "pts.npz"', 'file = "pts.csv"\ndx = 0.05')
    assert load_scene(_write(tmp_path, given)).cloud.dx == 0.05
    error = _error(tmp_path, 'task = "correction"\n[cloud]\nn = [8]\ndx = 0.1\n')
    assert error.key == "cloud.dx" and "1/n" in str(error)
    lines = (tmp_path / "pts.csv").read_text().splitlines(keepends=True)
    (tmp_path / "bare.csv").write_text("".join(x for x in lines if not x.startswith("# facet")))
    error = _error(tmp_path, text.replace('file = "pts.npz"', 'file = "pts.npz"\nn = [3]'))
    assert error.key == "cloud.n" and error.line == 4
    error = _error(tmp_path, text.replace("pts.npz", "nothing.npz"))
    assert error.key == "cloud.file" and error.line == 3 and "no such file" in str(error)
    moved = text.replace("correction", "adaptation").replace("pts.npz", "bare.csv")
    assert "facets" in str(_error(tmp_path, moved))
    adapted = text.replace("correction", "diffusion").replace("pts.npz", "bare.csv")
    adapted += '[diffusion]\nmethods = ["uncorrected", "adapted"]\n'
    error = _error(tmp_path, adapted)
    assert error.key == "cloud.file" and "facets" in str(error)
    error = _error(tmp_path, text.replace("pts.npz", "scene.toml"))
    assert error.key == "cloud.file" and "not a cloud file" in str(error)


def test_an_advection_writes_one_vtk_series_per_run(tmp_path):
    overrides = ["cloud.n=[12]", "advection.gammas=[0, 0.1]", "advection.scaled=[]"]
    overrides += ["advection.t_end=0.1", 'outputs.vtk="tg"', "outputs.table=false"]
    overrides += ["outputs.plot=false", "outputs.cloud_plot=false", "outputs.json=false"]
    scene = load_scene(
        EXAMPLES / "taylor_green.toml", overrides=overrides, reduced=True, out_dir=tmp_path
    )
    plan = plan_scene(scene)
    assert plan.outputs == () and plan.work[-1].name == "vtk"  # the study writes the series
    result = run_plan(plan, progress=False)
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["tg_n12_gamma0", "tg_n12_gamma0.1", "tg_n12_gamma0.1.pvd", "tg_n12_gamma0.pvd"]
    for run in result["runs"]:
        series = _series(Path(run["vtk"]))
        times = [t for t, _ in series]
        assert times[0] == 0.0 and times[-1] == pytest.approx(0.1) and times == sorted(times)
        first, last = meshio.read(series[0][1]), meshio.read(series[-1][1])
        boundary = first.point_data["boundary"] == 1
        np.testing.assert_array_equal(first.points[boundary], last.points[boundary])
        assert not np.array_equal(first.points, last.points)  # the interior moved


def _stl(path: Path, vertices, faces) -> Path:
    """An STL file of the triangles ``faces`` of ``vertices`` (written as they are)."""
    trimesh = pytest.importorskip("trimesh")
    trimesh.Trimesh(np.asarray(vertices, float), faces, process=False).export(path)
    return path


def _box():
    trimesh = pytest.importorskip("trimesh")
    box = trimesh.creation.box()
    return box.vertices + 0.5, box.faces


def _bad_geometries(tmp_path: Path) -> list[tuple[str, str, str]]:
    """(the [domain] table, the key at fault, words of the message) of scenes whose
    geometry cannot be built."""
    vertices, faces = _box()
    nan = vertices.copy()
    nan[3] = np.nan
    flat = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.3, 0.3, 0.0]])
    files = {
        "open.stl": _stl(tmp_path / "open.stl", vertices, faces[1:]),
        "nan.stl": _stl(tmp_path / "nan.stl", nan, faces),
        "flat.stl": _stl(tmp_path / "flat.stl", flat, [[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]]),
    }
    (tmp_path / "junk.stl").write_text("not a mesh")
    surface = 'shape = "surface"\nfile = "{}"'
    return [
        ('shape = "polygon"\nvertices = [[0, 0], [1, 1], [1, 0], [0, 1]]', "domain.vertices",
         "crosses itself: edge 0 (vertices 0, 1) meets edge 2"),
        ('shape = "polygon"\nvertices = [[0, 0], [1, 0], [1, 1], [0, 1]]\n'
         "holes = [[[0.2, 0.2], [0.5, 0.5], [0.5, 0.2], [0.2, 0.5]]]", "domain.holes",
         "crosses itself"),
        (surface.format("missing.stl"), "domain.file", "missing.stl: no such file"),
        (surface.format("junk.stl"), "domain.file", "junk.stl: no triangles in the file"),
        (surface.format(files["open.stl"].name), "domain.file", "open there"),
        (surface.format(files["nan.stl"].name), "domain.file", "has a non-finite vertex"),
        (surface.format(files["flat.stl"].name), "domain.file", "encloses no volume"),
    ]  # fmt: skip


def test_a_scene_whose_geometry_cannot_be_built_fails_before_the_cluster_starts(
    tmp_path, monkeypatch, capsys
):
    """A polygon that crosses itself, a surface file that is missing, unreadable, open,
    has a NaN vertex or encloses nothing: SceneError naming the key and its line when
    the scene is read, before any scheduler starts (not on a worker, after it)."""
    from compatcloud.workflow import sweep

    monkeypatch.setattr(sweep, "connect", _fail)
    for domain, key, words in _bad_geometries(tmp_path):
        text = f'task = "adaptation"\n\n[domain]\n{domain}\n\n[cloud]\nn = [6, 8]\n'
        path = tmp_path / "scene.toml"
        path.write_text(text)
        with pytest.raises(SceneError) as caught:
            load_scene(path)
        error = caught.value
        line = _line_of(text, key.split(".")[1] + " =")
        assert error.key == key and error.line == line, (key, str(error))
        assert words in str(error), str(error)
        assert cli.main(["run", str(path), "--scheduler", "local"]) == 2
        err = capsys.readouterr().err
        assert f"{key}: " in err and words in err and len(err.splitlines()) == 1


def test_scene_outputs_that_cannot_be_written_are_scene_errors(tmp_path, unwritable):
    """outputs.* are checked where the run would write them (under --out): an unwritable
    place, a figure suffix matplotlib cannot write; a vtk prefix names a directory,
    which may exist from an earlier run."""
    text = SMALL.replace('json = "out.json"', f'json = "{unwritable / "c.json"}"')
    error = _error(tmp_path, text)
    assert error.key == "outputs.json" and "cannot " in str(error)
    assert error.line == _line_of(text, "json =")
    path = _write(tmp_path, SMALL)
    with pytest.raises(SceneError) as caught:
        load_scene(path, out_dir=unwritable)
    assert caught.value.key == "outputs.json" and str(unwritable) in str(caught.value)
    adaptation = 'task = "adaptation"\n[cloud]\nn = [8]\n[outputs]\n'
    error = _error(tmp_path, adaptation + 'plot = "a.txt"\n')
    assert error.key == "outputs.plot" and "a figure is written as" in str(error)
    (tmp_path / "series" / "adapt").mkdir(parents=True)  # the snapshots of a first run
    scene = load_scene(_write(tmp_path, adaptation + 'vtk = "series/adapt"\n'), out_dir=tmp_path)
    assert scene.output_path("vtk") == tmp_path / "series" / "adapt"
