"""Figures, written to files without a display (matplotlib's Agg backend)."""

from __future__ import annotations

import numpy as np

from .diffusion import fitted_order


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _label(run: dict) -> str:
    return f"adapted tol={run['tol']:g}" if run["method"] == "adapted" else run["method"]


def convergence_plot(study: dict, path: str) -> None:
    """Error and ‖∇*1‖ against h, log-log, one curve per method with its fitted slope."""
    plt = _pyplot()
    fig, (ax_err, ax_def) = plt.subplots(1, 2, figsize=(10, 4.2), constrained_layout=True)
    for method in study["orders"]:
        runs = [r for r in study["runs"] if _label(r) == method]
        h = np.array([r["h"] for r in runs])
        for ax, key, label in ((ax_err, "error", "error"), (ax_def, "defect_norm", "‖∇*1‖")):
            values = np.array([r[key] for r in runs])
            order = fitted_order(h, values)
            (line,) = ax.loglog(h, values, "o", label=f"{method}: ∝ h^{order:.2f}")
            fit = np.exp(np.polyval(np.polyfit(np.log(h), np.log(values), 1), np.log(h)))
            ax.loglog(h, fit, "-", color=line.get_color(), alpha=0.6)
            ax.set_xlabel("h")
            ax.set_ylabel(label)
    options = study.get("options", {})
    title = f"{options.get('gradient', 'r1')} gradient, {options.get('interior', 'halton')} cloud"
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
    markers = {"uncorrected": "s", "corrected": "D", "adapted": "o"}
    for label in dict.fromkeys(_label(r) for r in runs):
        mine = [r for r in runs if _label(r) == label]
        ax.loglog(
            [r["total_seconds"] for r in mine],
            [r["error"] for r in mine],
            markers.get(mine[0]["method"], "o"),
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
    ax.set_title("speed against accuracy (talk's diffusion case)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=120)
    plt.close(fig)
