"""The command line (also ``python -m compatcloud``): ``compatcloud run SCENE.toml`` runs
a scene file; ``diffusion``, ``tradeoff`` and ``advect`` are shortcuts that build the
scene their options describe and run it the same way (see :mod:`compatcloud.workflow.scene`)."""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Sequence
from pathlib import Path

from ..errors import CompatCloudError
from ..geometry.generators import INTERIOR_KINDS
from ..motion.advect import INTEGRATORS, SHIFTS, VELOCITIES
from ..operators.kernels import DEFAULT_KERNEL, KERNELS
from ..operators.nodal import DEFAULT_HFAC, GRADIENTS, VOLUMES
from ..solves.diffusion import CASE_NAMES
from ..solves.solvers import SOLVERS, auto_rule
from .packing import DEFAULT_TOL as PACK_TOL
from .packing import PACK_KERNELS, PACK_PATIENCE
from .packing import PAIR_GAP as PACK_PAIR_GAP
from .runner import plan_scene, run_plan
from .scene import load_scene, scene_from_dict
from .study import DEFAULT_GAMMAS, DEFAULT_RESOLUTIONS, DEFAULT_TOLERANCES, DOMAINS, METHODS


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


def _add_scheduler(command: argparse.ArgumentParser) -> None:
    command.add_argument(
        "--scheduler",
        default="local",
        metavar="ADDRESS",
        help="where the runs go: 'local' (default: a Dask cluster of processes on this "
        "machine), 'none' (one after the other in this process) or the address of a Dask "
        "scheduler, e.g. tcp://10.0.0.5:8786",
    )


def _add_resolutions(command: argparse.ArgumentParser, task: str) -> None:
    """``--n`` and ``--domain``: the resolutions (default: the task's for the domain's
    dimension, :data:`compatcloud.workflow.study.DEFAULT_RESOLUTIONS`) and the domain."""
    defaults = DEFAULT_RESOLUTIONS[task]
    command.add_argument(
        "--n",
        type=_int_list,
        default=None,
        help="comma-separated resolutions n (dx = 1/n); default "
        + ",".join(map(str, defaults[2]))
        + " (in 3D: "
        + ",".join(map(str, defaults[3]))
        + ")",
    )
    command.add_argument(
        "--domain",
        choices=DOMAINS,
        default="unit_square",
        help="the domain at its default geometry (default unit_square; another radius or "
        "corners, a polygon, a surface file: a scene file's [domain] table)"
        + (
            "; the case is the talk's in 2D, sin(πx)sin(2πy)sin(πz) in 3D"
            if task != "advection"
            else ""
        ),
    )


def _add_cloud(command: argparse.ArgumentParser) -> None:
    """``--cloud`` and ``--seed``: the interior generator and its seed."""
    command.add_argument(
        "--cloud", choices=INTERIOR_KINDS, default="halton", help="interior node generator"
    )
    command.add_argument(
        "--seed",
        type=int,
        default=None,
        help="seed of the interior generator (default: Halton unscrambled, the others 0)",
    )


def _add_common(command: argparse.ArgumentParser, task: str, methods: Sequence[str]):
    _add_resolutions(command, task)
    command.add_argument(
        "--method",
        type=_name_list(METHODS),
        default=list(methods),
        help=f"comma-separated subset of {', '.join(METHODS)} (default {','.join(methods)})",
    )
    command.add_argument(
        "--gradient", choices=GRADIENTS, default="r1", type=str.lower, help="gradient family"
    )
    command.add_argument(
        "--kernel", choices=KERNELS, default=DEFAULT_KERNEL, help="smoothing kernel, support 2h"
    )
    command.add_argument("--hfac", type=float, default=DEFAULT_HFAC, help="h = hfac·dx")
    command.add_argument("--volumes", choices=VOLUMES, default="shepard", help="nodal volumes")
    _add_cloud(command)
    command.add_argument(
        "--solver",
        choices=SOLVERS,
        default="auto",
        help=f"linear solver: auto is {auto_rule('spd')}; with a local correction "
        f"(a non-symmetric K) {auto_rule('general')}",
    )
    command.add_argument(
        "--case",
        default=None,
        help="the exact solution: a name ("
        + ", ".join(CASE_NAMES)
        + ") or a formula in x, y, z such as 'exp(x)*cos(y)' (default: the talk's "
        "sin(2πx)sin(4πy) in 2D, sin(πx)sin(2πy)sin(πz) in 3D)",
    )
    command.add_argument(
        "--stabilisation",
        type=float,
        default=None,
        metavar="ALPHA",
        help="weight α of the pair stabilisation in every solve (default: 1 for adapted, "
        "0 for the other methods)",
    )
    _add_output(command, "--json", "file", metavar="FILE", help="write the runs as JSON")
    _add_output(
        command,
        "--plot",
        "plot",
        metavar="FILE.png",
        help="write the figure (.png, .pdf, .svg, ...)",
    )
    _add_run_flags(command)


