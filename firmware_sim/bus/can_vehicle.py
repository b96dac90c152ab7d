"""The simulated vehicle's CAN side: eight ESC nodes, the arm-encoder, IMU and depth nodes on one bus.

The simulator process owns a :class:`SimulatedCanVehicle` and steps it with its own time; the control
side runs :class:`drivers.can.driver.DroneCanDriver` on the adapter's channel::

    # simulator process
    sim = SimulatedCanVehicle.on_pty(link_path="run/sim-can0")      # emulated slcan adapter
    # control process: config/buses/sim_slcan_pty.toml (interface "slcan_bulk" or "slcan",
    #                  channel = the link path or sim.channel), make_thruster_bus(...) -> DroneCanDriver
    every tick at time t:
        sim.publish_sensors(t, [arm_joints, imu_sample, depth_sample])   # contract payloads
        ... controller: driver.read(t), compute, driver.write(t, command) ...
        n = sim.step(t)                  # take pending host frames; ESC Status / NodeStatus due at t
        plant.set_command(sim.outputs(t))    # normalized −1..1 per thruster, 0 after ESC timeout

In one process use ``SimulatedCanVehicle.on_python_can("virtual", name)`` and the driver on
``interface = "virtual"``, ``channel = name`` (``config/buses/sim_virtual.toml``).

``step`` returns how many RawCommand transfers arrived, so a lockstep simulator can wait for the
controller's answer to tick k before integrating (a pty hands bytes over asynchronously: call
``step`` again until it returns 1, bounded by a wall-clock timeout; the virtual bus delivers at once). ``outputs`` is what the ESCs drive: each ESC's
``cmd[esc_index] / 8191`` while its last command is younger than its timeout, else 0 (as real ESC
firmware stops). Faults go through the devices (``sim.escs[i].powered``, ``.silent``, ``.health``,
``sim.arm.fault_mask``) and :meth:`SimulatedCanVehicle.inject` (raw frames onto the bus); faults of the
bus itself (frame loss, bus-off) through ``sim.frames_lost``: a function ``(t, n, to_host) -> mask or
None`` naming which of ``n`` frames put on the bus at ``t`` never arrive, asked for either direction. The
time master's sync is exempt: it is the simulator's clock, not a vehicle's frame, and on a vehicle
time runs on while its bus is down. A lost frame from the host still counts as a RawCommand the host
sent (``step``'s return) when it ends one: in lockstep the simulator then knows the answer to its
tick was sent and eaten, and moves on with what the ESCs drive (their own command timeout).

With ``can_log`` every frame on the simulated bus, both directions, is written in candump format
(``--can-log``), time-stamped with the simulator's time and marked from the vehicle computer's side:
``T`` for what the driver sent (RawCommand, its NodeStatus), ``R`` for what the devices sent.
:func:`drivers.can.candump.read_transfers` decodes such a log with the ``dronecan`` package.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from drivers.can.candump import CandumpLogger
from drivers.can import can_id as canid
from drivers.can.codec import GlobalTimeSync, RawCommand
from drivers.failures import DropCounter
from firmware_sim.bus.python_can_adapter import PythonCanAdapter
from firmware_sim.bus.slcan_adapter import SlcanAdapter
from firmware_sim.devices.arm_encoder import SimArmEncoder
from firmware_sim.devices.dronecan_node import Frame, SimNode, make_codec
from firmware_sim.devices.esc import SimEsc
from firmware_sim.devices.imu_node import SimImuNode
from firmware_sim.devices.pressure_node import SimPressureNode
from rov_hil.contract.messages import ArmJoints, DepthSample, ImuSample, Payload

ESC_NODE_BASE = 20  # ESC i has node id 20 + i
ARM_NODE_ID = 30
IMU_NODE_ID = 31
PRESSURE_NODE_ID = 32
_TAIL_END = 0x40  # end-of-transfer bit of a DroneCAN frame's tail byte
TIME_MASTER_NODE_ID = 125  # the simulator's clock on the bus (lockstep runs)
#: the driver's sensor node ids for these devices: ``CanBusConfig(..., **SENSOR_NODE_IDS)``, and the
#: ``[bus.can.arm|imu|depth] node_id`` of ``config/buses/sim_*.toml``
SENSOR_NODE_IDS = {"arm_node_id": ARM_NODE_ID, "imu_node_id": IMU_NODE_ID, "depth_node_id": PRESSURE_NODE_ID}


class SimulatedCanVehicle:
    """Simulated DroneCAN devices behind one host adapter.

    Parameters
    ----------
    adapter : SlcanAdapter or PythonCanAdapter
        Where the driver is: anything with ``receive() -> frames``, ``send(frames)``, ``channel``, ``close()``.
    esc_count : int
        ESCs, esc_index 0..n-1, node ids 20..20+n-1.
    codec : str
        ``"fast"`` or ``"dronecan"`` (see :mod:`firmware_sim.devices.dronecan_node`).
    esc_status_rate_hz, esc_command_timeout_s : float
        [Hz], [s] ESC firmware settings.
    arm_zero_offset_counts, arm_direction : sequence
        Encoder mounting (must match the driver's ``[bus.can.arm]``).
    surface_pressure_pa, water_density_kg_m3, gravity_m_s2 : float
        Depth sensor calibration (must match the driver's ``[bus.can.depth]``).
    can_log : str or Path, optional
        candump ``.log`` of every frame on the bus.
    """

    def __init__(self, adapter, *, esc_count: int = 8, codec: str = "fast", esc_status_rate_hz: float = 25.0,
                 esc_command_timeout_s: float = 0.2, arm_zero_offset_counts=(0,) * 6, arm_direction=(1,) * 6,
                 surface_pressure_pa: float = 101_325.0, water_density_kg_m3: float = 1000.0,
                 gravity_m_s2: float = 9.81, can_log: str | Path | None = None):
        self.adapter = adapter
        self.codec = make_codec(codec)
        self.drops = DropCounter()
        self.escs = [SimEsc(node_id=ESC_NODE_BASE + i, codec=self.codec, esc_index=i, status_rate_hz=esc_status_rate_hz,
                            command_timeout_s=esc_command_timeout_s) for i in range(esc_count)]
        self.arm = SimArmEncoder(node_id=ARM_NODE_ID, codec=self.codec, zero_offset_counts=tuple(arm_zero_offset_counts),
                                 direction=tuple(arm_direction))
        self.imu = SimImuNode(node_id=IMU_NODE_ID, codec=self.codec)
        self.pressure = SimPressureNode(node_id=PRESSURE_NODE_ID, codec=self.codec,
                                        surface_pressure_pa=surface_pressure_pa,
                                        water_density_kg_m3=water_density_kg_m3, gravity_m_s2=gravity_m_s2)
        self.nodes = [*self.escs, self.arm, self.imu, self.pressure]
        self.time_master = SimNode(node_id=TIME_MASTER_NODE_ID, codec=self.codec)  # sends only when asked
        self.logger = CandumpLogger(can_log) if can_log else None
        self.commands_received = 0
        self.frames_from_host = 0
        self.frames_to_host = 0
        self.frames_lost: Callable[[float, int, bool], np.ndarray | None] | None = None  # a bus fault (module docstring)
        self.commands_lost = 0  # RawCommand transfers the host sent that a bus fault damaged
        self._command_damaged = False  # a frame of the RawCommand transfer under way was lost
        self._t = 0.0

    @classmethod
    def on_pty(cls, link_path: str | Path | None = None, **kw) -> "SimulatedCanVehicle":
        """On an emulated slcan adapter (pseudo-terminal); the driver uses interface ``slcan``."""
        return cls(SlcanAdapter(link_path), **kw)

    @classmethod
    def on_python_can(cls, interface: str = "virtual", channel: str = "rov_hil_sim", **kw) -> "SimulatedCanVehicle":
        """On a python-can bus (``virtual`` in one process, socketcan ``vcan0`` across processes)."""
        return cls(PythonCanAdapter(interface, channel), **kw)

    @property
    def channel(self) -> str:
        """The channel the driver opens (pty path for slcan, bus name otherwise)."""
        return self.adapter.channel

    # --- stepping -------------------------------------------------------------------------------
    def step(self, t: float) -> int:
        """Take every frame the host sent, deliver it to the devices, send what is due at ``t``.

        Returns
        -------
        int
            RawCommand transfers the host sent in this step: received, or (with a bus fault) lost.
        """
        self._t = t
        before = self.commands_received + self.commands_lost
        frames = self.adapter.receive()
        if self.frames_lost is not None and frames:  # a transfer may end after its fault did: always watched
            lost = self.frames_lost(t, len(frames), False)
            frames = self._eat(frames, np.zeros(len(frames), dtype=bool) if lost is None else lost)
        for f in frames:
            self.frames_from_host += 1
            if self.logger is not None and not f.remote:
                self.logger.log(t, f.can_id, f.data, rx=False)  # sent by the host
            if not f.extended or f.remote:
                self.drops.drop("not_dronecan")
                continue
            decoded = self.codec.feed(t, f.can_id, f.data)
            if decoded is None:
                continue
            source, msg = decoded
            if isinstance(msg, RawCommand):
                self.commands_received += 1
            for node in self.nodes:
                node.on_message(t, source, msg)
        out: list[Frame] = []
        for node in self.nodes:
            out += node.poll(t)
        self._send(t, out)
        return self.commands_received + self.commands_lost - before

    def _eat(self, frames: list, lost: np.ndarray) -> list:
        """The host's frames a bus fault lets through; counts the rest, and each RawCommand they
        damaged (one whose last frame was seen, itself lost or after a lost one, does not decode)."""
        kept = []
        for f, gone in zip(frames, lost):
            command = f.extended and not f.remote and not f.can_id & 0x80 and len(f.data) > 0 \
                and canid.parse(f.can_id).data_type_id == RawCommand.DTID
            self._command_damaged = self._command_damaged or (gone and command)
            if command and f.data[-1] & _TAIL_END:
                self.commands_lost += self._command_damaged
                self._command_damaged = False
            if gone:
                self.drops.drop("bus_fault.from_host")
            else:
                kept.append(f)
        return kept

    def outputs(self, t: float | None = None) -> np.ndarray:
        """Normalized output −1..1 each ESC drives at ``t`` (default: the last step's time)."""
        t = self._t if t is None else t
        return np.array([esc.output(t) for esc in self.escs])

    def publish_sensors(self, t: float, samples: Iterable[Payload]) -> None:
        """Send sensor samples (contract payloads) as their devices' frames, now.

        :class:`ArmJoints` → arm-encoder node, :class:`ImuSample` → IMU node, :class:`DepthSample` →
        pressure node; other payload types are ignored (counted ``not_a_bus_sensor``).
        """
        out: list[Frame] = []
        for s in samples:
            if isinstance(s, ArmJoints):
                out += self.arm.sample(t, s.joints)
            elif isinstance(s, ImuSample):
                out += self.imu.sample(t, s.gyro, s.accel)
            elif isinstance(s, DepthSample):
                out += self.pressure.sample(t, s.depth)
            else:
                self.drops.drop("not_a_bus_sensor")
        self._send(t, out)

    def publish_time_sync(self, t: float) -> None:
        """Send ``GlobalTimeSync`` with time ``t`` [s] from the time master: in lockstep it closes the
        frames of the tick at ``t`` (:mod:`drivers.node`)."""
        msg = GlobalTimeSync(previous_transmission_timestamp_usec=int(round(t * 1e6)))
        self._send(t, self.time_master.emit(msg, canid.PRIORITY_HIGHEST), clock=True)  # never lost (module docstring)

    def inject(self, t: float, frames: Iterable[Frame]) -> None:
        """Put raw frames ``(can_id, data)`` on the bus toward the host (fault injection, fuzzing)."""
        self._send(t, list(frames))

    def close(self) -> None:
        """Close the adapter and the log."""
        self.adapter.close()
        if self.logger is not None:
            self.logger.close()

    def __enter__(self) -> "SimulatedCanVehicle":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _send(self, t: float, frames: list[Frame], clock: bool = False) -> None:
        if not frames:
            return
        lost = self.frames_lost(t, len(frames), True) if self.frames_lost is not None and not clock else None
        if lost is not None:
            self.drops.drop("bus_fault.to_host", int(lost.sum()))
            frames = [f for f, gone in zip(frames, lost) if not gone]
            if not frames:
                return
        if self.logger is not None:
            for can_id, data in frames:
                self.logger.log(t, can_id, data, rx=True)  # received by the host
        self.frames_to_host += len(frames)
        self.adapter.send(frames)
