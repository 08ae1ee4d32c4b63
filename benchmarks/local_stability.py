"""The stability of the local order-2 correction at the extremes: the lowest generalised
eigenvalues of its non-symmetric K_II x = λ V_I x against the continuous Dirichlet ones.

For each cloud (quasi-uniform Halton, jittered, grid and uniform random interiors, a
cloud adapted to ‖∇*1‖ ≤ 1, a near-coincident pair, the thin stem of a T-shaped polygon)
and each hfac of ``--hfac``: the three lowest eigenvalues by real part (dense, so keep
N ≲ 3,000), the number of eigenvalues of negative real part, the largest relative
change of a column of the test gradient, the nodes whose degree was lowered, and the
interior RMS error on the ``exp`` case beside the global order-2 correction's. The
continuous values: the disc of radius 1/2 23.13, 58.72; the unit square 19.74, 49.35.

    PYTHONPATH=python python benchmarks/local_stability.py [--n 30] [--hfac 1.15,1.3,1.6,2]
        [--stabilisation 3] [--exactness 4,3]
"""

from __future__ import annotations

import argparse
import sys
import warnings

import numpy as np
import scipy.linalg as sla

import compatcloud as cc
from compatcloud.corrections.local import local_correction
from compatcloud.solves.diffusion import diffusion_matrix, manufactured_case


def near_pair(n: int) -> cc.Cloud:
    """The Halton disc with one interior node moved to 10⁻⁴ dx from another."""
    cloud = cc.disc(n=n)
    points = cloud.points.copy()
    interior = np.flatnonzero(cloud.interior)
    first = interior[interior.size // 2]
    nearest = interior[np.argsort(np.linalg.norm(points[interior] - points[first], axis=1))[1]]
    direction = (points[nearest] - points[first]) / np.linalg.norm(points[nearest] - points[first])
    points[nearest] = points[first] + 1e-4 * cloud.dx * direction
    return cc.from_arrays(
        points, cloud.boundary, surface=cloud.surface, dx=cloud.dx, measure=cloud.measure
    )


def t_polygon(n: int, stem: float) -> cc.Cloud:
    """A T: the bar [0, 1] × [0, 0.5] and a stem of width ``stem`` up to y = 1."""
    left, right = 0.5 - stem / 2, 0.5 + stem / 2
    corners = ((0, 0), (1, 0), (1, 0.5), (right, 0.5), (right, 1), (left, 1), (left, 0.5), (0, 0.5))
    return cc.polygon(corners, n, seed=1)


def clouds(n: int) -> dict:
    """The clouds of the table, by label."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        adapted = cc.adapt(cc.disc(n=n), tol=1.0, progress=False).cloud
    return {
        "disc, Halton": cc.disc(n=n),
        "disc, grid": cc.disc(n=n, interior="grid"),
        "square, jittered": cc.unit_square(n=n, interior="jittered", seed=2),
        "disc, random": cc.disc(n=n, interior="random", seed=0),
        "disc, adapted ‖∇*1‖ ≤ 1": adapted,
        "disc, pair at 1e-4 dx": near_pair(n),
        "T, stem 0.05": t_polygon(int(1.3 * n), 0.05),
    }


def lowest(ops: cc.Operators, matrix) -> np.ndarray:
    """All eigenvalues of K_II x = λ V_I x, sorted by real part."""
    interior = np.flatnonzero(ops.cloud.interior)
    k_ii = matrix.toarray()[np.ix_(interior, interior)]
    values = sla.eigvals(k_ii, np.diag(ops.volumes[interior]))
    return values[np.argsort(values.real)]


def error_of(ops: cc.Operators) -> float:
    case = manufactured_case("exp", ops.cloud.dim)
    u = cc.solve_diffusion(ops, case.source, case.exact)
    return cc.interior_rms(u - case.exact(ops.cloud.points), ops.volumes, ops.cloud.interior)


def largest_column_change(local: cc.Operators) -> float:
    """max_j ‖Â_·j − A_·j‖ / ‖A_·j‖ over the columns: how far the test gradient moved."""
    n = local.cloud.n_nodes
    columns = local.neighbours.indices
    change = ((local.test_coefficients - local.coefficients) ** 2).sum(1)
    size = (local.coefficients**2).sum(1)
    return float(np.sqrt(np.bincount(columns, change, n) / np.bincount(columns, size, n)).max())


def row(label: str, cloud: cc.Cloud, hfac: float, alpha: float, exactness) -> str:
    try:
        base = cc.operators(cloud, "r1", hfac=hfac)
        local, fields = local_correction(base, 2, stabilisation=alpha, exactness=exactness)
        values = lowest(local, diffusion_matrix(local))
    except cc.DegenerateNodesError as error:
        return f"{label:26s} {hfac:5.2f}  refused: {str(error).split(';')[1].strip()[:60]}"
    try:
        reference = f"{error_of(cc.correct(base, order=2)):.2e}"
    except cc.CompatCloudError as error:
        reference = f"fails ({type(error).__name__})"
    text = ", ".join(f"{v.real:9.2f}" for v in values[:3])
    negative = np.count_nonzero(values.real < 0)
    change = largest_column_change(local)
    return (
        f"{label:26s} {hfac:5.2f} {cloud.n_nodes:6d}  {text}  {negative:4d}  {change:8.1f}"
        f"  {fields['lowered']:7d}  {error_of(local):.2e}  {reference}"
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=30)
    parser.add_argument("--hfac", default="1.15,1.3,1.6,2")
    parser.add_argument("--stabilisation", type=float, default=None)
    parser.add_argument(
        "--exactness", default=None, help="interior,wall degrees of K's rows (default 4,3)"
    )
    args = parser.parse_args(argv)
    exactness = None
    if args.exactness is not None:
        exactness = tuple(int(k) for k in args.exactness.split(","))
    print(
        f"{'cloud':26s} {'hfac':>5s} {'N':>6s}  {'lowest three Re λ':>31s}  {'Re<0':>4s}"
        f"  {'col chg':>8s}  {'lowered':>7s}  {'local2':>8s}  {'corr2':>8s}"
    )
    for label, cloud in clouds(args.n).items():
        for hfac in (float(v) for v in args.hfac.split(",")):
            print(row(label, cloud, hfac, args.stabilisation, exactness), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
