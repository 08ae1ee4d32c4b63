"""The speed/accuracy trade at scale: static solves up to N ≈ 10⁶ and k steps of a moving
cloud, for every method.

(a) Static: one run of ``compatcloud.workflow.study.diffusion_run`` (the unit square, the talk's
    case, R1, Wendland C2, h = 1.3 dx, Shepard volumes, Halton interior, the default
    solver) per method, adaptation tolerance and n, each in a fresh interpreter so that
    its peak resident set is its own: seconds per stage, peak memory per stage, error.
(b) Moving: a cloud that moves must have its correction redone every step, while an
    adapted cloud keeps ‖∇*1‖ bounded by the ALE term γ∇*1 of its motion (no global
    system). At each n the benchmark adapts a cloud to the smallest tolerance, measures
    one advection step of it with the ALE term (``compatcloud.motion.advect``, Taylor–Green,
    RK2, the R1 residual, γ = 0.1·√h, over ``--steps`` steps; ‖∇*1‖ at the start and
    the end tells whether the term keeps the adapted quality) and composes, from the
    measured stages, the cost of k steps with one solve each:

    - uncorrected: k · (operators + solve);
    - corrected, corrected2, local1, local2: k · (operators + correction + solve);
    - adapted: adaptation + k · (ALE step + operators + solve).

    and the same without the solve (an explicit step: the operators only, e.g. for the
    gradients of the dynamics). It prints the k beyond which adapted costs less than
    each correction, and for a few target errors the fastest method for one static
    solve and for k = 10, 100, 1000 steps of each kind.

Run (after ``pip install .``; about 75 minutes and 16 GB at peak at the defaults):
    python benchmarks/bench_tradeoff.py [--n 100,200,400,700,1000] [--json FILE]
        [--plot FILE] [--tolerances 3,1] [--corrected2-max 200] [--timeout 2400]
        [--methods uncorrected,corrected,corrected2,local1,local2,adapted]
    python benchmarks/bench_tradeoff.py --from-json FILE [--plot FILE]   # report again
    python benchmarks/bench_tradeoff.py --methods local1,local2 --merge FILE --json FILE
``--merge`` reruns the static runs of ``--methods`` only and keeps the other runs and
the ALE steps of the saved run FILE (each run records its date). A run that takes
longer than ``--timeout`` seconds is reported as such.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os

from timing import in_fresh_process
from tqdm.auto import tqdm

from compatcloud.workflow.plots import METHOD_MARKERS
from compatcloud.workflow.study import label_of as label

STATIC = r"""
import json, sys
from compatcloud.workflow.report import as_json_ready
from compatcloud.workflow.study import diffusion_run
job = json.loads(sys.argv[1])
print(json.dumps(as_json_ready(diffusion_run(**job))))
"""

MOVING = r"""
import json, sys
import compatcloud as cc
from compatcloud.motion.advect import ScaledGamma, taylor_green
n, steps, tol = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
cloud = cc.adapt(cc.unit_square(n=n, interior="halton"), gradient="r1", tol=tol,
                 progress=False).cloud
cfl = 0.25
result = cc.advect(cloud, taylor_green, t_end=steps * cfl * cloud.dx, cfl=cfl,
                   gamma=ScaledGamma(0.1, 0.5), residual="r1", samples=2, progress=False)
print(json.dumps({"n": n, "N": cloud.n_nodes, "tol": tol, "steps": result.steps, "dt": result.dt,
                  "gamma": result.gamma, "seconds": result.seconds,
                  "step_seconds": result.seconds / result.steps,
                  "defect_start": float(result.defect_norms[0]),
                  "defect_end": float(result.defect_norms[-1])}))
