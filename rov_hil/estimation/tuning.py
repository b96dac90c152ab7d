"""Estimator tuning from the ``[estimator]`` table of a vehicle config (absent keys take defaults)."""

from __future__ import annotations

from dataclasses import dataclass

from rov_hil.errors import ConfigError

KINDS = ("ekf", "ukf", "truth")


@dataclass(frozen=True)
class EstimatorTuning:
    """Tuning of the Kalman estimators.

    Attributes
    ----------
    kind : str
        Default estimator for :func:`rov_hil.estimation.make_estimator`: ``ekf``, ``ukf`` or ``truth``.
    fusion_delay_s : float
        [s] the filter fuses on a horizon this far behind the step time, so samples that arrive late
        (up to this latency) are still fused at their own time stamp; the output is predicted from
        the horizon to the step time with the IMU. Must be ≥ the largest sensor latency.
    covariance_interval_s : float
        [s] longest covariance prediction without an update in between.
    position_sigma_m, attitude_sigma_rad, velocity_sigma_m_s : float
        [m], [rad], [m/s] initial 1-σ (after reset or start-up from the first arm sample).
    gyro_bias_sigma_rad_s, accel_bias_sigma_m_s2 : float or None
        [rad/s], [m/s²] initial bias 1-σ; None takes the IMU spec's turn-on bias.
    gate_probability : float
        [-] Mahalanobis gate: a measurement is rejected when its normalised innovation squared
        exceeds the chi-square quantile of this probability for its dimension.
    reacquire_after_rejections : int
        [-] after this many consecutive arm rejections the pose is re-initialised from the arm
        (the filter, not the arm, is then presumed wrong).
    arm_stale_s, arm_bad_s, imu_stale_s, imu_bad_s, depth_stale_s, depth_bad_s : float
        [s] health timeouts on the age of the last accepted sample: past ``*_stale_s`` the estimate
        is degraded (the filter coasts on its prediction, control goes on), past ``*_bad_s`` it is
        bad (thrusters neutral, estimator failsafe).
    position_sigma_bad_m : float
        [m] position 1-σ beyond which the estimate is reported bad (diverged).
    coast_accel_sigma_m_s2, coast_gyro_sigma_rad_s : float
        [m/s²], [rad/s] how far the true specific force and angular rate may be from the held IMU
        signal while the filter predicts past its newest IMU sample (the IMU late or silent). Over
        such a stretch the process noise densities are these times √(1 s), so the covariance grows
        with the unknown input, not with the sensor's noise density alone.
    ukf_alpha, ukf_beta, ukf_kappa : float
        [-] Van der Merwe scaled sigma-point parameters of the UKF.
    """

    kind: str = "ekf"
    fusion_delay_s: float = 0.015
    covariance_interval_s: float = 0.01
    position_sigma_m: float = 0.05
    attitude_sigma_rad: float = 0.02
    velocity_sigma_m_s: float = 0.1
    gyro_bias_sigma_rad_s: float | None = None
    accel_bias_sigma_m_s2: float | None = None
    gate_probability: float = 0.9999
    reacquire_after_rejections: int = 25
    arm_stale_s: float = 0.1
    arm_bad_s: float = 3.0
    imu_stale_s: float = 0.02
    imu_bad_s: float = 0.2
    depth_stale_s: float = 0.25
    depth_bad_s: float = 2.0
    position_sigma_bad_m: float = 0.25
    coast_accel_sigma_m_s2: float = 0.5
    coast_gyro_sigma_rad_s: float = 0.05
    ukf_alpha: float = 1.0
    ukf_beta: float = 2.0
    ukf_kappa: float = 0.0

    @classmethod
    def from_config(cls, vehicle_config=None) -> "EstimatorTuning":
        if vehicle_config is None:
            return cls()
        s = vehicle_config.section("estimator", required=False)
        d = cls()
        kind = s.string("kind", d.kind)
        if kind not in KINDS:
            raise ConfigError(
                f"{vehicle_config.source}: estimator.kind must be one of {', '.join(KINDS)}, got {kind!r}"
            )

        def opt(key):
            return s.number(key, lo=0.0, strict_lo=True) if s.has(key) else None

        tuning = cls(
            kind=kind,
            fusion_delay_s=s.number("fusion_delay_s", d.fusion_delay_s, lo=0.0),
            covariance_interval_s=s.number("covariance_interval_s", d.covariance_interval_s, lo=0.0, strict_lo=True),
            position_sigma_m=s.number("position_sigma_m", d.position_sigma_m, lo=0.0, strict_lo=True),
            attitude_sigma_rad=s.number("attitude_sigma_rad", d.attitude_sigma_rad, lo=0.0, strict_lo=True),
            velocity_sigma_m_s=s.number("velocity_sigma_m_s", d.velocity_sigma_m_s, lo=0.0, strict_lo=True),
            gyro_bias_sigma_rad_s=opt("gyro_bias_sigma_rad_s"),
            accel_bias_sigma_m_s2=opt("accel_bias_sigma_m_s2"),
            gate_probability=s.number("gate_probability", d.gate_probability, lo=0.5, hi=1.0 - 1e-12),
            reacquire_after_rejections=int(
                s.number("reacquire_after_rejections", d.reacquire_after_rejections, lo=1.0)
            ),
            arm_stale_s=s.number("arm_stale_s", d.arm_stale_s, lo=0.0, strict_lo=True),
            arm_bad_s=s.number("arm_bad_s", d.arm_bad_s, lo=0.0, strict_lo=True),
            imu_stale_s=s.number("imu_stale_s", d.imu_stale_s, lo=0.0, strict_lo=True),
            imu_bad_s=s.number("imu_bad_s", d.imu_bad_s, lo=0.0, strict_lo=True),
            depth_stale_s=s.number("depth_stale_s", d.depth_stale_s, lo=0.0, strict_lo=True),
            depth_bad_s=s.number("depth_bad_s", d.depth_bad_s, lo=0.0, strict_lo=True),
            position_sigma_bad_m=s.number("position_sigma_bad_m", d.position_sigma_bad_m, lo=0.0, strict_lo=True),
            coast_accel_sigma_m_s2=s.number("coast_accel_sigma_m_s2", d.coast_accel_sigma_m_s2, lo=0.0),
            coast_gyro_sigma_rad_s=s.number("coast_gyro_sigma_rad_s", d.coast_gyro_sigma_rad_s, lo=0.0),
            ukf_alpha=s.number("ukf_alpha", d.ukf_alpha, lo=0.0, strict_lo=True),
            ukf_beta=s.number("ukf_beta", d.ukf_beta, lo=0.0),
            ukf_kappa=s.number("ukf_kappa", d.ukf_kappa),
        )
        s.check_keys()
        for name in ("arm", "imu", "depth"):
            stale, bad = getattr(tuning, f"{name}_stale_s"), getattr(tuning, f"{name}_bad_s")
            if bad < stale:
                raise ConfigError(
                    f"{vehicle_config.source}: estimator.{name}_bad_s = {bad} must be ≥ {name}_stale_s = {stale}"
                )
        return tuning
