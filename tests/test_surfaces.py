"""Clouds inside geometry the project did not make: trimesh's primitives and booleans
(manifold3d), STL files, a NACA airfoil in a channel; closed, exact, nodes inside."""

from __future__ import annotations

import warnings

import meshio
import numpy as np
import pytest
from matplotlib.path import Path

import compatcloud as cc
from compatcloud.geometry.facets import quadrature_of_oriented as quadrature
from compatcloud.geometry.surfaces import Surface, surface_cloud
from compatcloud.solves.diffusion import manufactured_case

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
    # the airfoil's segments are finer than dx: coarsened, |Ω| is that of the cloud's
    # facets, and within the reported change of the file's
    assert cloud.measure == pytest.approx(_line_area(cloud), rel=1e-12)
    area = 1.2 * 0.4 - abs(cc.geometry.domains._shoelace_area(airfoil))
    report = Surface(vertices, lines).remesh_report(1 / 40)
    assert report.coarsened and report.within_tolerance
    assert cloud.measure == pytest.approx(area * (1 + report.volume_change), rel=1e-12)
    assert abs(report.volume_change) < report.hausdorff * 3.2 / area  # perimeter · distance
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


def _line_area(cloud: cc.Cloud) -> float:
    """The area the cloud's outward segments enclose (the shoelace formula)."""
    a, b = cloud.points[cloud.facets[:, 0]], cloud.points[cloud.facets[:, 1]]
    return float(0.5 * np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]))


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


def _capsule(radius: float, height: float, spacing: float):
    """A closed capsule tessellated like a CAD export: rings along its profile at equal
    arc length ``spacing``, each with the same count of vertices (2π radius / spacing,
    so they crowd towards the poles), the poles single vertices; outward."""
    arc = 0.5 * np.pi * radius
    total = 2 * arc + height
    s = np.linspace(0.0, total, max(3, round(total / spacing)) + 1)[1:-1]
    cap = np.minimum(s, total - s)  # arc length from the nearer pole
    rho = np.where(cap < arc, radius * np.sin(cap / radius), radius)
    offset = np.where(cap < arc, 0.5 * height + radius * np.cos(cap / radius), 0.0)
    z = np.where(cap < arc, np.where(s < arc, -offset, offset), s - arc - 0.5 * height)
    m = max(6, round(2 * np.pi * radius / spacing))
    t = 2 * np.pi * np.arange(m) / m
    rings = np.stack(
        [rho[:, None] * np.cos(t), rho[:, None] * np.sin(t), np.repeat(z[:, None], m, axis=1)],
        axis=2,
    ).reshape(-1, 3)
    pole = 0.5 * height + radius
    vertices = np.vstack([[0.0, 0.0, -pole], rings, [0.0, 0.0, pole]])
    k = np.arange(m)
    nxt = (k + 1) % m
    faces = [np.stack([np.zeros(m, dtype=int), 1 + nxt, 1 + k], axis=1)]
    for r in range(len(z) - 1):
        a, b = 1 + r * m + k, 1 + r * m + nxt
        faces += [np.stack([a, b, b + m], axis=1), np.stack([a, b + m, a + m], axis=1)]
    last = 1 + (len(z) - 1) * m
    faces.append(np.stack([np.full(m, len(vertices) - 1), last + k, last + nxt], axis=1))
    return vertices, np.vstack(faces)


def _check_remeshed(cloud: cc.Cloud, report, dx: float) -> None:
    """Closed, oriented, exact for linear fields, edges about dx, within the tolerance."""
    _exact_for_linear_fields(cloud)
    assert report.coarsened and report.within_tolerance
    assert report.hausdorff <= cc.geometry.surfaces.SHAPE_TOLERANCE * dx
    assert report.nodes == cloud.boundary.sum()
    if cloud.dim == 3:
        mesh = trimesh.Trimesh(cloud.points[cloud.boundary], cloud.facets, process=False)
        assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
        assert mesh.volume == pytest.approx(cloud.measure, rel=1e-12)
        lengths = mesh.edges_unique_length / dx
    else:
        ends = cloud.points[cloud.facets]
        lengths = np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1) / dx
        assert cloud.measure == pytest.approx(_line_area(cloud), rel=1e-12)
    assert lengths.max() <= cc.geometry.surfaces.LONGEST_EDGE + 1e-12
    assert 0.7 < np.median(lengths) < 1.3


