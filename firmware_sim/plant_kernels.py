"""Compiled twin of :meth:`firmware_sim.plant.TruthPlant.step` (numba; see :mod:`rov_hil.jit`).

One RK4 step of the truth plant (paper eq. 1; Butcher's classical tableau)

    M ν̇ + C(ν) ν + D(ν) ν + g(η) + d(t) = τ_v,    η̇ = J(η) ν

with the right-hand side of :meth:`TruthPlant._rhs` written out as there, the same operations in
the same order. The constants come packed in one array (:func:`pack`), so a call unboxes three
arrays; it returns the new state and ν̇ at the end of the step (the IMU's specific force needs it).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# layout of the packed constants
_DIAG, _DINV, _DL, _DQ, _W, _D0, _D1, _OM, _PH, _MS, _MI, _FLAG = 0, 6, 12, 18, 24, 28, 34, 40, 46, 52, 88, 124
SIZE = 125


def pack(Ms, Minv, diag, diag_inv, dl, dq, wb, mx, my, mz, d0, d1, om, ph) -> np.ndarray:
    """The plant's constants in the kernel's layout: diagonal M and its inverse (zeros when M is not
    diagonal), D_lin, D_quad, W − B and the moments of g(η), d(t)'s d0, d1, Ω, φ0, ½(M + Mᵀ), M⁻¹, and
    a flag (1: diagonal M)."""
    c = np.zeros(SIZE)
    is_diag = diag is not None
    c[_DIAG:_DIAG + 6] = diag if is_diag else 0.0
    c[_DINV:_DINV + 6] = diag_inv if is_diag else 0.0
    c[_DL:_DL + 6], c[_DQ:_DQ + 6] = dl, dq
    c[_W:_W + 4] = (wb, mx, my, mz)
    c[_D0:_D0 + 6], c[_D1:_D1 + 6], c[_OM:_OM + 6], c[_PH:_PH + 6] = d0, d1, om, ph
    c[_MS:_MS + 36] = np.asarray(Ms, dtype=float).ravel()
    c[_MI:_MI + 36] = np.asarray(Minv, dtype=float).ravel()
    c[_FLAG] = 1.0 if is_diag else 0.0
    return c


@njit(cache=True, nogil=True)
def _dist(c, t, out):
    """d(t) = d0 + d1 sin(Ω t + φ0) into ``out``."""
    for i in range(6):
        out[i] = c[_D0 + i] + c[_D1 + i] * math.sin(c[_OM + i] * t + c[_PH + i])


@njit(cache=True, nogil=True)
def _rhs(c, x, tau, e, out):
    """ẋ = [J(η)ν, M⁻¹(τ_v − C(ν)ν − D(ν)ν − g(η) − d)] into ``out`` (TruthPlant._rhs)."""
    phi, theta, psi = x[3], x[4], x[5]
    u, v, w, p, q, r = x[6], x[7], x[8], x[9], x[10], x[11]
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    wb, mx, my, mz = c[_W], c[_W + 1], c[_W + 2], c[_W + 3]
    # η̇ = J(η) ν (Fossen 2021 eq. 2.40)
    out[0] = cpsi * cth * u + (-spsi * cphi + cpsi * sth * sphi) * v + (spsi * sphi + cpsi * cphi * sth) * w
    out[1] = spsi * cth * u + (cpsi * cphi + sphi * sth * spsi) * v + (-cpsi * sphi + sth * spsi * cphi) * w
    out[2] = -sth * u + cth * sphi * v + cth * cphi * w
    tth = sth / cth
    out[3] = p + sphi * tth * q + cphi * tth * r
    out[4] = cphi * q - sphi * r
    out[5] = (sphi * q + cphi * r) / cth
    # C(ν)ν by m2c: a = M ν; Cν = [−a1 × ν2 ; −a1 × ν1 − a2 × ν2]
    diag = c[_FLAG] != 0.0
    if diag:
        a1x, a1y, a1z = c[_DIAG] * u, c[_DIAG + 1] * v, c[_DIAG + 2] * w
        a2x, a2y, a2z = c[_DIAG + 3] * p, c[_DIAG + 4] * q, c[_DIAG + 5] * r
    else:
        a = np.empty(6)
        for i in range(6):
            k = _MS + 6 * i
            a[i] = c[k] * u + c[k + 1] * v + c[k + 2] * w + c[k + 3] * p + c[k + 4] * q + c[k + 5] * r
        a1x, a1y, a1z, a2x, a2y, a2z = a[0], a[1], a[2], a[3], a[4], a[5]
    # g(η) (Fossen 2021 eq. 4.6), D(ν)ν, d: the net force per axis
    cc = cth * cphi
    cs = cth * sphi
    f = np.empty(6)
    f[0] = tau[0] + (a1y * r - a1z * q) - (c[_DL] + c[_DQ] * abs(u)) * u - wb * sth - e[0]
    f[1] = tau[1] + (a1z * p - a1x * r) - (c[_DL + 1] + c[_DQ + 1] * abs(v)) * v + wb * cs - e[1]
    f[2] = tau[2] + (a1x * q - a1y * p) - (c[_DL + 2] + c[_DQ + 2] * abs(w)) * w + wb * cc - e[2]
    f[3] = (tau[3] + (a1y * w - a1z * v) + (a2y * r - a2z * q) - (c[_DL + 3] + c[_DQ + 3] * abs(p)) * p
            - (-my * cc + mz * cs) - e[3])
    f[4] = (tau[4] + (a1z * u - a1x * w) + (a2z * p - a2x * r) - (c[_DL + 4] + c[_DQ + 4] * abs(q)) * q
            - (mz * sth + mx * cc) - e[4])
    f[5] = (tau[5] + (a1x * v - a1y * u) + (a2x * q - a2y * p) - (c[_DL + 5] + c[_DQ + 5] * abs(r)) * r
            - (-mx * cs - my * sth) - e[5])
    if diag:
        for i in range(6):
            out[6 + i] = c[_DINV + i] * f[i]
    else:
        for i in range(6):
            k = _MI + 6 * i
            out[6 + i] = (c[k] * f[0] + c[k + 1] * f[1] + c[k + 2] * f[2] + c[k + 3] * f[3] + c[k + 4] * f[4]
                          + c[k + 5] * f[5])


@njit(cache=True, nogil=True)
def rk4_step(c, x, t, h, tau):
    """x(t + h) by RK4 with τ_v held, and ν̇ at the end (TruthPlant.step and .nu_dot)."""
    hh = 0.5 * h
    d0, dm, de = np.empty(6), np.empty(6), np.empty(6)
    _dist(c, t, d0)
    _dist(c, t + hh, dm)
    _dist(c, t + h, de)
    k1, k2, k3, k4, xs = np.empty(12), np.empty(12), np.empty(12), np.empty(12), np.empty(12)
    _rhs(c, x, tau, d0, k1)
    for i in range(12):
        xs[i] = x[i] + hh * k1[i]
    _rhs(c, xs, tau, dm, k2)
    for i in range(12):
        xs[i] = x[i] + hh * k2[i]
    _rhs(c, xs, tau, dm, k3)
    for i in range(12):
        xs[i] = x[i] + h * k3[i]
    _rhs(c, xs, tau, de, k4)
    h6 = h / 6.0
    x_new = np.empty(12)
    for i in range(12):
        x_new[i] = x[i] + h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])
    _rhs(c, x_new, tau, de, k1)  # ν̇ at the end, with d(t + h)
    return x_new, k1[6:].copy()
