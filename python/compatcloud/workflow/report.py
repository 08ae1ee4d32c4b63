"""What a study prints and writes: its tables (diffusion and trade-off runs, the
trade-off verdict, advection, adaptation and correction) and its JSON-ready form."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .study import label_of, order_text
from .sweep import describe_failures


def format_table(study: dict) -> str:
    """The study as a fixed-width text table, one line per run, then the fitted orders."""
    first = study["runs"][0] if study["runs"] else {}
    title = f"{first.get('domain', 'unit_square')}: −Δu = s with u = {first.get('case', '')}"
    header = (
        f"{'method':<18} {'n':>5} {'N':>8} {'h':>9} {'‖∇*1‖ before':>13} {'after':>9} "
        f"{'error':>10} {'seconds':>8} {'peak MB':>8}"
    )
    lines = [title, header, "-" * len(header)]
    for r in study["runs"]:
        peak = r.get("peak_memory_bytes")
        # "after" is what the method made of ‖∇*1‖; the uncorrected operators keep theirs
        after = "–" if r["method"] == "uncorrected" else f"{r['defect_norm']:.2e}"
        lines.append(
            f"{label_of(r):<18} {r['n']:>5d} {r['N']:>8d} {r['h']:>9.3e} "
            f"{r.get('defect_before', r['defect_norm']):>13.3f} {after:>9} "
            f"{r['error']:>10.3e} {r['total_seconds']:>8.2f} "
            f"{'—' if peak is None else f'{peak / 1e6:.0f}':>8}"
        )
    for label, order in study["orders"].items():
        mine = [r for r in study["runs"] if label in (label_of(r), r["method"])]
        defect = study.get("defect_orders", {}).get(label)
        tail = "" if defect is None else f", ‖∇*1‖ {order_text(defect, mine, 'defect_norm')}"
        lines.append(f"fitted order ({label}): error {order_text(order, mine, 'error')}{tail}")
    return "\n".join(lines + describe_failures(study.get("failures", [])))


def format_verdict(study: dict) -> str:
    """The trade-off verdict: the fastest way to each target error."""
    lines = ["fastest way to reach a given error:"]
    for answer in study["verdict"]:
        if answer["label"] is None:
            lines.append(f"  error ≤ {answer['target']:g}: not reached by any run")
        else:
            lines.append(
                f"  error ≤ {answer['target']:g}: {answer['label']} at n = {answer['n']} "
                f"({answer['seconds']:.2f} s, error {answer['error']:.2e})"
            )
    return "\n".join(lines)


def as_json_ready(value):
    """Converts NumPy scalars and tuples inside ``value`` to plain Python for json."""
    if isinstance(value, dict):
        return {str(k): as_json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [as_json_ready(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return as_json_ready(dataclasses.asdict(value))
    return value


def format_advect(study: dict) -> str:
    """The advection study as a table, then the fitted exponents."""
    header = (
        f"{'n':>5} {'N':>7} {'h':>9} {'γ':>10} {'‖∇*1‖':>9} {'‖c‖':>10} {'steps':>7} {'seconds':>8}"
    )
    diffusion = any("diffusion_error" in r for r in study["runs"])
    if diffusion:
        header += f" {'R1 error':>10}"
    lines = [header, "-" * len(header)]
    for r in study["runs"]:
        line = (
            f"{r['n']:>5d} {r['N']:>7d} {r['h']:>9.3e} {r['gamma']:>10.3e} "
            f"{r['defect_norm']:>9.3f} {r['c_norm']:>10.3e} {r['steps']:>7d} "
            f"{r['seconds']:>8.2f}"
        )
        if diffusion:
            line += f" {r['diffusion_error']:>10.3e}"
        lines.append(line)
    f = study["fit"]
    lines.append(
        f"fit ‖∇*1‖ ∝ h^{f['defect']['a']:.2f} γ^{f['defect']['b']:.2f}   (talk: h^0.35 γ^-0.65)"
    )
    lines.append(f"fit ‖c‖    ∝ h^{f['c']['a']:.2f} γ^{f['c']['b']:.2f}   (talk: h^0.35 γ^0.35)")
    fixed = [r for r in study["runs"] if r.get("gamma_rule") is None]
    pure = [r for r in fixed if r["gamma"] == 0.0]
    lines.append(f"γ = 0: ‖∇*1‖ {order_text(study['pure']['defect_order'], pure, 'defect_norm')}")
    for c, s in study["scaled"].items():
        mine = [r for r in study["runs"] if r.get("gamma_rule") and f"{r['gamma_rule'][0]:g}" == c]
        lines.append(
            f"γ = {c}·√h: ‖∇*1‖ spread {s['defect_spread']:.2f}× over the n "
            f"({order_text(s['defect_order'], mine, 'defect_norm')}), "
            f"‖c‖ {order_text(s['c_order'], mine, 'c_norm')}"
        )
    for label, order in study.get("diffusion_orders", {}).items():
        fitted = (
            f"error ∝ h^{order:.2f}"
            if math.isfinite(order)
            else "no order (fewer than two runs with an error: see diffusion_failure)"
        )
        lines.append(f"diffusion on the advected cloud ({label}): {fitted}")
    return "\n".join(lines + describe_failures(study.get("failures", [])))


def format_defects(study: dict) -> str:
    """An adaptation or correction study as a table: ‖∇*1‖ before and after, per n."""
    adaptation = "iterations" in study["runs"][0]
    extra = f"{'iterations':>10} {'reason':>11}" if adaptation else f"{'residual':>10}"
    header = f"{'n':>5} {'N':>8} {'h':>9} {'‖∇*1‖ before':>13} {'after':>10} {extra} {'seconds':>8}"
    lines = [header, "-" * len(header)]
    for r in study["runs"]:
        tail = (
            f"{r['iterations']:>10d} {r['reason']:>11}" if adaptation else f"{r['residual']:>10.2e}"
        )
        lines.append(
            f"{r['n']:>5d} {r['N']:>8d} {r['h']:>9.3e} {r['defect_before']:>13.3f} "
            f"{r['defect_norm']:>10.3e} {tail} {r['total_seconds']:>8.2f}"
        )
    orders, runs = study["defect_orders"], study["runs"]
    before = order_text(orders["before"], runs, "defect_before")
    after = order_text(orders["after"], runs, "defect_norm")
    lines.append(f"fitted ‖∇*1‖: {before} before, {after} after")
    return "\n".join(lines + describe_failures(study.get("failures", [])))
