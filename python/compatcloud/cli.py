"""The command line: ``compatcloud diffusion`` (also ``python -m compatcloud``)."""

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
from .study import DEFAULT_NS, METHODS, as_json_ready, diffusion_study, format_table


def _int_list(text: str) -> list[int]:
    try:
        return [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers, got {text!r}"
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


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="compatcloud",
        description="Meshless operators with compatible differentiation and integration.",
    )
    commands = parser.add_subparsers(dest="command", required=True)
    diff = commands.add_parser(
        "diffusion",
        help="the talk's diffusion convergence study",
        description="Solve -Δu = 20π² sin(2πx) sin(4πy) on the unit square for each n and "
        "report ‖∇*1‖, the error and the fitted convergence order.",
    )
    diff.add_argument(
        "--n",
        type=_int_list,
        default=list(DEFAULT_NS),
        help="comma-separated resolutions n (dx = 1/n); default " + ",".join(map(str, DEFAULT_NS)),
    )
    diff.add_argument(
        "--method",
        type=_name_list(METHODS),
        default=["uncorrected"],
        help="comma-separated methods: " + ", ".join(METHODS),
    )
    diff.add_argument("--gradient", choices=GRADIENTS, default="r1", type=str.lower)
    diff.add_argument("--kernel", choices=KERNELS, default=DEFAULT_KERNEL)
    diff.add_argument("--hfac", type=float, default=DEFAULT_HFAC, help="h = hfac·dx")
    diff.add_argument("--volumes", choices=VOLUMES, default="shepard")
    diff.add_argument(
        "--cloud", choices=INTERIOR_KINDS, default="halton", help="interior node generator"
    )
    diff.add_argument("--seed", type=int, default=None, help="seed of random generators")
    diff.add_argument("--solver", choices=SOLVERS, default="auto")
    diff.add_argument("--json", metavar="FILE", help="write the runs and orders as JSON")
    diff.add_argument("--plot", metavar="FILE.png", help="write the error-vs-h plot")
    diff.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def _diffusion(args: argparse.Namespace) -> int:
    study = diffusion_study(
        args.n,
        methods=args.method,
        progress=False if args.quiet else None,
        gradient=args.gradient,
        kernel=args.kernel,
        hfac=args.hfac,
        volumes=args.volumes,
        interior=args.cloud,
        seed=args.seed,
        solver=args.solver,
    )
    print(format_table(study))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as out:
            json.dump(as_json_ready(study), out, indent=2)
    if args.plot:
        from .plots import convergence_plot

        convergence_plot(study, args.plot)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``compatcloud`` console script."""
    args = _parser().parse_args(argv)
    try:
        if args.command == "diffusion":
            return _diffusion(args)
    except CompatCloudError as error:
        print(f"compatcloud: error: {error}", file=sys.stderr)
        return 2
    return 1


if __name__ == "__main__":
    sys.exit(main())
