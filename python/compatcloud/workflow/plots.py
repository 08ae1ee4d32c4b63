"""Figures, written to files without a display (matplotlib's Agg backend)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..geometry.cloud import Cloud
from ..motion.adapt import AdaptResult
from .study import above_floor, label_of, order_text, run_order

METHOD_MARKERS = {
    "uncorrected": "s",
    "corrected": "D",
    "corrected2": "^",
    "local1": "v",
    "local2": "P",
    "adapted": "o",
}
"""The matplotlib marker of each method in the trade-off figures."""


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def convergence_plot(study: dict, path: str) -> None:
    """Error and ‖∇*1‖ against h, log-log, one curve per method with its fitted slope."""
    plt = _pyplot()
    fig, (ax_err, ax_def) = plt.subplots(1, 2, figsize=(10, 4.2), constrained_layout=True)
    for method in study["orders"]:
        runs = [r for r in study["runs"] if label_of(r) == method]
        h = np.array([r["h"] for r in runs])
        for ax, key, label in ((ax_err, "error", "error"), (ax_def, "defect_norm", "‖∇*1‖")):
            values = np.array([r[key] for r in runs])
            order = run_order(runs, key)
            if not np.isfinite(order):  # rounding (a correction's ‖∇*1‖): no slope
                ax.loglog(h, values, "o", label=f"{method}: {order_text(order, runs, key)}")
                continue
            (line,) = ax.loglog(h, values, "o", label=f"{method}: ∝ h^{order:.2f}")
            kept = np.array(above_floor(runs, key))
            slope = np.polyfit(np.log(h[kept]), np.log(values[kept]), 1)
            ax.loglog(
                h[kept],
                np.exp(np.polyval(slope, np.log(h[kept]))),
                "-",
                color=line.get_color(),
                alpha=0.6,
            )
            ax.set_xlabel("h")
            ax.set_ylabel(label)
    options = study.get("options", {})
    domain = study["runs"][0].get("domain", "unit_square") if study["runs"] else "unit_square"
    title = f"{options.get('gradient', 'r1')} gradient, {options.get('interior', 'halton')} cloud"
    title = f"{domain}, {title}"
    ax_err.set_title(f"diffusion error ({title})")
    ax_def.set_title("compatibility defect")
    for ax in (ax_err, ax_def):
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def tradeoff_plot(study: dict, path: str) -> None:
    """Error against wall time, one marker per run (per method), the Pareto front drawn."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 5), constrained_layout=True)
    runs = study["runs"]
    for label in dict.fromkeys(label_of(r) for r in runs):
        mine = [r for r in runs if label_of(r) == label]
        ax.loglog(
            [r["total_seconds"] for r in mine],
            [r["error"] for r in mine],
            METHOD_MARKERS.get(mine[0]["method"], "o"),
            label=label,
            alpha=0.85,
        )
    front = [runs[i] for i in study["front"]]
    ax.loglog(
        [r["total_seconds"] for r in front],
        [r["error"] for r in front],
        "k-",
        lw=2,
        alpha=0.5,
        label="Pareto front",
    )
    for r in front:
        ax.annotate(
            f"n={r['n']}",
            (r["total_seconds"], r["error"]),
            fontsize=7,
            xytext=(3, 3),
            textcoords="offset points",
        )
    ax.set_xlabel("wall time per run [s]")
    ax.set_ylabel("diffusion error (interior RMS)")
    case = f"{runs[0].get('domain', 'unit_square')}, u = {runs[0].get('case', '')}"
    ax.set_title(f"speed against accuracy ({case})")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def advect_plot(study: dict, path: str) -> None:
    """‖∇*1‖ and ‖c‖ at t_end against γ, one curve per h (γ = 0 as dashed levels)."""
    plt = _pyplot()
    fig, (ax_d, ax_c) = plt.subplots(1, 2, figsize=(10, 4.2), constrained_layout=True)
    fixed = [r for r in study["runs"] if r["gamma_rule"] is None]
    for n in sorted({r["n"] for r in fixed}):
        mine = sorted((r for r in fixed if r["n"] == n), key=lambda r: r["gamma"])
        positive = [r for r in mine if r["gamma"] > 0]
        label = f"h = {mine[0]['h']:.3g}"
        (line,) = ax_d.loglog(
            [r["gamma"] for r in positive], [r["defect_norm"] for r in positive], "o-", label=label
        )
        ax_c.loglog(
            [r["gamma"] for r in positive],
            [r["c_norm"] for r in positive],
            "o-",
            color=line.get_color(),
            label=label,
        )
        for r in mine:
            if r["gamma"] == 0:
                ax_d.axhline(r["defect_norm"], color=line.get_color(), ls="--", alpha=0.5)
    fit = study["fit"]
    ax_d.set_title(f"‖∇*1‖ ∝ h^{fit['defect']['a']:.2f} γ^{fit['defect']['b']:.2f} (dashed: γ = 0)")
    ax_c.set_title(f"‖c‖ ∝ h^{fit['c']['a']:.2f} γ^{fit['c']['b']:.2f}")
    for ax, label in ((ax_d, "‖∇*1‖ at t_end"), (ax_c, "‖c‖ at t_end")):
        ax.set_xlabel("γ")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def advect_clouds_plot(clouds: dict, path: str, residual: str = "sph") -> None:
    """The final clouds side by side, each node coloured by |∇*_i 1| (log scale)."""
    defect_clouds_plot(clouds, path, gradient=residual)


