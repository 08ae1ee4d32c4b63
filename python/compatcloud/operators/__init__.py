"""The nodal operators: kernels, neighbour lists, the operators of a gradient family
on a cloud (volumes, node matrices, A, the dual, the defect) and the norms."""