@pytest.mark.parametrize("n", [8, pytest.param(12, marks=pytest.mark.heavy)])
def test_a_capsule_ten_times_finer_than_dx_gets_the_nodes_of_a_coarse_one(tmp_path, n):
    dx = 1.0 / n
    shape = dict(radius=0.5, height=0.5)
    trimesh.Trimesh(*_capsule(**shape, spacing=dx / 10)).export(tmp_path / "fine.stl")
    trimesh.Trimesh(*_capsule(**shape, spacing=dx)).export(tmp_path / "coarse.stl")
    fine = surface_cloud(tmp_path / "fine.stl", n, seed=0)
    coarse = surface_cloud(tmp_path / "coarse.stl", n, seed=0)
    report = cc.geometry.surfaces.surface_remesh_report(tmp_path / "fine.stl", n)
    assert report.file_median_edge < 0.15 * dx and report.file_vertices > 20 * report.nodes
    _check_remeshed(fine, report, dx)
    assert not cc.geometry.surfaces.surface_remesh_report(tmp_path / "coarse.stl", n).coarsened
    assert 0.7 < fine.boundary.sum() / coarse.boundary.sum() < 1.3
    assert abs(report.volume_change) < 0.01
    # the inside and the distances follow the cloud's facets
    inner = fine.points[fine.interior]
    assert np.all(np.hypot(inner[:, 0], inner[:, 1]) < 0.5)
    assert np.all(np.abs(inner[:, 2]) < 0.75)


def test_a_fine_cube_stays_a_cube():
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    fine = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(box.vertices, box.faces, 0.02))
    coarse = surface_cloud((box.vertices + 0.5, box.faces), 8)
    cloud = surface_cloud((fine.vertices + 0.5, fine.faces), 8)
    report = Surface(fine.vertices + 0.5, fine.faces).remesh_report(1 / 8)
    _check_remeshed(cloud, report, 1 / 8)
    assert cloud.measure == pytest.approx(1.0, rel=1e-6)  # the corners and edges kept
    assert report.hausdorff < 1e-6
    corners = np.array(np.meshgrid([0, 1], [0, 1], [0, 1])).reshape(3, -1).T
    assert np.all(np.linalg.norm(cloud.points[:, None] - corners, axis=2).min(axis=0) < 1e-6)
    assert 0.7 < cloud.boundary.sum() / coarse.boundary.sum() < 1.3


def test_a_fine_polyline_gets_the_nodes_of_a_coarse_one():
    n = 20
    dx = 1.0 / n
    t = np.linspace(0.0, 2 * np.pi, 2000, endpoint=False)  # a ring 10× finer than dx
    ellipse = np.stack([0.5 + 0.4 * np.cos(t), 0.5 + 0.25 * np.sin(t)], axis=1)
    k = np.arange(2000)
    fine = (ellipse, np.stack([k, (k + 1) % 2000], axis=1))
    coarse_t = np.linspace(0.0, 2 * np.pi, 42, endpoint=False)  # about dx
    coarse = np.stack([0.5 + 0.4 * np.cos(coarse_t), 0.5 + 0.25 * np.sin(coarse_t)], axis=1)
    j = np.arange(42)
    fine_cloud = surface_cloud(fine, n, seed=0)
    coarse_cloud = surface_cloud((coarse, np.stack([j, (j + 1) % 42], axis=1)), n, seed=0)
    report = Surface(*fine).remesh_report(dx)
    _check_remeshed(fine_cloud, report, dx)
    assert 0.7 < fine_cloud.boundary.sum() / coarse_cloud.boundary.sum() < 1.3
    # corners stay: a square of fine segments around a round hole of radius dx
    side = np.linspace(0.0, 1.0, 200, endpoint=False)[:, None]
    square = np.vstack(
        [
            np.hstack([side, 0 * side]),
            np.hstack([1 + 0 * side, side]),
            np.hstack([1 - side, 1 + 0 * side]),
            np.hstack([0 * side, 1 - side]),
        ]
    )
    hole = 0.4 + dx * np.stack([np.cos(t[::10]), np.sin(t[::10])], axis=1)
    vertices, lines = _rings_as_lines(square, hole)
    cloud = surface_cloud((vertices, lines), n, seed=0)
    report = Surface(vertices, lines).remesh_report(dx)
    _check_remeshed(cloud, report, dx)
    corners = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    boundary = cloud.points[cloud.boundary]
    assert np.all(np.linalg.norm(boundary[:, None] - corners, axis=2).min(axis=0) < 1e-12)
    assert cloud.boundary.sum() == pytest.approx(4 * n + 2 * np.pi * dx * n, abs=4)