ALLOW_PARTIAL_HELP = "exit 0 even if {what} (it is still said on stderr)"

PARTIAL_EXIT = 3
"""The exit status of a command that ran but did not deliver everything asked: a study
with failed runs, a pack above its tolerance (errors in the input: 2; Ctrl-C: 130)."""
_OUTPUT_OPTIONS: dict[str, tuple[str, str]] = {}
"""The output options of every subcommand: their dest, the option and its kind, ``file``
(any suffix), ``plot`` (a figure's), ``cloud`` (what pack writes) or ``directory``;
:func:`_check_output_options` checks them before any work."""


def _add_output(command: argparse.ArgumentParser, flag: str, kind: str, *names, **options):
    """Adds the output option ``flag`` (and its short ``names``) of ``kind`` to ``command``
    and records it in :data:`_OUTPUT_OPTIONS`."""
    action = command.add_argument(*names, flag, **options)
    known = _OUTPUT_OPTIONS.setdefault(action.dest, (flag, kind))
    assert known == (flag, kind), f"{flag}: one dest, one kind of output"
    return action


def _check_output_options(args: argparse.Namespace) -> None:
    """InputError naming the option unless every output option given can be written
    (:func:`compatcloud.workflow.paths.check_output`): called before any work."""
    from .paths import check_output, plot_suffixes

    for dest, (flag, kind) in _OUTPUT_OPTIONS.items():
        value = getattr(args, dest, None)
        if value is None:
            continue
        if kind == "directory":
            check_output(value, flag, directory=True)
        elif kind == "plot":
            check_output(value, flag, suffixes=plot_suffixes(), what="a figure")
        elif kind == "cloud":
            from .packing import OUTPUT_FORMATS

            check_output(value, flag, suffixes=OUTPUT_FORMATS, what="a packed cloud")
        else:
            check_output(value, flag)


def _add_run_flags(command: argparse.ArgumentParser) -> None:
    command.add_argument("--quiet", action="store_true", help="no progress bar")
    command.add_argument(
        "--allow-partial",
        action="store_true",
        help=ALLOW_PARTIAL_HELP.format(what="some runs failed"),
    )
    command.add_argument(
        "--dry-run", action="store_true", help="list the stages it would compute; compute nothing"
    )
    _add_scheduler(command)


