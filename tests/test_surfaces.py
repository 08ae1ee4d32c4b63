"""Clouds inside geometry the project did not make: trimesh's primitives and booleans
(manifold3d), STL files, a NACA airfoil in a channel; closed, exact, nodes inside."""

from __future__ import annotations

import warnings

import meshio
import numpy as np
import pytest
from matplotlib.path import Path

import compatcloud as cc
from compatcloud.diffusion import manufactured_case
from compatcloud.surfaces import Surface, surface_cloud

trimesh = pytest.importorskip("trimesh")


def _exact_for_linear_fields(cloud: cc.Cloud) -> None:
    np.testing.assert_allclose(cloud.surface.sum(axis=0), 0.0, atol=1e-13)
    np.testing.assert_allclose(
        cloud.surface.T @ cloud.points, cloud.measure * np.eye(cloud.dim), atol=1e-13
    )


@pytest.fixture(scope="module")
def part():
    """A block with a cylindrical hole through it (a boolean by manifold3d)."""
    pytest.importorskip("manifold3d")
    block = trimesh.creation.box(extents=(1.0, 0.6, 0.4))
    return block.difference(trimesh.creation.cylinder(radius=0.12, height=1.0))


def test_a_torus_cloud_is_closed_exact_and_inside():
    torus = trimesh.creation.torus(major_radius=0.5, minor_radius=0.2)
    cloud = surface_cloud((torus.vertices, torus.faces), 16, seed=1)
    _exact_for_linear_fields(cloud)
    assert cloud.measure == pytest.approx(torus.volume, rel=1e-12)  # the input's own volume
    boundary = cloud.points[cloud.boundary]
    refined = trimesh.Trimesh(boundary, cloud.facets, process=False)
    assert refined.is_watertight and refined.is_winding_consistent
    assert refined.volume == pytest.approx(torus.volume, rel=1e-12)  # refining keeps Ω_h
    lengths = refined.edges_unique_length
    assert lengths.max() <= 1.5 / 16 + 1e-12
    # the polyhedron is inscribed in the analytic torus: interior nodes lie in the latter
    x, y, z = cloud.points[cloud.interior].T
    assert np.all((np.hypot(x, y) - 0.5) ** 2 + z**2 < 0.2**2)
    assert cloud.interior.sum() > 0.5 * torus.volume * 16**3


def test_a_part_with_a_hole_keeps_its_nodes_out_and_converges(part):
    errors = []
    case = manufactured_case("exp", 3)
    for n in (12, 18):
        cloud = surface_cloud((part.vertices, part.faces), n)
        _exact_for_linear_fields(cloud)
        inner = cloud.points[cloud.interior]
        assert not np.any(np.hypot(inner[:, 0], inner[:, 1]) < 0.12)
        assert np.all(np.abs(inner) < [0.5, 0.3, 0.2])
        ops = cc.correct(cc.operators(cloud, "r1"))
        u = cc.solve_diffusion(ops, case.source, case.exact)
        errors.append(cc.interior_rms(u - case.exact(cloud.points), ops.volumes, cloud.interior))
    assert errors[1] < 0.6 * errors[0], errors


def test_an_stl_file_gives_the_cloud_of_its_arrays(part, tmp_path):
    part.export(tmp_path / "part.stl")
    from_file = surface_cloud(tmp_path / "part.stl", 12)
    from_arrays = surface_cloud((part.vertices, part.faces), 12)
    assert from_file.n_nodes == from_arrays.n_nodes
    assert from_file.measure == pytest.approx(from_arrays.measure, rel=1e-12)
    assert from_file.name.startswith("part.stl")


def test_adapting_a_surface_cloud_keeps_it_inside_its_facets(part):
    cloud = surface_cloud((part.vertices, part.faces), 12)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = cc.adapt(cloud, tol=1.0, max_iter=30, progress=False)
    assert result.defect_norm < result.initial_norm
    moved = result.cloud.points[cloud.interior]
    assert Surface(part.vertices, part.faces).contains(moved).all()
    # and by the analytic shape, independently: inside the block, outside the hole
    # (its facets are inscribed in the cylinder, so the hole's facets stand 0.12·cos(π/32) off)
    assert np.all(np.abs(moved) < [0.5, 0.3, 0.2])
    assert not np.any(np.hypot(moved[:, 0], moved[:, 1]) < 0.12 * np.cos(np.pi / 32))


def _naca0012(count: int = 60, chord: float = 0.4, lead=(0.3, 0.2)) -> np.ndarray:
    """The closed NACA 0012 section (cosine spacing, closed trailing edge)."""
    beta = np.linspace(0.0, np.pi, count)
    x = 0.5 * (1.0 - np.cos(beta))
    t = 0.6 * (0.2969 * np.sqrt(x) - 0.1260 * x - 0.3516 * x**2 + 0.2843 * x**3 - 0.1036 * x**4)
    upper = np.stack([x, t], axis=1)[::-1]
    lower = np.stack([x, -t], axis=1)[1:-1]
    return np.asarray(lead) + chord * np.vstack([upper, lower])


