"""Sphinx configuration of the compatcloud documentation (``bash .ci/docs`` builds it)."""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if os.environ.get("COMPATCLOUD_DOCS_SOURCE") == "1":  # document the source tree's package
    sys.path.insert(0, str(ROOT / "python"))

import compatcloud  # noqa: E402

project = "compatcloud"
author = "compatcloud developers"
copyright = "2026, compatcloud developers"
release = compatcloud.__version__
version = release

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinxarg.ext",
    "sphinx_gallery.gen_gallery",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "auto_examples/*.ipynb", "auto_examples/*.py", "**.zip"]
myst_heading_anchors = 3
myst_enable_extensions = ["dollarmath"]
suppress_warnings = ["myst.header"]

autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_typehints_description_target = "documented"
autodoc_class_signature = "separated"
autodoc_default_options = {"members": True, "show-inheritance": False}
autosummary_generate = False


sphinx_gallery_conf = {
    "examples_dirs": str(ROOT / "examples"),
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/plot_",
    "download_all_examples": False,
    "remove_config_comments": True,
    "matplotlib_animations": False,
    "within_subsection_order": "FileNameSortKey",
    "show_signature": False,
}

html_theme = "furo"
html_title = f"compatcloud {release}"
html_show_sourcelink = False


_LITERAL = re.compile(r"(``.*?``|:\w+:`[^`]*`)", re.S)


def _plain_maths(text: str) -> str:
    """Docstrings write maths in plain Unicode (|Ω|, ‖∇*1‖, |x − c|): escape the bars,
    which reStructuredText would read as substitutions, outside inline literals and roles."""
    parts = _LITERAL.split(text)
    return "".join(p if i % 2 else p.replace("|", r"\|") for i, p in enumerate(parts))


def _escape_docstring(app, what, name, obj, options, lines) -> None:
    escaped = _plain_maths("\n".join(lines)).split("\n")
    lines[:] = escaped


def setup(app) -> None:
    app.connect("autodoc-process-docstring", _escape_docstring)
