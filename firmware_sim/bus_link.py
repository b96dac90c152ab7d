"""The simulated vehicle's end of a real bus: its device firmware, for :class:`firmware_sim.node.SimulatorNode`.

A *link* is how the simulator node reaches the vehicle computer (``publish_inputs``,
``take_commands``, ``lockstep``, ``commands``; :mod:`firmware_sim.node`). The Zenoh link puts the
simulated samples on the contract keys; the links here put them where a vehicle's devices put them,
so the vehicle's own driver node (``rov-hil driver``) is in the loop:

* :class:`CanDevicesLink` — the eight DroneCAN ESCs, the arm-encoder, IMU and pressure nodes of
  :class:`firmware_sim.bus.can_vehicle.SimulatedCanVehicle` on an emulated slcan adapter (a pty).
  Sensor samples go out as their devices' frames; the thrusters run on what the ESC firmware drives
  (its ``RawCommand`` values, its own command timeout).
* :class:`MavlinkBoardLink` — the MAVLink I/O board of
  :class:`firmware_sim.devices.mavlink_io_board.MavlinkIoBoard` on loopback UDP carries the
  thrusters; the board carries no sensors, so the simulated sensors stay on their Zenoh keys (the
  vehicle's sensor drivers would publish them there).

Both publish ``sim/truth`` on Zenoh for the loop test's records, and neither publishes
``actuator/thrusters/status``: the driver node derives it from the devices' reports. Real time only
(the devices' clocks are the simulator's tick times); ``commands`` is None (no Zenoh command mailbox).
"""

from __future__ import annotations

import numpy as np

from rov_hil.contract.messages import ThrusterCommand


class _DevicesLink:
    """What both device links share: truth on Zenoh, thruster commands from the devices' outputs."""

    lockstep = None
    commands = None

    def __init__(self, zenoh_link, devices, n: int = 8):
        self.zenoh = zenoh_link
        self.devices = devices
        self.n = n
        self._t = 0.0
        self._received = 0  # commands the devices took since the previous take_commands

    def _send(self, sample) -> None:  # pragma: no cover - overridden
        """Put one sensor sample where the vehicle's devices put it."""
        raise NotImplementedError

    def publish_inputs(self, inputs) -> int:
        """Truth on Zenoh, the sensors through the devices; the devices' reports due now go out too."""
        t = inputs.truth.t_sample if inputs.truth is not None else self._t
        self._t = t
        if inputs.truth is not None:
            self.zenoh.publish(inputs.truth)
        samples = [*inputs.arm, *inputs.depth, *inputs.imu]  # the IMU last, as the Zenoh link orders them
        for sample in samples:
            self._send(sample)
        self._received += self.devices.step(t)
        return len(samples) + (inputs.truth is not None)

    def take_commands(self) -> list[ThrusterCommand]:
        """One command when the devices received any since the previous call: what they drive now."""
        t = self._t
        self._received += self.devices.step(t)
        if not self._received:
            return []
        self._received = 0
        u = np.asarray(self.devices.outputs(t), dtype=float)
        return [ThrusterCommand(t_sample=t, t_publish=t, armed=int(np.any(u != 0.0)), normalized=u,
                                force=np.zeros(self.n))]

    def close(self) -> None:
        self.devices.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class CanDevicesLink(_DevicesLink):
    """The DroneCAN devices on the simulated bus (module docstring).

    Parameters
    ----------
    zenoh_link : SimulatorLink
        For ``sim/truth``.
    devices : SimulatedCanVehicle
    """

    def _send(self, sample) -> None:
        self.devices.publish_sensors(sample.t_sample, [sample])  # its own time stamp on the bus


class MavlinkBoardLink(_DevicesLink):
    """The MAVLink I/O board for the thrusters, the sensors on Zenoh (module docstring).

    Parameters
    ----------
    zenoh_link : SimulatorLink
        For ``sim/truth`` and the sensor keys.
    board : MavlinkIoBoard
    """

    def _send(self, sample) -> None:
        self.zenoh.publish(sample)

    def close(self) -> None:
        self.devices.endpoint.close()
