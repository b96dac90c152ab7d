"""Compiled twin of :meth:`firmware_sim.inprocess.InProcessVehicle.advance`'s substeps (numba; see
:mod:`rov_hil.jit`).

One tick of the simulated vehicle is ``n`` substeps of h seconds, each

    f ← lag(f, map(command))  (thruster lag),   τ_v = B f,   x ← RK4(x, t, h, τ_v)  (paper eq. 1)

with :func:`firmware_sim.thruster_kernels.lag_step` and :func:`firmware_sim.plant_kernels.rk4_step`,
the kernels the thrusters and the plant run alone: here the substeps of a tick take one call and
return one array (boxing an array back into Python costs as much as a small kernel's work).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from firmware_sim.plant_kernels import rk4_step
from firmware_sim.thruster_kernels import lag_step


@njit(cache=True, nogil=True)
def substeps(c, x, t, h, n, B, command, efficiency, fault_factor, force, k, pwm, table):
    """``n`` substeps from state ``x`` at t; row j is after substep j + 1:
    [thrust f (m), state x (12), ν̇ (6), τ_v = B f (6)] (m thrusters, ``c`` the plant's packed constants)."""
    m = force.shape[0]
    out = np.empty((n, m + 24))
    f = force
    for j in range(n):
        f = lag_step(command, efficiency, fault_factor, f, k, pwm, table)
        tau = np.dot(B, f)
        x, nu_dot = rk4_step(c, x, t, h, tau)
        t = t + h
        out[j, :m] = f
        out[j, m:m + 12] = x
        out[j, m + 12:m + 18] = nu_dot
        out[j, m + 18:] = tau
    return out
