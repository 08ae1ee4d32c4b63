"""The kd-tree neighbour search equals brute force, pair for pair."""

from __future__ import annotations

import numpy as np
import pytest

import compatcloud as cc
from compatcloud import _core, reference


def _rows(offsets, indices):
    return [np.sort(indices[offsets[i] : offsets[i + 1]]) for i in range(len(offsets) - 1)]


def _assert_same(points, radius):
    fast = cc.neighbours(points, radius)
    slow_offsets, slow_indices = _core.brute_force_neighbours(np.ascontiguousarray(points), radius)
    np.testing.assert_array_equal(fast.offsets, slow_offsets)
    for a, b in zip(_rows(fast.offsets, fast.indices), _rows(slow_offsets, slow_indices)):
        np.testing.assert_array_equal(a, b)
    ref_offsets, ref_indices = reference.pairs(points, radius)
    np.testing.assert_array_equal(fast.offsets, ref_offsets)


def _clustered(rng, dim):
    centres = rng.random((12, dim))
    spreads = 10.0 ** -rng.integers(1, 6, size=12)
    parts = [
        c + s * (rng.random((rng.integers(5, 60), dim)) - 0.5) for c, s in zip(centres, spreads)
    ]
    return np.concatenate(parts)


@pytest.mark.parametrize("dim", [2, 3])
def test_random_clouds(dim, rng):
    points = rng.random((1500, dim))
    for radius in (0.01, 0.05, 0.2):
        _assert_same(points, radius)


@pytest.mark.parametrize("dim", [2, 3])
def test_clustered_clouds_with_duplicates(dim, rng):
    points = _clustered(rng, dim)
    points = np.concatenate([points, points[:40], points[:5]])  # exact duplicates
    for radius in (1e-6, 1e-3, 0.05, 0.3):
        _assert_same(points, radius)


@pytest.mark.parametrize("dim", [2, 3])
def test_pairs_exactly_on_the_radius_are_excluded(dim):
    axes = [np.arange(7) * 0.125] * dim
    points = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, dim)
    nb = cc.neighbours(points, 0.125)
    assert np.all(nb.counts() == 1)  # the axis neighbours lie exactly at the radius
    for radius in (0.125, 0.125 * np.sqrt(2), 0.25):
        _assert_same(points, radius)


def test_rows_are_sorted_symmetric_and_hold_self(rng):
    points = rng.random((3000, 2))
    nb = cc.neighbours(points, 0.03)
    for i in range(0, 3000, 7):
        row = nb.row(i)
        assert np.all(np.diff(row.astype(np.int64)) > 0)
        assert i in row
        for j in row:
            assert i in nb.row(j)


def test_bad_points_and_radius_are_input_errors():
    with pytest.raises(cc.InputError, match=r"points\[1, 0\]"):
        cc.neighbours(np.array([[0.0, 0.0], [np.nan, 1.0]]), 0.1)
    with pytest.raises(cc.InputError, match="radius"):
        cc.neighbours(np.zeros((3, 2)), -1.0)
    with pytest.raises(cc.InputError, match="dimension"):
        cc.neighbours(np.zeros((3, 4)), 1.0)
    with pytest.raises(cc.InputError):
        cc.neighbours(np.zeros(3), 1.0)
