"""Compiled twin of :meth:`rov_hil.control.asmc.ASMC.update` (numba; see :mod:`rov_hil.jit`).

One control step in the body frame: e, ė, s of eq. 10 and Jᵀτ_cont of eq. 15 as
:class:`~rov_hil.control.body_form.SlidingTerms` computes them, the feedback of eq. 19-20 with the
sat of eq. 17, τ_v = Jᵀτ (eq. 7), and the bounded adaptation of eq. 21 as
:func:`~rov_hil.control.asmc.adaptation_rate` gives it, integrated and projected onto [0, ρ_max].
Every sum is taken in the order the readable code takes it.

With Λ_I ≠ 0 the surface is the integral one, s = ė + Λe + Λ_I ξ, and ξ = ∫e dt is integrated
and bounded as :func:`~rov_hil.control.asmc.integrate_error` does it.

Constants are packed in two arrays: the nominal model ``c`` (:func:`pack_model`) and the gains
``g`` (:func:`pack_gains`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rov_hil.kinematics import COS_THETA_MIN

# offsets in the packed model: M (36, rows), ½(M + Mᵀ) (36, rows), D_lin (6), D_quad (6), W − B, moments (3)
_M, _MS, _DL, _DQ, _WB = 0, 36, 72, 78, 84
# offsets in the packed gains: Λ, K_pd, W_r, sat slope (6 each), ρ_max, c⁻¹, ρ̂_initial (3 each), then
# dead zone, leakage, adaptation sign, freeze when saturated, damping on the reference velocity, then
# Λ_I and the bound on |ξ| (6 each)
_LAM, _KPD, _WR, _SAT, _RMAX, _CINV, _RHO0, _SCAL, _INT, _XIL = 0, 6, 12, 18, 24, 27, 30, 33, 38, 44

_PI = math.pi
_TWO_PI = 2.0 * math.pi
_TWO_OVER_PI = 2.0 / math.pi


def pack_model(nom) -> np.ndarray:
    """The nominal terms (``NominalTerms``) as 88 floats (offsets above)."""
    return np.array([*np.ravel(nom.M), *np.ravel(nom.Msym), *nom.d_lin, *nom.d_quad, nom.wb, nom.mx, nom.my, nom.mz],
                    dtype=float)


def pack_gains(gains) -> np.ndarray:
    """The ASMC gains (``ASMCGains``) as 50 floats (offsets above)."""
    return np.array([*gains.lam.tolist(), *gains.k_pd.tolist(), *gains.axis_scale.tolist(), *gains.sat_slope.tolist(),
                     *gains.rho_max.tolist(), *gains.adapt_rate_gain, *gains.rho_initial_floats, gains.dead_zone,
                     gains.leakage, gains.adaptation_sign, 1.0 if gains.freeze_when_saturated else 0.0,
                     1.0 if gains.damp_reference else 0.0, *gains.integral.tolist(), *gains.xi_limit], dtype=float)


@njit(cache=True, nogil=True)
def _wrap(a):
    """(−π, π] on a float (rov_hil.kinematics.wrap)."""
    w = np.fmod(a + _PI, _TWO_PI)  # C fmod, as math.fmod (exact: no rounding to differ)
    if w <= 0.0:
        w += _TWO_PI
    return w - _PI


@njit(cache=True, nogil=True)
def _norm(v):
    """‖v‖ summed from 0 as Python's sum does (body_form.norm)."""
    acc = 0.0
    for x in v:
        acc += x * x
    return math.sqrt(acc)


