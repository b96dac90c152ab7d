"""The sliding-mode terms evaluated in the body frame on plain floats — the controller's hot path.

Multiplying the earth-frame law by Jᵀ (eq. 7: τ_v = Jᵀτ) and using Jᵀ J⁻ᵀ = I gives, with
ν_r = J⁻¹ η̇_r and a_r = J⁻¹(η̈_r − J̇ ν_r),

    Jᵀ τ_cont = M a_r + C(ν) ν_r + D(ν) ν + g(η)                (eq. 15 in the body frame)

so no 6×6 earth-frame matrix is ever formed. :func:`rov_hil.control.sliding.tau_cont` is the
matrix route (M_η, C_η, D_η, g_η of eq. 4); the tests hold both routes equal to 1e-12.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rov_hil.errors import SingularityError
from rov_hil.kinematics import COS_THETA_MIN, wrap
from rov_hil.model import VehicleModel


@dataclass(frozen=True)
class NominalTerms:
    """The nominal model's constants as Python lists (precomputed once per model)."""

    M: list  # 6×6 rows
    Msym: list  # ½(M + Mᵀ) rows, for m2c
    d_lin: list
    d_quad: list
    wb: float  # W − B
    mx: float  # x_g W − x_b B
    my: float
    mz: float

    @classmethod
    def from_model(cls, model: VehicleModel) -> "NominalTerms":
        p = model.params
        W, B = float(p.weight), float(p.buoyancy)
        xg, yg, zg = np.asarray(p.r_g, dtype=float).tolist()
        xb, yb, zb = np.asarray(p.r_b, dtype=float).tolist()
        M = model.M
        return cls(
            M=M.tolist(), Msym=(0.5 * (M + M.T)).tolist(),
            d_lin=np.asarray(p.linear_damping, dtype=float).tolist(),
            d_quad=np.asarray(p.quadratic_damping, dtype=float).tolist(),
            wb=W - B, mx=xg * W - xb * B, my=yg * W - yb * B, mz=zg * W - zb * B,
        )


