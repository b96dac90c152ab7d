"""Rigid-body kinematics in Fossen's notation.

η = [x, y, z, φ, θ, ψ] in the earth-fixed NED frame {n}; ν = [u, v, w, p, q, r] in the body-fixed
FRD frame {b}. All functions are pure and take plain arrays; none reads a clock or mutates its input.

References
----------
Fossen, T. I. (2021). *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed., §2.2.
"""

from __future__ import annotations

import math

import numpy as np

from rov_hil.errors import SingularityError

#: |cos θ| below this is treated as the Euler-angle singularity (θ within ~0.06° of ±90°).
COS_THETA_MIN = 1e-3


def wrap_angle(a):
    """Smallest signed angle, wrapped to (−π, π]. Works element-wise on arrays."""
    w = np.mod(np.asarray(a, dtype=float) + math.pi, 2.0 * math.pi) - math.pi
    # np.mod maps +π to −π; the convention here is (−π, π].
    w = np.where(w == -math.pi, math.pi, w)
    return float(w) if np.ndim(w) == 0 else w


def wrap(a: float) -> float:
    """:func:`wrap_angle` of one float, on math instead of numpy (several times a control and a
    filter step): (−π, π]."""
    w = math.fmod(a + math.pi, 2.0 * math.pi)
    if w <= 0.0:
        w += 2.0 * math.pi
    return w - math.pi


def skew(a) -> np.ndarray:
    """Skew-symmetric matrix S(a) with S(a) b = a × b (Fossen 2021 eq. 2.10)."""
    x, y, z = a
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def rotation_zyx(phi: float, theta: float, psi: float) -> np.ndarray:
    """Rotation matrix R^n_b for zyx Euler angles (Fossen 2021 eq. 2.18)."""
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    return np.array(
        [
            [cpsi * cth, -spsi * cphi + cpsi * sth * sphi, spsi * sphi + cpsi * cphi * sth],
            [spsi * cth, cpsi * cphi + sphi * sth * spsi, -cpsi * sphi + sth * spsi * cphi],
            [-sth, cth * sphi, cth * cphi],
        ]
    )


def quaternion_zyx(phi: float, theta: float, psi: float) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) of R^n_b (:func:`rotation_zyx`), Hamilton convention.

    q = q_z(ψ) ⊗ q_y(θ) ⊗ q_x(φ) (Fossen 2021 eq. 2.38): it turns body vectors into NED ones, so
    MAVLink's ATTITUDE_QUATERNION and Foxglove's ``ned → base_link`` are both this (in their orders).
    """
    cf, sf = math.cos(0.5 * phi), math.sin(0.5 * phi)
    ct, st = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cp, sp = math.cos(0.5 * psi), math.sin(0.5 * psi)
    return (cf * ct * cp + sf * st * sp, sf * ct * cp - cf * st * sp,
            cf * st * cp + sf * ct * sp, cf * ct * sp - sf * st * cp)


def _check_theta(cth: float) -> None:
    if abs(cth) < COS_THETA_MIN:
        raise SingularityError(
            f"Euler-angle singularity: |cos(theta)| = {abs(cth):.3g} < {COS_THETA_MIN} (pitch near ±90°)"
        )


def t_theta(phi: float, theta: float) -> np.ndarray:
    """Euler-rate transform T_Θ with Θ̇ = T_Θ ω (Fossen 2021 eq. 2.28).

    Raises
    ------
    SingularityError
        If θ is within the :data:`COS_THETA_MIN` band of ±90°.
    """
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    _check_theta(cth)
    tth = sth / cth
    return np.array(
        [[1.0, sphi * tth, cphi * tth], [0.0, cphi, -sphi], [0.0, sphi / cth, cphi / cth]]
    )


def t_theta_inv(phi: float, theta: float) -> np.ndarray:
    """Inverse of T_Θ, ω = T_Θ⁻¹ Θ̇ (closed form, defined everywhere)."""
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    return np.array([[1.0, 0.0, -sth], [0.0, cphi, cth * sphi], [0.0, -sphi, cth * cphi]])


def jacobian(eta) -> np.ndarray:
    """J(η) = diag(R_zyx(φ, θ, ψ), T_Θ(φ, θ)) with η̇ = J(η) ν (Fossen 2021 eq. 2.40)."""
    J = np.zeros((6, 6))
    J[:3, :3] = rotation_zyx(eta[3], eta[4], eta[5])
    J[3:, 3:] = t_theta(eta[3], eta[4])
    return J


def jacobian_inv(eta) -> np.ndarray:
    """J(η)⁻¹ = diag(Rᵀ, T_Θ⁻¹), closed form (no numerical inversion)."""
    Ji = np.zeros((6, 6))
    Ji[:3, :3] = rotation_zyx(eta[3], eta[4], eta[5]).T
    cth = math.cos(eta[4])
    _check_theta(cth)
    Ji[3:, 3:] = t_theta_inv(eta[3], eta[4])
    return Ji


def t_theta_dot(phi: float, theta: float, phi_dot: float, theta_dot: float) -> np.ndarray:
    """Time derivative of T_Θ(φ, θ) for given Euler rates (analytic)."""
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    _check_theta(cth)
    tth = sth / cth
    sec2 = 1.0 / (cth * cth)
    # d/dt of each entry of T_Θ: ∂/∂φ · φ̇ + ∂/∂θ · θ̇
    return np.array(
        [
            [0.0, cphi * tth * phi_dot + sphi * sec2 * theta_dot, -sphi * tth * phi_dot + cphi * sec2 * theta_dot],
            [0.0, -sphi * phi_dot, -cphi * phi_dot],
            [
                0.0,
                cphi / cth * phi_dot + sphi * sth * sec2 * theta_dot,
                -sphi / cth * phi_dot + cphi * sth * sec2 * theta_dot,
            ],
        ]
    )


def jacobian_dot(eta, nu) -> np.ndarray:
    """J̇(η, ν): Ṙ = R S(ω) and the derivative of T_Θ along Θ̇ = T_Θ ω (analytic)."""
    phi, theta, psi = eta[3], eta[4], eta[5]
    R = rotation_zyx(phi, theta, psi)
    T = t_theta(phi, theta)
    omega = np.asarray(nu[3:6], dtype=float)
    euler_rates = T @ omega
    Jd = np.zeros((6, 6))
    Jd[:3, :3] = R @ skew(omega)
    Jd[3:, 3:] = t_theta_dot(phi, theta, euler_rates[0], euler_rates[1])
    return Jd


def eta_dot(eta, nu) -> np.ndarray:
    """η̇ = J(η) ν (Fossen 2021 eq. 2.40)."""
    return jacobian(eta) @ np.asarray(nu, dtype=float)


def pose_error(eta, eta_d) -> np.ndarray:
    """e = η − η_d with the three angle components wrapped to (−π, π]."""
    e = np.asarray(eta, dtype=float) - np.asarray(eta_d, dtype=float)
    e[3:] = wrap_angle(e[3:])
    return e
