"""The boundary quadrature from facets: exact for linear fields, orientation-blind,
and clear about boundaries that do not close."""

from __future__ import annotations

import numpy as np
import pytest

import compatcloud as cc
from compatcloud.geometry.facets import oriented_facets


def _scrambled(facets: np.ndarray, seed: int) -> np.ndarray:
    """The facets in another order, about half of them reversed."""
    rng = np.random.default_rng(seed)
    facets = facets[rng.permutation(len(facets))].copy()
    flip = rng.random(len(facets)) < 0.5
    facets[flip, 0], facets[flip, 1] = facets[flip, 1], facets[flip, 0].copy()
    return facets


def _torus(major: float = 1.0, minor: float = 0.35, m: int = 24, k: int = 12):
    """A triangulated torus about the z axis: vertices (m k, 3), triangles (2 m k, 3)."""
    u, v = np.meshgrid(2 * np.pi * np.arange(m) / m, 2 * np.pi * np.arange(k) / k, indexing="ij")
    ring = major + minor * np.cos(v)
    vertices = np.stack([ring * np.cos(u), ring * np.sin(u), minor * np.sin(v)], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(m), np.arange(k), indexing="ij")
    a, b = i * k + j, ((i + 1) % m) * k + j
    c, d = ((i + 1) % m) * k + (j + 1) % k, i * k + (j + 1) % k
    faces = np.concatenate([np.stack([a, b, c], -1), np.stack([a, c, d], -1)]).reshape(-1, 3)
    return vertices, faces


def _enclosed_volume(vertices, faces) -> float:
    """|Σ_f det(a, b, c)| / 6: the volume of a closed polyhedron, by tetrahedra."""
    corner = vertices[faces]
    return abs(np.einsum("fk,fk->f", corner[:, 0], np.cross(corner[:, 1], corner[:, 2])).sum()) / 6


def _exact_for_linear_fields(points, surface, measure):
    np.testing.assert_allclose(surface.sum(axis=0), 0.0, atol=1e-13)
    np.testing.assert_allclose(surface.T @ points, measure * np.eye(points.shape[1]), atol=1e-13)


@pytest.mark.parametrize("make", [lambda: cc.ball(n=8), lambda: cc.disc(n=20)])
def test_the_quadrature_of_a_domains_facets_is_the_domains_in_any_orientation(make):
    cloud = make()
    surface = cc.boundary_quadrature(cloud.points, _scrambled(cloud.facets, 1))
    np.testing.assert_allclose(surface, cloud.surface, atol=1e-15)


def test_holes_and_cavities_point_out_of_the_domain():
    square = cc.polygon(
        [(0, 0), (1, 0), (1, 1), (0, 1)], 16, holes=[[(0.3, 0.3), (0.6, 0.3), (0.5, 0.6)]]
    )
    surface = cc.boundary_quadrature(square.points, _scrambled(square.facets, 2))
    np.testing.assert_allclose(surface, square.surface, atol=1e-15)
    outer, inner = cc.unit_cube(n=4), cc.box(lower=(0.3,) * 3, upper=(0.6,) * 3, n=8)
    shift = len(outer.points)
    points = np.vstack([outer.points, inner.points])
    facets = np.vstack([outer.facets, inner.facets + shift])
    surface = cc.boundary_quadrature(points, _scrambled(facets, 3))
    _exact_for_linear_fields(points, surface, 1.0 - 0.3**3)
    # the cavity's normals point into it: towards its centre
    towards = np.einsum("ik,ik->i", surface[shift:], (0.45 - inner.points[:, :3]))
    assert np.all(towards[np.abs(surface[shift:]).sum(axis=1) > 0] > 0)


def test_a_torus_from_its_triangles_is_exact_for_linear_fields():
    vertices, faces = _torus()
    surface = cc.boundary_quadrature(vertices, _scrambled(faces, 4))
    _exact_for_linear_fields(vertices, surface, _enclosed_volume(vertices, faces))
    outward = np.hypot(vertices[:, 0], vertices[:, 1]) - 1.0, vertices[:, 2]
    radial = np.stack([outward[0] * vertices[:, 0], outward[0] * vertices[:, 1], outward[1]], 1)
    assert np.all(np.einsum("ik,ik->i", surface, radial) > 0)


def test_from_arrays_takes_facets_in_place_of_the_quadrature():
    disc = cc.disc(n=16)
    cloud = cc.from_arrays(
        disc.points, disc.boundary.astype(int), facets=_scrambled(disc.facets, 5)
    )
    np.testing.assert_allclose(cloud.surface, disc.surface, atol=1e-15)
    assert cloud.measure == pytest.approx(disc.measure, rel=1e-14)
    assert cc.operators(cloud, "r1").defect_norm() == pytest.approx(
        cc.operators(disc, "r1").defect_norm(), rel=0.05
    )  # the same nodes; only the estimated dx differs from 1/16
    inner = int(np.flatnonzero(disc.interior)[0])
    bad = disc.facets.copy()
    with pytest.raises(cc.InputError, match="give the boundary quadrature"):
        cc.from_arrays(disc.points, disc.boundary)
    flags = disc.boundary.copy()
    flags[bad[0, 0]] = False
    with pytest.raises(cc.InputError, match="not a boundary node") as caught:
        cc.from_arrays(disc.points, flags, facets=bad)
    assert caught.value.node == bad[0, 0] != inner


@pytest.mark.parametrize(
    ("change", "words"),
    [
        (lambda f: f[1:], "belongs to 1 triangle.*open"),
        (lambda f: np.vstack([f, f[:1]]), "belongs to 3 triangle.*not manifold"),
        (lambda f: np.vstack([f[:-1], [[0, 0, 1]]]), "repeats a node"),
        (lambda f: np.vstack([f[:-1], [[0, 1, 10**6]]]), "names a node outside"),
        (lambda f: f[:, :2], r"shape \(F, 3\)"),
        (lambda f: f + 0.5, "integer node indices"),
    ],
)
def test_facets_that_do_not_close_name_the_offending_edge(change, words):
    vertices, faces = _torus(m=8, k=6)
    with pytest.raises(cc.InputError, match=words) as caught:
        oriented_facets(vertices, change(faces))
    assert caught.value.argument == "facets"


def test_open_chains_in_2d_name_the_node():
    disc = cc.disc(n=12)
    with pytest.raises(cc.InputError, match=r"node \d+ belongs to 1 segment"):
        cc.boundary_quadrature(disc.points, disc.facets[1:])
