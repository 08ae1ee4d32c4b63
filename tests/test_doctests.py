"""The package and module docstrings are doctests."""

from __future__ import annotations

import doctest

import compatcloud
import compatcloud.clouds


def test_docstrings_run():
    for module in (compatcloud, compatcloud.clouds):
        failures, tried = doctest.testmod(module)
        assert failures == 0 and tried > 0
