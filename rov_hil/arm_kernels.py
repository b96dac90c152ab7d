"""Compiled twin of :meth:`rov_hil.arm.ArmGeometry.solve_counted` (numba; see :mod:`rov_hil.jit`).

The arm's inverse kinematics as there: Newton steps with Levenberg-Marquardt damping,

    (JᵀJ + μI) Δq = Jᵀe,   e = [p* − p; log(R* Rᵀ)],   μ = ‖e‖²,   |Δq|∞ ≤ ``max_step``

on the product of exponentials (eq. PoE of :mod:`rov_hil.arm`; :func:`rov_hil.arm._poe_chain`),
the space Jacobian columns [a_i × (p − c_i); a_i] (Lynch & Park eq. 5.11) and the rotation
logarithm of :func:`rov_hil.arm._log_from_parts` / :func:`rov_hil.arm.rotation_log` (L&P eq.
3.58-3.61, the branch near π included). The 6×6 system is solved by a Cholesky factorisation
written out (LAPACK's ``dposv`` in the readable version; the two agree to rounding), LU where it
is not positive definite. At convergence the caller takes the singularity check's bound from
:func:`sigma_min_lower_bound` (the SVD, in Python, only where the bound does not decide).
:func:`fk_pose` is ``ArmGeometry.forward`` and ``forward_with_jacobian`` on the same chain.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rov_hil.kinematics import COS_THETA_MIN

N = 6


def pack_screws(screws) -> np.ndarray:
    """The per-joint constants of :func:`rov_hil.arm._screw_constants` as a (6, 18) array."""
    return np.array(screws, dtype=float)


def pack_home(home_list) -> np.ndarray:
    """H of eq. PoE as 12 floats: the rotation row-major, then the translation."""
    (h0, h1, h2), hp = home_list
    return np.array([*h0, *h1, *h2, *hp], dtype=float)


@njit(cache=True, nogil=True)
def _chain(screws, q, R, t, a, c):
    """Product of the joint exponentials into R (9, row-major) and t (3); joint lines into a, c (6×3)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    t0 = t1 = t2 = 0.0
    for i in range(N):
        wx, wy, wz, px, py, pz = screws[i, 0], screws[i, 1], screws[i, 2], screws[i, 3], screws[i, 4], screws[i, 5]
        xx, yy, zz, xy, xz, yz = screws[i, 6], screws[i, 7], screws[i, 8], screws[i, 9], screws[i, 10], screws[i, 11]
        k10, k11, k12, k20, k21, k22 = (screws[i, 12], screws[i, 13], screws[i, 14], screws[i, 15], screws[i, 16],
                                        screws[i, 17])
        a[i, 0] = r00 * wx + r01 * wy + r02 * wz
        a[i, 1] = r10 * wx + r11 * wy + r12 * wz
        a[i, 2] = r20 * wx + r21 * wy + r22 * wz
        c[i, 0] = r00 * px + r01 * py + r02 * pz + t0
        c[i, 1] = r10 * px + r11 * py + r12 * pz + t1
        c[i, 2] = r20 * px + r21 * py + r22 * pz + t2
        s, v = math.sin(q[i]), 1.0 - math.cos(q[i])
        sx, sy, sz = s * wx, s * wy, s * wz
        e00, e01, e02 = 1.0 + v * xx, v * xy - sz, v * xz + sy
        e10, e11, e12 = v * xy + sz, 1.0 + v * yy, v * yz - sx
        e20, e21, e22 = v * xz - sy, v * yz + sx, 1.0 + v * zz
        f0, f1, f2 = -s * k10 - v * k20, -s * k11 - v * k21, -s * k12 - v * k22
        t0, t1, t2 = (r00 * f0 + r01 * f1 + r02 * f2 + t0, r10 * f0 + r11 * f1 + r12 * f2 + t1,
                      r20 * f0 + r21 * f1 + r22 * f2 + t2)
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = (
            r00 * e00 + r01 * e10 + r02 * e20, r00 * e01 + r01 * e11 + r02 * e21, r00 * e02 + r01 * e12 + r02 * e22,
            r10 * e00 + r11 * e10 + r12 * e20, r10 * e01 + r11 * e11 + r12 * e21, r10 * e02 + r11 * e12 + r12 * e22,
            r20 * e00 + r21 * e10 + r22 * e20, r20 * e01 + r21 * e11 + r22 * e21, r20 * e02 + r21 * e12 + r22 * e22,
        )
    R[0], R[1], R[2], R[3], R[4], R[5], R[6], R[7], R[8] = r00, r01, r02, r10, r11, r12, r20, r21, r22
    t[0], t[1], t[2] = t0, t1, t2