class _HelpWithDefaults(argparse.HelpFormatter):
    """Help that ends every option's line with its default, unless the text states it or
    there is none (a flag, or a default computed later)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if "default" in text or default in (None, False, argparse.SUPPRESS) or default == []:
            return text
        if isinstance(default, list):
            default = ",".join(f"{v:g}" if isinstance(v, float) else str(v) for v in default)
        return f"{text} (default {default})" if text else f"default {default}"


def build_parser() -> argparse.ArgumentParser:
    """The ``compatcloud`` command line: its subcommands and their options."""
    from .. import __version__

    parser = argparse.ArgumentParser(
        prog="compatcloud",
        description="Meshless operators with compatible differentiation and integration.",
        formatter_class=_HelpWithDefaults,
    )
    parser.add_argument("--version", action="version", version=f"compatcloud {__version__}")
    commands = parser.add_subparsers(dest="command", required=True)
    scene = commands.add_parser(
        "run",
        formatter_class=_HelpWithDefaults,
        help="run a scene file (TOML): one experiment, its outputs",
        description="Read and check the scene, then compute only what its outputs need and "
        "write them. The keys and their defaults: the Scenes page of the documentation; "
        "the repository's examples directory holds a scene for each study.",
    )
    scene.add_argument("scene", metavar="SCENE.toml", help="the scene file")
    scene.add_argument(
        "--set",
        metavar="KEY=VALUE",
        action="append",
        default=[],
        help="override a key with a TOML value, e.g. --set cloud.n=[12,16] (repeatable)",
    )
    scene.add_argument(
        "--reduced", action="store_true", help="apply the scene's [reduced] table (small sizes)"
    )
    _add_output(
        scene,
        "--out",
        "directory",
        metavar="DIR",
        default=None,
        help="directory of relative output paths (default .)",
    )
    _add_run_flags(scene)
    diffusion = commands.add_parser(
        "diffusion",
        formatter_class=_HelpWithDefaults,
        help="the talk's diffusion convergence study",
        description="Solve -Δu = 20π² sin(2πx) sin(4πy) on the unit square (or the domain's "
        "manufactured case, --domain) for each method and n; report ‖∇*1‖ before and after, "
        "the error, the seconds of each stage and the fitted convergence order.",
    )
    _add_common(diffusion, "diffusion", ["uncorrected"])
    diffusion.add_argument("--tol", type=float, default=1.0, help="adaptation target ‖∇*1‖")
    tradeoff = commands.add_parser(
        "tradeoff",
        formatter_class=_HelpWithDefaults,
        help="speed against accuracy: method × resolution × adaptation tolerance",
        description="Sweep the methods over resolutions and adaptation tolerances, record "
        "error, ‖∇*1‖ and wall time, plot the Pareto front and say which method reaches "
        "each error fastest.",
    )
    _add_common(tradeoff, "tradeoff", METHODS)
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
        formatter_class=_HelpWithDefaults,
        help="Taylor–Green advection with the ALE correction γ∇*1 and its γ(h) scaling",
        description="Advect unit-square clouds in the Taylor–Green field (or --domain's vortex: "
        "Taylor–Green with 2 × 2 cells on the L-shape, a swirl in the disc, a 3D Taylor–Green "
        "in the cube, Hill's vortex in the ball) to t_end for every n and γ, fit ‖∇*1‖ and "
        "‖c‖ ∝ h^a γ^b, and run γ = C·√h.",
    )
    _add_resolutions(adv, "advection")
    adv.add_argument(
        "--velocity",
        choices=tuple(VELOCITIES),
        default=None,
        help="the velocity field (default: the domain's vortex)",
    )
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
    adv.add_argument("--t-end", type=float, default=1.0, help="final time")
    adv.add_argument(
        "--integrator", choices=INTEGRATORS, default="rk2", help="explicit Runge–Kutta"
    )
    adv.add_argument(
        "--shift",
        choices=SHIFTS,
        default="ale",
        help="the node shift: ale (γ∇*1), fickian (Lind et al. 2012) or transport "
        "(Adami et al. 2013)",
    )
    adv.add_argument(
        "--residual",
        choices=GRADIENTS,
        default="sph",
        type=str.lower,
        help="whose dual ∇*1 the shift uses",
    )
    _add_cloud(adv)
    adv.add_argument(
        "--diffusion",
        action="store_true",
        help="solve the diffusion problem with R1 on each advected cloud",
    )
    _add_output(adv, "--json", "file", metavar="FILE", help="write the runs and fits as JSON")
    _add_output(adv, "--plot", "plot", metavar="FILE.png", help="‖∇*1‖ against γ, one curve per h")
    _add_output(
        adv,
        "--cloud-plot",
        "plot",
        metavar="FILE.png",
        help="the final clouds of the extreme runs coloured by the length of ∇*_i 1",
    )
    _add_output(
        adv,
        "--vtk",
        "directory",
        metavar="DIR",
        help="write each run's snapshots as a VTK time series DIR/advect_nN_gammaG.pvd per run "
        "(ParaView opens it as an animation)",
    )
    _add_run_flags(adv)
    _add_pack(commands)
    return parser


def _outputs(args: argparse.Namespace, *keys: str, **paths: str | None) -> dict:
    """The ``[outputs]`` table of a shortcut: the table, and the files asked for (the
    options ``keys``, and ``paths`` already made from options)."""
    outputs = {"table": True}
    for key in ("json", "plot", *keys):
        if getattr(args, key) is not None:
            outputs[key] = getattr(args, key)
    outputs.update({key: path for key, path in paths.items() if path is not None})
    return outputs


def _cloud(args: argparse.Namespace) -> dict:
    """The ``[cloud]`` table of a shortcut (no n: the scene's default for the domain)."""
    cloud = {"generator": args.cloud}
    for key in ("n", "seed"):
        if getattr(args, key) is not None:
            cloud[key] = getattr(args, key)
    return cloud


def _domain(args: argparse.Namespace) -> dict:
    """The ``[domain]`` table of a shortcut: ``--domain`` at its default geometry."""
    return {"shape": args.domain}


def _operators(args: argparse.Namespace) -> dict:
    return {
        "gradient": args.gradient,
        "kernel": args.kernel,
        "hfac": args.hfac,
        "volumes": args.volumes,
    }


def _case(args: argparse.Namespace) -> dict:
    """The scene keys of the solve: the case and the stabilisation, where given."""
    given = {"case": args.case, "stabilisation": args.stabilisation}
    return {key: value for key, value in given.items() if value is not None}


def _diffusion_scene(args: argparse.Namespace) -> dict:
    scene = {
        "task": "diffusion",
        "domain": _domain(args),
        "cloud": _cloud(args),
        "operators": _operators(args),
        "diffusion": {"methods": args.method, "solver": args.solver, **_case(args)},
        "outputs": _outputs(args),
    }
    if "adapted" in args.method:
        scene["adaptation"] = {"tol": args.tol}
    return scene


def _tradeoff_scene(args: argparse.Namespace) -> dict:
    return {
        "task": "tradeoff",
        "domain": _domain(args),
        "cloud": _cloud(args),
        "operators": _operators(args),
        "tradeoff": {
            "methods": args.method,
            "tolerances": args.tol,
            "solver": args.solver,
            **_case(args),
        },
        "outputs": _outputs(args),
    }


def _advect_scene(args: argparse.Namespace) -> dict:
    velocity = {} if args.velocity is None else {"velocity": args.velocity}
    return {
        "task": "advection",
        "domain": _domain(args),
        "cloud": _cloud(args),
        "advection": {
            **velocity,
            "gammas": args.gamma,
            "scaled": args.scaled,
            "t_end": args.t_end,
            "integrator": args.integrator,
            "shift": args.shift,
            "residual": args.residual,
            "diffusion": args.diffusion,
        },
        "outputs": _outputs(args, "cloud_plot", vtk=_vtk_prefix(args.vtk)),
    }


def _vtk_prefix(directory: str | None) -> str | None:
    """``outputs.vtk`` of ``advect --vtk DIR``: the series DIR/advect_n*_gamma*.pvd."""
    return None if directory is None else str(Path(directory) / "advect")


def _add_pack(commands) -> None:
    pack = commands.add_parser(
        "pack",
        formatter_class=_HelpWithDefaults,
        help="a packed cloud for your geometry: generate, adapt, write, report",
        description="Generate the cloud of GEOMETRY at spacing DX, move its interior nodes "
        "until ‖∇*1‖ ≤ TOL (the SPH or R1 dual), write it and print its quality: ‖∇*1‖, "
        "the spread of the Shepard volumes, the nearest-neighbour distances, the boundary "
        "nodes' distance to the surface, the seconds.",
    )
    pack.add_argument(
        "geometry",
        metavar="GEOMETRY",
        help="a closed surface or line mesh file (STL, OBJ, PLY, OFF, VTU, ...) or a shape: "
        + ", ".join(DOMAINS),
    )
    pack.add_argument("--dx", type=float, required=True, help="node spacing")
    pack.add_argument(
        "--gradient", choices=("sph", "r1"), default="sph", help="whose dual defect (default sph)"
    )
    pack.add_argument(
        "--kernels",
        type=_kernel_pairs,
        default=PACK_KERNELS,
        metavar="KERNEL:HFAC,...",
        help="the kernels (with h = HFAC·dx) the cloud is made compatible for (default "
        + ",".join(f"{k}:{hfac:g}" for k, hfac in PACK_KERNELS)
        + f"); kernels: {', '.join(KERNELS)}",
    )
    pack.add_argument(
        "--tol",
        type=float,
        default=PACK_TOL,
        help="target ‖∇*1‖, the largest of the kernels' (default: none, until "
        f"{PACK_PATIENCE} iterations bring no gain)",
    )
    pack.add_argument(
        "--interior", choices=INTERIOR_KINDS, default="grid", help="start nodes (default grid)"
    )
    pack.add_argument("--seed", type=int, default=None, help="seed of the start nodes")
    pack.add_argument(
        "--pair-gap",
        type=float,
        default=PACK_PAIR_GAP,
        help="no two nodes closer than this many dx, unless two boundary nodes are "
        "(the R1 dual needs close pairs: 0.1 lets it fall further, at the price of the spacing)",
    )
    pack.add_argument("--max-iter", type=int, default=500, help="iterations at most (default 500)")
    _add_output(
        pack,
        "--output",
        "cloud",
        "-o",
        required=True,
        metavar="FILE",
        help="cloud.vtu, cloud.vtk, cloud.csv or cloud.npz",
    )
    _add_output(pack, "--json", "file", metavar="FILE", help="write the report as JSON too")
    pack.add_argument("--quiet", action="store_true", help="no progress bar")
    pack.add_argument(
        "--allow-partial",
        action="store_true",
        help=ALLOW_PARTIAL_HELP.format(what="‖∇*1‖ stays above --tol"),
    )


def _kernel_pairs(text: str) -> tuple[tuple[str, float], ...]:
    """``--kernels``' "kernel:hfac,kernel:hfac" as (kernel, hfac) pairs."""
    pairs = []
    for item in text.split(","):
        name, colon, hfac = item.strip().partition(":")
        if name not in KERNELS or not colon:
            raise argparse.ArgumentTypeError(
                f"{item!r} is not KERNEL:HFAC with KERNEL one of {', '.join(KERNELS)}"
            )
        try:
            pairs.append((name, float(hfac)))
        except ValueError:
            raise argparse.ArgumentTypeError(f"{item!r}: HFAC {hfac!r} is not a number") from None
    return tuple(pairs)


def _pack(args: argparse.Namespace) -> int:
    import json

    from .packing import format_report, pack

    _, report = pack(
        args.geometry,
        args.output,
        dx=args.dx,
        gradient=args.gradient,
        kernels=args.kernels,
        tol=args.tol,
        interior=args.interior,
        seed=args.seed,
        pair_gap=args.pair_gap,
        max_iter=args.max_iter,
        progress=False if args.quiet else None,
    )
    print(format_report(report))
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1) + "\n")
    if report["reached"]:
        return 0
    missed = (
        f"is still falling after --max-iter {args.max_iter}"
        if report["tol"] is None
        else f"is above --tol {report['tol']:g}"
    )
    return _partial(
        f"‖∇*1‖ = {report['defect_after']:.3g} {missed} ({report['reason']} after "
        f"{report['iterations']} iterations); the cloud was written to {report['output']} "
        "as it is",
        args,
    )


