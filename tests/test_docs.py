"""The documentation's own preprocessing: maths in plain Unicode survives Markdown and
reStructuredText, and LaTeX maths ($...$, $$ blocks) is left as written (the site itself
is built by .ci/docs with warnings as errors)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

CONF = Path(__file__).resolve().parent.parent / "docs" / "conf.py"


@pytest.fixture(scope="module")
def conf():
    spec = importlib.util.spec_from_file_location("docs_conf", CONF)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_notation_is_escaped_in_prose_and_left_alone_in_code_and_latex(conf):
    text = "\n".join(
        [
            "the dual ∇*_i 1 and ‖∇^{SPH*}1‖, ∮_∂Ω f, and `∇*1` in code",
            "",
            "    V_j ∇*_j u = Γ_j u_j",
            "",
            "```",
            "∇*1 fenced",
            "```",
            "**bold** and *Proof.* stay",
            r"LaTeX is maths: $\nabla^{c*}_j 1 = 0$ and $$\|\nabla^*1\|$$ but ∇*1",
            "$$",
            r"V_j \nabla^*_j u = \Gamma_j u_j - \sum_i A_{ij} u_i, \quad \nabla^{c*}",
            "$$",
        ]
    )
    lines = conf._markdown_maths(text).split("\n")
    assert lines[0] == r"the dual ∇\*_i 1 and ‖∇^{SPH\*}1‖, ∮\_∂Ω f, and `∇*1` in code"
    assert lines[2] == "    V_j ∇*_j u = Γ_j u_j"
    assert lines[5] == "∇*1 fenced"
    assert lines[7] == "**bold** and *Proof.* stay"
    assert lines[8] == r"LaTeX is maths: $\nabla^{c*}_j 1 = 0$ and $$\|\nabla^*1\|$$ but ∇\*1"
    assert lines[9:] == text.split("\n")[9:]


def test_docstring_bars_are_escaped_outside_literals(conf):
    escaped = conf._plain_maths("|Ω| and ``|x|`` and :func:`a|b`")
    assert escaped == r"\|Ω\| and ``|x|`` and :func:`a|b`"
