"""The corrections of a gradient: the global least-norm corrections of order 1 and
2, and the local ones (no global system)."""
