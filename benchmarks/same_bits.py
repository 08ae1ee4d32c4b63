"""The same bits before and after a change that must not touch the numerics.

``save DIR`` writes, for a 2D and a 3D Halton cloud and every gradient family, the
volumes, the node matrices B_i, the coefficients, ∇*1, the operators of every
correction (global and local, orders 1 and 2) and the diffusion solution of each, plus
a few adaptation iterations, to DIR/*.npy; ``compare DIR`` recomputes them and checks
each with ``np.array_equal`` (bit for bit: run both on one machine with the same thread
count). Use it around a refactor::

    PYTHONPATH=python python benchmarks/same_bits.py save /tmp/before   # the old build
    PYTHONPATH=python python benchmarks/same_bits.py compare /tmp/before  # the new one
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np

import compatcloud as cc
from compatcloud.workflow.study import CORRECTIONS

CLOUDS = {"square": lambda: cc.unit_square(n=16, seed=0), "ball": lambda: cc.ball(n=8, seed=0)}
"""The clouds compared: Halton clouds, seeded."""


def _sparse(name: str, matrices) -> Iterator[tuple[str, np.ndarray]]:
    for k, matrix in enumerate(matrices):
        matrix = matrix.tocsr()
        yield f"{name}.{k}.indptr", matrix.indptr
        yield f"{name}.{k}.indices", matrix.indices
        yield f"{name}.{k}.data", matrix.data


def arrays() -> Iterator[tuple[str, np.ndarray]]:
    """(name, array) of every quantity compared."""
    for cloud_name, make in CLOUDS.items():
        cloud = make()
        case = cc.default_case(cloud.dim)
        for gradient in cc.GRADIENTS:
            key = f"{cloud_name}.{gradient}"
            ops = cc.operators(cloud, gradient)
            yield f"{key}.volumes", ops.volumes
            if ops.node_matrices is not None:
                yield f"{key}.B", ops.node_matrices
            yield f"{key}.coefficients", ops.coefficients
            yield f"{key}.defect", ops.defect()
            u = cc.solve_diffusion(ops, source=case.source, dirichlet=case.exact)
            yield f"{key}.uncorrected.u", u
            for method, (order, local) in CORRECTIONS.items():
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    corrected = cc.correct(ops, order=order, local=local)
                yield f"{key}.{method}.volumes", corrected.volumes
                yield from _sparse(f"{key}.{method}.A", corrected.A)
                u = cc.solve_diffusion(corrected, source=case.source, dirichlet=case.exact)
                yield f"{key}.{method}.u", u
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            moved = cc.adapt(cloud, max_iter=5, progress=False)
        yield f"{cloud_name}.adapt.points", moved.cloud.points


def _safe(name: str) -> str:
    return name.replace("/", "_")


def save(folder: Path) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    count = 0
    for name, array in arrays():
        np.save(folder / f"{_safe(name)}.npy", np.asarray(array))
        count += 1
    print(f"saved {count} arrays to {folder}")


def compare(folder: Path) -> int:
    differ, count = [], 0
    for name, array in arrays():
        path = folder / f"{_safe(name)}.npy"
        count += 1
        if not path.exists():
            differ.append(f"{name}: not saved before")
        elif not np.array_equal(np.load(path), np.asarray(array)):
            old = np.load(path)
            gap = float(np.max(np.abs(old - array))) if old.shape == np.shape(array) else "shape"
            differ.append(f"{name}: differs (largest change {gap})")
    for line in differ:
        print(line)
    print(f"{count - len(differ)} of {count} arrays the same bits")
    return 1 if differ else 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("action", choices=("save", "compare"))
    parser.add_argument("folder", type=Path)
    args = parser.parse_args(argv)
    if args.action == "save":
        save(args.folder)
        return 0
    return compare(args.folder)


if __name__ == "__main__":
    sys.exit(main())
