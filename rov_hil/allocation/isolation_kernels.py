"""Compiled twin of the per-tick part of :meth:`rov_hil.allocation.isolation.ThrusterIsolation.update`
(numba; see :mod:`rov_hil.jit`).

One tick of the reversed-thruster check up to its running sums (eq. R1 and R2 of
:mod:`rov_hil.allocation.isolation`): the thrusters' lag on the commanded thrust, the three
first-order filters F[u], F[ν], F[B u − C(ν)ν − D(ν)ν − g(η)] (C by m2c, Fossen 2021 eq. 3.46; D
eq. 6.43; g eq. 4.6, as :func:`~rov_hil.allocation.isolation.model_forces`), F[ν̇] = (ν − F[ν]) / T_f,
the filtered residual r_f = M F[ν̇] − F[h], and the sums ← λ·sums + dt·(1, u_f, r_f,
u_f ∘ Bᵀ W r_f, u_f u_fᵀ). The solve of eq. R3 and the decision stay in Python (every ``solve_s``).

The filter states are packed in one array: [u_lag (n), u_f (n), ν_f (6), h_f (6)].
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


def pack_nominal(nom) -> np.ndarray:
    """The nominal terms (``NominalTerms``) as 52 floats: ½(M + Mᵀ) by rows, D_lin, D_quad, W − B, moments."""
    return np.array([*np.ravel(nom.Msym), *nom.d_lin, *nom.d_quad, nom.wb, nom.mx, nom.my, nom.mz], dtype=float)


@njit(cache=True, nogil=True)
def _known(c, B, eta, nu, u, out):
    """B u − C(ν)ν − D(ν)ν − g(η) into out (isolation ``_known``)."""
    phi, theta = eta[3], eta[4]
    uu, v, w, p, q, r = nu[0], nu[1], nu[2], nu[3], nu[4], nu[5]
    cphi, sphi, cth, sth = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
    a = np.empty(6)
    for i in range(6):
        k = 6 * i
        a[i] = c[k] * uu + c[k + 1] * v + c[k + 2] * w + c[k + 3] * p + c[k + 4] * q + c[k + 5] * r
    a1x, a1y, a1z, a2x, a2y, a2z = a[0], a[1], a[2], a[3], a[4], a[5]
    Cn = np.empty(6)  # m2c: C ν = [−a1 × ν2 ; −a1 × ν1 − a2 × ν2], a = M ν
    Cn[0], Cn[1], Cn[2] = a1z * q - a1y * r, a1x * r - a1z * p, a1y * p - a1x * q
    Cn[3] = a1z * v - a1y * w + a2z * q - a2y * r
    Cn[4] = a1x * w - a1z * uu + a2x * r - a2z * p
    Cn[5] = a1y * uu - a1x * v + a2y * p - a2x * q
    wb, mx, my, mz = c[48], c[49], c[50], c[51]
    g = np.empty(6)
    g[0], g[1], g[2] = wb * sth, -wb * cth * sphi, -wb * cth * cphi
    g[3] = -my * cth * cphi + mz * cth * sphi
    g[4] = mz * sth + mx * cth * cphi
    g[5] = -mx * cth * sphi - my * sth
    n = B.shape[1]
    for i in range(6):
        bu = 0.0
        for j in range(n):
            bu += B[i, j] * u[j]
        x = nu[i]
        out[i] = bu - (Cn[i] + (c[36 + i] + c[42 + i] * abs(x)) * x + g[i])


@njit(cache=True, nogil=True)
def iso_tick(c, B, M, BtW, sums, filt, started, eta, nu, u, dt, a_lag, a, filter_s, lam):
    """One tick of eq. R1–R2 (module docstring); ``filt`` and ``sums`` are updated in place."""
    n = B.shape[1]
    iu, jf, jn, jh = 0, n, 2 * n, 2 * n + 6
    if not started:  # the filters start where the vehicle is, not at zero
        for i in range(n):
            filt[iu + i] = u[i]
            filt[jf + i] = u[i]
        for i in range(6):
            filt[jn + i] = nu[i]
        _known(c, B, eta, nu, u, filt[jh:jh + 6])
    for i in range(n):
        x = filt[iu + i]
        filt[iu + i] = x + a_lag * (u[i] - x)
    for i in range(n):  # F[u]
        x = filt[jf + i]
        filt[jf + i] = x + a * (filt[iu + i] - x)
    for i in range(6):  # F[ν]
        x = filt[jn + i]
        filt[jn + i] = x + a * (nu[i] - x)
    h = np.empty(6)
    _known(c, B, eta, nu, filt[iu:iu + n], h)
    for i in range(6):  # F[B u − C ν − D ν − g]
        x = filt[jh + i]
        filt[jh + i] = x + a * (h[i] - x)
    dn = np.empty(6)
    for i in range(6):  # F[ν̇] = (ν − F[ν]) / T_f
        dn[i] = (nu[i] - filt[jn + i]) / filter_s
    r_f = np.empty(6)
    for i in range(6):  # r_f = M F[ν̇] − F[h]
        s = 0.0
        for j in range(6):
            s += M[i, j] * dn[j]
        r_f[i] = s - filt[jh + i]
    # eq. R2: each sum ← λ sum + dt (new term); z = (1, u_f, r_f, u_f ∘ Bᵀ W r_f, u_f u_fᵀ)
    sums[0] = sums[0] * lam + dt * 1.0
    for i in range(n):
        sums[1 + i] = sums[1 + i] * lam + dt * filt[jf + i]
    for i in range(6):
        sums[1 + n + i] = sums[1 + n + i] * lam + dt * r_f[i]
    for i in range(n):
        s = 0.0
        for j in range(6):
            s += BtW[i, j] * r_f[j]
        sums[7 + n + i] = sums[7 + n + i] * lam + dt * (filt[jf + i] * s)
    k = 7 + 2 * n
    for i in range(n):
        for j in range(n):
            sums[k] = sums[k] * lam + dt * (filt[jf + i] * filt[jf + j])
            k += 1


@njit(cache=True, nogil=True)
def iso_decide(G, sums, BtW, prior, in_use, below_s, period, reversed_below, confirm_s):
    """δ̂ of eq. R3 from the sums (:func:`~rov_hil.allocation.isolation.solve_gains`) and the decision
    of ``update``: the thruster in use with the lowest δ̂, the confirmation times and the thruster
    confirmed reversed. Returns (δ̂, below_s, lowest in use or −1, confirmed or −1)."""
    n = G.shape[0]
    s = sums[0]
    ubar, rbar, q = sums[1:1 + n], sums[1 + n:7 + n], sums[7 + n:7 + 2 * n]
    P = sums[7 + 2 * n:].reshape(n, n)
    S = np.empty((n, n))
    for i in range(n):  # the Schur complement of w: regressors centred
        for j in range(n):
            S[i, j] = (P[i, j] - (ubar[i] * ubar[j]) / s) * G[i, j]
        S[i, i] += prior
    rhs = np.empty(n)
    for i in range(n):
        br = 0.0
        for k in range(6):
            br += BtW[i, k] * rbar[k]
        rhs[i] = q[i] - ubar[i] * br / s
    gains = np.linalg.solve(S, rhs)
    lowest = -1
    for i in range(n):
        if in_use[i] and (lowest < 0 or gains[i] < gains[lowest]):
            lowest = i
    below = np.empty(n)
    for i in range(n):
        below[i] = below_s[i] + period if (gains[i] < reversed_below and in_use[i]) else 0.0
    confirmed = -1
    for i in range(n):
        if below[i] >= confirm_s - 1e-12 and (confirmed < 0 or gains[i] < gains[confirmed]):
            confirmed = i
    return gains, below, lowest, confirmed
