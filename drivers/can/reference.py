"""The ``dronecan`` package as the reference codec, with this stack's vendor DSDL loaded.

Used where correctness matters more than speed: the property tests that hold
:mod:`drivers.can.codec` byte-identical to it, decoding ``--can-log`` files
(:func:`drivers.can.candump.read_transfers`), and the simulated device firmware when asked to use the
reference codec. ``dronecan`` parses DSDL on first use (about 0.3 s); :func:`dronecan_module` does it
once per process and keeps the vendor namespace ``rovhil`` (``drivers/can/dsdl/rovhil``) loaded.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

from drivers.can import codec


def dsdl_root() -> Path:
    """Folder holding the vendor DSDL namespaces of this stack."""
    return Path(__file__).resolve().parent / "dsdl"


@functools.lru_cache(maxsize=1)
def dronecan_module():
    """The ``dronecan`` module with the standard and the ``rovhil`` vendor types loaded."""
    import dronecan

    dronecan.load_dsdl(str(dsdl_root() / "rovhil"))
    return dronecan


def data_type(name: str):
    """The ``dronecan`` data type of a full DSDL name, e.g. ``"uavcan.equipment.esc.RawCommand"``."""
    return dronecan_module().TYPENAMES[name]


def to_reference(msg: codec.Message) -> Any:
    """A ``dronecan`` message object with the values of a :mod:`drivers.can.codec` message."""
    t = data_type(msg.NAME)
    if isinstance(msg, codec.RawCommand):
        return t(cmd=list(msg.cmd))
    if isinstance(msg, codec.EscStatus):
        return t(error_count=msg.error_count, voltage=msg.voltage, current=msg.current, temperature=msg.temperature,
                 rpm=msg.rpm, power_rating_pct=msg.power_rating_pct, esc_index=msg.esc_index)
    if isinstance(msg, codec.NodeStatus):
        return t(uptime_sec=msg.uptime_sec, health=msg.health, mode=msg.mode, sub_mode=msg.sub_mode,
                 vendor_specific_status_code=msg.vendor_specific_status_code)
    if isinstance(msg, codec.GlobalTimeSync):
        return t(previous_transmission_timestamp_usec=msg.previous_transmission_timestamp_usec)
    if isinstance(msg, codec.RawImu):
        return t(timestamp=data_type("uavcan.Timestamp")(usec=msg.timestamp_usec), integration_interval=msg.integration_interval,
                 rate_gyro_latest=list(msg.rate_gyro_latest), rate_gyro_integral=list(msg.rate_gyro_integral),
                 accelerometer_latest=list(msg.accelerometer_latest),
                 accelerometer_integral=list(msg.accelerometer_integral), covariance=list(msg.covariance))
    if isinstance(msg, codec.StaticPressure):
        return t(static_pressure=msg.static_pressure, static_pressure_variance=msg.static_pressure_variance)
    if isinstance(msg, codec.ArmJointCounts):
        return t(timestamp=data_type("uavcan.Timestamp")(usec=msg.timestamp_usec), fault_mask=msg.fault_mask,
                 count=list(msg.count))
    raise TypeError(f"no reference mapping for {type(msg).__name__}")


def from_reference(obj: Any) -> codec.Message:
    """The :mod:`drivers.can.codec` message with the values of a decoded ``dronecan`` object."""
    name = dronecan_module().get_dronecan_data_type(obj).full_name
    if name == codec.RawCommand.NAME:
        return codec.RawCommand(tuple(obj.cmd))
    if name == codec.EscStatus.NAME:
        return codec.EscStatus(obj.error_count, obj.voltage, obj.current, obj.temperature, obj.rpm,
                               obj.power_rating_pct, obj.esc_index)
    if name == codec.NodeStatus.NAME:
        return codec.NodeStatus(obj.uptime_sec, obj.health, obj.mode, obj.sub_mode, obj.vendor_specific_status_code)
    if name == codec.GlobalTimeSync.NAME:
        return codec.GlobalTimeSync(obj.previous_transmission_timestamp_usec)
    if name == codec.RawImu.NAME:
        return codec.RawImu(obj.timestamp.usec, obj.integration_interval, tuple(obj.rate_gyro_latest),
                            tuple(obj.rate_gyro_integral), tuple(obj.accelerometer_latest),
                            tuple(obj.accelerometer_integral), tuple(obj.covariance))
    if name == codec.StaticPressure.NAME:
        return codec.StaticPressure(obj.static_pressure, obj.static_pressure_variance)
    if name == codec.ArmJointCounts.NAME:
        return codec.ArmJointCounts(obj.timestamp.usec, obj.fault_mask, tuple(obj.count))
    raise TypeError(f"no codec mapping for {name}")


def encode(msg: codec.Message) -> bytes:
    """Payload bytes of ``msg`` serialized by ``dronecan``."""
    transfer = dronecan_module().transport.Transfer(payload=to_reference(msg), source_node_id=1)
    return bytes(transfer.payload)


def to_frames(msg: codec.Message, transfer_id: int, source: int, priority: int) -> list[tuple[int, bytes]]:
    """``(can_id, data)`` of every frame of one transfer, segmented by ``dronecan``."""
    transfer = dronecan_module().transport.Transfer(payload=to_reference(msg), source_node_id=source,
                                                    transfer_id=transfer_id & 0x1F, transfer_priority=priority)
    return [(f.message_id, bytes(f.bytes)) for f in transfer.to_frames()]


def decode(dtid: int, payload: bytes) -> Any:
    """Decode a payload with ``dronecan``; raises whatever it raises on a bad payload."""
    dc = dronecan_module()
    t = dc.DATATYPES[(dtid, dc.dsdl.CompoundType.KIND_MESSAGE)]
    obj = t()
    obj._unpack(dc.transport.bits_from_bytes(bytearray(payload)))
    return obj


def decode_frames(frames: list[tuple[int, bytes]]) -> Any:
    """Reassemble and decode one transfer with ``dronecan`` (checks tail bytes and CRC).

    Returns the ``dronecan`` transfer (``.payload`` is the message, ``.source_node_id`` the sender);
    raises ``dronecan.transport.TransferError`` on a bad transfer.
    """
    dc = dronecan_module()
    transfer = dc.transport.Transfer()
    transfer.from_frames([dc.transport.Frame(can_id, data) for can_id, data in frames])
    return transfer