def _partial(message: str, args: argparse.Namespace) -> int:
    """Says on stderr what was not delivered; PARTIAL_EXIT unless --allow-partial."""
    print(
        f"compatcloud: {'warning' if args.allow_partial else 'error'}: {message}", file=sys.stderr
    )
    return 0 if args.allow_partial else PARTIAL_EXIT


_FLAGS = {
    "cloud.n": "--n",
    "cloud.seed": "--seed",
    "cloud.generator": "--cloud",
    "domain.shape": "--domain",
    "operators.gradient": "--gradient",
    "operators.kernel": "--kernel",
    "operators.hfac": "--hfac",
    "operators.volumes": "--volumes",
    "adaptation.tol": "--tol",
    "tradeoff.tolerances": "--tol",
    "advection.gammas": "--gamma",
    "advection.scaled": "--scaled",
    "advection.t_end": "--t-end",
    "advection.velocity": "--velocity",
    "advection.integrator": "--integrator",
    "advection.shift": "--shift",
    "advection.residual": "--residual",
    "outputs.json": "--json",
    "outputs.plot": "--plot",
    "outputs.cloud_plot": "--cloud-plot",
    "outputs.vtk": "--vtk",
    **{
        f"{task}.{key}": flag
        for task in ("diffusion", "tradeoff")
        for key, flag in (
            ("methods", "--method"),
            ("solver", "--solver"),
            ("case", "--case"),
            ("stabilisation", "--stabilisation"),
        )
    },
}
"""The scene key each shortcut option fills: an error about the key names the option."""


