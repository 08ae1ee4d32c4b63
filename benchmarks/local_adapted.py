"""The local order-2 correction on adapted clouds: does adaptation buy accuracy or only
cheaper steps?

For each domain and n: the Halton cloud and the same cloud adapted to ‖∇*1‖ ≤ 1
(``cc.adapt``), the errors on ``--cases`` of local2 on both, of local2 with the pair
stabilisation added (K + H) and of the global order-2 correction on the adapted cloud,
and each one's fitted order. A cloud on which a method cannot be built (a support
without a quadratic fit) is reported as such.

    PYTHONPATH=python python benchmarks/local_adapted.py [--domains disc,unit_cube]
"""

from __future__ import annotations

import argparse
import sys
import warnings

import compatcloud as cc
from compatcloud.geometry.generators import SHAPES, domain_cloud
from compatcloud.solves.diffusion import diffusion_matrix, fitted_order, manufactured_case
from compatcloud.solves.stabilisation import stabilisation_matrix

NS = {2: (34, 48, 68), 3: (10, 14, 20)}


def errors(cloud: cc.Cloud, adapted: cc.Cloud, case) -> dict:
    """The error of each method on one resolution (or the error's class name)."""

    def error(ops, matrix=None):
        u = cc.solve_diffusion(ops, case.source, case.exact, matrix=matrix)
        return cc.interior_rms(u - case.exact(ops.cloud.points), ops.volumes, ops.cloud.interior)

    methods = {
        "local2, adapted": lambda: error(cc.correct(cc.operators(adapted), order=2, local=True)),
        "local2 + H, adapted": lambda: _with_pair(error, adapted),
        "corrected2, adapted": lambda: error(cc.correct(cc.operators(adapted), order=2)),
        "local2, not adapted": lambda: error(cc.correct(cc.operators(cloud), order=2, local=True)),
    }
    out = {}
    for name, run in methods.items():
        try:
            out[name] = run()
        except cc.CompatCloudError as failure:
            out[name] = type(failure).__name__
    return out


def _with_pair(error, adapted):
    local = cc.correct(cc.operators(adapted), order=2, local=True)
    return error(local, diffusion_matrix(local) + stabilisation_matrix(local))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--domains", default="disc,unit_cube")
    parser.add_argument("--cases", default="exp,cosh")
    args = parser.parse_args(argv)
    for domain in args.domains.split(","):
        dim = SHAPES[domain].dim
        for name in args.cases.split(","):
            case = manufactured_case(name, dim)
            table, hs = {}, []
            for n in NS[dim]:
                cloud = domain_cloud(domain, n)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    adapted = cc.adapt(cloud, tol=1.0, progress=False).cloud
                for method, value in errors(cloud, adapted, case).items():
                    table.setdefault(method, []).append(value)
                hs.append(cc.operators(cloud).h)
            for method, values in table.items():
                numbers = all(isinstance(v, float) for v in values)
                text = " ".join(f"{v:.2e}" if isinstance(v, float) else v for v in values)
                order = f"  order {fitted_order(hs, values):.2f}" if numbers else ""
                print(f"{domain:10s} {name:5s} {method:22s} {text}{order}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
