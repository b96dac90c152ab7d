"""Compiled twin of :class:`firmware_sim.thrusters.ThrusterBank`'s per-step work (numba; see
:mod:`rov_hil.jit`): the command's sanitising (non-finite → neutral, clipped to −1..1) and one step
of the static map and the first-order lag,

    f_static = map(pwm(command)) · efficiency · fault factor,   f ← f + (f_static − f)(1 − e^(−h/T)),

the map being the table interpolation of :func:`rov_hil.allocation.thruster_map_kernels.normalized_to_force`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rov_hil.allocation.thruster_map_kernels import normalized_to_force


@njit(cache=True, nogil=True)
def sanitize(c):
    """Non-finite entries neutral, the others clipped to −1..1 (``ThrusterBank.set_command``)."""
    out = np.empty(c.shape[0])
    for i in range(c.shape[0]):
        v = c[i]
        out[i] = (-1.0 if v < -1.0 else (1.0 if v > 1.0 else v)) if math.isfinite(v) else 0.0
    return out


@njit(cache=True, nogil=True)
def lag_step(command, efficiency, fault_factor, force, k, pwm, table):
    """The thrust after one step: f + (f_static − f) k, k = 1 − e^(−h/T) (k = 1: no lag)."""
    target = normalized_to_force(command, pwm, table)
    out = np.empty(force.shape[0])
    for i in range(force.shape[0]):
        t = target[i] * efficiency[i] * fault_factor[i]
        out[i] = t if k == 1.0 else force[i] + (t - force[i]) * k
    return out
