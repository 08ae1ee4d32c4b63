"""The command line: ``compatcloud diffusion`` and ``compatcloud tradeoff`` (also
``python -m compatcloud``)."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from .clouds import INTERIOR_KINDS
from .diffusion import SOLVERS
from .errors import CompatCloudError
from .kernels import DEFAULT_KERNEL, KERNELS
from .operators import DEFAULT_HFAC, GRADIENTS, VOLUMES
from .study import (
    DEFAULT_ADVECT_NS,
    DEFAULT_ADVECT_NS_3D,
    DEFAULT_GAMMAS,
    DEFAULT_NS,
    DEFAULT_NS_3D,
    DEFAULT_TOLERANCES,
    DOMAIN_DIMENSIONS,
    DOMAINS,
    METHODS,
    advect_study,
    as_json_ready,
    diffusion_study,
    format_advect,
    format_table,
    format_verdict,
    tradeoff_study,
)

TRADEOFF_NS = (25, 35, 50, 71, 100)


def _int_list(text: str) -> list[int]:
    try:
        return [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers, got {text!r}"
        ) from None


def _float_list(text: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers, got {text!r}"
        ) from None


def _name_list(choices: Sequence[str]):
    def parse(text: str) -> list[str]:
        names = [v.strip() for v in text.split(",") if v.strip()]
        unknown = [v for v in names if v not in choices]
        if unknown or not names:
            raise argparse.ArgumentTypeError(
                f"unknown {', '.join(unknown) or 'empty list'}; choose from {', '.join(choices)}"
            )
        return names

    return parse


def _add_common(command: argparse.ArgumentParser, ns: Sequence[int], methods: Sequence[str]):
    command.add_argument(
        "--n",
        type=_int_list,
        default=None,
        help="comma-separated resolutions n (dx = 1/n); default "
        + ",".join(map(str, ns))
        + " (in 3D: "
        + ",".join(map(str, DEFAULT_NS_3D))
        + ")",
    )
    _add_domain(command)
    command.add_argument(
        "--method",
        type=_name_list(METHODS),
        default=list(methods),
        help=f"comma-separated subset of {', '.join(METHODS)} (default {','.join(methods)})",
    )
    command.add_argument("--gradient", choices=GRADIENTS, default="r1", type=str.lower)
    command.add_argument("--kernel", choices=KERNELS, default=DEFAULT_KERNEL)
    command.add_argument("--hfac", type=float, default=DEFAULT_HFAC, help="h = hfac·dx")
    command.add_argument("--volumes", choices=VOLUMES, default="shepard")
    command.add_argument(
        "--cloud", choices=INTERIOR_KINDS, default="halton", help="interior node generator"
    )
    command.add_argument("--seed", type=int, default=None, help="seed of random generators")
    command.add_argument("--solver", choices=SOLVERS, default="auto")
    command.add_argument("--json", metavar="FILE", help="write the runs as JSON")
    command.add_argument("--plot", metavar="FILE.png", help="write the figure")
    command.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_domain(command: argparse.ArgumentParser) -> None:
    command.add_argument(
        "--domain",
        choices=DOMAINS,
        default="unit_square",
        help="the domain (default unit_square); the case is the talk's in 2D, "
        "sin(πx)sin(2πy)sin(πz) in 3D (where --hfac 1.0 is the one adaptation works with: "
        "docs/orders.md)",
    )


def _resolutions(args: argparse.Namespace, ns_2d: Sequence[int], ns_3d: Sequence[int]):
    """The --n given, or the subcommand's default for the domain's dimension."""
    if args.n is not None:
        return args.n
    return list(ns_3d if DOMAIN_DIMENSIONS[args.domain] == 3 else ns_2d)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="compatcloud",
        description="Meshless operators with compatible differentiation and integration.",
    )
    commands = parser.add_subparsers(dest="command", required=True)
    diffusion = commands.add_parser(
        "diffusion",
        help="the talk's diffusion convergence study",
        description="Solve -Δu = 20π² sin(2πx) sin(4πy) on the unit square (or the domain's "
        "manufactured case, --domain) for each method and n; report ‖∇*1‖ before and after, "
        "the error, the seconds of each stage and the fitted convergence order.",
    )
    _add_common(diffusion, DEFAULT_NS, ["uncorrected"])
    diffusion.add_argument("--tol", type=float, default=1.0, help="adaptation target ‖∇*1‖")
    tradeoff = commands.add_parser(
        "tradeoff",
        help="speed against accuracy: method × resolution × adaptation tolerance",
        description="Sweep the methods over resolutions and adaptation tolerances, record "
        "error, ‖∇*1‖ and wall time, plot the Pareto front and say which method reaches "
        "each error fastest.",
    )
    _add_common(tradeoff, TRADEOFF_NS, METHODS)
    tradeoff.add_argument(
        "--tol",
        type=_float_list,
        default=list(DEFAULT_TOLERANCES),
        help="comma-separated adaptation tolerances (default "
        + ",".join(f"{t:g}" for t in DEFAULT_TOLERANCES)
        + ")",
    )
    adv = commands.add_parser(
        "advect",
        help="Taylor–Green advection with the ALE correction γ∇*1 and its γ(h) scaling",
        description="Advect unit-square clouds in the Taylor–Green field (or --domain's vortex: "
        "Taylor–Green with 2 cells on the L-shape, a swirl in the disc, a 3D Taylor–Green in the "
        "cube, Hill's vortex in the ball) to t_end for every n and γ, fit ‖∇*1‖ and ‖c‖ "
        "∝ h^a γ^b, and run γ = C·√h.",
    )
    adv.add_argument(
        "--n",
        type=_int_list,
        default=None,
        help="comma-separated n; default "
        + ",".join(map(str, DEFAULT_ADVECT_NS))
        + " (in 3D: "
        + ",".join(map(str, DEFAULT_ADVECT_NS_3D))
        + ")",
    )
    _add_domain(adv)
    adv.add_argument(
        "--gamma",
        type=_float_list,
        default=list(DEFAULT_GAMMAS),
        help="comma-separated γ; default " + ",".join(f"{g:g}" for g in DEFAULT_GAMMAS),
    )
    adv.add_argument(
        "--scaled",
        type=_float_list,
        default=[0.1],
        help="comma-separated C of the runs with γ = C·√h (default 0.1)",
    )
    adv.add_argument("--t-end", type=float, default=1.0)
    adv.add_argument("--integrator", choices=("rk2", "rk4"), default="rk2")
    adv.add_argument("--shift", choices=("ale", "fickian", "transport"), default="ale")
    adv.add_argument("--residual", choices=GRADIENTS, default="sph", type=str.lower)
    adv.add_argument("--cloud", choices=INTERIOR_KINDS, default="halton")
    adv.add_argument("--seed", type=int, default=None)
    adv.add_argument(
        "--diffusion",
        action="store_true",
        help="solve the diffusion problem with R1 on each advected cloud",
    )
    adv.add_argument("--json", metavar="FILE", help="write the runs and fits as JSON")
    adv.add_argument("--plot", metavar="FILE.png", help="‖∇*1‖ against γ, one curve per h")
    adv.add_argument(
        "--cloud-plot",
        metavar="FILE.png",
        help="the final clouds of the extreme runs coloured by |∇*_i 1|",
    )
    adv.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def _advect(args: argparse.Namespace) -> int:
    study = advect_study(
        _resolutions(args, DEFAULT_ADVECT_NS, DEFAULT_ADVECT_NS_3D),
        args.gamma,
        scaled=args.scaled,
        progress=False if args.quiet else None,
        t_end=args.t_end,
        integrator=args.integrator,
        shift=args.shift,
        residual=args.residual,
        domain=args.domain,
        interior=args.cloud,
        seed=args.seed,
        diffusion=args.diffusion,
    )
    print(format_advect(study))
    kept = study.pop("clouds")
    _write_json(study, args.json)
    if args.plot or args.cloud_plot:
        from .plots import advect_clouds_plot, advect_plot

        if args.plot:
            advect_plot(study, args.plot)
        if args.cloud_plot:
            advect_clouds_plot(kept, args.cloud_plot, residual=args.residual)
    return 0


def _options(args: argparse.Namespace) -> dict:
    return {
        "domain": args.domain,
        "gradient": args.gradient,
        "kernel": args.kernel,
        "hfac": args.hfac,
        "volumes": args.volumes,
        "interior": args.cloud,
        "seed": args.seed,
        "solver": args.solver,
    }


def _write_json(study: dict, path: str | None) -> None:
    if path:
        with open(path, "w", encoding="utf-8") as out:
            json.dump(as_json_ready(study), out, indent=2)


def _diffusion(args: argparse.Namespace) -> int:
    study = diffusion_study(
        _resolutions(args, DEFAULT_NS, DEFAULT_NS_3D),
        methods=args.method,
        progress=False if args.quiet else None,
        tol=args.tol,
        **_options(args),
    )
    print(format_table(study))
    _write_json(study, args.json)
    if args.plot:
        from .plots import convergence_plot

        convergence_plot(study, args.plot)
    return 0


def _tradeoff(args: argparse.Namespace) -> int:
    study = tradeoff_study(
        _resolutions(args, TRADEOFF_NS, DEFAULT_NS_3D),
        methods=args.method,
        tolerances=args.tol,
        progress=False if args.quiet else None,
        **_options(args),
    )
    print(format_table(study))
    print(format_verdict(study))
    _write_json(study, args.json)
    if args.plot:
        from .plots import tradeoff_plot

        tradeoff_plot(study, args.plot)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``compatcloud`` console script."""
    args = _parser().parse_args(argv)
    commands = {"diffusion": _diffusion, "tradeoff": _tradeoff, "advect": _advect}
    try:
        return commands[args.command](args)
    except CompatCloudError as error:
        print(f"compatcloud: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
