"""The package and module docstrings are doctests."""

from __future__ import annotations

import doctest

import compatcloud
import compatcloud.geometry.generators


def test_docstrings_run():
    for module in (compatcloud, compatcloud.geometry.generators):
        failures, tried = doctest.testmod(module)
        assert failures == 0 and tried > 0


def _python_blocks(path):
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parent.parent / path).read_text()
    return re.findall(r"```python\n(.*?)```", text, re.S)


def test_the_readme_and_home_page_examples_run(capsys):
    """The Python examples of README.md and the documentation's home page run as they
    are, and print ‖∇*1‖ then errors that fall with each correction."""
    for path in ("README.md", "docs/index.md"):
        (block,) = _python_blocks(path)
        exec(compile(block, path, "exec"), {"__name__": "__example__"})
        printed = [float(v) for v in capsys.readouterr().out.split()]
        defect, *errors = printed
        assert defect > 10.0
        assert errors == sorted(errors, reverse=True) and errors[-1] < 0.05
