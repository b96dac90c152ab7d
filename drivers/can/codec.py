"""Hand codec of the DroneCAN messages this stack speaks, byte-identical to the ``dronecan`` package.

The ``dronecan`` reference codec builds bit strings and takes 150-750 µs per message, too slow for a
1 kHz loop; this one packs integers (:mod:`drivers.can.bits`): 20-30 µs per message with framing,
6-11 times faster (``bench/bench_can.py``). ``tests/unit/test_dronecan_codec.py`` proves with random
messages (hypothesis) that both give the same bytes and the same decoded values, and that the
signatures below are the ones ``dronecan`` computes from the DSDL.

=========================================  =====  ==========================================
message                                    DTID   payload
=========================================  =====  ==========================================
uavcan.equipment.esc.RawCommand            1030   int14[<=20] cmd (tail array, no length)
uavcan.equipment.esc.Status                1034   14 bytes, a 3-frame transfer
uavcan.protocol.NodeStatus                 341    7 bytes, single frame
uavcan.protocol.GlobalTimeSync             4      7 bytes, single frame
uavcan.equipment.ahrs.RawIMU               1003   47 bytes + covariance, 7 frames
uavcan.equipment.air_data.StaticPressure   1028   6 bytes, single frame
rovhil.ArmJointCounts (vendor, dsdl/)      20640  19 bytes for six joints, 3 frames
=========================================  =====  ==========================================

Decoding follows the reference: a payload too short for its fields raises :class:`DecodeError`,
bytes beyond the last field are ignored, a tail array takes elements while at least 8 bits remain.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from drivers.can.bits import BitReader, BitWriter, DecodeError
from drivers.can.crc import base_crc

__all__ = [
    "DecodeError",
    "Message",
    "RawCommand",
    "EscStatus",
    "NodeStatus",
    "GlobalTimeSync",
    "RawImu",
    "StaticPressure",
    "ArmJointCounts",
    "MESSAGES",
]


class Message:
    """Base of the message types: DTID, DSDL name, data type signature and payload limits."""

    DTID: ClassVar[int]
    NAME: ClassVar[str]
    SIGNATURE: ClassVar[int]
    MAX_BITS: ClassVar[int]
    MIN_BITS: ClassVar[int]  # with the tail array empty (tail array optimization: no length field)
    BASE_CRC: ClassVar[int]

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        cls.BASE_CRC = base_crc(cls.SIGNATURE)

    @classmethod
    def max_payload(cls) -> int:
        """Largest payload in bytes."""
        return (cls.MAX_BITS + 7) // 8

    @classmethod
    def min_payload(cls) -> int:
        """Smallest payload in bytes: a shorter one does not decode (a frame short of it is dropped)."""
        return (cls.MIN_BITS + 7) // 8

    def encode(self) -> bytes:  # pragma: no cover - overridden
        raise NotImplementedError

    @classmethod
    def decode(cls, payload: bytes) -> "Message":  # pragma: no cover - overridden
        raise NotImplementedError


@dataclass(frozen=True)
class RawCommand(Message):
    """``uavcan.equipment.esc.RawCommand``: one int14 per ESC, −8192..8191 (saturated), ≤ 20."""

    DTID: ClassVar[int] = 1030
    NAME: ClassVar[str] = "uavcan.equipment.esc.RawCommand"
    SIGNATURE: ClassVar[int] = 0x217F5C87D7EC951D
    MAX_BITS: ClassVar[int] = 285
    MIN_BITS: ClassVar[int] = 0
    MAX_LEN: ClassVar[int] = 20

    cmd: tuple[int, ...] = ()

    def encode(self) -> bytes:
        w = BitWriter()
        for c in self.cmd[: self.MAX_LEN]:
            w.sint(int(c), 14)
        return w.to_bytes()

    @classmethod
    def decode(cls, payload: bytes) -> "RawCommand":
        r = BitReader(payload)
        out = []
        while r.remaining >= 8:
            out.append(r.sint(14))
        return cls(tuple(out))


@dataclass(frozen=True)
class EscStatus(Message):
    """``uavcan.equipment.esc.Status``: telemetry of one ESC."""

    DTID: ClassVar[int] = 1034
    NAME: ClassVar[str] = "uavcan.equipment.esc.Status"
    SIGNATURE: ClassVar[int] = 0xA9AF28AEA2FBB254
    MAX_BITS: ClassVar[int] = 110
    MIN_BITS: ClassVar[int] = 110

    error_count: int = 0  # [-] resets when the motor restarts
    voltage: float = 0.0  # [V]
    current: float = 0.0  # [A]
    temperature: float = 0.0  # [K]
    rpm: int = 0  # [rev/min] signed
    power_rating_pct: int = 0  # [%] 0..127
    esc_index: int = 0  # [-] index into RawCommand.cmd

    def encode(self) -> bytes:
        w = BitWriter()
        w.usat(self.error_count, 32)
        w.f16(self.voltage)
        w.f16(self.current)
        w.f16(self.temperature)
        w.sint(self.rpm, 18)
        w.usat(self.power_rating_pct, 7)
        w.usat(self.esc_index, 5)
        return w.to_bytes()

    @classmethod
    def decode(cls, payload: bytes) -> "EscStatus":
        r = BitReader(payload)
        return cls(r.uint(32), r.f16(), r.f16(), r.f16(), r.sint(18), r.uint(7), r.uint(5))


@dataclass(frozen=True)
class NodeStatus(Message):
    """``uavcan.protocol.NodeStatus``: the heartbeat every node publishes (≤ 1 s period)."""

    DTID: ClassVar[int] = 341
    NAME: ClassVar[str] = "uavcan.protocol.NodeStatus"
    SIGNATURE: ClassVar[int] = 0x0F0868D0C1A7C6F1
    MAX_BITS: ClassVar[int] = 56
    MIN_BITS: ClassVar[int] = 56
    HEALTH_OK: ClassVar[int] = 0
    HEALTH_WARNING: ClassVar[int] = 1
    HEALTH_ERROR: ClassVar[int] = 2
    HEALTH_CRITICAL: ClassVar[int] = 3
    MODE_OPERATIONAL: ClassVar[int] = 0
    MODE_INITIALIZATION: ClassVar[int] = 1
    MODE_OFFLINE: ClassVar[int] = 7

    uptime_sec: int = 0  # [s]
    health: int = 0  # [-] 0 ok, 1 warning, 2 error, 3 critical
    mode: int = 0  # [-] 0 operational, 1 initialization, 2 maintenance, 3 software update, 7 offline
    sub_mode: int = 0
    vendor_specific_status_code: int = 0

    def encode(self) -> bytes:
        w = BitWriter()
        w.usat(self.uptime_sec, 32)
        w.usat(self.health, 2)
        w.usat(self.mode, 3)
        w.usat(self.sub_mode, 3)
        w.usat(self.vendor_specific_status_code, 16)
        return w.to_bytes()

    @classmethod
    def decode(cls, payload: bytes) -> "NodeStatus":
        r = BitReader(payload)
        return cls(r.uint(32), r.uint(2), r.uint(3), r.uint(3), r.uint(16))


@dataclass(frozen=True)
class GlobalTimeSync(Message):
    """``uavcan.protocol.GlobalTimeSync``: the time master's clock, broadcast at highest priority.

    In the spec the field holds the master's time at its *previous* sync transmission. The
    simulated bus's master puts the simulated time of the tick whose frames it closes, and a
    lockstep driver node takes the tick from it (:mod:`drivers.node`).
    """

    DTID: ClassVar[int] = 4
    NAME: ClassVar[str] = "uavcan.protocol.GlobalTimeSync"
    SIGNATURE: ClassVar[int] = 0x20271116A793C2DB
    MAX_BITS: ClassVar[int] = 56
    MIN_BITS: ClassVar[int] = 56

    previous_transmission_timestamp_usec: int = 0  # [µs] truncated to 56 bits, as uavcan.Timestamp

    def encode(self) -> bytes:
        w = BitWriter()
        w.uint(self.previous_transmission_timestamp_usec, 56)
        return w.to_bytes()

    @classmethod
    def decode(cls, payload: bytes) -> "GlobalTimeSync":
        return cls(BitReader(payload).uint(56))


def _vec(n: int):
    return field(default_factory=lambda: (0.0,) * n)


@dataclass(frozen=True)
class RawImu(Message):
    """``uavcan.equipment.ahrs.RawIMU``: body-frame (X forward, Y right, Z down) rate and acceleration.

    ``*_latest`` are float16 point samples; ``*_integral`` float32 integrals over
    ``integration_interval`` [s], the better measurement when the interval is positive.
    """

    DTID: ClassVar[int] = 1003
    NAME: ClassVar[str] = "uavcan.equipment.ahrs.RawIMU"
    SIGNATURE: ClassVar[int] = 0x8280632C40E574B5
    MAX_BITS: ClassVar[int] = 958
    MIN_BITS: ClassVar[int] = 376
    MAX_COVARIANCE: ClassVar[int] = 36

    timestamp_usec: int = 0  # [µs] bus time base, truncated to 56 bits
    integration_interval: float = 0.0  # [s]
    rate_gyro_latest: tuple[float, ...] = _vec(3)  # [rad/s]
    rate_gyro_integral: tuple[float, ...] = _vec(3)  # [rad]
    accelerometer_latest: tuple[float, ...] = _vec(3)  # [m/s²]
    accelerometer_integral: tuple[float, ...] = _vec(3)  # [m/s]
    covariance: tuple[float, ...] = ()

    def encode(self) -> bytes:
        w = BitWriter()
        w.uint(self.timestamp_usec, 56)
        w.f32(self.integration_interval)
        for v in self.rate_gyro_latest:
            w.f16(v)
        for v in self.rate_gyro_integral:
            w.f32(v)
        for v in self.accelerometer_latest:
            w.f16(v)
        for v in self.accelerometer_integral:
            w.f32(v)
        for v in self.covariance[: self.MAX_COVARIANCE]:
            w.f16(v)
        return w.to_bytes()

    @classmethod
    def decode(cls, payload: bytes) -> "RawImu":
        r = BitReader(payload)
        ts = r.uint(56)
        dt = r.f32()
        g = (r.f16(), r.f16(), r.f16())
        gi = (r.f32(), r.f32(), r.f32())
        a = (r.f16(), r.f16(), r.f16())
        ai = (r.f32(), r.f32(), r.f32())
        cov = []
        while r.remaining >= 8:
            cov.append(r.f16())
        return cls(ts, dt, g, gi, a, ai, tuple(cov))


@dataclass(frozen=True)
class StaticPressure(Message):
    """``uavcan.equipment.air_data.StaticPressure``: absolute pressure (a depth sensor under water)."""

    DTID: ClassVar[int] = 1028
    NAME: ClassVar[str] = "uavcan.equipment.air_data.StaticPressure"
    SIGNATURE: ClassVar[int] = 0xCDC7C43412BDC89A
    MAX_BITS: ClassVar[int] = 48
    MIN_BITS: ClassVar[int] = 48

    static_pressure: float = 0.0  # [Pa]
    static_pressure_variance: float = 0.0  # [Pa²]

    def encode(self) -> bytes:
        w = BitWriter()
        w.f32(self.static_pressure)
        w.f16(self.static_pressure_variance)
        return w.to_bytes()

    @classmethod
    def decode(cls, payload: bytes) -> "StaticPressure":
        r = BitReader(payload)
        return cls(r.f32(), r.f16())


@dataclass(frozen=True)
class ArmJointCounts(Message):
    """``rovhil.ArmJointCounts`` (vendor, ``drivers/can/dsdl/rovhil``): raw 14-bit arm encoder counts."""

    DTID: ClassVar[int] = 20640
    NAME: ClassVar[str] = "rovhil.ArmJointCounts"
    SIGNATURE: ClassVar[int] = 0x87ABACC1FC02718E
    MAX_BITS: ClassVar[int] = 180
    MIN_BITS: ClassVar[int] = 64
    MAX_JOINTS: ClassVar[int] = 8
    COUNTS_PER_REV: ClassVar[int] = 16384

    timestamp_usec: int = 0  # [µs] bus time base, truncated to 56 bits
    fault_mask: int = 0  # [-] bit i: encoder i faulty
    count: tuple[int, ...] = ()  # [-] 0..16383 per joint

    def encode(self) -> bytes:
        w = BitWriter()
        w.uint(self.timestamp_usec, 56)
        w.usat(self.fault_mask, 8)
        for c in self.count[: self.MAX_JOINTS]:
            w.usat(int(c), 14)
        return w.to_bytes()

    @classmethod
    def decode(cls, payload: bytes) -> "ArmJointCounts":
        r = BitReader(payload)
        ts = r.uint(56)
        mask = r.uint(8)
        counts = []
        while r.remaining >= 8:
            counts.append(r.uint(14))
        return cls(ts, mask, tuple(counts))


#: DTID → message type, for the receiver's dispatch.
MESSAGES: dict[int, type[Message]] = {
    m.DTID: m for m in (RawCommand, EscStatus, NodeStatus, GlobalTimeSync, RawImu, StaticPressure, ArmJointCounts)
}
