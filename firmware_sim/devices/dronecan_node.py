"""What every simulated DroneCAN device shares: node id, heartbeat, transfer ids and the wire codec.

A device is plain state advanced by time passed in; it never touches a bus itself. Outgoing messages
become frames through a :class:`WireCodec`:

- ``"fast"`` — the stack's hand codec (:mod:`drivers.can.codec`, proven byte-identical to
  ``dronecan`` by the unit tests), 20-30 µs per message;
- ``"dronecan"`` — the ``dronecan`` package itself, 150-750 µs per message, for end-to-end checks of
  the driver against an independent implementation.

Incoming frames from the host are reassembled once per simulated bus by the codec's receiver and
handed to the devices as decoded messages.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from drivers.can import can_id as canid
from drivers.can import codec, reference
from drivers.can.bits import DecodeError
from drivers.can.codec import Message, NodeStatus
from drivers.can.transfer import Reassembler, segment
from drivers.failures import DropCounter

Frame = tuple[int, bytes]  # (29-bit CAN id, data)


class WireCodec:
    """Serializes device messages to frames and reassembles host frames into messages."""

    name = "fast"

    def __init__(self) -> None:
        self.drops = DropCounter()
        self._reassembler = Reassembler(self.drops, timeout_s=0.5)

    def frames(self, msg: codec.Message, transfer_id: int, source: int, priority: int) -> list[Frame]:
        """Frames of one transfer of ``msg``."""
        can_id = canid.message_id(priority, msg.DTID, source)
        return [(can_id, d) for d in segment(msg.encode(), transfer_id, msg.BASE_CRC)]

    def feed(self, t: float, can_id: int, data: bytes) -> tuple[int, codec.Message] | None:
        """One host frame in; ``(source, message)`` out when it completes a known message transfer."""
        if not data or len(data) > 8 or can_id & 0x80 or not can_id & 0x7F:
            self.drops.drop("not_a_message_frame")
            return None
        dtid = (can_id >> 8) & 0xFFFF
        mtype = codec.MESSAGES.get(dtid)
        if mtype is None:
            self.drops.drop("unknown_dtid")
            return None
        payload = self._reassembler.push(t, (dtid, can_id & 0x7F), data, mtype.BASE_CRC, mtype.max_payload())
        if payload is None:
            return None
        try:
            return can_id & 0x7F, mtype.decode(payload)
        except DecodeError:
            self.drops.drop("decode")
            return None


class DronecanWireCodec(WireCodec):
    """The same interface, with ``dronecan`` doing segmentation, CRC, reassembly checks and decoding."""

    name = "dronecan"

    def __init__(self) -> None:
        super().__init__()
        self._dc = reference.dronecan_module()
        self._pending: dict[tuple[int, int], list[Frame]] = {}

    def frames(self, msg: codec.Message, transfer_id: int, source: int, priority: int) -> list[Frame]:
        return reference.to_frames(msg, transfer_id, source, priority)

    def feed(self, t: float, can_id: int, data: bytes) -> tuple[int, codec.Message] | None:
        if not data or len(data) > 8 or can_id & 0x80 or not can_id & 0x7F:
            self.drops.drop("not_a_message_frame")
            return None
        if codec.MESSAGES.get((can_id >> 8) & 0xFFFF) is None:
            self.drops.drop("unknown_dtid")
            return None
        tail = data[-1]
        key = (can_id, tail & 0x1F)
        if tail & 0x80:
            self._pending[key] = []
        frames = self._pending.get(key)
        if frames is None:
            self.drops.drop("missing_start")
            return None
        frames.append((can_id, bytes(data)))
        if not tail & 0x40:
            if len(frames) > 64:
                del self._pending[key]
                self.drops.drop("too_long")
            return None
        del self._pending[key]
        try:
            transfer = reference.decode_frames(frames)
        except (self._dc.transport.TransferError, ValueError, KeyError, IndexError):
            self.drops.drop("bad_transfer")
            return None
        return transfer.source_node_id, reference.from_reference(transfer.payload)


def make_codec(name: str) -> WireCodec:
    """``"fast"`` or ``"dronecan"`` (see the module docstring)."""
    if name == "fast":
        return WireCodec()
    if name == "dronecan":
        return DronecanWireCodec()
    raise ValueError(f"wire codec {name!r} is not 'fast' or 'dronecan'")


@dataclass
class SimNode:
    """Base of a simulated device node: heartbeat, health, transfer ids.

    Attributes
    ----------
    node_id : int
        DroneCAN node id, 1..127.
    codec : WireCodec
        How messages become frames.
    powered : bool
        False: the node is off — it neither reports nor acts (fault injection).
    silent : bool
        True: the node works but none of its frames reach the bus (broken transceiver, fault injection).
    health : int
        NodeStatus health it reports (0 ok .. 3 critical).
    """

    node_id: int
    codec: WireCodec
    powered: bool = True
    silent: bool = False
    health: int = NodeStatus.HEALTH_OK
    mode: int = NodeStatus.MODE_OPERATIONAL
    heartbeat_period_s: float = 1.0  # [s] NodeStatus period (UAVCAN: at most 1 s)
    frames_sent: int = 0
    _tid: dict = field(default_factory=dict, repr=False)
    _t_boot: float | None = field(default=None, repr=False)
    _t_heartbeat: float = field(default=-math.inf, repr=False)

    def emit(self, msg: Message, priority: int) -> list[Frame]:
        """Frames of one transfer of ``msg`` from this node (none if off or silent)."""
        tid = self._tid.get(msg.DTID, 0)
        self._tid[msg.DTID] = (tid + 1) & 0x1F
        if not self.powered or self.silent:
            return []
        frames = self.codec.frames(msg, tid, self.node_id, priority)
        self.frames_sent += len(frames)
        return frames

    def heartbeat(self, t: float) -> list[Frame]:
        """NodeStatus frames if one is due at ``t``."""
        if self._t_boot is None:
            self._t_boot = t
        if t - self._t_heartbeat < self.heartbeat_period_s - 1e-9:
            return []
        self._t_heartbeat = t
        uptime = int(max(0.0, t - self._t_boot))
        return self.emit(NodeStatus(uptime_sec=uptime, health=self.health, mode=self.mode), canid.PRIORITY_LOW)

    def poll(self, t: float) -> list[Frame]:
        """Frames due at ``t`` (the base node only heartbeats)."""
        return self.heartbeat(t)

    def on_message(self, t: float, source: int, msg: Message) -> None:
        """A decoded message from the bus (the base node ignores everything)."""
