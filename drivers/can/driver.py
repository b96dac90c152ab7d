"""DroneCAN thruster and sensor driver on any python-can interface.

Output of :meth:`DroneCanDriver.read`: the contract payloads :class:`~rov_hil.contract.messages.ArmJoints`
(from the vendor message ``rovhil.ArmJointCounts``), :class:`~rov_hil.contract.messages.ImuSample`
(``ahrs.RawIMU``), :class:`~rov_hil.contract.messages.DepthSample` (``air_data.StaticPressure``) and
:class:`~rov_hil.contract.messages.ThrusterStatus` (``esc.Status`` + ``NodeStatus`` → telemetry and
``healthy_mask``) and :class:`~rov_hil.contract.messages.SimClock` (``GlobalTimeSync`` from the bus's
time master: ``t_sample`` is its time; what to do with it is the node's choice). Input of :meth:`DroneCanDriver.write`: a
:class:`~rov_hil.contract.messages.ThrusterCommand`, sent as one ``esc.RawCommand`` transfer
(int14 per thruster in thruster order, through
:func:`rov_hil.allocation.thruster_map.normalized_to_int14`; all zeros when disarmed).

Usage (the loop passes its time in; nothing blocks)::

    driver = DroneCanDriver.from_config(load_bus_config("sim_slcan_pty"))
    driver.configure(); driver.activate()
    every tick:
        for payload in driver.read(t): ...      # sensor samples and thruster status
        driver.write(t, command)                # eight thruster commands
    driver.deactivate(); driver.shutdown()

Malformed traffic is counted in ``driver.drops`` (a :class:`~drivers.failures.DropCounter`) and dropped: frame
level (``error_frame``, ``bus_off``, ``remote_frame``, ``standard_id``, ``fd_frame``, ``empty``,
``oversize``, ``service_frame``, ``anonymous``, ``unknown_dtid``, ``node_id_conflict``,
``foreign_command``, ``foreign_sensor``: a frame of a sensor's data type from a node other than the one
configured for that sensor in ``[bus.can.arm|imu|depth] node_id``, dropped before reassembly), transfer
level (``missing_start``, ``transfer_id``, ``toggle``, ``short_frame``, ``too_long``, ``too_short``,
``crc``, ``duplicate``, ``conflict``, ``ambiguous``, ``truncated``, ``timeout``: see
:mod:`drivers.can.transfer`), content level (``decode``, ``nonfinite``, ``esc_index``,
``arm_joint_count``, ``arm_fault``, ``bad_command``) and I/O (``rx_error``, ``rx_garbage``,
``tx_error``). What a forged frame can and cannot do, and which of these counters it moves:
``docs/vehicle_bringup.md``. :meth:`DroneCanDriver.ingest` is the frame handler the
bus loop feeds; tests and fuzzers call it directly.
"""

from __future__ import annotations

import importlib
import math
from typing import Any, Callable

import can
import numpy as np

from drivers.failures import BusUnavailable, DropCounter
from drivers.can import can_id as canid
from drivers.can.bits import DecodeError, is_finite
from drivers.can.candump import CandumpLogger
from drivers.can.codec import (ArmJointCounts, EscStatus, GlobalTimeSync, Message, NodeStatus, RawCommand, RawImu,
                               StaticPressure)
from drivers.can.config import CanBusConfig
from drivers.can.esc_health import EscHealth
from drivers.can.transfer import Reassembler, segment
from rov_hil.allocation.thruster_map import normalized_to_int14
from rov_hil.contract.messages import (ArmJoints, DepthSample, ImuSample, Payload, SimClock, ThrusterCommand,
                                      ThrusterStatus)
from rov_hil.runtime.lifecycle import ACTIVE, INACTIVE, Lifecycle

N_THRUSTERS = ThrusterStatus.FIELDS[1][2]  # 8: the contract's thruster count
N_JOINTS = ArmJoints.FIELDS[0][2]  # 6
TWO_PI = 2.0 * math.pi


