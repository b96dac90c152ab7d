"""What a seed perturbs beyond the conditions file, and how far: the spreads of a Monte Carlo sweep.

A :class:`Variation` widens or narrows the conditions' model errors and disturbance, and adds the
spreads the conditions file has none of: the start pose, the sensors' noise and bias levels and
thruster failures. :func:`draw` turns a variation and a seed into one run's :class:`Perturbation`,
a pure function of the two: ``rov-hil sim --seed N --vary SPEC`` rebuilds any sweep row.

Its random numbers come from a stream of their own (spawned from the seed apart from the truth
model's, the sensors' and the faults' streams), a fixed count of them in a fixed order, so a run
without a variation is bit for bit the run it was before, and changing one spread leaves every
other term of the seed where it was.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from firmware_sim.faults import Fault
from firmware_sim.truth import SimConditions
from rov_hil.estimation.specs import SensorSpecs

#: the variation's own random stream, spawned from the seed: SeedSequence([seed, _STREAM])
_STREAM = 0x5EE9


@dataclass(frozen=True)
class Variation:
    """Spreads of one sweep (every field's default: what the conditions file says, nothing added).

    Attributes
    ----------
    mass, inertia, added_mass, damping : float or None
        [-] relative error bounds of the truth model (truth = nominal × U(1 − e, 1 + e) per term);
        None keeps the conditions file's.
    disturbance : float
        [-] scale of the conditions' disturbance: constant part and amplitude bounds × this.
    frequency_rad_s : (lo, hi) or None
        [rad/s] range of the disturbance frequency Ω; None keeps the conditions file's.
    noise : float
        [-] relative spread of each sensor's white-noise level (arm, gyro, accelerometer, depth):
        σ × U(1 − e, 1 + e), one factor per sensor.
    bias : float
        [-] relative spread of the IMU's turn-on bias levels (gyro, accelerometer): σ_b × U(1 − e, 1 + e).
    start_m : float
        [m] start position off the scenario's start, U(−a, a) per axis x, y, z.
    start_tilt_deg, start_yaw_deg : float
        [°] start roll and pitch, and start yaw, off the scenario's, U(−a, a) each.
    thrusters_dead : int
        Thrusters that fail in each run (``thruster_dead`` faults): which ones drawn per seed.
    dead_onset_s : (lo, hi)
        [s] when each of them fails, U(lo, hi).
    """

    mass: float | None = None
    inertia: float | None = None
    added_mass: float | None = None
    damping: float | None = None
    disturbance: float = 1.0
    frequency_rad_s: tuple[float, float] | None = None
    noise: float = 0.0
    bias: float = 0.0
    start_m: float = 0.0
    start_tilt_deg: float = 0.0
    start_yaw_deg: float = 0.0
    thrusters_dead: int = 0
    dead_onset_s: tuple[float, float] = (10.0, 20.0)

    def conditions(self, cond: SimConditions) -> SimConditions:
        """The conditions with this variation's model-error bounds and disturbance ranges."""
        errors = {k: getattr(self, f) for k, f in (("mass_error", "mass"), ("inertia_error", "inertia"),
                                                   ("added_mass_error", "added_mass"), ("damping_error", "damping"))
                  if getattr(self, f) is not None}
        if self.disturbance != 1.0:
            errors["constant_max"] = cond.constant_max * self.disturbance
            errors["amplitude_max"] = cond.amplitude_max * self.disturbance
        if self.frequency_rad_s is not None:
            errors["frequency_range"] = (float(self.frequency_rad_s[0]), float(self.frequency_rad_s[1]))
        return replace(cond, **errors) if errors else cond


@dataclass(frozen=True)
class Perturbation:
    """One run's draw of a :class:`Variation` (what the conditions file does not already draw).

    Attributes
    ----------
    variation : Variation
    start : (6,) array
        [m, rad] offset of the start pose from the scenario's, η order (x, y, z, φ, θ, ψ).
    noise_factor : (4,) array
        [-] arm, gyro, accelerometer and depth noise levels × these.
    bias_factor : (2,) array
        [-] gyro and accelerometer turn-on bias levels × these.
    faults : tuple of Fault
        The thruster failures of the run.
    """

    variation: Variation
    start: np.ndarray = field(default_factory=lambda: np.zeros(6))
    noise_factor: np.ndarray = field(default_factory=lambda: np.ones(4))
    bias_factor: np.ndarray = field(default_factory=lambda: np.ones(2))
    faults: tuple[Fault, ...] = ()

    def conditions(self, cond: SimConditions) -> SimConditions:
        return self.variation.conditions(cond)

    def sensor_specs(self, specs: SensorSpecs) -> SensorSpecs:
        """The truth sensors' specs: the datasheet's levels × the factors (the estimator keeps the datasheet)."""
        if np.all(self.noise_factor == 1.0) and np.all(self.bias_factor == 1.0):
            return specs
        na, ng, nacc, nd = (float(v) for v in self.noise_factor)
        bg, bacc = (float(v) for v in self.bias_factor)
        imu = specs.imu
        return replace(
            specs,
            arm=replace(specs.arm, noise_rad=specs.arm.noise_rad * na),
            imu=replace(imu, gyro_noise_density=imu.gyro_noise_density * ng,
                        accel_noise_density=imu.accel_noise_density * nacc,
                        gyro_bias_sigma=imu.gyro_bias_sigma * bg, accel_bias_sigma=imu.accel_bias_sigma * bacc),
            depth=replace(specs.depth, noise_m=specs.depth.noise_m * nd),
        )

    def summary(self) -> dict:
        """What was drawn, for a run's ``summary.json``."""
        return {"start_offset": self.start.tolist(), "noise_factor": self.noise_factor.tolist(),
                "bias_factor": self.bias_factor.tolist(), "faults": [f.label() for f in self.faults]}


def draw(variation: Variation, seed: int, thrusters: int = 8) -> Perturbation:
    """The perturbation of run ``seed`` under ``variation`` (a pure function of the two).

    Always draws 6 + 4 + 2 uniforms, a permutation of the thrusters and one onset per thruster, in
    this order, whatever the spreads: a spread of zero gives exactly the nominal value.
    """
    v = variation
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), _STREAM]))
    tilt, yaw = math.radians(v.start_tilt_deg), math.radians(v.start_yaw_deg)
    # 0.0 + … keeps a zero spread a positive zero (−0.0 · anything would otherwise reach the plant)
    start = 0.0 + rng.uniform(-1.0, 1.0, 6) * np.array([v.start_m, v.start_m, v.start_m, tilt, tilt, yaw])
    noise = 1.0 + v.noise * rng.uniform(-1.0, 1.0, 4)
    bias = 1.0 + v.bias * rng.uniform(-1.0, 1.0, 2)
    order = rng.permutation(thrusters)
    onset = rng.uniform(0.0, 1.0, thrusters)
    lo, hi = v.dead_onset_s
    faults = tuple(Fault("thruster_dead", float(lo + (hi - lo) * onset[k]), target=int(order[k]))
                   for k in range(min(v.thrusters_dead, thrusters)))
    return Perturbation(v, start, noise, bias, faults)