def defect_clouds_plot(
    clouds: Mapping[str, Cloud], path: str, gradient: str = "r1", **options
) -> None:
    """Clouds side by side (one panel per entry, titled by its key), each node coloured
    by |∇*_i 1| of ``gradient`` on one shared log colour scale; 3D clouds as 3D scatter.

    ``options`` (kernel, hfac, volumes) go to :func:`compatcloud.defect`.
    """
    from matplotlib.colors import LogNorm

    from ..operators.nodal import defect

    plt = _pyplot()
    three_d = any(c.dim == 3 for c in clouds.values())
    fig, axes = plt.subplots(
        1,
        len(clouds),
        figsize=(5 * len(clouds), 4.6),
        constrained_layout=True,
        squeeze=False,
        subplot_kw={"projection": "3d"} if three_d else None,
    )
    values = {k: np.linalg.norm(defect(c, gradient, **options), axis=1) for k, c in clouds.items()}
    low = max(min(v[c.interior].min() for v, c in zip(values.values(), clouds.values())), 1e-3)
    high = max(max(v.max() for v in values.values()), 2 * low)
    for ax, (label, cloud) in zip(axes[0], clouds.items()):
        art = ax.scatter(
            *cloud.points.T,
            c=np.maximum(values[label], low),
            s=3 if cloud.dim == 2 else 2,
            cmap="viridis",
            norm=LogNorm(low, high),
        )
        ax.set_aspect("equal")
        ax.set_title(f"{cloud.name}, {label}", fontsize=9)
    fig.colorbar(art, ax=axes[0].tolist(), label=f"|∇*_i 1| ({gradient})")
    fig.savefig(path, dpi=120)
    plt.close(fig)


def adaptation_plot(
    before: Cloud, result: AdaptResult, path: str, gradient: str = "r1", **options
) -> None:
    """The cloud before and after :func:`compatcloud.adapt`, side by side, coloured by
    |∇*_i 1| of ``gradient`` (the one the adaptation drove to zero; same options)."""
    defect_clouds_plot(
        {
            f"before: ‖∇*1‖ = {result.initial_norm:.3g}": before,
            f"after {result.iterations} iterations: ‖∇*1‖ = {result.defect_norm:.3g}": (
                result.cloud
            ),
        },
        path,
        gradient=gradient,
        **options,
    )


def adapt_history_plot(
    results: AdaptResult | Mapping[str, AdaptResult], path: str, tol: float | None = None
) -> None:
    """‖∇*1‖ and the step dt against the iteration of one adaptation or several (a
    mapping label -> AdaptResult, e.g. one per method); rejected steps marked ×,
    ``tol`` as a dashed line."""
    if not isinstance(results, Mapping):
        results = {"adapt": results}
    plt = _pyplot()
    fig, (ax_norm, ax_dt) = plt.subplots(1, 2, figsize=(10, 4.2), constrained_layout=True)
    for label, result in results.items():
        steps = [h for h in result.history if h["dt"] > 0]  # not the duplicate separation
        iterations = np.array([0] + [h["iteration"] for h in steps])
        norms = np.array([result.initial_norm] + [h["defect_norm"] for h in steps])
        rejected = np.array([False] + [not h["accepted"] for h in steps])
        (line,) = ax_norm.semilogy(
            iterations, norms, "-", label=f"{label} ({result.reason}, {result.seconds:.2g} s)"
        )
        ax_norm.semilogy(iterations[rejected], norms[rejected], "x", color=line.get_color())
        ax_dt.semilogy(iterations[1:], [h["dt"] for h in steps], "-", color=line.get_color())
    if tol is not None:
        ax_norm.axhline(tol, color="k", ls="--", alpha=0.6, label=f"tol = {tol:g}")
    ax_norm.set_ylabel("‖∇*1‖")
    ax_dt.set_ylabel("step dt")
    ax_norm.set_title("compatibility defect during the adaptation (× rejected)")
    ax_dt.set_title("step")
    for ax in (ax_norm, ax_dt):
        ax.set_xlabel("iteration")
        ax.grid(True, which="both", alpha=0.3)
    ax_norm.legend(fontsize=8)
    fig.savefig(path, dpi=120)
    plt.close(fig)
