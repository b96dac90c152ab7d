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

Both publish ``sim/truth`` on Zenoh for the loop test's records, after everything else of the tick,
and neither publishes ``actuator/thrusters/status``: the driver node derives it from the devices'
reports. ``commands`` is None (no Zenoh command mailbox). The leak detector stays on its Zenoh key
(``sensor/leak``) on both: neither bus carries it here (a probe read by the vehicle computer's own
input, whose reader publishes that key).

**Lockstep** (``lockstep=True``): :class:`BusLockstepLeader` is the simulator's half of the protocol
of :mod:`rov_hil.runtime.lockstep`, carried by the bus. After tick ``k``'s frames the bus's time
master sends its sync (DroneCAN ``GlobalTimeSync`` / MAVLink ``SYSTEM_TIME``, the time ``t_k``); the
driver node turns it into ``sim/clock`` tick ``k``; the leader waits until the devices received the
command that answers it and hands the simulator what the devices drive. The control node waits for
the tick's ``sim/truth`` too, so the sensors the simulator put on Zenoh (MAVLink) are in its mailbox.

**Faults** (:class:`BusFaults`): devices powered off at a simulated time (an ESC, or the board's
outputs), and on CAN random / mutated frames injected beside the devices' own
(:func:`firmware_sim.bus.fuzz.fuzz_frames`). The run's schedule (:mod:`firmware_sim.faults`) acts
on CAN: a silent ESC, and frames lost on the bus (frame loss, bus-off) in both directions. In
lockstep a lost command still answers its tick (:class:`SimulatedCanVehicle` counts the RawCommand
the host sent), and the time master's sync is never lost, so a lost frame cannot stall the lockstep.
"""

from __future__ import annotations

import random
import select
import time
from dataclasses import dataclass

import numpy as np

from rov_hil.contract.messages import ImuSample, SimTruth, ThrusterCommand
from rov_hil.runtime.lockstep import LockstepTimeout

_IO_SLICE = 0.05  # [s] longest single wait for the driver's bytes


@dataclass(frozen=True)
class BusFaults:
    """Faults the device links inject, on simulated time.

    Attributes
    ----------
    power_off : tuple of (float, int)
        ``(t, index)``: device ``index`` (ESC, or board output; 0-based) loses power at ``t`` [s].
    fuzz_frames : int
        CAN: random / mutated frames to inject in total, ``fuzz_per_tick`` a tick from ``fuzz_start_s``.
    fuzz_per_tick : int
    fuzz_start_s : float
        [s]
    fuzz_seed : int
    """

    power_off: tuple = ()
    fuzz_frames: int = 0
    fuzz_per_tick: int = 20
    fuzz_start_s: float = 1.0
    fuzz_seed: int = 0


class _DevicesLink:
    """What both device links share: truth on Zenoh, thruster commands from the devices' outputs."""

    commands = None

    def __init__(self, zenoh_link, devices, n: int = 8, *, lockstep: bool = False, lockstep_timeout: float = 5.0,
                 faults: BusFaults = BusFaults(), schedule=None):
        self.zenoh = zenoh_link
        self.devices = devices
        self.n = n
        self.faults = faults
        self.schedule = schedule  # the run's firmware_sim.faults.FaultSchedule: its device faults act here
        self.powered_off: list[tuple[float, int]] = []  # (t, index) as applied
        self.fuzz_injected = 0
        self._power_off = sorted(faults.power_off)
        self._t = 0.0
        self._ticks = 0
        self._received = 0  # commands the devices took since the previous take_commands
        self.lockstep = BusLockstepLeader(self, timeout=lockstep_timeout) if lockstep else None

    # --- what a bus is made of -----------------------------------------------------------------
    def _send(self, sample) -> None:  # pragma: no cover - overridden
        """Put one sensor sample where the vehicle's devices put it."""
        raise NotImplementedError

    def _power(self, index: int) -> None:  # pragma: no cover - overridden
        """Device ``index`` loses power."""
        raise NotImplementedError

    def _fuzz(self, t: float, samples) -> None:
        """Inject fuzz frames (CAN only)."""

    def _device_faults(self, t: float) -> None:
        """Apply the schedule's device faults at ``t`` (CAN only)."""

    def ready(self) -> bool:  # pragma: no cover - overridden
        """Whether the driver has the bus open (the devices can reach it)."""
        raise NotImplementedError

    def fileno(self) -> int:  # pragma: no cover - overridden
        """Readable when the driver sent something."""
        raise NotImplementedError

    def flush(self) -> None:
        """Push output the transport queued."""

    # --- link interface ------------------------------------------------------------------------
    def publish_inputs(self, inputs) -> int:
        """The sensors through the devices (the leak detector on Zenoh), the devices' reports due now,
        the truth on Zenoh last."""
        t = inputs.truth.t_sample if inputs.truth is not None else self._t
        self._t = t
        while self._power_off and self._power_off[0][0] <= t + 1e-12:
            _, index = self._power_off.pop(0)
            self._power(index)
            self.powered_off.append((t, index))
        if self.schedule is not None and self.schedule.on("can"):
            self._device_faults(t)
        for leak in inputs.leak:  # on Zenoh, before the truth that closes the tick
            self.zenoh.publish(leak)
        samples = [*inputs.arm, *inputs.depth, *inputs.imu]  # the IMU last, as the Zenoh link orders them
        for sample in samples:
            self._send(sample)
        self._fuzz(t, samples)
        self._received += self.devices.step(t)
        if inputs.truth is not None:
            self.zenoh.publish(inputs.truth)
        self._ticks += 1
        return len(inputs.leak) + len(samples) + (inputs.truth is not None)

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

    def report(self) -> dict:
        """The devices' counters: commands taken, faults applied, drops by reason."""
        return {"commands_received": int(self.devices.commands_received), "powered_off": list(self.powered_off),
                "fuzz_injected": self.fuzz_injected, "final_outputs": self.devices.outputs(self._t).tolist(),
                "drops": self._drops()}

    def _drops(self) -> dict:  # pragma: no cover - overridden
        raise NotImplementedError

    def wait_io(self, timeout: float) -> None:
        """Block up to ``timeout`` [s] until the driver sent something."""
        self.flush()
        select.select([self.fileno()], [], [], max(0.0, timeout))

    def close(self) -> None:
        self.devices.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class BusLockstepLeader:
    """The simulator's side of the lockstep on a bus (module docstring); the interface of
    :class:`rov_hil.runtime.lockstep.LockstepLeader`.

    Parameters
    ----------
    link : CanDevicesLink or MavlinkBoardLink
    timeout : float
        [s] default bound of :meth:`wait_command` and :meth:`wait_ready`.
    """

    def __init__(self, link: _DevicesLink, *, timeout: float = 5.0):
        self.link = link
        self.timeout = float(timeout)
        self.late_commands = 0  # the bus carries no tick number: always 0

    def wait_ready(self, timeout: float | None = None) -> None:
        """Block until the driver has the bus open and a control node listens to ``sim/truth``.

        Raises
        ------
        LockstepTimeout
        """
        link = self.link
        deadline = self._until(link.ready, timeout, "the driver did not open the simulated bus")
        if not link.zenoh.outbox.publisher(SimTruth).wait_matched(max(0.0, deadline - time.monotonic())):
            raise LockstepTimeout("no control node subscribed to sim/truth in time")

    def publish_tick(self, tick: int, t: float) -> None:
        """The time master's sync of tick ``tick`` at ``t`` [s], after the tick's frames."""
        self.link.devices.publish_time_sync(t)
        self.link.flush()

    def wait_command(self, tick: int, timeout: float | None = None) -> ThrusterCommand:
        """Block until the devices received the command answering ``tick``; what they drive then.

        Raises
        ------
        LockstepTimeout
        """
        got: list[ThrusterCommand] = []

        def arrived() -> bool:
            got.extend(self.link.take_commands())
            return bool(got)

        self._until(arrived, timeout, f"no thruster command on the bus for tick {tick}")
        return got[-1]

    def _until(self, done, timeout: float | None, what: str) -> float:
        """Wait on the driver's bytes until ``done()``, bounded; returns the deadline (monotonic [s])."""
        bound = self.timeout if timeout is None else timeout
        deadline = time.monotonic() + bound
        while not done():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise LockstepTimeout(f"{what} within {bound} s")
            self.link.wait_io(min(remaining, _IO_SLICE))
        return deadline


