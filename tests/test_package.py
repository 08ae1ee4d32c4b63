"""The distribution: one version everywhere, metadata that pip show and an index display."""

from __future__ import annotations

import re
from importlib import metadata
from pathlib import Path

import pytest

import compatcloud as cc

SOURCE_TREE = Path(__file__).resolve().parents[1]


def test_version_is_the_installed_distributions():
    assert cc.__version__ == metadata.version("compatcloud")
    assert re.fullmatch(r"\d+\.\d+\.\d+", cc.__version__)


def test_version_comes_from_the_cargo_workspace():
    tomllib = pytest.importorskip("tomllib")  # Python ≥ 3.11
    cargo = SOURCE_TREE / "Cargo.toml"
    if not cargo.is_file():
        pytest.skip("not run from a source checkout")
    workspace = tomllib.loads(cargo.read_text(encoding="utf-8"))["workspace"]["package"]
    assert workspace["version"] == cc.__version__
    project = tomllib.loads((SOURCE_TREE / "pyproject.toml").read_text(encoding="utf-8"))
    assert "version" not in project["project"] and "version" in project["project"]["dynamic"]


def _tested_package_is_the_installed_one() -> bool:
    """True when ``compatcloud`` was imported from the installed distribution's own files
    (a wheel: CI and .ci/wheel), not from a source tree on PYTHONPATH, whose installed
    metadata may be another checkout's."""
    files = metadata.files("compatcloud") or []
    imported = Path(cc.__file__).resolve()
    return any(Path(f.locate()).resolve() == imported for f in files)


def test_installed_metadata_is_filled():
    if not _tested_package_is_the_installed_one():
        pytest.skip(f"compatcloud is imported from {cc.__file__}, not the installed wheel")
    meta = metadata.metadata("compatcloud")
    assert meta["License-Expression"] == "MIT"
    assert meta["Author"] == "compatcloud developers"
    assert meta["Requires-Python"] == ">=3.9"
    assert meta["Description-Content-Type"].startswith("text/markdown")
    assert meta["Description"].lstrip().startswith("# compatcloud")
    urls = dict(entry.split(", ", 1) for entry in meta.get_all("Project-URL"))
    assert set(urls) >= {"Homepage", "Repository", "Issues", "Changelog"}
    assert all(u.startswith("https://github.com/compatcloud/compatcloud") for u in urls.values())
    classifiers = meta.get_all("Classifier")
    assert "Programming Language :: Rust" in classifiers and "Typing :: Typed" in classifiers
    requirements = " ".join(meta.get_all("Requires-Dist"))
    for name in ("numpy", "scipy", "matplotlib", "meshio"):
        assert name in requirements
    files = metadata.files("compatcloud")
    assert any(f.name == "LICENSE" for f in files)
    assert any(f.name.startswith("_core") and f.suffix == ".so" for f in files)


def test_import_loads_the_numerics_only():
    """``import compatcloud`` loads no scene, study, sweep, plot or Dask code (a fresh
    interpreter: this one has imported everything)."""
    import subprocess
    import sys

    heavy = ("compatcloud.workflow", "dask", "distributed", "matplotlib", "scipy.stats")
    code = (
        "import sys, compatcloud\n"
        f"print(','.join(m for m in {heavy!r} if any(k == m or k.startswith(m + '.') "
        "for k in sys.modules)))"
    )
    loaded = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.strip()
    assert loaded == ""


def test_orchestration_names_load_on_first_use():
    from compatcloud.workflow import plots, runner, scene

    assert cc.plots is plots
    assert cc.load_scene is scene.load_scene and cc.run_plan is runner.run_plan
    assert {"plots", "load_scene", "Plan"} <= set(dir(cc))
    with pytest.raises(AttributeError, match="no attribute 'nonexistent'"):
        _ = cc.nonexistent


def test_the_public_names_are_all_and_nothing_else():
    """Every attribute of ``compatcloud`` not starting with _ is a name of ``__all__``, a
    lazily imported orchestration name or one of its own modules (no module imported
    from elsewhere); ``__all__`` has no repeats and ``dir`` lists exactly these."""
    import types

    public = {name for name in vars(cc) if not name.startswith("_")}
    modules = {
        name
        for name in public
        if isinstance(getattr(cc, name), types.ModuleType)
        and getattr(cc, name).__name__ == f"compatcloud.{name}"
    }
    assert public - modules - set(cc._LAZY) == set(cc.__all__)
    assert len(cc.__all__) == len(set(cc.__all__))
    assert set(dir(cc)) >= set(cc.__all__) | set(cc._LAZY) | modules
    assert not {name for name in dir(cc) if not name.startswith("_")} - (
        set(cc.__all__) | set(cc._LAZY) | modules
    )


def test_every_public_name_is_in_the_api_reference():
    """docs/api.rst documents each name of ``compatcloud.__all__`` (as ``name`` or, for
    the name lists, the module attribute it is)."""
    api = (Path(__file__).resolve().parent.parent / "docs" / "api.rst").read_text()
    documented = set(re.findall(r"^\.\. auto\w+:: (?:compatcloud\.)?(?:\w+\.)*?(\w+)$", api, re.M))
    lazy = {name for name in cc._LAZY if name not in ("plots", "workflow")}  # modules
    missing = sorted((set(cc.__all__) | lazy) - documented)
    assert missing == []
