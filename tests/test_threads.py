"""The library called from several Python threads at once gives, bit for bit, what it
gives serially. The core releases the GIL around its work, so the threads really do
run the Rust core (and its rayon pool) concurrently."""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

import compatcloud as cc

JOBS = [
    (lambda: cc.unit_square(n=16), "r1"),
    (lambda: cc.disc(n=16, interior="random", seed=1), "mls"),
    (lambda: cc.l_shape(n=16, interior="jittered", seed=2), "sph"),
    (lambda: cc.unit_cube(n=5), "r1"),
    (lambda: cc.ball(n=6, interior="jittered", seed=3), "adami"),
]
"""Different clouds, dimensions and gradient families."""

REPEATS = 2
"""Every job runs this many times at once, so that threads also share a cloud."""


def _work(cloud: cc.Cloud, gradient: str) -> dict[str, np.ndarray]:
    """Operators, defect (matrix-free and from positions), correction, adaptation."""
    ops = cc.operators(cloud, gradient)
    corrected = cc.correct(ops)
    adapted = cc.adapt(cloud, gradient=gradient, tol=0.0, max_iter=8, progress=False)
    return {
        "neighbours": ops.neighbours.indices,
        "volumes": ops.volumes,
        "defect": ops.defect(),
        "defect from positions": cc.defect(cloud, gradient),
        "coefficients": ops.coefficients,
        "corrected": corrected.coefficients,
        "corrected defect": corrected.defect(),
        "adapted points": adapted.cloud.points,
        "adapted history": np.array([step["defect_norm"] for step in adapted.history]),
    }


@pytest.mark.filterwarnings("ignore:adaptation stopped")  # tol = 0 is never reached
def test_concurrent_calls_give_the_serial_results_bit_for_bit():
    clouds = [(make(), gradient) for make, gradient in JOBS]
    serial = [_work(cloud, gradient) for cloud, gradient in clouds]
    tasks = [k for k in range(len(clouds)) for _ in range(REPEATS)]
    start = threading.Barrier(len(tasks))

    def run(k: int) -> tuple[dict, str]:
        start.wait()  # every thread enters the library at the same moment
        return _work(*clouds[k]), threading.current_thread().name

    with ThreadPoolExecutor(max_workers=len(tasks)) as pool:
        outcomes = list(pool.map(run, tasks))
    assert len({name for _, name in outcomes}) == len(tasks)
    for k, (result, _) in zip(tasks, outcomes):
        for key, expected in serial[k].items():
            assert np.array_equal(result[key], expected), (JOBS[k][1], key)
