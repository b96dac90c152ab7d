"""Fossen 6-DOF vehicle model: M ν̇ + C(ν) ν + D(ν) ν + g(η) = τ_v.

:class:`VehicleParams` holds the physical parameters (SI units); :class:`VehicleModel` precomputes
the constant matrices and offers pure functions of (η, ν). The controller uses a *nominal* model;
the simulator builds its own *truth* model from perturbed parameters — the same class, other numbers.

References
----------
Fossen, T. I. (2021). *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed.
  eq. 3.44 (M_RB), 3.46 / m2c (C from M), 4.5-4.6 (restoring forces g(η)), 6.43 (D).
Hoang, N. Q. and Kreuzer, E. — eq. 4 (earth-frame form).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from rov_hil.kinematics import jacobian, jacobian_dot, jacobian_inv, skew


@dataclass(frozen=True)
class VehicleParams:
    """Physical parameters of a vehicle, SI units, body frame FRD at the origin CO.

    Attributes
    ----------
    mass : float
        Dry mass m [kg].
    volume : float
        Displaced volume ∇ [m³].
    inertia : (3, 3) array
        Inertia tensor about the centre of gravity I_g [kg·m²].
    r_g, r_b : (3,) arrays
        Centre of gravity and of buoyancy relative to CO [m].
    added_mass : (6,) array
        Added-mass magnitudes [kg, kg, kg, kg·m², kg·m², kg·m²] (M_A = diag of these).
    linear_damping : (6,) array
        D_lin diagonal [N·s/m, N·m·s/rad].
    quadratic_damping : (6,) array
        Quadratic drag d_i with D_quad = diag(d_i |ν_i|) [N·s²/m², N·m·s²/rad²].
    rho, g : float
        Water density [kg/m³] and gravity [m/s²].
    """

    mass: float
    volume: float
    inertia: np.ndarray
    r_g: np.ndarray
    r_b: np.ndarray
    added_mass: np.ndarray
    linear_damping: np.ndarray
    quadratic_damping: np.ndarray
    rho: float = 1000.0
    g: float = 9.81
    name: str = field(default="vehicle", compare=False)

    @property
    def weight(self) -> float:
        """W = m g [N]."""
        return self.mass * self.g

    @property
    def buoyancy(self) -> float:
        """B = ρ g ∇ [N]."""
        return self.rho * self.g * self.volume

    def scaled(self, **factors: float) -> "VehicleParams":
        """Copy with multiplicative factors on named fields (``mass=1.1, added_mass=0.8``)."""
        changes = {k: getattr(self, k) * v for k, v in factors.items()}
        return replace(self, **changes)


def rigid_body_mass(p: VehicleParams) -> np.ndarray:
    """M_RB about CO for a CG at r_g (Fossen 2021 eq. 3.44)."""
    m = p.mass
    S = skew(p.r_g)
    M = np.zeros((6, 6))
    M[:3, :3] = m * np.eye(3)
    M[:3, 3:] = -m * S
    M[3:, :3] = m * S
    M[3:, 3:] = np.asarray(p.inertia, dtype=float) - m * S @ S
    return M


def added_mass(p: VehicleParams) -> np.ndarray:
    """M_A = diag of added-mass magnitudes."""
    return np.diag(np.asarray(p.added_mass, dtype=float))


def m2c(M: np.ndarray, nu) -> np.ndarray:
    """Coriolis-centripetal matrix from a 6×6 mass matrix (Fossen 2021 eq. 3.46, ``m2c``).

    M ← ½(M + Mᵀ); a1 = M11 ν1 + M12 ν2; a2 = M21 ν1 + M22 ν2; C = [[0, −S(a1)], [−S(a1), −S(a2)]].
    """
    M = 0.5 * (M + M.T)
    nu1, nu2 = np.asarray(nu[:3], dtype=float), np.asarray(nu[3:6], dtype=float)
    a1 = M[:3, :3] @ nu1 + M[:3, 3:] @ nu2
    a2 = M[3:, :3] @ nu1 + M[3:, 3:] @ nu2
    C = np.zeros((6, 6))
    S1 = skew(a1)
    C[:3, 3:] = -S1
    C[3:, :3] = -S1
    C[3:, 3:] = -skew(a2)
    return C


def damping(p: VehicleParams, nu) -> np.ndarray:
    """D(ν) = D_lin + diag(d_i |ν_i|) (Fossen 2021 eq. 6.43, diagonal form)."""
    nu = np.asarray(nu, dtype=float)
    return np.diag(np.asarray(p.linear_damping) + np.asarray(p.quadratic_damping) * np.abs(nu))


def restoring(p: VehicleParams, eta) -> np.ndarray:
    """Restoring forces g(η) for weight W and buoyancy B (Fossen 2021 eq. 4.6)."""
    W, B = p.weight, p.buoyancy
    xg, yg, zg = p.r_g
    xb, yb, zb = p.r_b
    cphi, sphi = math.cos(eta[3]), math.sin(eta[3])
    cth, sth = math.cos(eta[4]), math.sin(eta[4])
    return np.array(
        [
            (W - B) * sth,
            -(W - B) * cth * sphi,
            -(W - B) * cth * cphi,
            -(yg * W - yb * B) * cth * cphi + (zg * W - zb * B) * cth * sphi,
            (zg * W - zb * B) * sth + (xg * W - xb * B) * cth * cphi,
            -(xg * W - xb * B) * cth * sphi - (yg * W - yb * B) * sth,
        ]
    )


@dataclass(frozen=True)
class EarthFrameTerms:
    """The earth-frame matrices of Hoang & Kreuzer eq. 4 at one (η, ν)."""

    M: np.ndarray
    C: np.ndarray
    D: np.ndarray
    g: np.ndarray
    J: np.ndarray
    J_inv: np.ndarray


class VehicleModel:
    """Fossen model with the constant matrices precomputed.

    Parameters
    ----------
    params : VehicleParams
        Physical parameters. The model never changes them.
    """

    def __init__(self, params: VehicleParams):
        self.params = params
        self.M_rb = rigid_body_mass(params)
        self.M_a = added_mass(params)
        self.M = self.M_rb + self.M_a
        self.M_inv = np.linalg.inv(self.M)
        self._d_lin = np.asarray(params.linear_damping, dtype=float)
        self._d_quad = np.asarray(params.quadratic_damping, dtype=float)

    # --- body frame -------------------------------------------------------------------------
    def coriolis(self, nu) -> np.ndarray:
        """C(ν) = C_RB(ν) + C_A(ν), each from its own mass matrix by m2c."""
        return m2c(self.M_rb, nu) + m2c(self.M_a, nu)

    def damping(self, nu) -> np.ndarray:
        """D(ν) = D_lin + diag(d_i |ν_i|)."""
        return np.diag(self._d_lin + self._d_quad * np.abs(nu))

    def restoring(self, eta) -> np.ndarray:
        """g(η)."""
        return restoring(self.params, eta)

    def body_wrench(self, eta, nu, nu_dot) -> np.ndarray:
        """Inverse dynamics τ_v = M ν̇ + C(ν)ν + D(ν)ν + g(η) (no disturbance)."""
        nu = np.asarray(nu, dtype=float)
        return self.M @ nu_dot + self.coriolis(nu) @ nu + self.damping(nu) @ nu + self.restoring(eta)

    def acceleration(self, eta, nu, tau_v) -> np.ndarray:
        """Forward dynamics ν̇ = M⁻¹(τ_v − C(ν)ν − D(ν)ν − g(η))."""
        nu = np.asarray(nu, dtype=float)
        rhs = tau_v - self.coriolis(nu) @ nu - (self._d_lin + self._d_quad * np.abs(nu)) * nu - self.restoring(eta)
        return self.M_inv @ rhs

    # --- earth frame (Hoang & Kreuzer eq. 4) -----------------------------------------------
    def earth_frame(self, eta, nu) -> EarthFrameTerms:
        """M_η = J⁻ᵀ M J⁻¹, C_η = J⁻ᵀ[C(ν) − M J⁻¹ J̇]J⁻¹, D_η = J⁻ᵀ D J⁻¹, g_η = J⁻ᵀ g.

        Raises :class:`~rov_hil.errors.SingularityError` at θ = ±90°.
        """
        J = jacobian(eta)
        Ji = jacobian_inv(eta)
        JiT = Ji.T
        Jd = jacobian_dot(eta, nu)
        M_eta = JiT @ self.M @ Ji
        C_eta = JiT @ (self.coriolis(nu) - self.M @ Ji @ Jd) @ Ji
        D_eta = JiT @ self.damping(nu) @ Ji
        g_eta = JiT @ self.restoring(eta)
        return EarthFrameTerms(M=M_eta, C=C_eta, D=D_eta, g=g_eta, J=J, J_inv=Ji)