"""

K_STEPS = (1, 10, 100, 1000)


METHODS = ("uncorrected", "corrected", "corrected2", "local1", "local2", "adapted")


def static_jobs(ns, tolerances, corrected2_max, methods=METHODS) -> list[dict]:
    """The static runs of ``methods``, smallest n first."""
    jobs = []
    for n in ns:
        for method in methods:
            if method == "adapted":
                jobs += [{"n": n, "method": method, "tol": tol} for tol in tolerances]
            elif method != "corrected2" or n <= corrected2_max:
                jobs.append({"n": n, "method": method})
    return jobs


CORRECTIONS = ("corrected", "corrected2", "local1", "local2")
"""The methods whose correction is redone at every step of a moving cloud."""

STEP_KINDS = ("solve", "explicit")
"""A moving cloud's step: with one diffusion solve (an implicit step), or without (an
explicit step that needs the operators only, e.g. gradients for the dynamics)."""


def per_step_seconds(run: dict, ale_step: float | None, kind: str = "solve") -> float | None:
    """One step of a moving cloud: the run's stages that must be redone (the solve only
    for kind "solve"), and for an adapted run the ALE step that keeps it adapted."""
    s = run["seconds"]
    rebuilt = s["neighbours"] + s["defect"] + s["operators"]
    if kind == "solve":
        rebuilt += s["solve"]
    if run["method"] == "adapted":
        return None if ale_step is None else rebuilt + ale_step
    return rebuilt + s.get("correction", 0.0)


def setup_seconds(run: dict) -> float:
    """What is paid once: the cloud, and the adaptation of an adapted run."""
    return run["seconds"]["cloud"] + run["seconds"].get("adaptation", 0.0)


def k_step_seconds(run: dict, ale_step: float | None, k: int, kind: str = "solve"):
    step = per_step_seconds(run, ale_step, kind)
    return None if step is None else setup_seconds(run) + k * step


def crossover(adapted: dict, corrected: dict, ale_step, kind: str = "solve"):
    """The k from which ``adapted`` costs less than ``corrected`` over k steps (0: from
    the first; None: never)."""
    a_step = per_step_seconds(adapted, ale_step, kind)
    c_step = per_step_seconds(corrected, None, kind)
    if a_step is None:
        return None
    a_setup, c_setup = setup_seconds(adapted), setup_seconds(corrected)
    if a_step >= c_step:
        return 0.0 if a_setup <= c_setup and a_step == c_step else None
    return max((a_setup - c_setup) / (c_step - a_step), 0.0)


def _step_of(moving: dict, n) -> float | None:
    entry = moving.get(n) or moving.get(str(n)) or {}
    return entry.get("step_seconds")


def fastest(runs: list[dict], moving: dict, target: float, k: int | None, kind: str = "solve"):
    """The run reaching ``target`` at the least cost (one static run: k None)."""
    best = None
    for run in runs:
        if run["error"] > target:
            continue
        cost = (
            run["total_seconds"]
            if k is None
            else k_step_seconds(run, _step_of(moving, run["n"]), k, kind)
        )
        if cost is not None and (best is None or cost < best[1]):
            best = (run, cost)
    return best


def print_static(runs: list[dict], failures: list[dict]) -> None:
    print(
        f"{'method':<16} {'n':>5} {'N':>8} {'error':>9} {'adapt/corr':>10} {'solve':>7} "
        f"{'rest':>6} {'total':>7} {'peak GB':>8}"
    )
    for r in runs:
        s = r["seconds"]
        middle = s.get("adaptation", s.get("correction", 0.0))
        rest = r["total_seconds"] - middle - s["solve"]
        peak = r["peak_memory_bytes"]
        print(
            f"{label(r):<16} {r['n']:>5} {r['N']:>8} {r['error']:>9.2e} {middle:>10.1f} "
            f"{s['solve']:>7.1f} {rest:>6.1f} {r['total_seconds']:>7.1f} "
            f"{'—' if peak is None else f'{peak / 1e9:.2f}':>8}"
        )
    for f in failures:
        print(f"{label(f):<16} {f['n']:>5}  {f['failed']}")


def print_moving(runs: list[dict], moving: dict) -> list[dict]:
    """Per n: the ALE step, each method's seconds per step of each kind and the k beyond
    which each adapted run costs less than each correction over k steps."""
    print("\nmoving cloud: seconds per step (with one solve | explicit, operators only), and")
    print("the k beyond which adapted (tol) costs less than the correction over k steps")
    rows = []
    for n, m in moving.items():
        if "failed" in m:
            print(f"n={n}: ALE step {m['failed']}")
            continue
        print(
            f"n={n} N={m['N']}, adapted to {m['tol']:g}: ALE step {m['step_seconds'] * 1e3:.1f} ms "
            f"(dt {m['dt']:.2e}, ‖∇*1‖ {m['defect_start']:.2f} → {m['defect_end']:.2f} "
            f"over {m['steps']} steps)"
        )
        mine = [r for r in runs if r["n"] == int(n)]
        for r in mine:
            steps = {kind: per_step_seconds(r, m["step_seconds"], kind) for kind in STEP_KINDS}
            line = f"  {label(r):<16} {steps['solve']:8.2f} | {steps['explicit']:8.3f} s/step"
            entry = {
                "n": int(n),
                "label": label(r),
                "error": r["error"],
                **{f"{kind}_step": steps[kind] for kind in STEP_KINDS},
            }
            if r["method"] == "adapted":
                for c in (c for c in mine if c["method"] in CORRECTIONS):
                    for kind in STEP_KINDS:
                        k = crossover(r, c, m["step_seconds"], kind)
                        entry[f"crossover_{c['method']}_{kind}"] = k
                    ks = [entry[f"crossover_{c['method']}_{kind}"] for kind in STEP_KINDS]
                    text = " | ".join("never" if k is None else f"k > {k:.1f}" for k in ks)
                    line += f"; beats {c['method']}: {text}"
            print(line)
            rows.append(entry)
    return rows


def print_verdict(runs: list[dict], moving: dict) -> list[dict]:
    verdicts = []
    targets = sorted({10.0**e for e in range(-8, 1)}, reverse=True)
    for kind in STEP_KINDS:
        what = "with one solve each" if kind == "solve" else "explicit (operators only)"
        print(f"\nfastest to each target error: one static solve, and k steps {what}")
        for target in targets:
            line, entry = [f"error ≤ {target:g}:"], {"target": target, "steps": kind}
            for k in (None, *K_STEPS[1:]):
                best = fastest(runs, moving, target, k, kind)
                key = "static" if k is None else f"k={k}"
                if best is None:
                    line.append(f"{key} none;")
                    entry[key] = None
                    continue
                run, cost = best
                line.append(f"{key} {label(run)} n={run['n']} ({cost:.3g} s);")
                entry[key] = {"label": label(run), "n": run["n"], "seconds": cost}
            print(" ".join(line))
            verdicts.append(entry)
    return verdicts


def plot(runs: list[dict], moving: dict, path: str) -> None:
    """Left: error against the seconds of one static run; middle and right: the seconds
    of k steps of a moving cloud (with one solve each; explicit) at the largest n every
    method reached, against k."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(16, 4.8), constrained_layout=True)
    left = axes[0]
    names = list(dict.fromkeys(label(r) for r in runs))
    colour = {name: f"C{k}" for k, name in enumerate(names)}
    for name in names:
        mine = [r for r in runs if label(r) == name]
        left.loglog(
            [r["total_seconds"] for r in mine],
            [r["error"] for r in mine],
            METHOD_MARKERS[mine[0]["method"]] + "-",
            color=colour[name],
            label=name,
            alpha=0.85,
        )
        for r in mine[-1:]:
            left.annotate(f"N={r['N']:,}", (r["total_seconds"], r["error"]), fontsize=7)
    left.set_xlabel("wall time of one static run [s]")
    left.set_ylabel("diffusion error (interior RMS)")
    left.set_title("one static solve")
    left.grid(True, which="both", alpha=0.3)
    left.legend(fontsize=8)
    ks = [1, 2, 5, 10, 20, 50, 100, 200, 500, 1000]
    measured = [int(n) for n, m in moving.items() if "failed" not in m]
    n = max(measured, default=None)
    for axis, kind in zip(axes[1:], STEP_KINDS):
        if n is None:
            continue
        for r in (r for r in runs if r["n"] == n):
            costs = [k_step_seconds(r, _step_of(moving, n), k, kind) for k in ks]
            style = METHOD_MARKERS[r["method"]] + "-"
            axis.loglog(
                ks,
                costs,
                style,
                color=colour[label(r)],
                label=f"{label(r)}, error {r['error']:.1e}",
            )
        what = "one solve per step" if kind == "solve" else "explicit steps (no solve)"
        axis.set_title(f"k steps of a moving cloud, N = {_n_nodes(runs, n):,}\n{what}")
        axis.set_xlabel("time steps k")
        axis.set_ylabel("wall time [s]")
        axis.grid(True, which="both", alpha=0.3)
        axis.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _n_nodes(runs: list[dict], n: int) -> int:
    return next(r["N"] for r in runs if r["n"] == n)


