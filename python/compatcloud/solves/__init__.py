"""The solves: the nodal Laplacian and its stabilisations, the diffusion solves,
the factorisations and the registry of the linear solvers."""
