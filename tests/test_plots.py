"""Figures written without a display: the adaptation's clouds and history, 3D clouds."""

from __future__ import annotations

import warnings

import matplotlib.image
import numpy as np
import pytest

import compatcloud as cc
from compatcloud.workflow import plots

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def adapted():
    cloud = cc.unit_square(n=14, interior="halton")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a method may stop on iterations: still a history
        results = {
            m: cc.adapt(cloud, method=m, tol=1.0, max_iter=60, progress=False)
            for m in ("fire", "flow")
        }
    return cloud, results


def _assert_png_figure(path, panels: int):
    """A PNG, wider for more panels, with more than a background and a few colours."""
    assert path.read_bytes()[:8] == PNG_SIGNATURE
    image = matplotlib.image.imread(path)
    height, width = image.shape[:2]
    assert width > panels * 0.8 * height
    colours = np.unique(image[..., :3].reshape(-1, 3), axis=0)
    assert len(colours) > 50  # markers on a colour scale, not a blank canvas
    return image


def test_adaptation_plot_before_and_after(adapted, tmp_path):
    cloud, results = adapted
    path = tmp_path / "adapt.png"
    plots.adaptation_plot(cloud, results["fire"], path)
    _assert_png_figure(path, panels=2)


def test_adapt_history_plot_one_or_several_runs(adapted, tmp_path):
    _, results = adapted
    for label, argument in (("one", results["fire"]), ("several", results)):
        path = tmp_path / f"{label}.png"
        plots.adapt_history_plot(argument, path, tol=1.0)
        _assert_png_figure(path, panels=2)
    assert all(r.history for r in results.values())


def test_defect_clouds_plot_3d(tmp_path):
    cube = cc.unit_cube(n=5, interior="jittered", seed=1)
    path = tmp_path / "cube.png"
    plots.defect_clouds_plot({"jittered": cube}, path, gradient="r1")
    _assert_png_figure(path, panels=1)


def test_plots_use_no_display():
    import matplotlib

    plots._pyplot()
    assert matplotlib.get_backend().lower() == "agg"