def report(data: dict, plot_path: str | None) -> dict:
    """Prints the tables of a run (fresh or read back) and draws its figure."""
    print_static(data["runs"], data["failures"])
    data["per_step"] = print_moving(data["runs"], data["moving"])
    data["verdict"] = print_verdict(data["runs"], data["moving"])
    if plot_path:
        plot(data["runs"], data["moving"], plot_path)
    return data


def load(path: str) -> dict:
    """A saved run (its --json), the ALE steps keyed by n."""
    with open(path) as saved:
        data = json.load(saved)
    data["moving"] = {int(n): m for n, m in data["moving"].items()}
    return data


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", default="100,200,400,700,1000", help="comma-separated n (N ≈ n²)")
    parser.add_argument("--tolerances", default="3,1", help="adaptation targets ‖∇*1‖")
    parser.add_argument("--corrected2-max", type=int, default=200, help="largest n of corrected2")
    parser.add_argument("--steps", type=int, default=20, help="ALE steps measured per n")
    parser.add_argument("--timeout", type=float, default=2400.0, help="seconds per run")
    parser.add_argument("--json", help="write the runs and the verdict here")
    parser.add_argument("--plot", help="write the figure here (PNG)")
    parser.add_argument("--from-json", help="report a saved run (its --json) without running")
    parser.add_argument("--methods", default=",".join(METHODS), help="the static runs' methods")
    parser.add_argument("--merge", help="keep the other methods' runs and the ALE steps of FILE")
    args = parser.parse_args()
    methods = args.methods.split(",")
    unknown = sorted(set(methods) - set(METHODS))
    if unknown:
        parser.error(f"--methods: unknown {', '.join(unknown)} (known: {', '.join(METHODS)})")
    if args.from_json:
        data = load(args.from_json)
    else:
        today = str(datetime.date.today())
        print(f"# bench_tradeoff {today}  cpus={os.cpu_count()}")
        ns = [int(v) for v in args.n.split(",")]
        tolerances = [float(v) for v in args.tolerances.split(",")]
        jobs = static_jobs(ns, tolerances, args.corrected2_max, methods)
        runs, failures, moving = [], [], {}
        for job in tqdm(jobs, desc="static runs", unit="run"):
            record = in_fresh_process(STATIC, [json.dumps(job)], args.timeout)
            (failures if "failed" in record else runs).append({**job, **record, "date": today})
        if args.merge:
            saved = load(args.merge)
            kept = [r for r in saved["runs"] if r["method"] not in methods]
            runs = sorted(kept + runs, key=lambda r: (r["n"], METHODS.index(r["method"])))
            failures += [f for f in saved["failures"] if f["method"] not in methods]
            moving = saved["moving"]
        else:
            for n in tqdm(ns, desc="ALE steps", unit="n"):
                arguments = [str(n), str(args.steps), str(min(tolerances))]
                moving[n] = {**in_fresh_process(MOVING, arguments, args.timeout), "date": today}
        data = {"runs": runs, "failures": failures, "moving": moving, "options": vars(args)}
    data = report(data, args.plot)
    if args.json:
        with open(args.json, "w") as out:
            json.dump(data, out, indent=1)


if __name__ == "__main__":
    main()
