"""State estimation: passive arm + IMU (+ depth) fused by a Kalman filter.

    est = make_estimator(vehicle_config, kind="ekf")
    state = est.step(t, arm, imu, depth)            # once per control tick
    msg = est.to_message(seq, t)

Kinds (lazy registry, like python-can's ``BACKENDS``): ``ekf`` (default, see ``docs/estimation.md``
for the EKF/UKF benchmark), ``ukf``, and ``truth`` (passes the simulator's true state through).
"""

from __future__ import annotations

from rov_hil.estimation.health import (
    FLAG_ARM_STALE,
    FLAG_DEPTH_STALE,
    FLAG_IMU_STALE,
    HEALTH_BAD,
    HEALTH_OK,
    HEALTH_DEGRADED,
    usable,
)
from rov_hil.estimation.state import EstimateState
from rov_hil.estimation.tuning import KINDS, EstimatorTuning


def _kalman(vehicle_config, core_kind: str):
    from rov_hil.arm import ArmGeometry
    from rov_hil.estimation.backends import EkfCore, UkfCore
    from rov_hil.estimation.filter import KalmanEstimator, process_noise
    from rov_hil.estimation.specs import SensorSpecs

    specs = SensorSpecs.from_config(vehicle_config)
    tuning = EstimatorTuning.from_config(vehicle_config)
    g = vehicle_config.params.g if vehicle_config is not None else 9.81
    noise = process_noise(specs)
    core: EkfCore | UkfCore
    if core_kind == "ekf":
        core = EkfCore(noise, g)
    else:
        core = UkfCore(noise, g, tuning.ukf_alpha, tuning.ukf_beta, tuning.ukf_kappa)
    return KalmanEstimator(ArmGeometry.from_config(vehicle_config), specs, tuning, core)


def _truth(vehicle_config):
    from rov_hil.estimation.truth import TruthEstimator

    return TruthEstimator.from_config(vehicle_config)


ESTIMATORS = {
    "ekf": lambda cfg: _kalman(cfg, "ekf"),
    "ukf": lambda cfg: _kalman(cfg, "ukf"),
    "truth": _truth,
}


def make_estimator(vehicle_config, kind: str | None = None):
    """Build an estimator for a vehicle.

    Parameters
    ----------
    vehicle_config : rov_hil.config.VehicleConfig
        Supplies ``[arm]``, ``[sensors.*]``, ``[estimator]`` (defaults where absent) and gravity.
    kind : {"ekf", "ukf", "truth"}, optional
        Default: ``estimator.kind`` of the config (``ekf``).

    Raises
    ------
    ValueError
        For an unknown kind (the message lists the known ones).
    """
    if kind is None:
        kind = EstimatorTuning.from_config(vehicle_config).kind
    if kind not in ESTIMATORS:
        raise ValueError(f"unknown estimator kind {kind!r}; known: {', '.join(ESTIMATORS)}")
    return ESTIMATORS[kind](vehicle_config)


__all__ = [
    "make_estimator",
    "ESTIMATORS",
    "KINDS",
    "EstimateState",
    "EstimatorTuning",
    "HEALTH_OK",
    "HEALTH_DEGRADED",
    "HEALTH_BAD",
    "FLAG_ARM_STALE",
    "FLAG_IMU_STALE",
    "FLAG_DEPTH_STALE",
    "usable",
]
