"""The 29-bit CAN identifier of DroneCAN (UAVCAN v0) frames.

Message frame::

    bits 28..24  priority            0 = highest, 31 = lowest
    bits 23..8   data type id        0..65535 (message DTID)
    bit  7       service_not_message 0
    bits 6..0    source node id      1..127 (0 = anonymous: bits 23..10 are a discriminator and
                                     bits 9..8 the two low bits of the DTID)

Service frame: bits 23..16 service type id, bit 15 request_not_response, bits 14..8 destination
node id, bit 7 = 1. This stack only publishes and subscribes messages; service frames are counted
and dropped by the receiver.
"""

from __future__ import annotations

from dataclasses import dataclass

PRIORITY_HIGHEST = 0
PRIORITY_HIGH = 8
PRIORITY_MEDIUM = 16
PRIORITY_LOW = 24
PRIORITY_LOWEST = 31
CAN_EFF_MASK = 0x1FFFFFFF


@dataclass(frozen=True)
class CanId:
    """Fields of a DroneCAN CAN identifier."""

    priority: int
    source: int
    service: bool
    data_type_id: int  # message DTID, or service type id for service frames
    dest: int = 0  # service frames only
    request: bool = False  # service frames only

    @property
    def anonymous(self) -> bool:
        """A message frame from a node without an id (source 0)."""
        return not self.service and self.source == 0


def message_id(priority: int, data_type_id: int, source: int) -> int:
    """CAN identifier of a (non-anonymous) message frame."""
    if not (0 <= priority <= 31 and 0 <= data_type_id <= 0xFFFF and 1 <= source <= 127):
        raise ValueError(f"message id fields out of range: priority={priority} dtid={data_type_id} source={source}")
    return (priority << 24) | (data_type_id << 8) | source


def parse(can_id: int) -> CanId:
    """Split a 29-bit identifier into its DroneCAN fields."""
    priority = (can_id >> 24) & 0x1F
    source = can_id & 0x7F
    if can_id & 0x80:
        return CanId(priority, source, True, (can_id >> 16) & 0xFF, (can_id >> 8) & 0x7F, bool(can_id & 0x8000))
    if source == 0:
        return CanId(priority, 0, False, (can_id >> 8) & 0x3)
    return CanId(priority, source, False, (can_id >> 8) & 0xFFFF)
