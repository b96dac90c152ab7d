"""Robust adaptive sliding-mode controller (Hoang & Kreuzer eq. 18-21, with the corrected sign).

    τ   = τ_cont − K_pd s − (ρ̂0 + ρ̂1‖e‖ + ρ̂2‖ė‖) W_r sat(s)      (eq. 18-20, sat of eq. 17)
    dρ̂_i/dt = + c_i⁻¹ ‖s‖ φ_i,   φ = (1, ‖e‖, ‖ė‖)                 (eq. 21, sign corrected)
    τ_v = Jᵀ τ                                                    (eq. 7)

and, bounded as on a real vehicle (docs/control.md, "Beyond the paper"):

    dρ̂_i/dt = c_i⁻¹ ‖s‖ φ_i · [‖s‖ ≥ s_Δ] − σ (ρ̂_i − ρ̂_i,initial)   (eq. 21 with dead zone, σ-modification)
    ρ̂_i ← min(max(ρ̂_i, 0), ρ_i,max)                                (projection)

**Erratum.** The paper prints dρ̂_i/dt = −c_i⁻¹‖s‖φ_i. Working its proof through, the
term that cancels Σ c_i ρ̃_i dρ̂_i/dt against −‖s‖ Σ ρ̃_i φ_i needs the **+** sign: the estimated
bounds grow while the vehicle is off the surface. ``adaptation_sign=-1`` keeps the printed law for
comparison; its estimates only shrink and the robust term vanishes.

Integral action (beyond the paper, ``integral_1_s2``; zeros = the paper's surface): the surface
s = ė + Λe + Λ_I ξ with ξ = ∫e dt, so that the constant part of the sea is held by Λ_I ξ rather than
by a standing position error; τ_cont takes η̇_r = η̇_d − Λe − Λ_I ξ, η̈_r = η̈_d − Λė − Λ_I e. ξ is
bounded (``integral_limit`` on |Λ_I ξ|), frozen while the allocator saturates, emptied at a mode
change (:meth:`ASMC.on_mode_change`) and at :meth:`ASMC.reset` (:func:`integrate_error`). η̈_r takes
Λ_I e on every tick, including those where ξ is held at its bound or frozen (then ξ̇ = 0): feeding
the rate ξ actually took would step the thrust by M_0 Λ_I e whenever the clamp or the freeze
switches (docs/control.md, "Integral action").

Bounded adaptation (beyond the paper, each a configured switch): dead zone (no adaptation while
‖s‖ < s_Δ), projection onto [0, ρ_max], σ-leakage toward the initial estimate, and no growth while
the allocator saturates. :meth:`ASMC.reset` restores the initial estimates — it never zeroes them.
W_r (``axis_scale``) weighs the robust term per axis (W_r = I is the paper's law).

The hot path evaluates the law in the body frame (:mod:`rov_hil.control.body_form`); the
earth-frame matrix route of eq. 4 is :meth:`ASMC.tau_earth_route`, held equal in the tests. Where
numba imports, the same body-frame steps run compiled (:mod:`rov_hil.control.asmc_kernels`), the
code here their oracle and fallback.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rov_hil.control.body_form import NominalTerms, SlidingTerms, floats as _floats, norm
from rov_hil.control.gains import ASMCGains
from rov_hil.control.reference import ReferenceSample
from rov_hil.control.sliding import ControlOutput, sat, sliding_state, tau_cont
from rov_hil.jit import kernels
from rov_hil.model import VehicleModel

_TWO_OVER_PI = 2.0 / math.pi


def _load_kernels():
    """The compiled kernels of this module (:mod:`rov_hil.control.asmc_kernels`), imported when first built (numba)."""
    from rov_hil.control import asmc_kernels  # noqa: PLC0415

    return asmc_kernels


@dataclass
class ASMCState:
    """Mutable state of the ASMC: the bound estimates ρ̂ = (ρ̂0, ρ̂1, ρ̂2) and the integral of the
    error ξ = ∫e dt of the integral surface (zeros without one)."""

    rho: np.ndarray
    xi: np.ndarray = field(default_factory=lambda: np.zeros(6))


def adaptation_rate(gains: ASMCGains, s_norm: float, phi, rho, saturated: bool) -> tuple[float, ...]:
    """dρ̂/dt of eq. 21 (sign per ``gains.adaptation_sign``) with dead zone, leakage and anti-windup.

        dρ̂_i/dt = ±c_i⁻¹ ‖s‖ φ_i · [‖s‖ ≥ s_Δ] − σ (ρ̂_i − ρ̂_i,initial)

    with s_Δ = ``dead_zone`` (inside it only the leakage acts) and σ = ``leakage``; while the
    allocator saturates (``freeze_when_saturated``) a rate is never positive. Pure function on
    plain floats (:meth:`ASMC.update` calls it every tick); the caller integrates and projects.
    """
    rate: tuple[float, ...]
    if s_norm < gains.dead_zone:
        rate = (0.0, 0.0, 0.0)
    else:
        sg = gains.adaptation_sign * s_norm
        rate = tuple([sg * f * ci for f, ci in zip(phi, gains.adapt_rate_gain)])  # ±c_i⁻¹ ‖s‖ φ_i
    if gains.leakage > 0.0:  # σ-modification
        sigma = gains.leakage
        rate = tuple([r - sigma * (x - x0) for r, x, x0 in zip(rate, rho, gains.rho_initial_floats)])
    if saturated and gains.freeze_when_saturated:
        rate = tuple([min(r, 0.0) for r in rate])  # never grow while the thrusters cannot deliver
    return rate


def integrate_error(gains: ASMCGains, xi, e, dt: float, saturated: bool) -> list[float]:
    """ξ after one tick of the integral surface: ξ_i ← clamp(ξ_i + dt e_i, ±integral_limit_i/Λ_I,i).

    Frozen while the allocator saturates (with ``freeze_when_saturated``, as ρ̂: anti-windup) and
    where Λ_I,i = 0; a step that is not finite (an infinite or NaN error) keeps the previous ξ_i, so
    one bad tick cannot poison the integral nor throw it to its bound. Pure function on plain
    floats (explicit Euler, as ρ̂).
    """
    if saturated and gains.freeze_when_saturated:
        return list(xi)
    out = []
    for x, ei, li, lim in zip(xi, e, gains.integral.tolist(), gains.xi_limit):
        if li != 0.0:
            y = x + dt * ei
            if math.isfinite(y):
                x = min(max(y, -lim), lim)
        out.append(x)
    return out


def project(rho, rho_max) -> np.ndarray:
    """Projection onto [0, ρ_max] (the proof assumes ρ̂ ≥ 0)."""
    return np.minimum(np.maximum(np.asarray(rho, dtype=float), 0.0), rho_max)


class ASMC:
    """Adaptive sliding-mode controller.

    Parameters
    ----------
    model : VehicleModel
        The *nominal* model (M_0, C_0, D_0, g_0).
    gains : ASMCGains
    """

    name = "asmc"
    adaptive = True

    def __init__(self, model: VehicleModel, gains: ASMCGains):
        self.model = model
        self._nom = NominalTerms.from_model(model)
        # the compiled step (rov_hil.control.asmc_kernels) and the packed model, or None
        k = kernels(_load_kernels)
        self._kernel: Any = None if k is None else (k.asmc_step, k.pack_model(self._nom), k.pack_gains)
        self.set_gains(gains)
        self.reset()
        if self._kernel is not None:  # numba loads a kernel on its first call: here, not on a tick
            step, c, _ = self._kernel
            z = np.zeros(6)
            step(c, self._g, z, z, z, z, z, np.zeros(3), z, 0.005, False)

    def reset(self) -> None:
        """Restore the initial bound estimates (never zero them) and empty the integral."""
        self.state = ASMCState(self.gains.rho_initial.astype(float).copy())
        self._rho = self.state.rho.tolist()

    def on_mode_change(self) -> None:
        """A new reference (a mode change, an arming): the integral starts empty; ρ̂, what was learnt
        of the sea, is kept."""
        self.state.xi = np.zeros(6)

    def set_gains(self, gains: ASMCGains) -> None:
        """Swap gains live (parameter protocol); ρ̂ is kept, projected to the new bounds, and Λ_I ξ
        (ξ's share of s) within the new limit."""
        old: ASMCGains | None = getattr(self, "gains", None)  # None: from __init__, before the state
        self.gains = gains
        g = gains
        self._lam = g.lam.tolist()
        self._kpd = g.k_pd.tolist()
        self._c = g.sat_slope.tolist()
        self._w = g.axis_scale.tolist()
        self._rmax = g.rho_max.tolist()
        self._damp_reference = g.damp_reference
        self._g = None if self._kernel is None else self._kernel[2](g)  # the gains packed for the kernel
        if old is not None:
            self.state.rho = project(self._rho, g.rho_max)  # ρ̂ is kept, within the new bounds
            self._rho = self.state.rho.tolist()
            # ξ too: Λ_I ξ, its share of s, kept across a new Λ_I (no step in s), within the new limit
            self.state.xi = np.array([min(max(x * a / b if a > 0.0 and b > 0.0 else 0.0, -lim), lim)
                                      for x, a, b, lim in zip(self.state.xi.tolist(), old.integral.tolist(),
                                                              g.integral.tolist(), g.xi_limit)])

    @property
    def rho(self) -> np.ndarray:
        return np.array(self._rho)

    def update(self, t: float, dt: float, eta, nu, ref: ReferenceSample, saturated: bool = False) -> ControlOutput:
        """One control step; adapts ρ̂ over ``dt`` (explicit Euler, then projection)."""
        if self._kernel is not None:
            return self._update_compiled(dt, eta, nu, ref, saturated)
        return self._update_readable(dt, eta, nu, ref, saturated)

    def _update_readable(self, dt: float, eta, nu, ref: ReferenceSample, saturated: bool) -> ControlOutput:
        """:meth:`update` on Python floats through :class:`~rov_hil.control.body_form.SlidingTerms`."""
        g = self.gains
        integral = g.integral_on
        xi = self.state.xi.tolist() if integral else None
        st = SlidingTerms(self._nom, _floats(eta), _floats(nu), ref.eta.tolist(), ref.eta_dot.tolist(),
                          ref.eta_ddot.tolist(), self._lam, damp_reference=self._damp_reference,
                          lam_i=g.integral.tolist() if integral else None, xi=xi)
        s = st.s
        e_norm, ed_norm, s_norm = norm(st.e), norm(st.e_dot), norm(s)
        rho = self._rho
        k = rho[0] + rho[1] * e_norm + rho[2] * ed_norm
        atan = math.atan
        # earth-frame feedback −K_pd s − (ρ̂·φ) W_r sat(s)   (eq. 19-20, sat of eq. 17)
        fb = [-kp * si - k * wi * _TWO_OVER_PI * atan(ci * si) for kp, si, wi, ci in zip(self._kpd, s, self._w, self._c)]
        assert st.tau_cont_v is not None  # computed by st's update above
        tau_v = [a + b for a, b in zip(st.tau_cont_v, st.jt(fb))]  # τ_v = Jᵀ(τ_cont + fb)
        # dρ̂_i/dt = ±c_i⁻¹ ‖s‖ φ_i with dead zone, leakage, anti-windup; then projection
        rate = adaptation_rate(g, s_norm, (1.0, e_norm, ed_norm), rho, saturated)
        self._rho = [min(max(x + dt * r, 0.0), m) for x, r, m in zip(rho, rate, self._rmax)]
        self.state.rho = np.array(self._rho)
        if xi is not None:
            self.state.xi = np.array(integrate_error(g, xi, st.e, dt, saturated))
        return ControlOutput(tau_v=np.array(tau_v), tau=None, s=np.array(s), rho=self.state.rho.copy())

    def _update_compiled(self, dt: float, eta, nu, ref: ReferenceSample, saturated: bool) -> ControlOutput:
        """:meth:`update` by :func:`rov_hil.control.asmc_kernels.asmc_step` (the same steps, compiled).

        At the Euler-angle singularity the kernel computes nothing and the readable route raises.
        """
        step, c, _ = self._kernel
        f = np.asarray
        ok, tau_v, s, rho, xi = step(c, self._g, f(eta, dtype=float), f(nu, dtype=float), f(ref.eta, dtype=float),
                                     f(ref.eta_dot, dtype=float), f(ref.eta_ddot, dtype=float), np.array(self._rho),
                                     self.state.xi, float(dt), bool(saturated))
        if not ok:
            return self._update_readable(dt, eta, nu, ref, saturated)  # raises SingularityError
        self._rho = rho.tolist()
        self.state.rho = rho
        self.state.xi = xi  # ξ as given where there is no integral
        return ControlOutput(tau_v=tau_v, tau=None, s=s, rho=rho.copy())

    def tau_earth_route(self, eta, nu, ref: ReferenceSample) -> np.ndarray:
        """The same law through the earth-frame matrices of eq. 4 (no adaptation step): τ_v = Jᵀτ; on
        the integral surface with ξ integrating freely (ξ̇ = e, as a tick of :meth:`update` within ξ's bound).

        Reference implementation for the tests; the hot path is :meth:`update`.
        """
        g = self.gains
        terms = self.model.earth_frame(np.asarray(eta, dtype=float), np.asarray(nu, dtype=float))
        st = sliding_state(np.asarray(eta, dtype=float), np.asarray(nu, dtype=float), terms.J, ref, g.lam,
                           g.integral if g.integral_on else None, self.state.xi)
        phi = np.array([1.0, np.linalg.norm(st.e), np.linalg.norm(st.e_dot)])
        tau = tau_cont(terms, st, g.damp_reference) - g.k_pd * st.s - float(np.array(self._rho) @ phi) * g.axis_scale * sat(st.s, g.sat_slope)
        return terms.J.T @ tau
