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


def _can_create_in(folder: Path) -> bool:
    try:
        (folder / ".probe").write_text("")
    except OSError:
        return False
    (folder / ".probe").unlink()
    return True


@pytest.fixture(params=["read-only directory", "under a file"])
def unwritable(request, tmp_path):
    """A directory path where no output can be written: a read-only directory (made so
    with its permission bits, or, where those do not stop the tests' user, root, a
    directory of a read-only or pseudo file system), or a path under a regular file."""
    if request.param == "under a file":
        (tmp_path / "a_file").write_text("")
        return tmp_path / "a_file" / "out"
    folder = tmp_path / "read_only"
    folder.mkdir()
    folder.chmod(0o555)
    request.addfinalizer(lambda: folder.chmod(0o755))
    if not _can_create_in(folder):
        return folder
    for candidate in (Path("/sys"), Path("/proc")):
        if candidate.is_dir() and not _can_create_in(candidate):
            return candidate
    pytest.skip("no read-only directory this user cannot write in")
