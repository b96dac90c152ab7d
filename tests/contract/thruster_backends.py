"""Every thruster bus backend as a (driver, simulated hardware) pair, for the shared contract tests.

A backend builds the real driver on its real interface and the simulated device firmware behind it;
``deliver(t)`` steps the simulation until the command written at ``t`` has arrived (at once on the
virtual bus and UDP; a pseudo-terminal hands data over asynchronously), bounded in time.
"""

from __future__ import annotations

import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from drivers.can.config import CanBusConfig
from drivers.can.driver import DroneCanDriver
from drivers.mavlink.thruster_io import MavlinkIoConfig, MavlinkThrusterIO
from firmware_sim.bus.can_vehicle import SENSOR_NODE_IDS, SimulatedCanVehicle
from firmware_sim.bus.mavlink_endpoints import PtySerialEndpoint, UdpEndpoint
from firmware_sim.devices.mavlink_io_board import MavlinkIoBoard
from rov_hil.allocation.thruster_map import int14_to_normalized, normalized_to_int14, normalized_to_pwm, pwm_to_normalized

DELIVERY_TIMEOUT_S = 0.5  # [s] wall-clock bound on waiting for a pty to hand data over


def vcan_available() -> bool:
    return Path("/sys/class/net/vcan0").exists()


@dataclass
class Backend:
    name: str
    driver: object
    sim: object
    quantize: Callable[[np.ndarray], np.ndarray]  # the command as the hardware receives it
    has_sensors: bool
    command_timeout_s: float
    close: Callable[[], None]

    def deliver(self, t: float) -> int:
        """Step the simulation at ``t`` until at least one command arrived (bounded); commands seen."""
        deadline = time.monotonic() + DELIVERY_TIMEOUT_S
        while True:
            n = self.sim.step(t)
            if n or time.monotonic() > deadline:
                return n
            time.sleep(0.0002)


def _int14(x):
    return int14_to_normalized(normalized_to_int14(x))


def _pwm(x):
    return pwm_to_normalized(np.round(normalized_to_pwm(x)))


def _f32(x):
    return np.asarray(x, dtype=np.float32).astype(float)


def make_backend(name: str) -> Backend:
    if name.startswith("can-"):
        kind = name[4:]
        if kind in ("virtual", "virtual-dronecan"):
            channel = f"contract-{uuid.uuid4().hex}"
            sim = SimulatedCanVehicle.on_python_can("virtual", channel, codec="dronecan" if "dronecan" in kind else "fast")
            cfg = CanBusConfig(**SENSOR_NODE_IDS, interface="virtual", channel=channel, timestamp_source="bus")
        elif kind in ("slcan-pty", "slcan_bulk-pty"):
            sim = SimulatedCanVehicle.on_pty()
            cfg = CanBusConfig(**SENSOR_NODE_IDS, interface=kind[:-4], channel=sim.channel, timestamp_source="bus",
                               send_timeout_s=0.05 if kind == "slcan-pty" else 0.0005,
                               options={"sleep_after_open": 0.0, "timeout": 0.0})
        elif kind == "socketcan-vcan":
            sim = SimulatedCanVehicle.on_python_can("socketcan", "vcan0")
            cfg = CanBusConfig(**SENSOR_NODE_IDS, interface="socketcan", channel="vcan0", timestamp_source="bus")
        else:
            raise ValueError(name)
        drv = DroneCanDriver(cfg)

        def close():
            drv.shutdown()
            sim.close()

        return Backend(name, drv, sim, _int14, True, sim.escs[0].command_timeout_s, close)
    if name.startswith("mavlink-"):
        _, transport, mode = name.split("-", 2)
        ep = UdpEndpoint() if transport == "udp" else PtySerialEndpoint()
        board = MavlinkIoBoard(ep)
        mode_name = "actuator_control" if mode == "actuator" else "rc_override"
        drv = MavlinkThrusterIO(MavlinkIoConfig(url=ep.url, mode=mode_name))

        def close():
            drv.shutdown()
            ep.close()

        return Backend(name, drv, board, _f32 if mode == "actuator" else _pwm, False, board.command_timeout_s, close)
    raise ValueError(name)


BACKENDS = [
    "can-virtual",
    "can-virtual-dronecan",
    "can-slcan-pty",
    "can-slcan_bulk-pty",
    "can-socketcan-vcan",
    "mavlink-udp-actuator",
    "mavlink-udp-rc",
    "mavlink-serial-actuator",
    "mavlink-serial-rc",
]
