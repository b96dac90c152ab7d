"""Compiled twins of :meth:`rov_hil.allocation.thruster_map.ThrusterMap.force_to_normalized` and
``normalized_to_force`` (numba; see :mod:`rov_hil.jit`): the same table interpolation (``np.interp``,
which numba implements after numpy's algorithm) and the same linear PWM encoding,

    normalized = clip((pwm − 1500) / 400, −1, 1),   pwm = 1500 + 400 · clip(normalized, −1, 1),

with zero force mapped to exactly neutral (the dead-band compensation of the module docstring).
"""

from __future__ import annotations

import numpy as np
from numba import njit

PWM_NEUTRAL_US = 1500.0
PWM_HALF_RANGE_US = 400.0


@njit(cache=True, nogil=True)
def _clip1(v):
    """v limited to [−1, 1], NaN and −0.0 kept (as np.minimum(np.maximum(v, −1), 1))."""
    if v != v:
        return v
    return -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)


@njit(cache=True, nogil=True)
def force_to_normalized(force, inv_f, inv_p):
    """Force [N] → normalized command −1..1 (dead-band compensated)."""
    p = np.interp(force, inv_f, inv_p)
    out = np.empty(force.shape[0])
    for i in range(force.shape[0]):
        pwm = PWM_NEUTRAL_US if force[i] == 0.0 else p[i]
        out[i] = _clip1((pwm - PWM_NEUTRAL_US) / PWM_HALF_RANGE_US)
    return out


@njit(cache=True, nogil=True)
def normalized_to_force(x, pwm, force):
    """Normalized command −1..1 → thrust [N] (linear interpolation in the table)."""
    p = np.empty(x.shape[0])
    for i in range(x.shape[0]):
        p[i] = PWM_NEUTRAL_US + PWM_HALF_RANGE_US * _clip1(x[i])
    return np.interp(p, pwm, force)
