"""A simulated IMU node: rate and specific force → ``uavcan.equipment.ahrs.RawIMU``.

The sample handed in is taken as the mean over the interval since the previous one: the node
publishes it as the float16 "latest" values and as float32 integrals over that interval (rate · dt,
acceleration · dt), which a receiver divides back to the float32 mean. Axes are body FRD, which is
RawIMU's X forward, Y right, Z down.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from drivers.can import can_id as canid
from drivers.can import codec
from firmware_sim.devices.dronecan_node import Frame, SimNode


@dataclass
class SimImuNode(SimNode):
    """The IMU's node."""

    samples: int = 0
    _t_last: float = field(default=-math.inf, repr=False)

    def sample(self, t: float, gyro, accel) -> list[Frame]:
        """Frames of one IMU sample (gyro [rad/s], accel [m/s²] specific force) taken at ``t`` [s]."""
        dt = t - self._t_last if math.isfinite(self._t_last) and t > self._t_last else 0.0
        self._t_last = t
        self.samples += 1
        g = tuple(float(v) for v in gyro)
        a = tuple(float(v) for v in accel)
        msg = codec.RawImu(timestamp_usec=int(round(t * 1e6)), integration_interval=dt, rate_gyro_latest=g,
                           rate_gyro_integral=tuple(v * dt for v in g), accelerometer_latest=a,
                           accelerometer_integral=tuple(v * dt for v in a))
        return self.emit(msg, canid.PRIORITY_HIGH)