@njit(cache=True, nogil=True)
def asmc_step(c, g, eta, nu, ref_eta, ref_eta_dot, ref_eta_ddot, rho, xi, dt, saturated):
    """(ok, τ_v, s, ρ̂ after dt, ξ after dt); ok False at the Euler-angle singularity (nothing else
    computed, ξ returned as given)."""
    tau_v, s, rho_new, xi_new = np.zeros(6), np.zeros(6), np.zeros(3), xi.copy()
    phi, theta, psi = eta[3], eta[4], eta[5]
    u, v, w, p, q, r = nu[0], nu[1], nu[2], nu[3], nu[4], nu[5]
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    if abs(cth) < COS_THETA_MIN:
        return False, tau_v, s, rho_new, xi_new
    tth = sth / cth
    # R = R_zyx(φ, θ, ψ) and T_Θ (Fossen 2021 eq. 2.18, 2.28)
    R00, R01, R02 = cpsi * cth, -spsi * cphi + cpsi * sth * sphi, spsi * sphi + cpsi * cphi * sth
    R10, R11, R12 = spsi * cth, cpsi * cphi + sphi * sth * spsi, -cpsi * sphi + sth * spsi * cphi
    R20, R21, R22 = -sth, cth * sphi, cth * cphi
    T01, T02 = sphi * tth, cphi * tth
    T11, T12 = cphi, -sphi
    T21, T22 = sphi / cth, cphi / cth
    # η̇ = J ν
    ed = np.empty(6)
    ed[0] = R00 * u + R01 * v + R02 * w
    ed[1] = R10 * u + R11 * v + R12 * w
    ed[2] = R20 * u + R21 * v + R22 * w
    ed[3] = p + T01 * q + T02 * r
    ed[4] = T11 * q + T12 * r
    ed[5] = T21 * q + T22 * r
    e, e_dot, erd, erdd = np.empty(6), np.empty(6), np.empty(6), np.empty(6)
    for i in range(6):
        e[i] = eta[i] - ref_eta[i]
    for i in range(3, 6):
        e[i] = _wrap(e[i])
    for i in range(6):
        e_dot[i] = ed[i] - ref_eta_dot[i]
        s[i] = e_dot[i] + g[_LAM + i] * e[i]  # s = ė + Λe (eq. 10)
        erd[i] = ref_eta_dot[i] - g[_LAM + i] * e[i]  # η̇_r = η̇_d − Λe
        erdd[i] = ref_eta_ddot[i] - g[_LAM + i] * e_dot[i]  # η̈_r = η̈_d − Λė
        lam_i = g[_INT + i]
        if lam_i != 0.0:  # the integral surface: s += Λ_I ξ, η̇_r −= Λ_I ξ, η̈_r −= Λ_I e
            ix = lam_i * xi[i]
            s[i] = s[i] + ix
            erd[i] = erd[i] - ix
            erdd[i] = erdd[i] - lam_i * e[i]
    # ν_r = J⁻¹ η̇_r = [Rᵀ η̇_r,1 ; T⁻¹ η̇_r,2]
    a0, a1, a2, b0, b1, b2 = erd[0], erd[1], erd[2], erd[3], erd[4], erd[5]
    n10 = R00 * a0 + R10 * a1 + R20 * a2
    n11 = R01 * a0 + R11 * a1 + R21 * a2
    n12 = R02 * a0 + R12 * a1 + R22 * a2
    n20, n21, n22 = b0 - sth * b2, cphi * b1 + cth * sphi * b2, -sphi * b1 + cth * cphi * b2
    # J̇ ν_r = [R (ω × ν_r,1) ; Ṫ ν_r,2] with Ṫ along the Euler rates (φ̇, θ̇) = (ed[3], ed[4])
    wx = q * n12 - r * n11
    wy = r * n10 - p * n12
    wz = p * n11 - q * n10
    phd, thd = ed[3], ed[4]
    sec2 = 1.0 / (cth * cth)
    t01 = cphi * tth * phd + sphi * sec2 * thd
    t02 = -sphi * tth * phd + cphi * sec2 * thd
    t11, t12 = -sphi * phd, -cphi * phd
    t21 = cphi / cth * phd + sphi * sth * sec2 * thd
    t22 = -sphi / cth * phd + cphi * sth * sec2 * thd
    c0 = erdd[0] - (R00 * wx + R01 * wy + R02 * wz)  # a_r = J⁻¹ (η̈_r − J̇ ν_r)
    c1 = erdd[1] - (R10 * wx + R11 * wy + R12 * wz)
    c2 = erdd[2] - (R20 * wx + R21 * wy + R22 * wz)
    d0 = erdd[3] - (t01 * n21 + t02 * n22)
    d1 = erdd[4] - (t11 * n21 + t12 * n22)
    d2 = erdd[5] - (t21 * n21 + t22 * n22)
    ar = np.empty(6)
    ar[0] = R00 * c0 + R10 * c1 + R20 * c2
    ar[1] = R01 * c0 + R11 * c1 + R21 * c2
    ar[2] = R02 * c0 + R12 * c1 + R22 * c2
    ar[3] = d0 - sth * d2
    ar[4] = cphi * d1 + cth * sphi * d2
    ar[5] = -sphi * d1 + cth * cphi * d2
    # C(ν) ν_r by m2c: a = ½(M + Mᵀ) ν;  C ν_r = [−a1 × ν_r2 ; −a1 × ν_r1 − a2 × ν_r2]
    A = np.empty(6)
    for i in range(6):
        k = _MS + 6 * i
        A[i] = c[k] * u + c[k + 1] * v + c[k + 2] * w + c[k + 3] * p + c[k + 4] * q + c[k + 5] * r
    a1x, a1y, a1z, a2x, a2y, a2z = A[0], A[1], A[2], A[3], A[4], A[5]
    ru, rv, rw, rp, rq, rr = n10, n11, n12, n20, n21, n22
    Cn = np.empty(6)
    Cn[0] = -(a1y * rr - a1z * rq)
    Cn[1] = -(a1z * rp - a1x * rr)
    Cn[2] = -(a1x * rq - a1y * rp)
    Cn[3] = -(a1y * rw - a1z * rv) - (a2y * rr - a2z * rq)
    Cn[4] = -(a1z * ru - a1x * rw) - (a2z * rp - a2x * rr)
    Cn[5] = -(a1x * rv - a1y * ru) - (a2x * rq - a2y * rp)
    wb, mx, my, mz = c[_WB], c[_WB + 1], c[_WB + 2], c[_WB + 3]
    gv = np.empty(6)
    gv[0], gv[1], gv[2] = wb * sth, -wb * cth * sphi, -wb * cth * cphi
    gv[3] = -my * cth * cphi + mz * cth * sphi
    gv[4] = mz * sth + mx * cth * cphi
    gv[5] = -mx * cth * sphi - my * sth
    damp_reference = g[_SCAL + 4] != 0.0
    nu_r = (n10, n11, n12, n20, n21, n22)  # ν_r, for the damping on the reference velocity
    tau_cont = np.empty(6)  # Jᵀ τ_cont = M a_r + C(ν) ν_r + D(ν) ν (or D(ν) ν_r) + g(η)   (eq. 15)
    for i in range(6):
        k = _M + 6 * i
        Ma = c[k] * ar[0] + c[k + 1] * ar[1] + c[k + 2] * ar[2] + c[k + 3] * ar[3] + c[k + 4] * ar[4] + c[k + 5] * ar[5]
        Dn = (c[_DL + i] + c[_DQ + i] * abs(nu[i])) * (nu_r[i] if damp_reference else nu[i])
        tau_cont[i] = Ma + Cn[i] + Dn + gv[i]
    # the law of eq. 18-20
    e_norm, ed_norm, s_norm = _norm(e), _norm(e_dot), _norm(s)
    kr = rho[0] + rho[1] * e_norm + rho[2] * ed_norm
    fb = np.empty(6)  # earth-frame feedback −K_pd s − (ρ̂·φ) W_r sat(s)
    for i in range(6):
        si = s[i]
        fb[i] = -g[_KPD + i] * si - kr * g[_WR + i] * _TWO_OVER_PI * math.atan(g[_SAT + i] * si)
    f0, f1, f2, h0, h1, h2 = fb[0], fb[1], fb[2], fb[3], fb[4], fb[5]  # τ_v = Jᵀ(τ_cont + fb)
    tau_v[0] = tau_cont[0] + (R00 * f0 + R10 * f1 + R20 * f2)
    tau_v[1] = tau_cont[1] + (R01 * f0 + R11 * f1 + R21 * f2)
    tau_v[2] = tau_cont[2] + (R02 * f0 + R12 * f1 + R22 * f2)
    tau_v[3] = tau_cont[3] + h0
    tau_v[4] = tau_cont[4] + (T01 * h0 + T11 * h1 + T21 * h2)
    tau_v[5] = tau_cont[5] + (T02 * h0 + T12 * h1 + T22 * h2)
    # dρ̂_i/dt = ±c_i⁻¹ ‖s‖ φ_i with dead zone, leakage, anti-windup (asmc.adaptation_rate)
    dead_zone, leakage, sign, freeze = g[_SCAL], g[_SCAL + 1], g[_SCAL + 2], g[_SCAL + 3]
    rate = np.zeros(3)
    if not s_norm < dead_zone:
        sg = sign * s_norm
        rate[0] = sg * 1.0 * g[_CINV]
        rate[1] = sg * e_norm * g[_CINV + 1]
        rate[2] = sg * ed_norm * g[_CINV + 2]
    for i in range(3):
        ri = rate[i]
        if leakage > 0.0:  # σ-modification
            ri = ri - leakage * (rho[i] - g[_RHO0 + i])
        if saturated and freeze != 0.0 and 0.0 < ri:  # min(r, 0): never grow while saturated
            ri = 0.0
        x = rho[i] + dt * ri  # then the projection min(max(x, 0), ρ_max), as Python's min and max
        if 0.0 > x:
            x = 0.0
        if g[_RMAX + i] < x:
            x = g[_RMAX + i]
        rho_new[i] = x
    # ξ ← clamp(ξ + dt e, ±limit) where Λ_I ≠ 0, frozen while saturated (asmc.integrate_error)
    if not (saturated and freeze != 0.0):
        for i in range(6):
            if g[_INT + i] != 0.0:
                y = xi[i] + dt * e[i]
                if math.isfinite(y):  # an infinite or NaN error keeps ξ
                    lim = g[_XIL + i]
                    if -lim > y:  # then min(max(y, −lim), lim), as Python's min and max
                        y = -lim
                    if lim < y:
                        y = lim
                    xi_new[i] = y
    return True, tau_v, s, rho_new, xi_new
