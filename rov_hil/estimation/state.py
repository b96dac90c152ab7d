"""What an estimator hands the controller each tick."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rov_hil.contract.messages import Estimate

#: [m, rad] 1-σ reported while there is no estimate (finite, so the payload still encodes).
UNKNOWN_SIGMA = 1.0e6


@dataclass(frozen=True)
class EstimateState:
    """Estimated pose and velocity at time ``t`` with 1-σ and health.

    Attributes
    ----------
    eta : (6,) array
        [m, rad] η̂ = [x, y, z, φ, θ, ψ] in NED, angles wrapped to (−π, π].
    nu : (6,) array
        [m/s, rad/s] ν̂ = [u, v, w, p, q, r] in body FRD.
    sigma_eta : (6,) array
        [m, rad] 1-σ of η̂.
    health : int
        0 ok, 1 degraded (coasting), 2 bad (:mod:`rov_hil.estimation.health`).
    sensor_flags : int
        Why it is not ok: bit0 arm stale, bit1 IMU stale, bit2 depth stale.
    t : float
        [s] time the estimate refers to.
    sigma_nu : (6,) array
        [m/s, rad/s] 1-σ of ν̂.
    sensor_age : (3,) array
        [s] age of the last accepted arm, IMU and depth sample at ``t``.
    """

    eta: np.ndarray
    nu: np.ndarray
    sigma_eta: np.ndarray
    health: int
    sensor_flags: int
    t: float = 0.0
    sigma_nu: np.ndarray = field(default_factory=lambda: np.zeros(6))
    sensor_age: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def to_message(self, seq: int, t_publish: float) -> Estimate:
        """The contract payload (t_sample = the estimate's time, t_publish given)."""
        return Estimate(
            seq=seq,
            t_sample=self.t,
            t_publish=t_publish,
            eta=np.array(self.eta, dtype=float),
            nu=np.array(self.nu, dtype=float),
            sigma_eta=np.array(self.sigma_eta, dtype=float),
            health=int(self.health),
            sensor_flags=int(self.sensor_flags),
            sensor_age=np.array(self.sensor_age, dtype=float),
        )