def _rings_as_lines(*rings) -> tuple[np.ndarray, np.ndarray]:
    vertices, lines, first = [], [], 0
    for ring in rings:
        k = np.arange(len(ring))
        lines.append(np.stack([k, (k + 1) % len(ring)], axis=1) + first)
        vertices.append(ring)
        first += len(ring)
    return np.vstack(vertices), np.vstack(lines)


def test_an_airfoil_in_a_channel_from_a_line_mesh(tmp_path):
    channel = np.array([[0.0, 0.0], [1.2, 0.0], [1.2, 0.4], [0.0, 0.4]])
    airfoil = _naca0012()
    vertices, lines = _rings_as_lines(channel, airfoil)
    cloud = surface_cloud((vertices, lines), 40)
    _exact_for_linear_fields(cloud)
    area = 1.2 * 0.4 - abs(cc.domains._shoelace_area(airfoil))
    assert cloud.measure == pytest.approx(area, rel=1e-12)
    inner = cloud.points[cloud.interior]
    assert not Path(airfoil).contains_points(inner).any()
    assert Path(channel).contains_points(inner).all()
    # the same line mesh from a file meshio reads
    mesh = meshio.Mesh(np.column_stack([vertices, np.zeros(len(vertices))]), [("line", lines)])
    mesh.write(tmp_path / "channel.vtu")
    from_file = surface_cloud(tmp_path / "channel.vtu", 40)
    assert from_file.dim == 2 and from_file.n_nodes == cloud.n_nodes
    corrected = cc.correct(cc.operators(cloud, "r1"), return_report=True)[1]
    assert corrected.defect_after < 1e-10 * corrected.defect_before


def _box_faces(lower=(0.0, 0.0, 0.0), size=1.0):
    box = trimesh.creation.box(extents=(size,) * 3)
    return box.vertices + np.asarray(lower) + size / 2, box.faces


@pytest.mark.parametrize(
    ("make", "words"),
    [
        (lambda: (_box_faces()[0], _box_faces()[1][1:]), "open there"),
        (
            lambda: (
                np.vstack([_box_faces()[0], _box_faces((0.5, 0.5, 0.5))[0]]),
                np.vstack([_box_faces()[1], _box_faces((0.5, 0.5, 0.5))[1] + 8]),
            ),
            "crosses itself",
        ),
        (
            lambda: (
                np.vstack([_box_faces()[0], _box_faces((1.0, 1.0, 0.0))[0]]),
                np.vstack([_box_faces()[1], _box_faces((1.0, 1.0, 0.0))[1] + 8]),
            ),
            "crosses itself|not manifold",
        ),
    ],
)
def test_surfaces_that_are_not_closed_solids_are_input_errors(make, words):
    with pytest.raises(cc.InputError, match=words) as caught:
        surface_cloud(make(), 8)
    assert caught.value.argument == "facets"


def test_files_that_are_not_surfaces_say_so(tmp_path):
    (tmp_path / "junk.stl").write_text("not a mesh")
    with pytest.raises(cc.InputError, match="junk.stl"):
        surface_cloud(tmp_path / "junk.stl", 8)
    with pytest.raises(cc.InputError, match="no such file"):
        surface_cloud(tmp_path / "missing.obj", 8)
    points = meshio.Mesh(
        np.random.default_rng(0).random((5, 3)), [("vertex", np.arange(5)[:, None])]
    )
    points.write(tmp_path / "points.vtu")
    with pytest.raises(cc.InputError, match="no triangle cells"):
        surface_cloud(tmp_path / "points.vtu", 8)


def test_a_scene_runs_on_an_stl_file_beside_it(part, tmp_path):
    from compatcloud.errors import SceneError
    from compatcloud.workflow.runner import plan_scene, run_plan
    from compatcloud.workflow.scene import load_scene

    part.export(tmp_path / "part.stl")
    text = (
        'task = "diffusion"\n[domain]\nshape = "surface"\nfile = "part.stl"\n'
        '[cloud]\nn = [10, 14]\n[diffusion]\nmethods = ["corrected"]\ncase = "exp"\n'
        "[outputs]\ntable = false\n"
    )
    (tmp_path / "part.toml").write_text(text)
    scene = load_scene(tmp_path / "part.toml")
    assert scene.domain.dim == 3 and scene.recipe().name == "part.stl"
    runs = run_plan(plan_scene(scene), progress=False)["runs"]
    assert runs[1]["error"] < 0.7 * runs[0]["error"]
    assert runs[0]["domain"] == "part.stl"
    (tmp_path / "missing.toml").write_text(text.replace("part.stl", "nothing.stl"))
    with pytest.raises(SceneError) as caught:
        load_scene(tmp_path / "missing.toml")
    assert caught.value.key == "domain.file" and "no such file" in str(caught.value)
    (tmp_path / "disc.toml").write_text(text.replace('"surface"', '"disc"'))
    with pytest.raises(SceneError, match="takes no file") as caught:
        load_scene(tmp_path / "disc.toml")