def _in_flags(message: str) -> str:
    """``message`` with the scene keys of :data:`_FLAGS` replaced by the options typed."""
    pattern = "|".join(re.escape(key) for key in sorted(_FLAGS, key=len, reverse=True))
    return re.sub(rf"(?<![\w.])({pattern})(?![\w])", lambda m: _FLAGS[m.group(1)], message)


_SHORTCUTS = {"diffusion": _diffusion_scene, "tradeoff": _tradeoff_scene, "advect": _advect_scene}
"""The subcommands that are shortcuts: each builds the scene its options describe."""


def _run_scene(scene, args: argparse.Namespace) -> int:
    plan = plan_scene(scene)
    if args.dry_run:
        print(plan.describe())
        return 0
    result = run_plan(plan, progress=False if args.quiet else None, scheduler=args.scheduler)
    failures = result.get("failures") or []
    if not failures:
        return 0
    count = f"{len(failures)} run{'s' if len(failures) > 1 else ''}"
    return _partial(f"{count} failed (listed above); the outputs hold the others", args)


def _run(args: argparse.Namespace) -> int:
    scene = load_scene(args.scene, overrides=args.set, reduced=args.reduced, out_dir=args.out)
    return _run_scene(scene, args)


def _shortcut(args: argparse.Namespace) -> int:
    data = _SHORTCUTS[args.command](args)
    return _run_scene(scene_from_dict(data, source=f"compatcloud {args.command}"), args)


