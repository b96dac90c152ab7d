"""PID position/attitude hold with restoring-force compensation — the ArduSub-style baseline.

    τ = −K_p e − K_i ∫e dt − K_d ė            (earth frame, angles of e wrapped)
    τ_v = Jᵀ τ + g_0(η)                        (restoring forces of the nominal model cancelled)

The integral is clamped to ``integral_limit`` (as K_i ∫e) and frozen while the allocator saturates.
No model feed-forward beyond g_0: that is what separates it from the sliding-mode controllers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rov_hil.control.body_form import NominalTerms, SlidingTerms, floats as _floats
from rov_hil.control.gains import PIDGains
from rov_hil.control.reference import ReferenceSample
from rov_hil.control.sliding import ControlOutput
from rov_hil.model import VehicleModel


@dataclass
class PIDState:
    """Integral of the pose error [m·s, rad·s]."""

    integral: np.ndarray


class PID:
    """Six-axis PID with restoring-force compensation."""

    name = "pid"
    adaptive = False

    def __init__(self, model: VehicleModel, gains: PIDGains):
        self.model = model
        self._nom = NominalTerms.from_model(model)
        self.gains = gains
        self.reset()

    def reset(self) -> None:
        """Restore the initial (empty) integral."""
        self.state = PIDState(np.zeros(6))

    def set_gains(self, gains: PIDGains) -> None:
        self.gains = gains

    def update(self, t: float, dt: float, eta, nu, ref: ReferenceSample, saturated: bool = False) -> ControlOutput:
        g = self.gains
        st = SlidingTerms(self._nom, _floats(eta), _floats(nu), ref.eta.tolist(), ref.eta_dot.tolist(),
                          ref.eta_ddot.tolist(), [1.0] * 6, with_model=False)
        e = np.array(st.e)
        e_dot = np.array(st.e_dot)
        if not saturated:
            lim = np.divide(g.integral_limit, g.ki, out=np.zeros(6), where=g.ki > 0)
            self.state.integral = np.clip(self.state.integral + dt * e, -lim, lim)
        tau = -g.kp * e - g.ki * self.state.integral - g.kd * e_dot
        tau_v = np.array(st.jt(tau.tolist())) + self.model.restoring(np.asarray(eta, dtype=float))
        return ControlOutput(tau_v=tau_v, tau=tau, s=e_dot + e, rho=None)
