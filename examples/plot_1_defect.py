"""
The defect ∇*1 on an irregular cloud, and adaptation
====================================================

On a Halton cloud the dual of the R1 gradient does not vanish on constants: ‖∇*1‖ grows
like 1/h. Moving the interior nodes along −γ V ∇*1 (:func:`compatcloud.adapt`) brings it
to O(1) without changing the operator.
"""

import matplotlib.pyplot as plt
import numpy as np

import compatcloud as cc

cloud = cc.unit_square(n=40, interior="halton")
ops = cc.operators(cloud, gradient="r1")
print(f"N = {cloud.n_nodes}, ‖∇*1‖ = {ops.defect_norm():.2f}")

# %%
# Adapt to ‖∇^{R1*}1‖ ≤ 1; the boundary nodes stay where they are.
result = cc.adapt(cloud, gradient="r1", tol=1.0, progress=False)
adapted = cc.operators(result.cloud, gradient="r1")
print(result)

# %%
# The nodes coloured by the length of ∇*_i 1, before and after (same colour scale).
fig, axes = plt.subplots(1, 2, figsize=(9, 4.4), constrained_layout=True)
before = np.linalg.norm(ops.defect(), axis=1)
after = np.linalg.norm(adapted.defect(), axis=1)
vmax = np.percentile(before[cloud.interior], 99)
for ax, c, values, title in [
    (axes[0], cloud, before, f"Halton: ‖∇*1‖ = {ops.defect_norm():.1f}"),
    (axes[1], result.cloud, after, f"adapted: ‖∇*1‖ = {adapted.defect_norm():.2f}"),
]:
    shown = ax.scatter(*c.points.T, c=values, s=6, vmin=0, vmax=vmax, cmap="viridis")
    ax.set_title(title)
    ax.set_aspect("equal")
    ax.set_axis_off()
fig.colorbar(shown, ax=axes, label="|∇*_i 1|", shrink=0.8)
plt.show()
