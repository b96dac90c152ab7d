"""The estimator that is not one: it passes the simulator's true state through (tests, baselines)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rov_hil.contract.messages import ArmJoints, DepthSample, Estimate, ImuSample, SimTruth
from rov_hil.estimation.health import HEALTH_BAD, HEALTH_DEGRADED, HEALTH_OK
from rov_hil.estimation.state import UNKNOWN_SIGMA, EstimateState
from rov_hil.estimation.tuning import EstimatorTuning
from rov_hil.kinematics import wrap_angle

#: the truth stands for every sensor: all flags set while it is late
_ALL_SENSORS = 0b111


class TruthEstimator:
    """Same interface as :class:`rov_hil.estimation.filter.KalmanEstimator`; returns ``Inputs.truth``.

    The newest true state is held (angles wrapped to (−π, π], as every estimate); the health follows its age as a sensor's would: DEGRADED once
    it is older than ``stale_s`` (the held state is what the controller coasts on), BAD beyond
    ``bad_s`` or before the first one. The sensor lists are ignored.

    Parameters
    ----------
    stale_s, bad_s : float
        [s] age of the newest ``sim/truth`` at which the estimate turns degraded, and bad.
    """

    kind = "truth"

    def __init__(self, stale_s: float = 0.05, bad_s: float = 0.1):
        if not 0.0 < stale_s <= bad_s:
            raise ValueError(f"truth estimator: need 0 < stale_s ({stale_s}) ≤ bad_s ({bad_s})")
        self.stale_s = float(stale_s)
        self.bad_s = float(bad_s)
        self._last: SimTruth | None = None
        self._state: EstimateState | None = None

    @classmethod
    def from_config(cls, vehicle_config=None, stale_s: float | None = None) -> "TruthEstimator":
        """Bad after the vehicle's IMU bad timeout (the truth stands in for the IMU); degraded after
        ``stale_s`` (default 50 ms), at most that."""
        bad = EstimatorTuning.from_config(vehicle_config).imu_bad_s
        return cls(min(0.05 if stale_s is None else stale_s, bad), bad)

    def reset(self, eta0=None, nu0=None, t0: float | None = None) -> None:
        """Forget the held state (the truth is the state: there is no initial estimate to restore)."""
        self._last = None
        self._state = None

    def step(self, t: float, arm: Sequence[ArmJoints] = (), imu: Sequence[ImuSample] = (),
             depth: Sequence[DepthSample] = (), truth: SimTruth | None = None) -> EstimateState:
        if truth is not None:
            self._last = truth
        last = self._last
        if last is None:
            unknown = np.full(6, UNKNOWN_SIGMA)
            state = EstimateState(np.zeros(6), np.zeros(6), unknown, HEALTH_BAD, _ALL_SENSORS, t, unknown)
        else:
            age = t - last.t_sample
            health = HEALTH_OK if age <= self.stale_s else HEALTH_DEGRADED if age <= self.bad_s else HEALTH_BAD
            eta = np.array(last.eta, dtype=float)
            eta[3:] = wrap_angle(eta[3:])
            state = EstimateState(eta, np.array(last.nu, dtype=float), np.zeros(6), health,
                                  0 if health == HEALTH_OK else _ALL_SENSORS, t, np.zeros(6),
                                  np.full(3, max(age, 0.0)))
        self._state = state
        return state

    def to_message(self, seq: int, t: float) -> Estimate:
        if self._state is None:
            unknown = np.full(6, UNKNOWN_SIGMA)
            return EstimateState(np.zeros(6), np.zeros(6), unknown, HEALTH_BAD, _ALL_SENSORS, t,
                                 unknown).to_message(seq, t)
        return self._state.to_message(seq, t)
