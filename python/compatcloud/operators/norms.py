"""The volume-weighted RMS over interior nodes, the one norm of the project (theory §4, §5)."""

from __future__ import annotations

import numpy as np

from ..errors import InputError

__all__ = ["interior_rms"]


def interior_rms(values, volumes, interior) -> float:
    """sqrt(Σ_{i∉∂C} V_i |v_i|² / Σ_{i∉∂C} V_i) for a scalar (N,) or vector (N, d) field.

    Units: those of the field. InputError when no node is interior (the norm of an
    empty set is not a number).
    """
    values = np.asarray(values, dtype=np.float64)
    volumes = np.asarray(volumes, dtype=np.float64)
    interior = np.asarray(interior, dtype=bool)
    squared = values**2 if values.ndim == 1 else np.einsum("ij,ij->i", values, values)
    if not interior.any():
        raise InputError(
            "the cloud has no interior node: the interior norm is undefined", argument="interior"
        )
    weights = volumes[interior]
    return float(np.sqrt((weights * squared[interior]).sum() / weights.sum()))
