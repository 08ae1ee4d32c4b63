"""
Your own points: an annulus from arrays
=======================================

Any nodes will do: give the positions, which of them are on the boundary and the
boundary facets (segments in 2D, triangles in 3D, in any orientation).
:func:`compatcloud.from_arrays` orients the facets outwards, computes the boundary
quadrature Γ from them (exact for linear fields) and checks that every interior node is
inside. Here: an annulus, its interior filled with random points, and the non-oscillating
solution u = e^{x+y} solved with the order-1 and the order-2 corrections.
"""

import matplotlib.pyplot as plt
import numpy as np

import compatcloud as cc

rng = np.random.default_rng(7)
dx = 0.04


def ring(radius):
    """Nodes evenly spaced on a circle, and the segments joining them."""
    count = int(np.ceil(2 * np.pi * radius / dx))
    angle = 2 * np.pi * np.arange(count) / count
    nodes = radius * np.column_stack([np.cos(angle), np.sin(angle)])
    return nodes, np.column_stack([np.arange(count), (np.arange(count) + 1) % count])


outer, outer_segments = ring(1.0)
inner, inner_segments = ring(0.4)
# random interior points, kept at least dx/2 away from both circles
candidates = rng.uniform(-1, 1, size=(4000, 2))
radius = np.linalg.norm(candidates, axis=1)
interior = candidates[(radius < 1.0 - dx / 2) & (radius > 0.4 + dx / 2)][:1500]

points = np.vstack([outer, inner, interior])
boundary = np.r_[np.ones(len(outer) + len(inner)), np.zeros(len(interior))]
facets = np.vstack([outer_segments, inner_segments + len(outer)])
cloud = cc.from_arrays(points, boundary, facets=facets, dx=dx, name="annulus")
print(cloud)
print(
    f"Σ Γ = {cloud.surface.sum(axis=0)} (closed), |Ω| = {cloud.measure:.4f} "
    f"(π(1 − 0.4²) = {np.pi * 0.84:.4f} for the circles)"
)

# %%
# The same problem with both corrections: u = e^{x+y}, s = −Δu = −2 e^{x+y}.
case = cc.solves.diffusion.expression_case("exp(x + y)")
ops = cc.operators(cloud, gradient="r1")
errors = {}
for label, corrected in [
    ("uncorrected", ops),
    ("order 1", cc.correct(ops)),
    ("order 2", cc.correct(ops, order=2)),
]:
    u = cc.solve_diffusion(corrected, source=case.source, dirichlet=case.exact)
    errors[label] = u - case.exact(cloud.points)
    rms = cc.interior_rms(errors[label], corrected.volumes, cloud.interior)
    print(f"{label:12s} error {rms:.2e}")

# %%
# The nodal errors of the two corrections.
fig, axes = plt.subplots(1, 2, figsize=(9, 4.4), constrained_layout=True)
for ax, label in zip(axes, ("order 1", "order 2")):
    shown = ax.scatter(*cloud.points.T, c=np.abs(errors[label]), s=5, cmap="magma")
    ax.set_title(f"|u − u_exact|, {label}")
    ax.set_aspect("equal")
    ax.set_axis_off()
    fig.colorbar(shown, ax=ax, shrink=0.8)
plt.show()