#: Interfaces of this package, beside python-can's own (``interface`` name → ``module:class``).
LOCAL_INTERFACES = {"slcan_bulk": "drivers.can.slcan_bulk:BulkSlcanBus"}


def counts_to_angles(counts, zero_offset, direction) -> np.ndarray:
    """14-bit encoder counts → joint angles [rad] in (−π, π]: q = dir · 2π (count − zero) / 16384."""
    c = (np.asarray(counts, dtype=np.int64) - np.asarray(zero_offset, dtype=np.int64)) % ArmJointCounts.COUNTS_PER_REV
    c = np.where(c > ArmJointCounts.COUNTS_PER_REV // 2, c - ArmJointCounts.COUNTS_PER_REV, c)
    return np.asarray(direction, dtype=float) * (TWO_PI / ArmJointCounts.COUNTS_PER_REV) * c


class DroneCanDriver(Lifecycle):
    """A DroneCAN node commanding the ESCs and reading the sensors, on a python-can bus.

    Parameters
    ----------
    config : CanBusConfig
        Interface, channel and protocol settings.
    bus : can.BusABC, optional
        An already open python-can bus to use instead of opening one from the config (tests).
    logger : CandumpLogger, optional
        Receives every frame sent and received (``config.log_file`` opens one in :meth:`configure`).
    """

    def __init__(self, config: CanBusConfig, *, bus: can.BusABC | None = None, logger: CandumpLogger | None = None):
        if config.esc_count > N_THRUSTERS:
            raise ValueError(f"esc_count {config.esc_count} exceeds the contract's {N_THRUSTERS} thrusters")
        self.config = config
        self.drops = DropCounter()
        self.frames_rx = 0
        self.frames_tx = 0
        self.transfers_rx: dict[int, int] = {}
        self.commands_sent = 0
        self.reads_capped = 0  # read() calls that stopped at max_frames_per_read with frames left
        self.last_command: tuple[int, ...] = (0,) * config.esc_count
        self._bus = bus
        self._own_bus = bus is None
        self._logger = logger
        self._own_logger = logger is None
        self._reassembler = Reassembler(self.drops, config.transfer_timeout_s)
        self._health = EscHealth(config.esc_count, config.esc_status_timeout_s, config.esc_node_status_timeout_s)
        self._tid: dict[int, int] = {}
        self._seq: dict[type, int] = {}
        self._pending: list[Payload] = []
        self._t0: float | None = None
        self._t_seen = 0.0  # [s] latest loop time passed in
        self._t_heartbeat = -math.inf
        self._t_status = -math.inf
        self._last_mask = -1
        self._cmd_id = canid.message_id(config.command_priority, RawCommand.DTID, config.node_id)
        self._handlers: dict[int, tuple[type[Message], Callable[[float, int, Any], None]]] = {
            RawCommand.DTID: (RawCommand, self._on_foreign_command),
            EscStatus.DTID: (EscStatus, self._on_esc_status),
            NodeStatus.DTID: (NodeStatus, self._on_node_status),
            GlobalTimeSync.DTID: (GlobalTimeSync, self._on_time_sync),
            RawImu.DTID: (RawImu, self._on_raw_imu),
            StaticPressure.DTID: (StaticPressure, self._on_static_pressure),
            ArmJointCounts.DTID: (ArmJointCounts, self._on_arm_counts),
        }
        self._max_payload = {d: m.max_payload() for d, (m, _) in self._handlers.items()}
        self._min_payload = {d: m.min_payload() for d, (m, _) in self._handlers.items()}
        self._sensor_node = {RawImu.DTID: config.imu_node_id, StaticPressure.DTID: config.depth_node_id,
                             ArmJointCounts.DTID: config.arm_node_id}
        self._arm_zero = np.array(config.arm_zero_offset_counts[:N_JOINTS], dtype=np.int64)
        self._arm_dir = np.array(config.arm_direction[:N_JOINTS], dtype=float)

    @classmethod
    def from_config(cls, bus_table: dict, label: str = "bus config") -> "DroneCanDriver":
        """Build from a ``[bus]`` table with a ``can`` sub-table."""
        return cls(CanBusConfig.from_table(bus_table, label))

    # --- lifecycle ------------------------------------------------------------------------------
    def on_configure(self) -> None:
        """Open the bus (and the candump log, if configured).

        Raises
        ------
        BusUnavailable
            The interface or channel cannot be opened; the message names both.
        """
        c = self.config
        if self._bus is None:
            try:
                if c.interface in LOCAL_INTERFACES:
                    module, name = LOCAL_INTERFACES[c.interface].split(":")
                    cls = getattr(importlib.import_module(module), name)
                    self._bus = cls(channel=c.channel, bitrate=c.bitrate_bit_s, **c.options)
                else:
                    self._bus = can.Bus(interface=c.interface, channel=c.channel, bitrate=c.bitrate_bit_s, **c.options)
            except (can.CanError, OSError, ValueError, ImportError, TypeError) as exc:
                raise BusUnavailable(f"cannot open CAN interface {c.interface!r} channel {c.channel!r}: {exc}") from exc
        if self._logger is None and c.log_file:
            self._logger = CandumpLogger(c.log_file, channel=c.channel)

    def on_activate(self) -> None:
        """Start commanding: from now on :meth:`write` transmits."""

    def on_deactivate(self, t: float | None = None) -> None:
        """Send one all-zero command (the ESCs stop now rather than at their timeout) and stop commanding.

        ``t`` [s] stamps the log line; by default the latest time passed to read/write.
        """
        self._send_command(self._t_seen if t is None else t, (0,) * self.config.esc_count)

    def on_shutdown(self) -> None:
        """Close the bus and the log; the driver cannot be used afterwards."""
        if self._bus is not None and self._own_bus:
            try:
                self._bus.shutdown()
            except (can.CanError, OSError):
                self.drops.drop("shutdown_error")
        if self._logger is not None and self._own_logger:
            self._logger.close()
        self._bus = None

    # --- loop interface -------------------------------------------------------------------------
    def read(self, t: float) -> list[Payload]:
        """Take every frame waiting on the bus (at most ``max_frames_per_read``) and return the payloads.

        Parameters
        ----------
        t : float
            [s] loop time; receive time of everything read now and the clock of every timeout.
        """
        if self.state not in (INACTIVE, ACTIVE):
            return []
        self._t_seen = t
        bus = self._bus
        assert bus is not None  # configured (INACTIVE or ACTIVE)
        for n in range(self.config.max_frames_per_read):
            try:
                msg = bus.recv(timeout=0)
            except ValueError:  # an interface's parser choked on a garbled line (slcan)
                self.drops.drop("rx_garbage")
                continue
            except (can.CanError, OSError):
                self.drops.drop("rx_error")
                break
            if msg is None:
                break
            if n == self.config.max_frames_per_read - 1:
                self.reads_capped += 1  # frames left queued for the next tick: the bus outpaces the loop
            self.ingest(t, msg.arbitration_id, msg.data, extended=msg.is_extended_id, remote=msg.is_remote_frame,
                        error=msg.is_error_frame, fd=msg.is_fd)
        self._reassembler.expire(t)
        self._heartbeat(t)
        self._thruster_status(t)
        out, self._pending = self._pending, []
        return out

    def write(self, t: float, cmd: ThrusterCommand) -> None:
        """Send the thruster command of this tick as one RawCommand transfer (only while active).

        Disarmed, or a command that is not eight finite numbers, sends zeros (the latter is counted
        as ``bad_command``).
        """
        if self.state != ACTIVE:
            return
        self._t_seen = t
        n = self.config.esc_count
        values = (0,) * n
        if cmd.armed:
            x = np.asarray(cmd.normalized, dtype=float)
            if x.shape != (N_THRUSTERS,) or not np.all(np.isfinite(x)):
                self.drops.drop("bad_command")
            else:
                values = tuple(int(v) for v in normalized_to_int14(x[:n]))
        self._send_command(t, values)
        self._heartbeat(t)

    def fileno(self) -> int | None:
        """File descriptor that becomes readable when frames arrive (None: the interface has none; poll)."""
        try:
            return int(self._bus.fileno()) if self._bus is not None else None
        except (NotImplementedError, can.CanError, OSError, AttributeError, TypeError, ValueError):
            return None

    def health_mask(self, t: float) -> int:
        """Bit i set = ESC i healthy at time ``t`` (see :mod:`drivers.can.esc_health`)."""
        return self._health.mask(t)

    # --- frame handler --------------------------------------------------------------------------
    def ingest(self, t: float, can_id: int, data: bytes | bytearray, *, extended: bool = True, remote: bool = False,
               error: bool = False, fd: bool = False) -> None:
        """Handle one received frame: check, reassemble, decode, turn into payloads. Never raises."""
        self.frames_rx += 1
        if self._logger is not None and not (error or remote):
            self._logger.log(t, can_id, bytes(data), rx=True)
        if error:
            self.drops.drop("bus_off" if can_id & 0x40 else "error_frame")  # CAN_ERR_BUSOFF
            return
        if remote:
            self.drops.drop("remote_frame")
            return
        if not extended:
            self.drops.drop("standard_id")
            return
        if fd:
            self.drops.drop("fd_frame")
            return
        n = len(data)
        if n == 0:
            self.drops.drop("empty")
            return
        if n > 8:
            self.drops.drop("oversize")
            return
        if can_id & 0x80:
            self.drops.drop("service_frame")
            return
        source = can_id & 0x7F
        if source == 0:
            self.drops.drop("anonymous")
            return
        dtid = (can_id >> 8) & 0xFFFF
        handler = self._handlers.get(dtid)
        if handler is None:
            self.drops.drop("unknown_dtid")
            return
        if source == self.config.node_id:
            self.drops.drop("node_id_conflict")
            return
        if self._sensor_node.get(dtid, source) != source:
            self.drops.drop("foreign_sensor")
            return
        mtype, on_message = handler
        payload = self._reassembler.push(t, (dtid, source), bytes(data), mtype.BASE_CRC, self._max_payload[dtid],
                                         self._min_payload[dtid])
        if payload is None:
            return
        try:
            msg = mtype.decode(payload)
        except DecodeError:
            self.drops.drop("decode")
            return
        self.transfers_rx[dtid] = self.transfers_rx.get(dtid, 0) + 1
        on_message(t, source, msg)

    # --- message handlers -----------------------------------------------------------------------
    def _stamp(self, cls: type, t: float, bus_usec: int, **fields: Any) -> None:
        seq = self._seq.get(cls, 0)
        self._seq[cls] = seq + 1
        t_sample = bus_usec * 1e-6 if self.config.timestamp_source == "bus" and bus_usec else t
        self._pending.append(cls(seq=seq, t_sample=t_sample, t_publish=t, **fields))

    def _on_foreign_command(self, t: float, source: int, msg: Message) -> None:
        self.drops.drop("foreign_command")  # another node commands the ESCs: never ours to act on

    def _on_esc_status(self, t: float, source: int, msg: EscStatus) -> None:
        if not self._health.on_status(t, source, msg):
            self.drops.drop("esc_index")

    def _on_node_status(self, t: float, source: int, msg: NodeStatus) -> None:
        self._health.on_node_status(t, source, msg)

    def _on_time_sync(self, t: float, source: int, msg: GlobalTimeSync) -> None:
        seq = self._seq.get(SimClock, 0)
        self._seq[SimClock] = seq + 1
        self._pending.append(SimClock(seq=seq, t_sample=msg.previous_transmission_timestamp_usec * 1e-6, t_publish=t))

    def _on_raw_imu(self, t: float, source: int, msg: RawImu) -> None:
        dt = msg.integration_interval
        if self.config.imu_use_integrals and dt > 0.0 and math.isfinite(dt):
            gyro = [v / dt for v in msg.rate_gyro_integral]
            accel = [v / dt for v in msg.accelerometer_integral]
        else:
            gyro, accel = list(msg.rate_gyro_latest), list(msg.accelerometer_latest)
        if not is_finite(*gyro, *accel):
            self.drops.drop("nonfinite")
            return
        self._stamp(ImuSample, t, msg.timestamp_usec, gyro=np.array(gyro), accel=np.array(accel))

    def _on_static_pressure(self, t: float, source: int, msg: StaticPressure) -> None:
        p = msg.static_pressure
        if not math.isfinite(p):
            self.drops.drop("nonfinite")
            return
        c = self.config
        depth = (p - c.surface_pressure_pa) / (c.water_density_kg_m3 * c.gravity_m_s2)  # p = p0 + ρ g z
        self._stamp(DepthSample, t, 0, depth=depth)

    def _on_arm_counts(self, t: float, source: int, msg: ArmJointCounts) -> None:
        if len(msg.count) < N_JOINTS:
            self.drops.drop("arm_joint_count")
            return
        if msg.fault_mask & ((1 << N_JOINTS) - 1):
            self.drops.drop("arm_fault")
            return
        joints = counts_to_angles(msg.count[:N_JOINTS], self._arm_zero, self._arm_dir)
        self._stamp(ArmJoints, t, msg.timestamp_usec, joints=joints)

    # --- transmit -------------------------------------------------------------------------------
    def _next_tid(self, dtid: int) -> int:
        tid = self._tid.get(dtid, 0)
        self._tid[dtid] = (tid + 1) & 0x1F
        return tid

    def _send_frames(self, t: float, can_id: int, frames: list[bytes]) -> bool:
        bus = self._bus
        assert bus is not None  # configured
        for data in frames:
            try:
                bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=True, timestamp=t),
                         timeout=self.config.send_timeout_s)
            except (can.CanError, OSError, ValueError):
                self.drops.drop("tx_error")  # the rest of the transfer is abandoned; receivers drop the stub
                return False
            self.frames_tx += 1
            if self._logger is not None:
                self._logger.log(t, can_id, data, rx=False)
        return True

    def _send_command(self, t: float, values: tuple[int, ...]) -> None:
        payload = RawCommand(values).encode()
        if self._send_frames(t, self._cmd_id, segment(payload, self._next_tid(RawCommand.DTID), RawCommand.BASE_CRC)):
            self.commands_sent += 1
        self.last_command = values

    def _heartbeat(self, t: float) -> None:
        if self._t0 is None:
            self._t0 = t
        if t - self._t_heartbeat < self.config.node_status_period_s - 1e-9:
            return
        self._t_heartbeat = t
        mode = NodeStatus.MODE_OPERATIONAL if self.state == ACTIVE else NodeStatus.MODE_INITIALIZATION
        msg = NodeStatus(uptime_sec=int(max(0.0, t - self._t0)), health=NodeStatus.HEALTH_OK, mode=mode)
        can_id = canid.message_id(canid.PRIORITY_LOW, NodeStatus.DTID, self.config.node_id)
        self._send_frames(t, can_id, segment(msg.encode(), self._next_tid(NodeStatus.DTID), NodeStatus.BASE_CRC))

    def _thruster_status(self, t: float) -> None:
        mask = self._health.mask(t)
        if mask == self._last_mask and t - self._t_status < self.config.thruster_status_period_s - 1e-9:
            return
        self._last_mask, self._t_status = mask, t
        h = self._health

        def pad(a: np.ndarray) -> np.ndarray:
            out = np.zeros(N_THRUSTERS)
            out[: a.size] = a
            return out

        seq = self._seq.get(ThrusterStatus, 0)
        self._seq[ThrusterStatus] = seq + 1
        self._pending.append(ThrusterStatus(seq=seq, t_sample=t, t_publish=t, healthy_mask=mask, rpm=pad(h.rpm),
                                            current=pad(h.current), temperature=pad(h.temperature)))
