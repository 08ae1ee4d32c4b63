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
    "sphinx.ext.mathjax",
    "sphinx-mathjax-offline",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinxarg.ext",
    "sphinx_gallery.gen_gallery",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "auto_examples/*.ipynb", "auto_examples/*.py", "**.zip"]
myst_heading_anchors = 3
myst_enable_extensions = ["dollarmath"]
mathjax_path = "mathjax/tex-chtml.js"
"""MathJax 3 ships with the site: sphinx-mathjax-offline copies it into _static/mathjax,
so the pages load no script from elsewhere."""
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
    "write_computation_times": False,  # its pages load jQuery and DataTables from CDNs
}

smartquotes_action = "qe"
"""Quotes and ellipses only: "--set" must stay two hyphens, as typed on a command line."""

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


_CODE = re.compile(r"(`[^`]*`|\$\$.*?\$\$|\$[^$]+\$)")
"""Inline code and inline maths ($...$, $$...$$ on one line), left as they are."""
_NOTATION = (
    (re.compile(r"∇\*"), r"∇\*"),  # the dual: ∇*1, ∇*_i
    (re.compile(r"(\^\{[A-Za-z0-9]*)\*\}"), r"\1\*}"),  # ∇^{R1*}, ∇^{c*}
    (re.compile(r"∮_"), r"∮\_"),  # ∮_∂Ω
)


def _markdown_maths(text: str) -> str:
    """Pages that write maths in plain Unicode: escape the stars and underscores of the
    notation (∇*1, ∇^{SPH*}, ∮_∂Ω) that Markdown would read as emphasis, outside code and
    outside LaTeX maths: fenced blocks, indented blocks (four spaces after a blank line),
    $$ blocks, inline code and $...$."""
    lines, fenced, displayed, indented, previous_blank = [], False, False, False, True
    for line in text.split("\n"):
        if line.lstrip().startswith("```"):
            fenced = not fenced
        elif not fenced and line.lstrip().startswith("$$") and line.count("$$") == 1:
            displayed = not displayed
        elif not fenced and not displayed:
            indented = line.startswith("    ") and (previous_blank or indented)
            if not indented:
                parts = _CODE.split(line)
                for i in range(0, len(parts), 2):
                    for pattern, replacement in _NOTATION:
                        parts[i] = pattern.sub(replacement, parts[i])
                line = "".join(parts)
        previous_blank = not line.strip()
        lines.append(line)
    return "\n".join(lines)


def _escape_source(app, docname, source) -> None:
    if app.env.doc2path(docname).suffix == ".md":
        source[0] = _markdown_maths(source[0])


def _escape_include(app, relative_path, parent_docname, content) -> None:
    if str(relative_path).endswith(".md"):
        content[0] = _markdown_maths(content[0])


def _unlink_addresses(app, doctree, docname) -> None:
    """Scheduler addresses (tcp://10.0.0.5:8786) in the option help are examples to type,
    not links: docutils links every bare URI, so they are turned back into text."""
    from docutils import nodes

    for reference in list(doctree.findall(nodes.reference)):
        if reference.get("refuri", "").startswith("tcp://"):
            reference.replace_self(nodes.literal(text=reference.astext()))


def setup(app) -> None:
    app.connect("doctree-resolved", _unlink_addresses)
    app.connect("autodoc-process-docstring", _escape_docstring)
    app.connect("source-read", _escape_source)
    app.connect("include-read", _escape_include)
