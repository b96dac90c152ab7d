"""Tools to validate an estimator without a closed loop: kinematic truth, NEES and its chi-square band.

A smooth pose trajectory η(t) with analytic η̇, η̈ defines the full body motion through the
kinematics (Fossen 2021 eq. 2.40 and its derivative):

    ν = J(η)⁻¹ η̇,     ν̇ = J(η)⁻¹ (η̈ − J̇(η, ν) ν)

which is all the simulated sensors need. The normalised estimation error squared
ε = eᵀ P⁻¹ e (Bar-Shalom, Li & Kirubarajan 2001, §5.4.2) averaged over N independent runs is, for a
consistent filter, χ²(N n) / N distributed; its two-sided 95 % band is the acceptance test.
"""

from __future__ import annotations

import math

import numpy as np

from rov_hil.estimation import chi_square
from rov_hil.kinematics import jacobian_dot, jacobian_inv, wrap_angle


def body_motion(eta, eta_dot, eta_ddot) -> tuple[np.ndarray, np.ndarray]:
    """(ν, ν̇) from η, η̇, η̈ (module docstring)."""
    Ji = jacobian_inv(eta)
    nu = Ji @ np.asarray(eta_dot, dtype=float)
    nu_dot = Ji @ (np.asarray(eta_ddot, dtype=float) - jacobian_dot(eta, nu) @ nu)
    return nu, nu_dot


def circle_with_wobble(t: float, radius: float = 3.0, speed: float = 0.5, depth: float = 1.0,
                       wobble_rad: float = 0.03, wobble_rad_s: float = 0.7):
    """The paper's circle (x = R cos ωt, y = R sin ωt, ψ = π/2 + ωt, ω = V/R) with small roll,
    pitch and heave oscillations so that every axis of the IMU is excited.

    Returns
    -------
    eta, eta_dot, eta_ddot : (6,) arrays
    """
    w = speed / radius
    c, s = math.cos(w * t), math.sin(w * t)
    a, W = wobble_rad, wobble_rad_s
    cw, sw = math.cos(W * t), math.sin(W * t)
    c2, s2 = math.cos(1.3 * W * t), math.sin(1.3 * W * t)
    hz = 0.1  # [m] heave amplitude
    eta = np.array([radius * c, radius * s, depth + hz * s2, a * sw, 0.7 * a * cw, math.pi / 2 + w * t])
    eta_dot = np.array([-radius * w * s, radius * w * c, hz * 1.3 * W * c2, a * W * cw, -0.7 * a * W * sw, w])
    eta_ddot = np.array([-radius * w * w * c, -radius * w * w * s, -hz * (1.3 * W) ** 2 * s2, -a * W * W * sw,
                         -0.7 * a * W * W * cw, 0.0])
    return eta, eta_dot, eta_ddot


def state_error(x_true: np.ndarray, x_hat: np.ndarray) -> np.ndarray:
    """x_true − x_hat with the Euler-angle components (3:6) wrapped."""
    e = np.asarray(x_true, dtype=float) - np.asarray(x_hat, dtype=float)
    e[3:6] = wrap_angle(e[3:6])
    return e


def nees(error: np.ndarray, P: np.ndarray) -> float:
    """ε = eᵀ P⁻¹ e."""
    return float(error @ np.linalg.solve(P, error))


def anees_band(dof: int, runs: int, probability: float = 0.95) -> tuple[float, float]:
    """Two-sided band of the run-averaged NEES: χ²((1∓p)/2; N n) / N."""
    lo = chi_square.quantile(0.5 * (1.0 - probability), dof * runs) / runs
    hi = chi_square.quantile(0.5 * (1.0 + probability), dof * runs) / runs
    return lo, hi
