"""Shared fixtures: small seeded clouds."""

from __future__ import annotations

import numpy as np
import pytest

import compatcloud as cc


@pytest.fixture(scope="session")
def halton_square():
    return cc.unit_square(n=24, interior="halton")


@pytest.fixture(scope="session")
def random_cube():
    return cc.unit_cube(n=8, interior="jittered", seed=3)


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)
