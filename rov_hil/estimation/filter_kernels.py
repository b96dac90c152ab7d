"""Compiled twin of the EKF's prediction and pose update, the IMU means and the estimator's output
(numba; see :mod:`rov_hil.jit`).

:func:`ekf_predict` is :meth:`rov_hil.estimation.backends.EkfCore.predict`: the linearisation of
:func:`rov_hil.estimation.process.transition_and_rate` (F = I + A Δt from the structural non-zeros
of A, Q_d = G Q_c Gᵀ Δt in the closed form of ``_noise_from``), the mean by one midpoint step of the
strapdown model (:func:`~rov_hil.estimation.process.integrate`, ẋ of
:func:`~rov_hil.estimation.process.state_derivative`) and the covariance P = F P Fᵀ + Q.
:func:`ekf_update_pose` is ``EkfCore.update_pose``: the residual y = z − h(x) with the angles
wrapped, S = P_ηη + R = L Lᵀ, [V | w] = L⁻¹ [P_η· | y], d² = wᵀw, x⁺ = x + Vᵀw, P⁺ = P − VᵀV.
:func:`imu_mean` is ``ImuBuffer.mean`` of :mod:`rov_hil.estimation.filter` on the buffer's arrays
(the mean of the piecewise-linear IMU signal from its running trapezoid integral);
:func:`estimate_output` is ``KalmanEstimator._output``: the finiteness check, the largest position
1-σ, the output predictor x + ẋ Δ from the fusion horizon to the step time over the buffer's mean,
and the estimate's η̂, ν̂, σ_η, σ_ν in one array. The same formulas in the same order, on arrays
instead of Python floats.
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
def ekf_update_pose(x, P, z, R, gate):
    """The gated pose update (module docstring) for the arm pose z: returns (x, P, status, d²);
    status 0 fused, 1 gated out, 2 S not positive definite (x and P then the prior)."""
    y = np.empty(6)  # y = z − h(x), angles wrapped (measurements.pose_residual)
    for i in range(6):
        y[i] = z[i] - x[i] if i < 3 else _wrap(z[i] - x[i])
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


@njit(cache=True, nogil=True)
def _wrap(a):
    """rov_hil.kinematics.wrap: the angle in (−π, π]."""
    w = np.fmod(a + math.pi, 2.0 * math.pi)  # C fmod, as math.fmod (exact: no rounding to differ)
    if w <= 0.0:
        w += 2.0 * math.pi
    return w - math.pi


@njit(cache=True, nogil=True)
def estimate_output(x, P, predict, t_f, t, T, V, I, n, g, gyro_sigma):
    """The estimate at t from the filter's (x, P) at the horizon t_f (module docstring).

    ``predict``: step x by x + ẋ Δ, Δ = t − t_f, with ẋ for the mean IMU input over [t_f, t] of the
    buffer's first n samples (T, V, I as :func:`imu_mean`). Returns (out, status, finite,
    position σ): out = [η̂, ν̂, σ_η, σ_ν] (24,), status 1 when ẋ met the Euler-angle singularity
    (then ẋ = 0, the caller reports BAD).
    """
    sx = 0.0
    for i in range(N):
        sx += x[i]
    sv = 0.0
    for i in range(N):
        sv += P[i, i]
    finite = math.isfinite(sx + sv)  # one NaN/inf makes the sum non-finite
    pos_sigma = math.sqrt(max(P[0, 0], P[1, 1], P[2, 2], 0.0)) if finite else math.inf
    y = x.copy()
    status = 0
    if predict:
        u = np.empty(6)
        _mean(T, V, I, n, t_f, t, u)
        xd = np.zeros(9)  # ẋ = 0 where _derivative refuses (it writes nothing then)
        if not _derivative(x, u[0] - x[9], u[1] - x[10], u[2] - x[11], u[3] - x[12], u[4] - x[13], u[5] - x[14],
                           g, xd):
            status = 1
        dt = t - t_f
        for i in range(9):
            y[i] = x[i] + dt * xd[i]
    out = np.empty(24)
    for i in range(3):
        out[i] = y[i]
        out[3 + i] = _wrap(y[3 + i])
        out[6 + i] = y[6 + i]
    for i in range(3):  # ν̂'s rates: the newest gyro sample, bias-corrected
        out[9 + i] = (V[n - 1, i] if n > 0 else 0.0) - y[9 + i]
    for i in range(9):
        v = P[i, i]
        out[12 + i] = math.sqrt(v) if v > 0.0 else 0.0
    for i in range(21, 24):
        out[i] = gyro_sigma
    return out, status, finite, pos_sigma


@njit(cache=True, nogil=True)
def _bisect_right(T, n, t):
    """bisect.bisect_right over T[:n]: the index after the last sample at or before t."""
    lo, hi = 0, n
    while lo < hi:
        mid = (lo + hi) // 2
        if t < T[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


@njit(cache=True, nogil=True)
def _integral_at(T, V, I, n, t, out):
    """ImuBuffer._integral_at: ∫ u dt from the first kept sample to t into out[:6]."""
    i = _bisect_right(T, n, t) - 1
    if i < 0:  # before the first sample: held value
        for c in range(6):
            out[c] = V[0, c] * (t - T[0])
        return
    h = 0.5 * (t - T[i])
    if i + 1 < n:
        w = (t - T[i]) / (T[i + 1] - T[i])
        for c in range(6):
            u = V[i, c] + w * (V[i + 1, c] - V[i, c])
            out[c] = I[i, c] + h * (V[i, c] + u)
    else:
        for c in range(6):
            out[c] = I[i, c] + h * (V[i, c] + V[i, c])


@njit(cache=True, nogil=True)
def _mean(T, V, I, n, a, b, out):
    """ImuBuffer.mean over [a, b] into out[:6] (the value at a for an empty interval)."""
    if b <= a or n == 0:  # ImuBuffer.at(a)
        if n == 0:
            for c in range(6):
                out[c] = 0.0
            return
        i = _bisect_right(T, n, a)
        if i == 0 or i == n:
            j = 0 if i == 0 else n - 1
            for c in range(6):
                out[c] = V[j, c]
            return
        w = (a - T[i - 1]) / (T[i] - T[i - 1])
        for c in range(6):
            out[c] = V[i - 1, c] + w * (V[i, c] - V[i - 1, c])
        return
    x = np.empty(6)
    y = np.empty(6)
    _integral_at(T, V, I, n, a, x)
    _integral_at(T, V, I, n, b, y)
    k = 1.0 / (b - a)
    for c in range(6):
        out[c] = (y[c] - x[c]) * k


@njit(cache=True, nogil=True)
def imu_mean(T, V, I, n, a, b):
    """(1/(b−a)) ∫ u dt over [a, b] of the first n samples (times T, values V, integrals I)."""
    out = np.empty(6)
    _mean(T, V, I, n, a, b, out)
    return out