def test_a_gmsh_part_with_a_hole_and_a_cavity(tmp_path):
    """OpenCASCADE booleans meshed by gmsh: the STL's cavity comes oriented into the
    solid, which the outward orientation corrects (|Ω| is the block's less both holes)."""
    gmsh = pytest.importorskip("gmsh")
    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("part")
        block = gmsh.model.occ.addBox(0, 0, 0, 1, 0.6, 0.4)
        hole = gmsh.model.occ.addCylinder(0.5, 0.3, -0.1, 0, 0, 0.6, 0.12)
        cavity = gmsh.model.occ.addSphere(0.2, 0.3, 0.2, 0.08)
        gmsh.model.occ.cut([(3, block)], [(3, hole), (3, cavity)])
        gmsh.model.occ.synchronize()
        gmsh.option.setNumber("Mesh.MeshSizeMax", 0.05)
        gmsh.model.mesh.generate(2)
        gmsh.write(str(tmp_path / "part.stl"))
    finally:
        gmsh.finalize()
    cloud = surface_cloud(tmp_path / "part.stl", 25)
    _exact_for_linear_fields(cloud)
    exact = 0.24 - np.pi * 0.12**2 * 0.4 - 4 / 3 * np.pi * 0.08**3
    assert cloud.measure == pytest.approx(exact, rel=0.01)  # inscribed facets: a bit more
    inner = cloud.points[cloud.interior]
    assert not np.any(np.hypot(inner[:, 0] - 0.5, inner[:, 1] - 0.3) < 0.12)
    assert not np.any(np.linalg.norm(inner - [0.2, 0.3, 0.2], axis=1) < 0.08)
    report = cc.correct(cc.operators(cloud, "r1"), return_report=True)[1]
    assert report.defect_after < 1e-10 * report.defect_before


def test_a_part_in_millimetres_at_n_per_unit_length_is_refused_before_the_work():
    box = trimesh.creation.box(extents=(800.0, 600.0, 400.0))  # millimetres
    with pytest.raises(cc.InputError, match="about .* nodes; pass a larger dx") as caught:
        surface_cloud((box.vertices, box.faces), 25)
    assert caught.value.argument == "n"
    assert surface_cloud((box.vertices, box.faces), dx=100.0).n_nodes > 0


def test_a_non_finite_vertex_in_a_file_is_named_not_taken_for_a_hole(tmp_path):
    """A NaN in an STL (trimesh) or mesh file (meshio) is reported as the vertex it is,
    with its triangle and corner, not as the open edge its dropped triangle leaves."""
    vertices, faces = _box_faces()
    vertices = vertices.copy()
    vertices[5] = [np.nan, 0.5, np.inf]
    corner = int(np.flatnonzero(faces[(faces == 5).any(axis=1)][0] == 5)[0])
    triangle = int(np.flatnonzero((faces == 5).any(axis=1))[0])
    trimesh.Trimesh(vertices, faces, process=False).export(tmp_path / "nan.stl")
    with pytest.raises(cc.InputError, match="non-finite vertex") as caught:
        surface_cloud(tmp_path / "nan.stl", 8)
    assert "open" not in str(caught.value) and "nan.stl: triangle " in str(caught.value)
    assert "nan" in str(caught.value) and caught.value.argument == "source"
    meshio.Mesh(vertices, [("triangle", faces)]).write(tmp_path / "nan.vtu")
    with pytest.raises(cc.InputError) as caught:
        surface_cloud(tmp_path / "nan.vtu", 8)
    assert f"triangle {triangle} has a non-finite vertex: its corner {corner} (vertex 5)" in str(
        caught.value
    )


def test_a_closed_surface_that_encloses_nothing_says_so():
    """A flat tetrahedron (every vertex in a plane) or a flat line mesh is closed but
    encloses no volume: said as such, not as a resolution too coarse."""
    flat = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.3, 0.3, 0.0]])
    faces = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]])
    with pytest.raises(cc.InputError, match="the surface encloses no volume") as caught:
        surface_cloud((flat, faces), 10)
    assert caught.value.argument == "facets" and "too coarse" not in str(caught.value)
    line = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    with pytest.raises(cc.InputError, match="the line mesh encloses no area"):
        Surface(line, np.array([[0, 1], [1, 2], [2, 0]]))
    # a solid with a cavity still encloses the difference
    outer, inner = _box_faces(size=1.0), _box_faces((0.3, 0.3, 0.3), size=0.4)
    Surface(np.vstack([outer[0], inner[0]]), np.vstack([outer[1], inner[1] + len(outer[0])]))
