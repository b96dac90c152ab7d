"""Compiled twin of the EKF's prediction and pose update (numba; see :mod:`rov_hil.jit`).

:func:`ekf_predict` is :meth:`rov_hil.estimation.backends.EkfCore.predict`: the linearisation of
:func:`rov_hil.estimation.process.transition_and_rate` (F = I + A Δt from the structural non-zeros
of A, Q_d = G Q_c Gᵀ Δt in the closed form of ``_noise_from``), the mean by one midpoint step of the
strapdown model (:func:`~rov_hil.estimation.process.integrate`, ẋ of
:func:`~rov_hil.estimation.process.state_derivative`) and the covariance P = F P Fᵀ + Q. :func:`ekf_update_pose` is ``EkfCore.update_pose``: S = P_ηη + R
= L Lᵀ, [V | w] = L⁻¹ [P_η· | y], d² = wᵀw, x⁺ = x + Vᵀw, P⁺ = P − VᵀV. The same formulas in the
same order, on arrays instead of Python floats.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rov_hil.kinematics import COS_THETA_MIN

N = 15


@njit(cache=True, nogil=True)
def _derivative(x, p, q, r, f0, f1, f2, g, out):
    """ẋ of state_derivative (p, Θ, v) for corrected ω = (p, q, r) and f into out[:9]; False at θ = ±90°."""
    phi, theta, psi = x[3], x[4], x[5]
    u, v, w = x[6], x[7], x[8]
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    if abs(ct) < COS_THETA_MIN:
        return False
    cp, sp = math.cos(psi), math.sin(psi)
    out[0] = cp * ct * u + (-sp * cf + cp * st * sf) * v + (sp * sf + cp * cf * st) * w
    out[1] = sp * ct * u + (cp * cf + sf * st * sp) * v + (-cp * sf + st * sp * cf) * w
    out[2] = -st * u + ct * sf * v + ct * cf * w
    a = sf * q + cf * r
    out[3] = p + st / ct * a
    out[4] = cf * q - sf * r
    out[5] = a / ct
    out[6] = f0 - (q * w - r * v) - g * st
    out[7] = f1 - (r * u - p * w) + g * ct * sf
    out[8] = f2 - (p * v - q * u) + g * ct * cf
    return True


@njit(cache=True, nogil=True)
def ekf_predict(x, P, gyro, accel, dt, g, noise):
    """x = f(x, u), P = F P Fᵀ + Q over dt (module docstring).

    ``noise`` = [σ_g, σ_a, σ_bg, σ_ba] (ProcessNoise). Returns (x, P, status, cos θ): status 0 done,
    1 the start and 2 the midpoint at the Euler-angle singularity (x and P then unchanged).
    """
    phi, theta, psi = x[3], x[4], x[5]
    u, v, w = x[6], x[7], x[8]
    p, q, r = gyro[0] - x[9], gyro[1] - x[10], gyro[2] - x[11]
    f0, f1, f2 = accel[0] - x[12], accel[1] - x[13], accel[2] - x[14]
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    if abs(ct) < COS_THETA_MIN:
        return x, P, 1, ct
    cp, sp = math.cos(psi), math.sin(psi)
    tt = st / ct
    r00, r01, r02 = cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st
    r10, r11, r12 = sp * ct, cp * cf + sf * st * sp, -cp * sf + st * sp * cf
    r20, r21, r22 = -st, ct * sf, ct * cf
    dphi0, dphi1, dphi2 = -r01 * w + r02 * v, -r11 * w + r12 * v, -r21 * w + r22 * v
    wx2 = sf * v + cf * w
    s0, s2 = wx2, -u
    ry0, ry2 = ct * s0 + st * s2, -st * s0 + ct * s2
    dth0, dth1, dth2 = cp * ry0, sp * ry0, ry2
    rv0 = r00 * u + r01 * v + r02 * w
    rv1 = r10 * u + r11 * v + r12 * w
    a = sf * q + cf * r
    b = cf * q - sf * r
    ic = 1.0 / ct
    t00, t01, t02 = 1.0, sf * tt, cf * tt
    t10, t11, t12 = 0.0, cf, -sf
    t20, t21, t22 = 0.0, sf * ic, cf * ic
    # F = I + A Δt (A's structural non-zeros as in process._jacobian_values)
    F = np.zeros((N, N))
    F[0, 3], F[0, 4], F[0, 5], F[0, 6], F[0, 7], F[0, 8] = dphi0, dth0, -rv1, r00, r01, r02
    F[1, 3], F[1, 4], F[1, 5], F[1, 6], F[1, 7], F[1, 8] = dphi1, dth1, rv0, r10, r11, r12
    F[2, 3], F[2, 4], F[2, 5], F[2, 6], F[2, 7], F[2, 8] = dphi2, dth2, 0.0, r20, r21, r22
    F[3, 3], F[3, 4] = tt * b, a * ic * ic
    F[4, 3], F[4, 4] = -a, 0.0
    F[5, 3], F[5, 4] = b * ic, a * st * ic * ic
    F[3, 9], F[3, 10], F[3, 11] = -1.0, -t01, -t02
    F[4, 9], F[4, 10], F[4, 11] = -t10, -t11, -t12
    F[5, 9], F[5, 10], F[5, 11] = -t20, -t21, -t22
    F[6, 3], F[6, 4] = 0.0, -g * ct
    F[7, 3], F[7, 4] = g * ct * cf, -g * st * sf
    F[8, 3], F[8, 4] = -g * ct * sf, -g * st * cf
    F[6, 6], F[6, 7], F[6, 8], F[6, 9], F[6, 10], F[6, 11] = 0.0, r, -q, 0.0, w, -v  # −S(ω) | −S(v)
    F[7, 6], F[7, 7], F[7, 8], F[7, 9], F[7, 10], F[7, 11] = -r, 0.0, p, -w, 0.0, u
    F[8, 6], F[8, 7], F[8, 8], F[8, 9], F[8, 10], F[8, 11] = q, -p, 0.0, v, -u, 0.0
    F[6, 12], F[7, 13], F[8, 14] = -1.0, -1.0, -1.0
    for i in range(N):
        for j in range(N):
            F[i, j] *= dt
        F[i, i] += 1.0
    # Q_d = G Q_c Gᵀ Δt in closed form (process._noise_from)
    qg, qa = noise[0] ** 2 * dt, noise[1] ** 2 * dt
    a00, a01 = t00 * t00 + t01 * t01 + t02 * t02, t00 * t10 + t01 * t11 + t02 * t12
    a02 = t00 * t20 + t01 * t21 + t02 * t22
    a11, a12 = t10 * t10 + t11 * t11 + t12 * t12, t10 * t20 + t11 * t21 + t12 * t22
    a22 = t20 * t20 + t21 * t21 + t22 * t22
    b00, b01, b02 = -t01 * w + t02 * v, t00 * w - t02 * u, -t00 * v + t01 * u
    b10, b11, b12 = -t11 * w + t12 * v, t10 * w - t12 * u, -t10 * v + t11 * u
    b20, b21, b22 = -t21 * w + t22 * v, t20 * w - t22 * u, -t20 * v + t21 * u
    n2 = u * u + v * v + w * w
    c00, c11, c22 = qg * (n2 - u * u) + qa, qg * (n2 - v * v) + qa, qg * (n2 - w * w) + qa
    c01, c02, c12 = -qg * u * v, -qg * u * w, -qg * v * w
    bg, ba = noise[2] ** 2 * dt, noise[3] ** 2 * dt
    Q = np.zeros((N, N))
    Q[3, 3], Q[3, 4], Q[3, 5] = qg * a00, qg * a01, qg * a02
    Q[4, 3], Q[4, 4], Q[4, 5] = qg * a01, qg * a11, qg * a12
    Q[5, 3], Q[5, 4], Q[5, 5] = qg * a02, qg * a12, qg * a22
    Q[3, 6], Q[3, 7], Q[3, 8] = qg * b00, qg * b01, qg * b02
    Q[4, 6], Q[4, 7], Q[4, 8] = qg * b10, qg * b11, qg * b12
    Q[5, 6], Q[5, 7], Q[5, 8] = qg * b20, qg * b21, qg * b22
    Q[6, 3], Q[6, 4], Q[6, 5] = qg * b00, qg * b10, qg * b20
    Q[7, 3], Q[7, 4], Q[7, 5] = qg * b01, qg * b11, qg * b21
    Q[8, 3], Q[8, 4], Q[8, 5] = qg * b02, qg * b12, qg * b22
    Q[6, 6], Q[6, 7], Q[6, 8] = c00, c01, c02
    Q[7, 6], Q[7, 7], Q[7, 8] = c01, c11, c12
    Q[8, 6], Q[8, 7], Q[8, 8] = c02, c12, c22
    for i in range(9, 12):
        Q[i, i] = bg
    for i in range(12, 15):
        Q[i, i] = ba
    # the mean: one midpoint step, k1 = ẋ at x (the linearisation's), k2 at the midpoint
    k1 = np.empty(9)
    k1[0], k1[1], k1[2] = rv0, rv1, r20 * u + r21 * v + r22 * w
    k1[3], k1[4], k1[5] = p + tt * a, b, a / ct
    k1[6] = f0 - (q * w - r * v) - g * st
    k1[7] = f1 - (r * u - p * w) + g * ct * sf
    k1[8] = f2 - (p * v - q * u) + g * ct * cf
    h = 0.5 * dt
    mid = x.copy()
    for i in range(9):
        mid[i] = x[i] + h * k1[i]
    k2 = np.empty(9)
    if not _derivative(mid, p, q, r, f0, f1, f2, g, k2):
        return x, P, 2, math.cos(mid[4])
    x_new = x.copy()
    for i in range(9):
        x_new[i] = x[i] + dt * k2[i]
    P_new = np.dot(np.dot(F, P), F.T) + Q
    return x_new, P_new, 0, ct


@njit(cache=True, nogil=True)
def ekf_update_pose(x, P, y, R, gate):
    """The gated pose update (module docstring): returns (x, P, status, d²); status 0 fused, 1 gated
    out, 2 S not positive definite (x and P then the prior)."""
    S = np.empty((6, 6))
    for i in range(6):
        for j in range(6):
            S[i, j] = P[i, j] + R[i, j]
    L = np.zeros((6, 6))  # S = L Lᵀ
    for j in range(6):
        d = S[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return x, P, 2, math.inf
        L[j, j] = math.sqrt(d)
        for i in range(j + 1, 6):
            s = S[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
    W = np.empty((6, N + 1))  # [V | w] = L⁻¹ [P_η· | y], forward substitution
    for c in range(N + 1):
        for i in range(6):
            s = P[i, c] if c < N else y[i]
            for k in range(i):
                s -= L[i, k] * W[k, c]
            W[i, c] = s / L[i, i]
    d2 = 0.0
    for i in range(6):
        d2 += W[i, N] * W[i, N]  # d² = wᵀw = yᵀ S⁻¹ y
    if not d2 <= gate:
        return x, P, 1, d2
    G = np.dot(W.T, W)  # [[VᵀV, Vᵀw], [wᵀV, wᵀw]]
    x_new = x + G[:N, N]  # x = x + Vᵀw
    P_new = P - G[:N, :N]  # P = P − VᵀV
    return x_new, P_new, 0, d2