def _printable_streams() -> None:
    """Standard output and error that print ‖∇*1‖ and the like on any terminal: what the
    stream's encoding (``PYTHONIOENCODING=ascii``, say) cannot encode is escaped."""
    for stream in (sys.stdout, sys.stderr):
        if hasattr(stream, "reconfigure"):
            stream.reconfigure(errors="backslashreplace")


INTERRUPTED = 130
"""The exit status after Ctrl-C (128 + SIGINT, as shells report it)."""


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``compatcloud`` console script: 0 when done, 2 for bad input
    (one line on stderr), :data:`INTERRUPTED` after Ctrl-C (one line; a local cluster
    is shut down first, :mod:`compatcloud.workflow.sweep`)."""
    _printable_streams()
    try:
        args = build_parser().parse_args(argv)
        try:
            _check_output_options(args)
            if args.command == "pack":
                return _pack(args)
            return _run(args) if args.command == "run" else _shortcut(args)
        except CompatCloudError as error:
            message = _in_flags(str(error)) if args.command in _SHORTCUTS else str(error)
            print(f"compatcloud: error: {message}", file=sys.stderr)
            return 2
    except KeyboardInterrupt:
        after_bar = "\n" if sys.stderr.isatty() else ""  # off the line of ^C and the bar
        print(f"{after_bar}compatcloud: interrupted", file=sys.stderr)
        return INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