class CanDevicesLink(_DevicesLink):
    """The DroneCAN devices on the simulated bus (module docstring).

    Parameters
    ----------
    zenoh_link : SimulatorLink
        For ``sim/truth``.
    devices : SimulatedCanVehicle
    n : int
    lockstep, lockstep_timeout, faults
        See :class:`_DevicesLink` (module docstring).
    """

    def __init__(self, zenoh_link, devices, n: int = 8, **kw):
        super().__init__(zenoh_link, devices, n, **kw)
        from drivers.can import codec  # noqa: PLC0415

        self._rng = random.Random(self.faults.fuzz_seed)
        if self.schedule is not None and self.schedule.on_bus():  # frame loss, bus-off: both directions
            devices.frames_lost = self.schedule.can_frames_lost
        self._device_nodes = {d.node_id for d in devices.nodes} | {devices.time_master.node_id}
        self._known_dtids = sorted(codec.MESSAGES)

    def _send(self, sample) -> None:
        self.devices.publish_sensors(sample.t_sample, [sample])  # its own time stamp on the bus

    def _power(self, index: int) -> None:
        self.devices.escs[index].powered = False

    def _device_faults(self, t: float) -> None:
        for index, silent in self.schedule.silent_escs(t).items():
            self.devices.escs[index].silent = silent

    def _fuzz(self, t: float, samples) -> None:
        f = self.faults
        if not f.fuzz_frames or t < f.fuzz_start_s - 1e-12 or self.fuzz_injected >= f.fuzz_frames:
            return
        from drivers.can import codec  # noqa: PLC0415
        from firmware_sim.bus import can_vehicle as cv  # noqa: PLC0415
        from firmware_sim.bus.fuzz import fuzz_frames  # noqa: PLC0415

        dev, rng, tid = self.devices, self._rng, self._ticks & 31
        genuine = []  # frames the devices would send, generated but not sent
        for s in samples:
            if isinstance(s, ImuSample):
                genuine += dev.codec.frames(codec.RawImu(timestamp_usec=int(t * 1e6)), tid, cv.IMU_NODE_ID, 16)
        genuine += dev.codec.frames(codec.EscStatus(esc_index=rng.randrange(len(dev.escs))), tid,
                                    cv.ESC_NODE_BASE + rng.randrange(len(dev.escs)), 16)
        n = min(f.fuzz_per_tick, f.fuzz_frames - self.fuzz_injected)
        dev.inject(t, fuzz_frames(rng, genuine, n, self._device_nodes, self._known_dtids))
        self.fuzz_injected += n

    def ready(self) -> bool:
        self.devices.adapter.receive()  # the driver's open command (before it, nothing it sends matters)
        return bool(self.devices.adapter.is_open)

    def fileno(self) -> int:
        return self.devices.adapter.link.fileno()

    def report(self) -> dict:
        d = self.devices
        return {**super().report(), "frames_to_host": d.frames_to_host, "frames_from_host": d.frames_from_host,
                "commands_lost": d.commands_lost}

    def _drops(self) -> dict:
        d = self.devices
        return {**dict(d.drops), **{f"codec.{k}": v for k, v in d.codec.drops.items()},
                **{f"adapter.{k}": v for k, v in d.adapter.drops.items()},
                **{f"pty.{k}": v for k, v in d.adapter.link.drops.items()}}

    def flush(self) -> None:
        self.devices.adapter.link.flush()


class MavlinkBoardLink(_DevicesLink):
    """The MAVLink I/O board for the thrusters, the sensors on Zenoh (module docstring).

    Parameters
    ----------
    zenoh_link : SimulatorLink
        For ``sim/truth`` and the sensor keys.
    board : MavlinkIoBoard
    n : int
    lockstep, lockstep_timeout, faults
        See :class:`_DevicesLink` (module docstring); ``power_off`` switches the whole board off.
    """

    def _send(self, sample) -> None:
        self.zenoh.publish(sample)

    def _power(self, index: int) -> None:
        self.devices.powered = False

    def ready(self) -> bool:
        self.devices.endpoint.receive()  # learns the driver's address from its heartbeat
        return self.devices.endpoint.peer is not None

    def fileno(self) -> int:
        return self.devices.endpoint.sock.fileno()

    def _drops(self) -> dict:
        d = self.devices
        return {**dict(d.drops), **{f"udp.{k}": v for k, v in d.endpoint.drops.items()}}

    def close(self) -> None:
        self.devices.endpoint.close()
