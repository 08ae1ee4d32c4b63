"""
Advection with the ALE term γ∇*1
================================

Halton clouds advected in the Taylor–Green field v = (sin πx cos πy, −cos πx sin πy)
(:func:`compatcloud.advect`). Pure advection (γ = 0) lets the defect grow and empties
the corners; the ALE term dx_i/dt = v(x_i) − γ ∇^{SPH*}_i 1 keeps ‖∇*1‖ bounded while
moving the nodes by O(γ).
"""

import matplotlib.pyplot as plt

import compatcloud as cc

cloud = cc.unit_square(n=30, interior="halton")
runs = {
    "γ = 0": cc.advect(cloud, cc.taylor_green, t_end=1.0, gamma=0.0, progress=False),
    "γ = 0.1√h": cc.advect(
        cloud, cc.taylor_green, t_end=1.0, gamma=cc.ScaledGamma(0.1), progress=False
    ),
}
for label, run in runs.items():
    print(
        f"{label:10s} ‖∇*1‖ {run.defect_norms[0]:.2f} → {run.defect_norms[-1]:.2f}, "
        f"dt = {run.dt:.2e}"
    )

# %%
# ‖∇^{SPH*}1‖ over time, and the final clouds.
fig, axes = plt.subplots(1, 3, figsize=(12, 3.8), constrained_layout=True)
for label, run in runs.items():
    axes[0].plot(run.times, run.defect_norms, label=label)
axes[0].set_xlabel("t")
axes[0].set_ylabel("‖∇*1‖")
axes[0].legend()
for ax, (label, run) in zip(axes[1:], runs.items()):
    ax.plot(*run.cloud.points[run.cloud.interior].T, ".", ms=2)
    ax.set_title(f"t = 1, {label}")
    ax.set_aspect("equal")
    ax.set_axis_off()
plt.show()
