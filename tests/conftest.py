"""Shared fixtures: small seeded clouds; the installed-package guard of the wheel check."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

import compatcloud as cc


def pytest_sessionstart(session):
    """With COMPATCLOUD_TEST_INSTALLED=1 (``.ci/wheel``), compatcloud must come from an
    installed wheel, not from this checkout's python/ directory."""
    if os.environ.get("COMPATCLOUD_TEST_INSTALLED"):
        source = Path(__file__).resolve().parents[1] / "python"
        location = Path(cc.__file__).resolve()
        if source in location.parents:
            raise pytest.UsageError(
                f"COMPATCLOUD_TEST_INSTALLED is set but compatcloud was imported from the "
                f"source tree ({location}), not from the installed wheel"
            )


@pytest.fixture(scope="session")
def halton_square():
    return cc.unit_square(n=24, interior="halton")


@pytest.fixture(scope="session")
def random_cube():
    return cc.unit_cube(n=8, interior="jittered", seed=3)


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)
