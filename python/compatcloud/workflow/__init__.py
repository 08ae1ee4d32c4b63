"""The orchestration layer: scene files, the plan of a scene and its runner, the studies,
the Dask sweeps, the command line, the plots, the packing job and the check of the
output paths.

Nothing here is imported by ``import compatcloud``; the numerics (clouds, operators,
diffusion, the corrections, adaptation, advection) do not depend on it. The names most
used from here are also reachable from the top level, loaded on first use:
``compatcloud.load_scene``, ``compatcloud.plan_scene``, ``compatcloud.run_plan``,
``compatcloud.Scene``, ``compatcloud.Plan`` and the module ``compatcloud.plots``.
"""
