"""The estimator that is not one: it passes the simulator's true state through (tests, baselines)."""

from __future__ import annotations

import numpy as np

from rov_hil.contract.messages import ArmJoints, DepthSample, Estimate, ImuSample, SimTruth
from rov_hil.estimation.health import HEALTH_BAD, HEALTH_OK, HEALTH_STALE
from rov_hil.estimation.state import EstimateState
from rov_hil.kinematics import wrap_angle


class TruthEstimator:
    """Same interface as :class:`rov_hil.estimation.filter.KalmanEstimator`; returns ``truth``.

    A step without ``truth`` repeats the last true state with health STALE (BAD if there never was
    one). The sensor lists are ignored.
    """

    kind = "truth"

    def __init__(self):
        self._last: EstimateState | None = None

    def reset(self, eta0=None, nu0=None, t0: float | None = None) -> None:
        """Forget the last state; with η₀ given it becomes the state until the first truth."""
        self._last = None
        if eta0 is not None:
            nu = np.zeros(6) if nu0 is None else np.asarray(nu0, dtype=float)
            eta = np.array(eta0, dtype=float)
            eta[3:] = wrap_angle(eta[3:])
            self._last = EstimateState(eta, nu.copy(), np.zeros(6), HEALTH_OK, 0, 0.0 if t0 is None else t0)

    def step(self, t: float, arm: list[ArmJoints] = (), imu: list[ImuSample] = (),
             depth: list[DepthSample] = (), truth: SimTruth | None = None) -> EstimateState:
        if truth is None:
            if self._last is None:
                return EstimateState(np.zeros(6), np.zeros(6), np.zeros(6), HEALTH_BAD, 0, t)
            last = self._last
            return EstimateState(last.eta, last.nu, last.sigma_eta, HEALTH_STALE, 0, t)
        eta = np.array(truth.eta, dtype=float)
        eta[3:] = wrap_angle(eta[3:])
        self._last = EstimateState(eta, np.array(truth.nu, dtype=float), np.zeros(6), HEALTH_OK, 0, float(t))
        return self._last

    def to_message(self, seq: int, t: float) -> Estimate:
        if self._last is None:
            return EstimateState(np.zeros(6), np.zeros(6), np.zeros(6), HEALTH_BAD, 0, t).to_message(seq, t)
        return self._last.to_message(seq, t)
