"""Thruster effectiveness matrix B: τ_v = B u (Hoang & Kreuzer eq. 3)."""

from __future__ import annotations

import numpy as np

from rov_hil.errors import ConfigError


def effectiveness_matrix(positions, axes) -> np.ndarray:
    """B (6×n) with column i = [e_i ; r_i × e_i] for thruster position r_i and unit axis e_i.

    Parameters
    ----------
    positions : (n, 3) array
        Thruster positions in the body frame [m].
    axes : (n, 3) array
        Direction of positive thrust (normalized here).
    """
    r = np.asarray(positions, dtype=float)
    e = np.asarray(axes, dtype=float)
    if r.ndim != 2 or r.shape[1] != 3 or r.shape != e.shape:
        raise ConfigError(f"thruster positions {r.shape} and axes {e.shape} must both be (n, 3)")
    e = e / np.linalg.norm(e, axis=1, keepdims=True)
    return np.vstack([e.T, np.cross(r, e).T])
