"""Settings of the DroneCAN driver, read from the ``[bus.can]`` table of a ``config/buses/*.toml`` file.

Every key has its unit in the name or the comment of the example files; defaults are the values of
``config/buses/vehicle_socketcan.toml``. Invalid values raise :class:`~rov_hil.errors.ConfigError`
naming the dotted key.

The node ids of the sensors (``[bus.can.arm]``, ``[bus.can.imu]``, ``[bus.can.depth]`` ``node_id``)
have no default: every bus config names them, 1..127, none equal to the driver's own ``node_id``.
Sensor frames from any other node are dropped before reassembly (``foreign_sensor``). DroneCAN v0
has no authentication, so this keeps out misaddressed and stray traffic, not a node that sends in
the sensor's name (``docs/vehicle_bringup.md``, "What a forged frame can and cannot do").
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rov_hil.config import Section
from rov_hil.contract.messages import ArmJoints, ThrusterStatus
from rov_hil.errors import ConfigError

N_JOINTS = ArmJoints.FIELDS[0][2]  # 6 joints in the contract
N_THRUSTERS = ThrusterStatus.FIELDS[1][2]  # 8 thrusters in the contract


_KEYS = {
    "can": {"interface", "channel", "bitrate_bit_s", "node_id", "command_priority", "send_timeout_s", "max_frames_per_read",
            "transfer_timeout_s", "timestamp_source", "node_status_period_s", "log_file", "options", "escs", "arm",
            "imu", "depth"},
    "escs": {"count", "status_timeout_s", "node_status_timeout_s", "thruster_status_period_s"},
    "arm": {"node_id", "zero_offset_counts", "direction"},
    "imu": {"node_id", "use_integrals"},
    "depth": {"node_id", "surface_pressure_pa", "water_density_kg_m3", "gravity_m_s2"},
}


#: the sensor tables and the config field holding each one's node id
SENSOR_NODE_KEYS = {"arm": "arm_node_id", "imu": "imu_node_id", "depth": "depth_node_id"}


def _int(sec: Section, key: str, default: int, lo: int, hi: int) -> int:
    v = sec.number(key, float(default), lo=lo, hi=hi)
    if v != int(v):
        raise ConfigError(f"{sec.label}: {sec.path}.{key}: expected an integer, got {v}")
    return int(v)


@dataclass(frozen=True)
class CanBusConfig:
    """Validated ``[bus.can]`` settings."""

    interface: str = "socketcan"  # python-can interface name (socketcan, slcan, virtual, pcan, ...)
    channel: str = "can0"  # interface channel (network name, serial port or pty path, virtual bus name)
    bitrate_bit_s: int = 1_000_000  # [bit/s] nominal bit rate (ignored by socketcan: set with `ip link`)
    options: dict = field(default_factory=dict)  # extra keyword arguments for can.Bus (interface-specific)
    node_id: int = 10  # [-] DroneCAN node id of this driver, 1..127
    command_priority: int = 8  # [-] CAN priority of RawCommand, 0 highest .. 31 lowest
    send_timeout_s: float = 0.0005  # [s] > 0: longest wait for room in the transmit buffer per frame (slcan: see slcan_bulk)
    max_frames_per_read: int = 500  # [-] frames taken from the bus per read() at most (bounds the time of a read)
    transfer_timeout_s: float = 0.5  # [s] a multi-frame transfer must complete within this
    timestamp_source: str = "receive"  # "receive": t of read(); "bus": the message's timestamp field
    node_status_period_s: float = 1.0  # [s] period of this node's own NodeStatus
    log_file: str = ""  # candump .log of every frame sent and received ("" = off)
    esc_count: int = 8  # [-] ESCs = thrusters, esc_index 0..n-1 = thruster order
    esc_status_timeout_s: float = 0.2  # [s] ESC failed when its esc.Status is older
    esc_node_status_timeout_s: float = 3.0  # [s] ESC failed when its NodeStatus is older
    thruster_status_period_s: float = 0.1  # [s] ThrusterStatus publish period (and on every health change)
    arm_zero_offset_counts: tuple = (0,) * N_JOINTS  # [counts] encoder count at joint angle 0, joints 1..6
    arm_direction: tuple = (1,) * N_JOINTS  # [-] +1 or −1: encoder count direction vs joint angle
    imu_use_integrals: bool = True  # use the float32 integrals (rate = integral / interval) when available
    arm_node_id: int = field(kw_only=True)  # [-] node id the arm samples must come from, 1..127 (required)
    imu_node_id: int = field(kw_only=True)  # [-] node id the IMU samples must come from, 1..127 (required)
    depth_node_id: int = field(kw_only=True)  # [-] node id the pressure samples must come from, 1..127 (required)
    surface_pressure_pa: float = 101_325.0  # [Pa] absolute pressure at the surface
    water_density_kg_m3: float = 1000.0  # [kg/m³]
    gravity_m_s2: float = 9.81  # [m/s²]

    def __post_init__(self):
        for name in ("node_id", *SENSOR_NODE_KEYS.values()):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 127:
                raise ConfigError(f"CanBusConfig.{name}: expected a DroneCAN node id 1..127, got {v!r}")
        for key, name in SENSOR_NODE_KEYS.items():
            if getattr(self, name) == self.node_id:
                raise ConfigError(f"CanBusConfig.{name}: {self.node_id} is the driver's own node_id; "
                                  f"bus.can.{key}.node_id must name the sensor's node")

    @classmethod
    def from_table(cls, bus: dict, label: str = "bus config") -> "CanBusConfig":
        """Build from a ``[bus]`` table (reads its ``can`` sub-table)."""
        root = Section(bus, "bus", label)
        can = root.section("can")
        escs = can.section("escs", required=False)
        arm = can.section("arm")  # required: each holds its sensor's node id
        imu = can.section("imu")
        depth = can.section("depth")
        for sec, name in ((can, "can"), (escs, "escs"), (arm, "arm"), (imu, "imu"), (depth, "depth")):
            sec.check_keys(_KEYS[name])
        options = can.raw("options", {})
        if not isinstance(options, dict):
            raise ConfigError(f"{label}: bus.can.options must be a table, got {options!r}")
        ts = can.string("timestamp_source", "receive")
        if ts not in ("receive", "bus"):
            raise ConfigError(f"{label}: bus.can.timestamp_source: {ts!r} is not 'receive' or 'bus'")
        n_joints = N_JOINTS
        offsets = arm.array("zero_offset_counts", (n_joints,), default=[0] * n_joints)
        direction = arm.array("direction", (n_joints,), default=[1] * n_joints)
        if not np.all(np.isin(direction, (-1, 1))):
            raise ConfigError(f"{label}: bus.can.arm.direction must be +1 or -1 per joint, got {direction.tolist()}")
        if np.any(offsets < 0) or np.any(offsets >= 16384) or np.any(offsets != np.round(offsets)):
            raise ConfigError(f"{label}: bus.can.arm.zero_offset_counts must be integers 0..16383, got {offsets.tolist()}")
        own = _int(can, "node_id", 10, 1, 127)
        sensor_ids = {}
        for sec in (arm, imu, depth):
            name = sec.path.rsplit(".", 1)[-1]
            if not sec.has("node_id"):
                raise ConfigError(f"{label}: {sec.path}.node_id: missing; the node id (1..127) the {name} samples "
                                  "come from is required in every bus config")
            v = sec.integer("node_id", lo=1, hi=127)
            if v == own:
                raise ConfigError(f"{label}: {sec.path}.node_id: {v} is bus.can.node_id, the driver's own node id")
            sensor_ids[SENSOR_NODE_KEYS[name]] = v
        return cls(
            interface=can.string("interface"),
            channel=can.string("channel"),
            bitrate_bit_s=_int(can, "bitrate_bit_s", 1_000_000, 10_000, 8_000_000),
            options=dict(options),
            node_id=own,
            command_priority=_int(can, "command_priority", 8, 0, 31),
            send_timeout_s=can.number("send_timeout_s", 0.0005, lo=0.0, strict_lo=True, hi=0.1),
            max_frames_per_read=_int(can, "max_frames_per_read", 500, 1, 1_000_000),
            transfer_timeout_s=can.number("transfer_timeout_s", 0.5, lo=0.0, strict_lo=True),
            timestamp_source=ts,
            node_status_period_s=can.number("node_status_period_s", 1.0, lo=0.002, hi=1.0),
            log_file=can.string("log_file", ""),
            esc_count=_int(escs, "count", N_THRUSTERS, 1, N_THRUSTERS),
            esc_status_timeout_s=escs.number("status_timeout_s", 0.2, lo=0.0, strict_lo=True),
            esc_node_status_timeout_s=escs.number("node_status_timeout_s", 3.0, lo=0.0, strict_lo=True),
            thruster_status_period_s=escs.number("thruster_status_period_s", 0.1, lo=0.0, strict_lo=True),
            arm_zero_offset_counts=tuple(int(v) for v in offsets),
            arm_direction=tuple(int(v) for v in direction),
            imu_use_integrals=imu.boolean("use_integrals", True),
            **sensor_ids,
            surface_pressure_pa=depth.number("surface_pressure_pa", 101_325.0, lo=0.0, strict_lo=True),
            water_density_kg_m3=depth.number("water_density_kg_m3", 1000.0, lo=0.0, strict_lo=True),
            gravity_m_s2=depth.number("gravity_m_s2", 9.81, lo=0.0, strict_lo=True),
        )
