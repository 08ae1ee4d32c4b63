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
    DEFAULT_NS,
    DEFAULT_TOLERANCES,
    METHODS,
    as_json_ready,
    diffusion_study,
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
        default=list(ns),
        help="comma-separated resolutions n (dx = 1/n); default " + ",".join(map(str, ns)),
    )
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


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="compatcloud",
        description="Meshless operators with compatible differentiation and integration.",
    )
    commands = parser.add_subparsers(dest="command", required=True)
    diffusion = commands.add_parser(
        "diffusion",
        help="the talk's diffusion convergence study",
        description="Solve -Δu = 20π² sin(2πx) sin(4πy) on the unit square for each method "
        "and n; report ‖∇*1‖ before and after, the error, the seconds of each stage and the "
        "fitted convergence order.",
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
    return parser


def _options(args: argparse.Namespace) -> dict:
    return {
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
        args.n,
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
        args.n,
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
    commands = {"diffusion": _diffusion, "tradeoff": _tradeoff}
    try:
        return commands[args.command](args)
    except CompatCloudError as error:
        print(f"compatcloud: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
