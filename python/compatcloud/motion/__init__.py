"""Moving the nodes: the adaptation of a cloud (∇*1 driven to zero) and the
advection of a cloud with an ALE term."""
