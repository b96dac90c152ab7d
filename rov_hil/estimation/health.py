"""Estimator health: per sensor fresh / stale / bad, and one overall verdict.

A sensor is *fresh* while its last accepted sample is younger than its stale timeout, *stale* up to
its bad timeout, *bad* beyond (a sensor never heard from counts from the first step). The overall
health is

    BAD       not initialised, non-finite state or covariance, position 1-σ above its limit, or any
              required sensor bad: the controller must not act on it (thrusters neutral, and the
              estimator failsafe of the mode machine)
    DEGRADED  any required sensor stale: the filter coasts on its prediction (the IMU signal held
              when the IMU itself is late) while its covariance grows, and control goes on
    OK        otherwise

A late sample is normal on a busy vehicle computer; a thrust dropout is not. So only the bad
timeouts (a few tenths of a second for the IMU, seconds for the arm and depth) stop the thrusters.

The codes are those of :class:`rov_hil.contract.messages.Estimate`: health 0/1/2, the reason in
``sensor_flags`` (bit0 arm, bit1 IMU, bit2 depth stale, set for stale and for bad) and each
sensor's age in ``sensor_age``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

HEALTH_OK = 0
HEALTH_DEGRADED = 1
HEALTH_BAD = 2

FLAG_ARM_STALE = 1 << 0
FLAG_IMU_STALE = 1 << 1
FLAG_DEPTH_STALE = 1 << 2

SENSOR_FLAGS = {"arm": FLAG_ARM_STALE, "imu": FLAG_IMU_STALE, "depth": FLAG_DEPTH_STALE}
#: order of the sensors in ``sensor_age``
SENSOR_ORDER = ("arm", "imu", "depth")
_AGE_INDEX = {name: i for i, name in enumerate(SENSOR_ORDER)}


def usable(health: int) -> bool:
    """Whether the controller may act on an estimate of this health: OK or DEGRADED, never BAD."""
    return health != HEALTH_BAD


@dataclass(frozen=True)
class Timeouts:
    """[s] age of the last accepted sample at which a sensor turns stale, and bad."""

    stale_s: float
    bad_s: float


@dataclass
class SensorHealth:
    """Bookkeeping of one sensor: times, counters, consecutive gate rejections."""

    timeouts: Timeouts
    required: bool = True
    last_accepted: float | None = None  # [s] t_sample of the last accepted sample
    accepted: int = 0
    rejected: int = 0
    rejected_in_row: int = 0
    late: int = 0  # arrived behind the fusion horizon
    invalid: int = 0  # could not be turned into a measurement (e.g. FK at pitch ±90°)
    frozen: int = 0  # a bit-identical repeat of the sample before (a hung driver re-sending its last sample)

    def accept(self, t_sample: float) -> None:
        self.accepted += 1
        self.rejected_in_row = 0
        if self.last_accepted is None or t_sample > self.last_accepted:
            self.last_accepted = t_sample

    def reject(self) -> None:
        self.rejected += 1
        self.rejected_in_row += 1

    def age(self, t: float, t_start: float) -> float:
        """[s] age at t of the last accepted sample (never heard from: time since the start)."""
        return max(0.0, t - (t_start if self.last_accepted is None else self.last_accepted))

    def status(self, t: float, t_start: float) -> int:
        """HEALTH_OK (fresh) / HEALTH_DEGRADED (stale) / HEALTH_BAD from the age of the last sample."""
        return self.status_at(self.age(t, t_start))

    def status_at(self, age: float) -> int:
        """:meth:`status` for a known ``age`` [s] of the last sample."""
        if age > self.timeouts.bad_s:
            return HEALTH_BAD
        if self.last_accepted is None or age > self.timeouts.stale_s:
            return HEALTH_DEGRADED
        return HEALTH_OK


@dataclass
class HealthMonitor:
    """Per-sensor health and the overall verdict (module docstring)."""

    sensors: dict[str, SensorHealth]
    position_sigma_bad_m: float
    t_start: float | None = None
    per_sensor: dict[str, int] = field(default_factory=dict)
    ages: tuple[float, ...] = (0.0, 0.0, 0.0)  # [s] arm, IMU, depth at the last evaluation

    def evaluate(self, t: float, initialised: bool, finite: bool, position_sigma: float) -> tuple[int, int]:
        """Overall health code and sensor_flags at time t.

        Parameters
        ----------
        finite : bool
            Whether the filter's state and covariance are finite.
        position_sigma : float
            [m] largest position 1-σ of the filter.
        """
        if self.t_start is None:
            self.t_start = t
        t_start = self.t_start
        flags = 0
        overall = HEALTH_OK
        ages = [0.0, 0.0, 0.0]  # in SENSOR_ORDER; 0 for a sensor the vehicle does not have
        per_sensor = self.per_sensor
        for name, s in self.sensors.items():
            ages[_AGE_INDEX[name]] = age = s.age(t, t_start)
            per_sensor[name] = st = s.status_at(age)
            if st != HEALTH_OK:
                flags |= SENSOR_FLAGS[name]
                if s.required and st > overall:
                    overall = st
        self.ages = tuple(ages)
        if not initialised or not finite or not position_sigma <= self.position_sigma_bad_m:
            return HEALTH_BAD, flags
        return overall, flags

    def reset(self) -> None:
        self.t_start = None
        self.per_sensor.clear()
        self.ages = (0.0, 0.0, 0.0)
        for s in self.sensors.values():
            s.last_accepted = None
            s.accepted = s.rejected = s.rejected_in_row = s.late = s.invalid = 0
