"""Truth plant of the simulated vehicle: Fossen 6-DOF rigid body in water, integrated by RK4.

    M ν̇ + C(ν) ν + D(ν) ν + g(η) + d(t) = τ_v = B u,    η̇ = J(η) ν        (paper eq. 1)

RK4 (Butcher's classical tableau, as :func:`firmware_sim.integrate.rk4_step`) runs on plain floats;
the generic numpy version is the cross-check in the tests. Where numba imports, the step runs
compiled (:mod:`firmware_sim.plant_kernels`, the same operations), this float code its oracle.

The plant has its own :class:`~rov_hil.model.VehicleParams` (perturbed from the controller's nominal
ones, :mod:`firmware_sim.truth`). The right-hand side is written out for speed — C(ν)ν uses
m2c of the total mass matrix (m2c is linear in M, so m2c(M_RB) + m2c(M_A) = m2c(M_RB + M_A)) — and is
cross-checked against :class:`rov_hil.model.VehicleModel` in the tests.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from firmware_sim.disturbance import HarmonicDisturbance
from rov_hil.jit import kernels
from rov_hil.model import VehicleModel, VehicleParams

_cos, _sin = math.cos, math.sin


def _load_kernels():
    """The compiled kernels of this module (:mod:`firmware_sim.plant_kernels`), imported when first built (numba)."""
    from firmware_sim import plant_kernels  # noqa: PLC0415

    return plant_kernels


class TruthPlant:
    """State x = [η (6), ν (6)] of the true vehicle; thrust wrench held constant over a step (ZOH).

    Parameters
    ----------
    params : VehicleParams
        The truth parameters.
    disturbance : HarmonicDisturbance, optional
        d(t); none by default.
    eta0, nu0 : (6,) arrays, optional
        Initial pose and body velocity.
    """

    def __init__(self, params: VehicleParams, disturbance: HarmonicDisturbance | None = None, eta0=None, nu0=None):
        self.params = params
        self.model = VehicleModel(params)
        self.disturbance = disturbance or HarmonicDisturbance.none()
        M = self.model.M
        self._Ms = 0.5 * (M + M.T)
        self._Minv = self.model.M_inv
        self._dl = np.asarray(params.linear_damping, dtype=float)
        self._dq = np.asarray(params.quadratic_damping, dtype=float)
        W, B = float(params.weight), float(params.buoyancy)
        self._wb = W - B
        xg, yg, zg = np.asarray(params.r_g, dtype=float).tolist()
        xb, yb, zb = np.asarray(params.r_b, dtype=float).tolist()
        self._mx = xg * W - xb * B
        self._my = yg * W - yb * B
        self._mz = zg * W - zb * B
        self.t = 0.0
        self.x = np.zeros(12)
        if eta0 is not None:
            self.x[:6] = eta0
        if nu0 is not None:
            self.x[6:] = nu0
        self._nu_dot: np.ndarray | None = None
        self._d_cache: tuple[float | None, Any] = (None, None)
        self._tau = [0.0] * 6
        self._Ms_l = self._Ms.tolist()
        is_diag = np.count_nonzero(self._Ms - np.diag(np.diag(self._Ms))) == 0
        self._diag = np.diag(self._Ms).tolist() if is_diag else None
        self._diag_inv = (1.0 / np.diag(self._Ms)).tolist() if is_diag else None
        self._Minv_l = self._Minv.tolist()
        self._dl_l = self._dl.tolist()
        self._dq_l = self._dq.tolist()
        self._consts: tuple[Any, ...] = (self._diag, self._diag_inv, self._wb, self._mx, self._my, self._mz, self._dl_l, self._dq_l)
        d = self.disturbance
        self._dist = (d.constant.tolist(), d.amplitude.tolist(), d.frequency.tolist(), d.phase.tolist())
        k = kernels(_load_kernels)  # the compiled step, or None: the readable one below
        self._kernel = None if k is None else (k.rk4_step, k.pack(
            self._Ms, self._Minv, self._diag, self._diag_inv, self._dl, self._dq, self._wb, self._mx, self._my,
            self._mz, *self._dist))
        if self._kernel is not None:  # numba loads a kernel on its first call: here, not on a tick
            self._kernel[0](self._kernel[1], np.zeros(12), 0.0, 1e-3, np.zeros(6))

    @property
    def eta(self) -> np.ndarray:
        return self.x[:6].copy()

    @property
    def nu(self) -> np.ndarray:
        return self.x[6:].copy()

    def restoring(self, phi: float, theta: float) -> np.ndarray:
        """g(η) of the truth parameters (Fossen 2021 eq. 4.6)."""
        cphi, sphi = math.cos(phi), math.sin(phi)
        cth, sth = math.cos(theta), math.sin(theta)
        wb, mx, my, mz = self._wb, self._mx, self._my, self._mz
        return np.array(
            [
                wb * sth,
                -wb * cth * sphi,
                -wb * cth * cphi,
                -my * cth * cphi + mz * cth * sphi,
                mz * sth + mx * cth * cphi,
                -mx * cth * sphi - my * sth,
            ]
        )

    def derivative(self, t: float, x, tau_v) -> np.ndarray:
        """ẋ = [J(η)ν, M⁻¹(τ_v − C(ν)ν − D(ν)ν − g(η) − d(t))] as an array."""
        xl = x.tolist() if isinstance(x, np.ndarray) else list(x)
        tl = tau_v.tolist() if isinstance(tau_v, np.ndarray) else list(tau_v)
        return np.array(self._rhs(t, xl, tl))

    def _dist_at(self, t: float) -> tuple:
        """d(t) on floats (the harmonic + constant disturbance)."""
        d0, d1, om, ph = self._dist
        sin = math.sin
        return tuple(a0 + a1 * sin(w0 * t + p0) for a0, a1, w0, p0 in zip(d0, d1, om, ph))

    def _rhs(self, t: float, x: list, tau: list, dist: tuple | None = None) -> list:
        """Right-hand side on plain floats (no numpy scalars: this is the simulator's hot path).

        ``dist`` is d(t) when the caller already has it (RK4 evaluates two stages at t + h/2).
        """
        _, _, _, phi, theta, psi, u, v, w, p, q, r = x
        cphi, sphi = _cos(phi), _sin(phi)
        cth, sth = _cos(theta), _sin(theta)
        cpsi, spsi = _cos(psi), _sin(psi)
        diag, diag_inv, wb, mx, my, mz, dl, dq = self._consts
        # η̇ = J(η) ν (Fossen 2021 eq. 2.40)
        xd = cpsi * cth * u + (-spsi * cphi + cpsi * sth * sphi) * v + (spsi * sphi + cpsi * cphi * sth) * w
        yd = spsi * cth * u + (cpsi * cphi + sphi * sth * spsi) * v + (-cpsi * sphi + sth * spsi * cphi) * w
        zd = -sth * u + cth * sphi * v + cth * cphi * w
        tth = sth / cth
        phid = p + sphi * tth * q + cphi * tth * r
        thd = cphi * q - sphi * r
        psid = (sphi * q + cphi * r) / cth
        # C(ν)ν by m2c: a = M ν; Cν = [−a1 × ν2 ; −a1 × ν1 − a2 × ν2]
        if diag is not None:  # diagonal M (CG at CO, diagonal added mass): 6 products instead of 36
            m0, m1, m2, m3, m4, m5 = diag
            a1x, a1y, a1z, a2x, a2y, a2z = m0 * u, m1 * v, m2 * w, m3 * p, m4 * q, m5 * r
        else:
            a1x, a1y, a1z, a2x, a2y, a2z = [
                m0 * u + m1 * v + m2 * w + m3 * p + m4 * q + m5 * r for m0, m1, m2, m3, m4, m5 in self._Ms_l
            ]
        # g(η) (Fossen 2021 eq. 4.6), D(ν)ν, d(t): the net force per axis, unrolled
        l0, l1, l2, l3, l4, l5 = dl
        k0, k1, k2, k3, k4, k5 = dq
        e0, e1, e2, e3, e4, e5 = self._dist_at(t) if dist is None else dist
        t0, t1, t2, t3, t4, t5 = tau
        cc = cth * cphi
        cs = cth * sphi
        f0 = t0 + (a1y * r - a1z * q) - (l0 + k0 * abs(u)) * u - wb * sth - e0
        f1 = t1 + (a1z * p - a1x * r) - (l1 + k1 * abs(v)) * v + wb * cs - e1
        f2 = t2 + (a1x * q - a1y * p) - (l2 + k2 * abs(w)) * w + wb * cc - e2
        f3 = t3 + (a1y * w - a1z * v) + (a2y * r - a2z * q) - (l3 + k3 * abs(p)) * p - (-my * cc + mz * cs) - e3
        f4 = t4 + (a1z * u - a1x * w) + (a2z * p - a2x * r) - (l4 + k4 * abs(q)) * q - (mz * sth + mx * cc) - e4
        f5 = t5 + (a1x * v - a1y * u) + (a2x * q - a2y * p) - (l5 + k5 * abs(r)) * r - (-mx * cs - my * sth) - e5
        if diag is not None:
            i0, i1, i2, i3, i4, i5 = diag_inv
            return [xd, yd, zd, phid, thd, psid, i0 * f0, i1 * f1, i2 * f2, i3 * f3, i4 * f4, i5 * f5]
        acc = [m0 * f0 + m1 * f1 + m2 * f2 + m3 * f3 + m4 * f4 + m5 * f5 for m0, m1, m2, m3, m4, m5 in self._Minv_l]
        return [xd, yd, zd, phid, thd, psid] + acc

    def step(self, h: float, tau_v) -> None:
        """Advance the state by h seconds with the body wrench τ_v held constant (RK4).

        With numba, :func:`firmware_sim.plant_kernels.rk4_step` (the same steps, compiled) runs
        instead of the code below, and ν̇ at the end comes with it.
        """
        if self._kernel is not None:
            rk4, c = self._kernel
            self.x, self._nu_dot = rk4(c, np.asarray(self.x, dtype=float), float(self.t), float(h),
                                       np.asarray(tau_v, dtype=float))
            self.t = self.t + h
            self._tau = tau_v
            return
        tau = tau_v.tolist() if isinstance(tau_v, np.ndarray) else list(tau_v)
        x = self.x.tolist()
        t = self.t
        f = self._rhs
        hh = 0.5 * h
        d0 = self._d_cache[1] if self._d_cache[0] == t else self._dist_at(t)
        d_mid = self._dist_at(t + hh)
        d_end = self._dist_at(t + h)
        self._d_cache = (t + h, d_end)  # the next step starts where this one ends
        k1 = f(t, x, tau, d0)
        k2 = f(t + hh, [a + hh * b for a, b in zip(x, k1)], tau, d_mid)
        k3 = f(t + hh, [a + hh * b for a, b in zip(x, k2)], tau, d_mid)
        k4 = f(t + h, [a + h * b for a, b in zip(x, k3)], tau, d_end)
        h6 = h / 6.0
        self.x = np.array([a + h6 * (b1 + 2.0 * (b2 + b3) + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)])
        self.t = t + h
        self._tau = tau
        self._nu_dot = None  # computed on demand (IMU simulation)

    @property
    def nu_dot(self) -> np.ndarray:
        """ν̇ at the current state and the last applied wrench (for the IMU's specific force)."""
        if self._nu_dot is None:
            self._nu_dot = np.array(self._rhs(self.t, self.x.tolist(), list(self._tau))[6:])
        return self._nu_dot

    def kinetic_energy(self) -> float:
        """T = ½ νᵀ M ν [J] (conserved with no damping, thrust, disturbance or net restoring force)."""
        nu = self.x[6:]
        return 0.5 * float(nu @ self._Ms @ nu)