class SlidingTerms:
    """e, ė, s (eq. 10) and Jᵀτ_cont (eq. 15) at one (η, ν, reference), plus Jᵀ for other terms.

    Attributes are Python lists of 6 floats: ``e``, ``e_dot``, ``s``, ``tau_cont_v``. With ``lam_i``
    and ``xi`` (Λ_I and ξ = ∫e dt, 6 floats each) the surface is the integral one, s = ė + Λe + Λ_I ξ,
    and the reference velocities follow it: η̇_r = η̇_d − Λe − Λ_I ξ, η̈_r = η̈_d − Λė − Λ_I e.
    """

    __slots__ = ("e", "e_dot", "s", "tau_cont_v", "_R", "_T")

    def __init__(self, nom: NominalTerms, eta, nu, ref_eta, ref_eta_dot, ref_eta_ddot, lam, with_model: bool = True,
                 damp_reference: bool = False, lam_i=None, xi=None):
        x, y, z, phi, theta, psi = eta
        u, v, w, p, q, r = nu
        cphi, sphi = math.cos(phi), math.sin(phi)
        cth, sth = math.cos(theta), math.sin(theta)
        cpsi, spsi = math.cos(psi), math.sin(psi)
        if abs(cth) < COS_THETA_MIN:
            raise SingularityError(f"Euler-angle singularity: |cos(theta)| = {abs(cth):.3g} (pitch near ±90°)")
        tth = sth / cth
        # R = R_zyx(φ, θ, ψ) and T_Θ (Fossen 2021 eq. 2.18, 2.28)
        R = (
            (cpsi * cth, -spsi * cphi + cpsi * sth * sphi, spsi * sphi + cpsi * cphi * sth),
            (spsi * cth, cpsi * cphi + sphi * sth * spsi, -cpsi * sphi + sth * spsi * cphi),
            (-sth, cth * sphi, cth * cphi),
        )
        T = ((1.0, sphi * tth, cphi * tth), (0.0, cphi, -sphi), (0.0, sphi / cth, cphi / cth))
        self._R, self._T = R, T
        # η̇ = J ν
        ed = (
            R[0][0] * u + R[0][1] * v + R[0][2] * w,
            R[1][0] * u + R[1][1] * v + R[1][2] * w,
            R[2][0] * u + R[2][1] * v + R[2][2] * w,
            p + T[0][1] * q + T[0][2] * r,
            T[1][1] * q + T[1][2] * r,
            T[2][1] * q + T[2][2] * r,
        )
        e = [a - b for a, b in zip(eta, ref_eta)]
        e[3], e[4], e[5] = wrap(e[3]), wrap(e[4]), wrap(e[5])
        e_dot = [a - b for a, b in zip(ed, ref_eta_dot)]
        self.e, self.e_dot = e, e_dot
        self.s = [a + l * b for a, l, b in zip(e_dot, lam, e)]  # s = ė + Λe (eq. 10)
        ix = None
        if lam_i is not None:  # the integral surface s = ė + Λe + Λ_I ξ
            ix = [li * x for li, x in zip(lam_i, xi)]
            self.s = [a + b for a, b in zip(self.s, ix)]
        if not with_model:
            self.tau_cont_v = None
            return
        erd = [a - l * b for a, l, b in zip(ref_eta_dot, lam, e)]  # η̇_r = η̇_d − Λe
        erdd = [a - l * b for a, l, b in zip(ref_eta_ddot, lam, e_dot)]  # η̈_r = η̈_d − Λė
        if ix is not None:  # η̇_r = η̇_d − Λe − Λ_I ξ,  η̈_r = η̈_d − Λė − Λ_I e
            erd = [a - b for a, b in zip(erd, ix)]
            erdd = [a - li * b for a, li, b in zip(erdd, lam_i, e)]
        # ν_r = J⁻¹ η̇_r = [Rᵀ η̇_r,1 ; T⁻¹ η̇_r,2],  T⁻¹ = [[1, 0, −sθ], [0, cφ, cθsφ], [0, −sφ, cθcφ]]
        a0, a1, a2, b0, b1, b2 = erd
        n1 = (
            R[0][0] * a0 + R[1][0] * a1 + R[2][0] * a2,
            R[0][1] * a0 + R[1][1] * a1 + R[2][1] * a2,
            R[0][2] * a0 + R[1][2] * a1 + R[2][2] * a2,
        )
        n2 = (b0 - sth * b2, cphi * b1 + cth * sphi * b2, -sphi * b1 + cth * cphi * b2)
        # J̇ ν_r = [R (ω × ν_r,1) ; Ṫ ν_r,2] with Ṫ along the Euler rates (φ̇, θ̇) = (ed[3], ed[4])
        wx = q * n1[2] - r * n1[1]
        wy = r * n1[0] - p * n1[2]
        wz = p * n1[1] - q * n1[0]
        phd, thd = ed[3], ed[4]
        sec2 = 1.0 / (cth * cth)
        t01 = cphi * tth * phd + sphi * sec2 * thd
        t02 = -sphi * tth * phd + cphi * sec2 * thd
        t11, t12 = -sphi * phd, -cphi * phd
        t21 = cphi / cth * phd + sphi * sth * sec2 * thd
        t22 = -sphi / cth * phd + cphi * sth * sec2 * thd
        jd = (
            R[0][0] * wx + R[0][1] * wy + R[0][2] * wz,
            R[1][0] * wx + R[1][1] * wy + R[1][2] * wz,
            R[2][0] * wx + R[2][1] * wy + R[2][2] * wz,
            t01 * n2[1] + t02 * n2[2],
            t11 * n2[1] + t12 * n2[2],
            t21 * n2[1] + t22 * n2[2],
        )
        # a_r = J⁻¹ (η̈_r − J̇ ν_r)
        c0, c1, c2, d0, d1, d2 = [a - b for a, b in zip(erdd, jd)]
        ar = (
            R[0][0] * c0 + R[1][0] * c1 + R[2][0] * c2,
            R[0][1] * c0 + R[1][1] * c1 + R[2][1] * c2,
            R[0][2] * c0 + R[1][2] * c1 + R[2][2] * c2,
            d0 - sth * d2,
            cphi * d1 + cth * sphi * d2,
            -sphi * d1 + cth * cphi * d2,
        )
        nu_r = n1 + n2
        # M a_r
        Ma = [m0 * ar[0] + m1 * ar[1] + m2 * ar[2] + m3 * ar[3] + m4 * ar[4] + m5 * ar[5] for m0, m1, m2, m3, m4, m5 in nom.M]
        # C(ν) ν_r by m2c: a = M ν;  C ν_r = [−a1 × ν_r2 ; −a1 × ν_r1 − a2 × ν_r2]
        A = [m0 * u + m1 * v + m2 * w + m3 * p + m4 * q + m5 * r for m0, m1, m2, m3, m4, m5 in nom.Msym]
        a1x, a1y, a1z, a2x, a2y, a2z = A
        ru, rv, rw, rp, rq, rr = nu_r
        Cn = (
            -(a1y * rr - a1z * rq),
            -(a1z * rp - a1x * rr),
            -(a1x * rq - a1y * rp),
            -(a1y * rw - a1z * rv) - (a2y * rr - a2z * rq),
            -(a1z * ru - a1x * rw) - (a2z * rp - a2x * rr),
            -(a1x * rv - a1y * ru) - (a2x * rq - a2y * rp),
        )
        # D(ν) ν (eq. 15 as printed) or D(ν) ν_r (``damp_reference``), and g(η)
        damped = nu_r if damp_reference else nu
        Dn = [(dl + dq * abs(n)) * x for dl, dq, n, x in zip(nom.d_lin, nom.d_quad, nu, damped)]
        wb, mx, my, mz = nom.wb, nom.mx, nom.my, nom.mz
        g = (
            wb * sth, -wb * cth * sphi, -wb * cth * cphi,
            -my * cth * cphi + mz * cth * sphi, mz * sth + mx * cth * cphi, -mx * cth * sphi - my * sth,
        )
        self.tau_cont_v = [a + b + c + d for a, b, c, d in zip(Ma, Cn, Dn, g)]

    def jt(self, vec) -> list:
        """Jᵀ applied to an earth-frame wrench: [Rᵀ v1 ; T_Θᵀ v2]."""
        R, T = self._R, self._T
        a0, a1, a2, b0, b1, b2 = vec
        return [
            R[0][0] * a0 + R[1][0] * a1 + R[2][0] * a2,
            R[0][1] * a0 + R[1][1] * a1 + R[2][1] * a2,
            R[0][2] * a0 + R[1][2] * a1 + R[2][2] * a2,
            b0,
            T[0][1] * b0 + T[1][1] * b1 + T[2][1] * b2,
            T[0][2] * b0 + T[1][2] * b1 + T[2][2] * b2,
        ]


def floats(v) -> list:
    """A sequence as a list of Python floats (numpy scalars are several times slower in arithmetic)."""
    return v.tolist() if isinstance(v, np.ndarray) else [float(x) for x in v]


def norm(v) -> float:
    """Euclidean norm of a short float sequence."""
    return math.sqrt(sum([x * x for x in v]))