@pytest.mark.heavy
def test_corrected2_converges_on_a_fine_file_as_on_a_coarse_one(tmp_path):
    """corrected2 on a capsule 10× finer than dx (coarsened) converges as on the same
    capsule from a file at dx (refined), over n = 6, 8, 10: errors alike at each n and
    both orders about 2 (3D orders at these sizes scatter by ±0.5 from one set of
    clouds to another: measured 2.06 on the coarse file, 2.66 on the fine one)."""
    ns = np.array([6, 8, 10])
    shape = dict(radius=0.5, height=0.5)
    trimesh.Trimesh(*_capsule(**shape, spacing=1.0 / ns[0])).export(tmp_path / "coarse.stl")
    trimesh.Trimesh(*_capsule(**shape, spacing=0.1 / ns[-1])).export(tmp_path / "fine.stl")
    case = manufactured_case("exp", 3)
    orders, errors = {}, {}
    for name in ("coarse", "fine"):
        errors[name] = []
        for n in ns:
            cloud = surface_cloud(tmp_path / f"{name}.stl", n, seed=0)
            ops = cc.correct(cc.operators(cloud, "r1"), order=2)
            u = cc.solve_diffusion(ops, case.source, case.exact, solver="direct")
            error = u - case.exact(cloud.points)
            errors[name].append(cc.interior_rms(error, ops.volumes, cloud.interior))
        orders[name] = cc.fitted_order(1.0 / ns, np.array(errors[name]))
    ratio = np.array(errors["fine"]) / np.array(errors["coarse"])
    assert np.all((0.6 < ratio) & (ratio < 1.4)), ratio
    assert min(orders.values()) > 1.5, orders
    assert abs(orders["fine"] - orders["coarse"]) <= 0.7, orders


def _pieces_along(nodes: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """The lengths of the pieces the refined ``nodes`` cut the segment start–end into."""
    direction = end - start
    t = (nodes - start) @ direction / (direction @ direction)
    off = np.linalg.norm(nodes - start - t[:, None] * direction, axis=1)
    on = np.sort(t[(off < 1e-12) & (t > -1e-12) & (t < 1 + 1e-12)])
    return np.diff(on) * np.linalg.norm(direction)


@pytest.mark.parametrize("floor", [0.6, 0.85, 1.0])
def test_a_refine_floor_splits_no_edge_into_pieces_shorter_than_it(floor):
    """With a floor, the refinement splits only the edges longer than 2·floor·dx (into
    pieces no shorter than floor·dx), still leaves no edge longer than
    max(1.5, 2·floor)·dx, keeps the file's vertices and refines the same surface."""
    dx = 0.05
    for subdivisions, radius in ((1, 0.25), (2, 0.3), (2, 0.55)):  # edges 1.6–3.6 dx
        ball = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
        plain = Surface(ball.vertices, ball.faces).refined(dx)
        floored = Surface(ball.vertices, ball.faces, refine_floor=floor)
        nodes, facets = floored.refined(dx)
        edges = np.linalg.norm(nodes[facets] - nodes[np.roll(facets, 1, axis=1)], axis=2)
        assert edges.max() <= max(1.5, 2 * floor) * dx * (1 + 1e-12)
        for a, b in {tuple(sorted(e)) for e in ball.edges}:
            pieces = _pieces_along(nodes, ball.vertices[a], ball.vertices[b])
            if len(pieces) > 1:
                assert pieces.min() >= floor * dx * (1 - 1e-12)
        np.testing.assert_array_equal(nodes[: len(floored.vertices)], floored.vertices)
        volume = np.einsum("ij,ij->", nodes, quadrature(nodes, facets)) / 3
        assert volume == pytest.approx(
            np.einsum("ij,ij->", plain[0], quadrature(*plain)) / 3, rel=1e-12
        )


def test_a_refine_floor_splits_segments_into_pieces_no_shorter_than_it():
    dx = 0.1
    lengths = np.array([0.05, 0.09, 0.16, 0.17, 0.26, 0.34, 1.0])  # 0.5–10 dx
    for floor in (0.85, 1.0):
        ends = np.concatenate([[0.0], np.cumsum(lengths)])
        bottom = np.stack([ends, np.zeros_like(ends)], axis=1)
        ring = np.vstack([bottom, [[ends[-1], 1.0], [0.0, 1.0]]])  # a box, its bottom split
        k = np.arange(len(ring))
        lines = np.stack([k, (k + 1) % len(ring)], axis=1)
        segments = Surface(ring, lines).refined(dx)[1]
        nodes_f, segments_f = Surface(ring, lines, refine_floor=floor).refined(dx)
        pieces = np.linalg.norm(np.diff(nodes_f[segments_f], axis=1)[:, 0], axis=1)
        own = np.linalg.norm(np.diff(ring[lines], axis=1)[:, 0], axis=1)
        assert pieces.min() >= min(floor * dx, own.min()) * (1 - 1e-12)
        # a segment is split into fewer pieces than without the floor only to keep them long
        assert len(segments_f) <= len(segments)
        shorter = pieces < floor * dx * (1 - 1e-12)
        np.testing.assert_allclose(np.sort(pieces[shorter]), np.sort(own[own < floor * dx]))


@pytest.mark.parametrize("floor", [0.0, -1.0, 1.5, "x", float("nan")])
def test_a_refine_floor_out_of_range_is_named(floor):
    ball = trimesh.creation.icosphere(subdivisions=1)
    with pytest.raises(cc.InputError, match="refine_floor") as error:
        Surface(ball.vertices, ball.faces, refine_floor=floor)
    assert error.value.argument == "refine_floor"
