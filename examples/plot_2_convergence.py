"""
Solving −Δu = s: uncorrected, corrected, adapted
================================================

The diffusion problem of the talk, u = sin(2πx) sin(4πy) on the unit square, solved
with R1 in nodal integration (:func:`compatcloud.solve_diffusion`) on Halton clouds:
as it is, after the order-1 least-norm correction (:func:`compatcloud.correct`), and on
the cloud adapted to ‖∇*1‖ ≤ 1 with the pair stabilisation.
"""

import matplotlib.pyplot as plt
import numpy as np

import compatcloud as cc

case = cc.talk_case()
ns = (20, 28, 40, 56)


def error(ops):
    """Volume-weighted RMS error over the interior nodes of the solve (with K + αH, the
    α the operators carry: 1 on an adapted cloud, 0 otherwise)."""
    u = cc.solve_diffusion(ops, source=case.source, dirichlet=case.exact)
    points = ops.cloud.points
    return cc.interior_rms(u - case.exact(points), ops.volumes, ops.cloud.interior)


h, errors = [], {"uncorrected": [], "corrected": [], "adapted": []}
for n in ns:
    cloud = cc.unit_square(n=n, interior="halton")
    ops = cc.operators(cloud, gradient="r1")
    h.append(ops.h)
    errors["uncorrected"].append(error(ops))
    errors["corrected"].append(error(cc.correct(ops)))
    adapted = cc.adapt(cloud, gradient="r1", tol=1.0, progress=False).cloud
    errors["adapted"].append(error(cc.operators(adapted, gradient="r1")))

# %%
# The fitted orders p of error ∝ h^p.
for method, values in errors.items():
    order = cc.fitted_order(h, values)
    print(f"{method:12s} error {values[-1]:.2e} at n = {ns[-1]}, order {order:.2f}")

fig, ax = plt.subplots(figsize=(5.5, 4.2), constrained_layout=True)
for method, values in errors.items():
    ax.loglog(h, values, "o-", label=f"{method} (h^{cc.fitted_order(h, values):.2f})")
ax.loglog(h, 0.5 * errors["corrected"][0] * (np.array(h) / h[0]) ** 2, "k:", label="h²")
ax.set_xlabel("h")
ax.set_ylabel("error (interior RMS)")
ax.legend()
plt.show()