@njit(cache=True, nogil=True)
def _log(m, w):
    """Rotation vector of the 3×3 rotation m (9, row-major) into w (L&P eq. 3.58-3.61)."""
    v0, v1, v2 = m[7] - m[5], m[2] - m[6], m[3] - m[1]
    s = 0.5 * math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    c = 0.5 * ((m[0] + m[4] + m[8]) - 1.0)
    angle = math.atan2(s, c)
    if angle < 1e-7:
        w[0], w[1], w[2] = 0.5 * v0, 0.5 * v1, 0.5 * v2  # first order: R ≈ I + [w]
        return
    if math.pi - angle < 1e-3:  # near π the axis comes from the symmetric part
        aat = np.empty((3, 3))
        for i in range(3):
            for j in range(3):
                aat[i, j] = (0.5 * (m[3 * i + j] + m[3 * j + i]) - (c if i == j else 0.0)) / (1.0 - c)
        k = 0
        for i in range(1, 3):
            if aat[i, i] > aat[k, k]:
                k = i
        r = math.sqrt(aat[k, k])
        x0, x1, x2 = aat[0, k] / r, aat[1, k] / r, aat[2, k] / r
        if x0 * v0 + x1 * v1 + x2 * v2 < 0.0:  # the skew part (∝ sin α · a) fixes the sign
            x0, x1, x2 = -x0, -x1, -x2
        w[0], w[1], w[2] = angle * x0, angle * x1, angle * x2
        return
    k = angle / (2.0 * s)
    w[0], w[1], w[2] = k * v0, k * v1, k * v2


@njit(cache=True, nogil=True)
def _solve_spd(A, b, x):
    """x = A⁻¹ b for the 6×6 symmetric positive definite A (Cholesky), else LU; A is overwritten."""
    L = np.zeros((N, N))
    ok = True
    for j in range(N):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            ok = False
            break
        L[j, j] = math.sqrt(d)
        for i in range(j + 1, N):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
    if not ok:  # numerically indefinite (μ underflowed at a singular J): LU instead
        x[:] = np.linalg.solve(A, b)
        return
    y = np.empty(N)
    for i in range(N):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * y[k]
        y[i] = s / L[i, i]
    for i in range(N - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, N):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]


@njit(cache=True, nogil=True)
def ik_solve(screws, home, eta, q0, tol, max_step, max_iterations):
    """Newton-LM iterations of ``solve_counted`` from q0 toward the pose η.

    Returns (q, iterations, converged, Jᵀ at the solution, last ‖e_pos‖, last ‖e_rot‖).
    """
    px_t, py_t, pz_t, phi, theta, psi = eta[0], eta[1], eta[2], eta[3], eta[4], eta[5]
    q = q0.copy()
    cf, sf, ct, st = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    # R* (Fossen 2021 eq. 2.18) and G = R* H_Rᵀ
    Rt = np.empty((3, 3))
    Rt[0, 0], Rt[0, 1], Rt[0, 2] = cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st
    Rt[1, 0], Rt[1, 1], Rt[1, 2] = sp * ct, cp * cf + sf * st * sp, -cp * sf + st * sp * cf
    Rt[2, 0], Rt[2, 1], Rt[2, 2] = -st, ct * sf, ct * cf
    G = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            G[i, j] = Rt[i, 0] * home[3 * j] + Rt[i, 1] * home[3 * j + 1] + Rt[i, 2] * home[3 * j + 2]
    hx, hy, hz = home[9], home[10], home[11]
    R, t, a, c = np.empty(9), np.empty(3), np.empty((N, 3)), np.empty((N, 3))
    m, w, e = np.empty(9), np.empty(3), np.empty(N)
    Jt = np.empty((N, N))
    A, b, dq = np.empty((N, N)), np.empty(N), np.empty(N)
    e_pos = e_rot = 0.0
    for it in range(max_iterations):
        _chain(screws, q, R, t, a, c)
        px = R[0] * hx + R[1] * hy + R[2] * hz + t[0]
        py = R[3] * hx + R[4] * hy + R[5] * hz + t[1]
        pz = R[6] * hx + R[7] * hy + R[8] * hz + t[2]
        # M = R* Rᵀ = G R_cᵀ
        for i in range(3):
            for j in range(3):
                m[3 * i + j] = G[i, 0] * R[3 * j] + G[i, 1] * R[3 * j + 1] + G[i, 2] * R[3 * j + 2]
        _log(m, w)
        e[0], e[1], e[2], e[3], e[4], e[5] = px_t - px, py_t - py, pz_t - pz, w[0], w[1], w[2]
        e_pos = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
        e_rot = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
        for i in range(N):  # rows of Jᵀ: the columns [a_i × (p − c_i); a_i] of J
            a0, a1, a2 = a[i, 0], a[i, 1], a[i, 2]
            d0, d1, d2 = px - c[i, 0], py - c[i, 1], pz - c[i, 2]
            Jt[i, 0], Jt[i, 1], Jt[i, 2] = a1 * d2 - a2 * d1, a2 * d0 - a0 * d2, a0 * d1 - a1 * d0
            Jt[i, 3], Jt[i, 4], Jt[i, 5] = a0, a1, a2
        if e_pos < tol and e_rot < tol:
            return q, it, True, Jt, e_pos, e_rot
        mu = e_pos * e_pos + e_rot * e_rot
        for i in range(N):  # JᵀJ + μI and Jᵀe
            for j in range(N):
                s = 0.0
                for k in range(N):
                    s += Jt[i, k] * Jt[j, k]
                A[i, j] = s + (mu if i == j else 0.0)
            s = 0.0
            for k in range(N):
                s += Jt[i, k] * e[k]
            b[i] = s
        _solve_spd(A, b, dq)
        step = 0.0
        for i in range(N):
            step = max(step, abs(dq[i]))
        k = max_step / step if step > max_step else 1.0
        for i in range(N):
            q[i] = q[i] + k * dq[i]
    return q, max_iterations, False, Jt, e_pos, e_rot


