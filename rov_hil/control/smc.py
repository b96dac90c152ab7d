"""Fixed-gain sliding-mode controller, the baseline of Hoang & Kreuzer eq. 15-17.

    τ = τ_cont − K sat(s),   K_ii > |δ_i| + ε,   τ_v = Jᵀ τ

The gains K must bound the uncertainty in advance — exactly the prior knowledge the adaptive
controller (:mod:`rov_hil.control.asmc`) does without.
"""

from __future__ import annotations

import math

import numpy as np

from rov_hil.control.body_form import NominalTerms, SlidingTerms, floats as _floats
from rov_hil.control.gains import SMCGains
from rov_hil.control.reference import ReferenceSample
from rov_hil.control.sliding import ControlOutput, sat, sliding_state, tau_cont
from rov_hil.model import VehicleModel

_TWO_OVER_PI = 2.0 / math.pi


class SMC:
    """Fixed-gain SMC on the nominal model."""

    name = "smc"
    adaptive = False

    def __init__(self, model: VehicleModel, gains: SMCGains):
        self.model = model
        self._nom = NominalTerms.from_model(model)
        self.set_gains(gains)

    def reset(self) -> None:
        """Stateless: nothing to restore."""

    def set_gains(self, gains: SMCGains) -> None:
        self.gains = gains
        self._lam, self._k, self._c = gains.lam.tolist(), gains.k.tolist(), gains.sat_slope.tolist()
        self._damp_reference = gains.damp_reference

    def update(self, t: float, dt: float, eta, nu, ref: ReferenceSample, saturated: bool = False) -> ControlOutput:
        st = SlidingTerms(self._nom, _floats(eta), _floats(nu), ref.eta.tolist(), ref.eta_dot.tolist(),
                          ref.eta_ddot.tolist(), self._lam, damp_reference=self._damp_reference)
        atan = math.atan
        fb = [-k * _TWO_OVER_PI * atan(c * si) for k, c, si in zip(self._k, self._c, st.s)]  # −K sat(s)
        assert st.tau_cont_v is not None  # computed by st's update above
        tau_v = [a + b for a, b in zip(st.tau_cont_v, st.jt(fb))]
        return ControlOutput(tau_v=np.array(tau_v), tau=None, s=np.array(st.s), rho=None)

    def tau_earth_route(self, eta, nu, ref: ReferenceSample) -> np.ndarray:
        """Eq. 15-17 through the earth-frame matrices (reference implementation for the tests)."""
        g = self.gains
        terms = self.model.earth_frame(np.asarray(eta, dtype=float), np.asarray(nu, dtype=float))
        st = sliding_state(np.asarray(eta, dtype=float), np.asarray(nu, dtype=float), terms.J, ref, g.lam)
        return terms.J.T @ (tau_cont(terms, st, g.damp_reference) - g.k * sat(st.s, g.sat_slope))
