"""Sensor specifications, read from the ``[sensors.*]`` tables of a vehicle config.

One description per sensor, shared by the simulated sensors (``firmware_sim.sensors``) and by the
estimator's noise models: a datasheet is what the filter designer tunes against. Missing tables or
keys take the defaults below (an MTi-300-class IMU, a 14-bit absolute encoder per joint, a
Bar30-class pressure sensor).

Noise conventions: a white-noise density N [unit/√Hz] sampled at f_s gives a per-sample standard
deviation N·√f_s; a bias random walk K [unit/s/√Hz, i.e. unit/√s per second] moves the bias by
K·√Δt per sample (IEEE Std 952 angle/velocity random walk and rate random walk).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rov_hil.errors import ConfigError

DEG = math.pi / 180.0
G0 = 9.80665  # [m/s²] standard gravity, for µg conversions only


@dataclass(frozen=True)
class ArmEncoderSpec:
    """Absolute joint encoders of the passive arm.

    Attributes
    ----------
    rate_hz : float
        [Hz] sample rate of all six joints (sampled together).
    latency_s : float
        [s] delay from sampling to publication.
    resolution_bits : int
        [-] encoder resolution; one count is 2π / 2**bits rad (mid-tread rounding).
    noise_rad : float
        [rad] 1-σ electrical noise before quantization.
    phase_s : float
        [s] time of the first sample after t = 0 (offset of the sample grid).
    """

    rate_hz: float = 100.0
    latency_s: float = 0.005
    resolution_bits: int = 14
    noise_rad: float = 5.0e-5
    phase_s: float = 0.0

    @property
    def step_rad(self) -> float:
        """[rad] one encoder count."""
        return 2.0 * math.pi / (1 << self.resolution_bits)

    @property
    def variance_rad2(self) -> float:
        """[rad²] per-joint measurement variance: noise² + step²/12 (uniform quantization error)."""
        return self.noise_rad**2 + self.step_rad**2 / 12.0


@dataclass(frozen=True)
class ImuSpec:
    """Strapdown IMU at the vehicle origin CO, axes aligned with the body frame FRD.

    Attributes
    ----------
    rate_hz, latency_s, phase_s : float
        [Hz], [s], [s] as for :class:`ArmEncoderSpec`.
    gyro_noise_density : float
        [rad/s/√Hz] angle random walk (MTi-300: 0.01 °/s/√Hz).
    accel_noise_density : float
        [m/s²/√Hz] velocity random walk (MTi-300: 60 µg/√Hz).
    gyro_bias_walk : float
        [rad/s²/√Hz] rate random walk of the gyro bias.
    accel_bias_walk : float
        [m/s³/√Hz] random walk of the accelerometer bias.
    gyro_bias_sigma : float
        [rad/s] 1-σ turn-on gyro bias.
    accel_bias_sigma : float
        [m/s²] 1-σ turn-on accelerometer bias.
    """

    rate_hz: float = 400.0
    latency_s: float = 0.001
    phase_s: float = 0.0
    gyro_noise_density: float = 0.01 * DEG
    accel_noise_density: float = 60e-6 * G0
    gyro_bias_walk: float = 2.0e-5
    accel_bias_walk: float = 1.0e-4
    gyro_bias_sigma: float = 0.2 * DEG
    accel_bias_sigma: float = 0.02


@dataclass(frozen=True)
class DepthSpec:
    """Pressure (depth) sensor.

    Attributes
    ----------
    enabled : bool
        Whether the vehicle carries one.
    rate_hz, latency_s, phase_s : float
        [Hz], [s], [s] as for :class:`ArmEncoderSpec`.
    noise_m : float
        [m] 1-σ depth noise.
    position_m : (3,) array
        [m] sensor position in the body frame.
    surface_z_m : float
        [m] NED z of the water surface; depth = z_sensor − surface_z.
    required : bool
        Whether a stale depth sensor degrades the overall estimator health.
    """

    enabled: bool = True
    rate_hz: float = 25.0
    latency_s: float = 0.01
    phase_s: float = 0.0025
    noise_m: float = 0.002
    position_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    surface_z_m: float = -1.0
    required: bool = False


@dataclass(frozen=True)
class LeakSpec:
    """Leak detector inside the hull (water probes read together); the supervisor's input, not the filter's.

    Attributes
    ----------
    enabled : bool
        Whether the vehicle carries one (the simulated vehicle then publishes it).
    rate_hz, phase_s : float
        [Hz], [s] as for :class:`ArmEncoderSpec`; the reading is published when taken.
    """

    enabled: bool = True
    rate_hz: float = 5.0
    phase_s: float = 0.0


@dataclass(frozen=True)
class SensorSpecs:
    """All sensor descriptions of one vehicle."""

    arm: ArmEncoderSpec = field(default_factory=ArmEncoderSpec)
    imu: ImuSpec = field(default_factory=ImuSpec)
    depth: DepthSpec = field(default_factory=DepthSpec)
    leak: LeakSpec = field(default_factory=LeakSpec)

    @classmethod
    def from_config(cls, vehicle_config=None) -> "SensorSpecs":
        """Read ``[sensors.arm]``, ``[sensors.imu]``, ``[sensors.depth]``, ``[sensors.leak]``; absent keys
        take defaults."""
        if vehicle_config is None:
            return cls()
        s = vehicle_config.section("sensors", required=False)
        a, i, d = s.section("arm", False), s.section("imu", False), s.section("depth", False)
        lk = s.section("leak", False)
        A, I, D, L = ArmEncoderSpec(), ImuSpec(), DepthSpec(), LeakSpec()
        bits = a.number("resolution_bits", A.resolution_bits, lo=1.0, hi=32.0)
        if bits != int(bits):
            raise ConfigError(f"{vehicle_config.source}: sensors.arm.resolution_bits must be an integer, got {bits}")
        arm = ArmEncoderSpec(
            rate_hz=a.number("rate_hz", A.rate_hz, lo=0.0, strict_lo=True),
            latency_s=a.number("latency_s", A.latency_s, lo=0.0),
            resolution_bits=int(bits),
            noise_rad=a.number("noise_rad", A.noise_rad, lo=0.0),
            phase_s=a.number("phase_s", A.phase_s, lo=0.0),
        )
        imu = ImuSpec(
            rate_hz=i.number("rate_hz", I.rate_hz, lo=0.0, strict_lo=True),
            latency_s=i.number("latency_s", I.latency_s, lo=0.0),
            phase_s=i.number("phase_s", I.phase_s, lo=0.0),
            gyro_noise_density=i.number("gyro_noise_density_rad_s_sqrt_hz", I.gyro_noise_density, lo=0.0),
            accel_noise_density=i.number("accel_noise_density_m_s2_sqrt_hz", I.accel_noise_density, lo=0.0),
            gyro_bias_walk=i.number("gyro_bias_walk_rad_s2_sqrt_hz", I.gyro_bias_walk, lo=0.0),
            accel_bias_walk=i.number("accel_bias_walk_m_s3_sqrt_hz", I.accel_bias_walk, lo=0.0),
            gyro_bias_sigma=i.number("gyro_bias_sigma_rad_s", I.gyro_bias_sigma, lo=0.0),
            accel_bias_sigma=i.number("accel_bias_sigma_m_s2", I.accel_bias_sigma, lo=0.0),
        )
        depth = DepthSpec(
            enabled=d.boolean("enabled", D.enabled),
            rate_hz=d.number("rate_hz", D.rate_hz, lo=0.0, strict_lo=True),
            latency_s=d.number("latency_s", D.latency_s, lo=0.0),
            phase_s=d.number("phase_s", D.phase_s, lo=0.0),
            noise_m=d.number("noise_m", D.noise_m, lo=0.0, strict_lo=True),
            position_m=d.array("position_m", (3,), D.position_m.tolist()),
            surface_z_m=d.number("surface_z_m", D.surface_z_m),
            required=d.boolean("required", D.required),
        )
        leak = LeakSpec(
            enabled=lk.boolean("enabled", L.enabled),
            rate_hz=lk.number("rate_hz", L.rate_hz, lo=0.0, hi=100.0, strict_lo=True),
            phase_s=lk.number("phase_s", L.phase_s, lo=0.0),
        )
        for sec in (s, a, i, d, lk):
            sec.check_keys()
        return cls(arm, imu, depth, leak)