@njit(cache=True, nogil=True)
def sigma_min_lower_bound(M):
    """|det M| ((n − 1) / ‖M‖_F²)^((n−1)/2) ≤ σ_min(M) (:func:`rov_hil.arm._sigma_min_lower_bound`),
    |det M| from an LU factorisation with partial pivoting; 0 for an exactly singular M."""
    n = M.shape[0]
    fro2 = 0.0
    for i in range(n):
        for j in range(n):
            fro2 += M[i, j] * M[i, j]
    if not fro2 > 0.0:
        return 0.0
    A = M.copy()
    det = 1.0
    for k in range(n):
        p = k
        for i in range(k + 1, n):
            if abs(A[i, k]) > abs(A[p, k]):
                p = i
        if A[p, k] == 0.0:
            return 0.0
        if p != k:
            for j in range(n):
                A[k, j], A[p, j] = A[p, j], A[k, j]
        det *= A[k, k]
        for i in range(k + 1, n):
            f = A[i, k] / A[k, k]
            for j in range(k + 1, n):
                A[i, j] -= f * A[k, j]
    return abs(det) * ((n - 1) / fro2) ** (0.5 * (n - 1))


@njit(cache=True, nogil=True)
def fk_pose(screws, home, q, with_jacobian):
    """η(q) of eq. PoE (``ArmGeometry.forward``) and, with ``with_jacobian``, ∂η/∂q of
    ``forward_with_jacobian``: [[a_i × (p − c_i)], [T_Θ Rᵀ a_i]] (Fossen 2021 eq. 2.28).

    Returns (η, ∂η/∂q or zeros, cos θ); cos θ < COS_THETA_MIN is the caller's to refuse.
    """
    R, t, a, c = np.empty(9), np.empty(3), np.empty((N, 3)), np.empty((N, 3))
    _chain(screws, q, R, t, a, c)
    # R_v = R H_R, p_v = R H_p + t
    V = np.empty(9)
    for i in range(3):
        for j in range(3):
            V[3 * i + j] = R[3 * i] * home[j] + R[3 * i + 1] * home[3 + j] + R[3 * i + 2] * home[6 + j]
    px = R[0] * home[9] + R[1] * home[10] + R[2] * home[11] + t[0]
    py = R[3] * home[9] + R[4] * home[10] + R[5] * home[11] + t[1]
    pz = R[6] * home[9] + R[7] * home[10] + R[8] * home[11] + t[2]
    c_th = math.hypot(V[7], V[8])
    eta = np.empty(6)
    Jq = np.zeros((6, N))
    if c_th < COS_THETA_MIN:
        return eta, Jq, c_th
    phi, theta = math.atan2(V[7], V[8]), math.atan2(-V[6], c_th)
    eta[0], eta[1], eta[2] = px, py, pz
    eta[3], eta[4], eta[5] = phi, theta, math.atan2(V[3], V[0])
    if with_jacobian:
        sf, cf = math.sin(phi), math.cos(phi)
        ct = math.cos(theta)
        tt = math.sin(theta) / ct
        T10, T11, T20, T21 = sf * tt, cf * tt, sf / ct, cf / ct
        m00, m01, m02 = V[0] + T10 * V[1] + T11 * V[2], V[3] + T10 * V[4] + T11 * V[5], V[6] + T10 * V[7] + T11 * V[8]
        m10, m11, m12 = cf * V[1] - sf * V[2], cf * V[4] - sf * V[5], cf * V[7] - sf * V[8]
        m20, m21, m22 = T20 * V[1] + T21 * V[2], T20 * V[4] + T21 * V[5], T20 * V[7] + T21 * V[8]
        for i in range(N):
            a0, a1, a2 = a[i, 0], a[i, 1], a[i, 2]
            d0, d1, d2 = px - c[i, 0], py - c[i, 1], pz - c[i, 2]
            Jq[0, i], Jq[1, i], Jq[2, i] = a1 * d2 - a2 * d1, a2 * d0 - a0 * d2, a0 * d1 - a1 * d0
            Jq[3, i] = m00 * a0 + m01 * a1 + m02 * a2
            Jq[4, i] = m10 * a0 + m11 * a1 + m12 * a2
            Jq[5, i] = m20 * a0 + m21 * a1 + m22 * a2
    return eta, Jq, c_th
