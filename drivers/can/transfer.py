"""DroneCAN transfers over classic CAN: segmentation into frames and reassembly with checks.

Every frame ends in a tail byte::

    bit 7  start of transfer    bit 6  end of transfer    bit 5  toggle    bits 4..0  transfer id

A payload of ≤ 7 bytes is a single frame (start and end set, toggle 0). A longer one is prefixed
with the 16-bit transfer CRC (little-endian, :mod:`drivers.can.crc`) and cut into 7-byte pieces;
the toggle bit alternates from 0, every frame but the last is a full 8 bytes, and every frame of the
transfer carries the same transfer id (incremented modulo 32 per data type and sender).

The :class:`Reassembler` keeps one transfer in progress per (data type, source node). Frames that cannot belong to
a valid transfer are dropped and counted by reason, never raised:

==================  ===========================================================================
``missing_start``   a continuation frame without a transfer in progress
``transfer_id``     a continuation frame whose transfer id differs from the transfer in progress
``toggle``          a toggle bit out of sequence (or set on a first frame)
``short_frame``     a non-final frame of a multi-frame transfer shorter than 8 bytes
``truncated``       a transfer abandoned by a new start frame before its end frame arrived
``timeout``         a transfer that did not complete within the transfer timeout
``too_long``        more payload than the data type can hold
``crc``             transfer CRC mismatch
``duplicate``       a transfer id repeated within the timeout (a frame duplicated on the bus)
==================  ===========================================================================

Like libcanard, a frame with the wrong toggle or transfer id is dropped without aborting the transfer
in progress, so an injected frame cannot destroy a good transfer.
"""

from __future__ import annotations

from dataclasses import dataclass

from drivers.failures import DropCounter
from drivers.can.crc import crc16

SOT = 0x80
EOT = 0x40
TOGGLE = 0x20
TID_MASK = 0x1F
FRAME_DATA = 7  # payload bytes per classic CAN frame (the eighth is the tail byte)


def segment(payload: bytes, transfer_id: int, base_crc: int) -> list[bytes]:
    """Frame data (≤ 8 bytes each) of one transfer of ``payload``.

    Parameters
    ----------
    payload : bytes
        Serialized message.
    transfer_id : int
        Transfer id, taken modulo 32.
    base_crc : int
        The data type's CRC seed (``Message.BASE_CRC``); used only for multi-frame transfers.
    """
    tid = transfer_id & TID_MASK
    if len(payload) <= FRAME_DATA:
        return [bytes(payload) + bytes((SOT | EOT | tid,))]
    crc = crc16(payload, base_crc)
    stream = bytes((crc & 0xFF, crc >> 8)) + bytes(payload)
    frames = []
    toggle = 0
    n = len(stream)
    for i in range(0, n, FRAME_DATA):
        tail = (SOT if i == 0 else 0) | (EOT if i + FRAME_DATA >= n else 0) | toggle | tid
        frames.append(stream[i : i + FRAME_DATA] + bytes((tail,)))
        toggle ^= TOGGLE
    return frames


@dataclass
class _Partial:
    transfer_id: int
    toggle: int  # expected toggle of the next frame (0 or TOGGLE)
    crc: int
    buf: bytearray
    t_start: float


class Reassembler:
    """Reassembles transfers from frames, per (data type, source) key.

    Parameters
    ----------
    drops : DropCounter
        Where rejected frames and transfers are counted.
    timeout_s : float
        [s] a transfer must complete within this time of its first frame; also the window in which a
        repeated transfer id counts as a duplicate.
    """

    def __init__(self, drops: DropCounter, timeout_s: float = 0.5):
        self.drops = drops
        self.timeout_s = timeout_s
        self._partial: dict[tuple, _Partial] = {}
        self._last: dict[tuple, tuple[int, float]] = {}

    @property
    def in_progress(self) -> int:
        """Transfers started and not yet complete."""
        return len(self._partial)

    def push(self, t: float, key: tuple, data: bytes, base_crc: int, max_payload: int) -> bytes | None:
        """Feed one frame; returns the payload when it completes a valid transfer, else ``None``.

        Parameters
        ----------
        t : float
            [s] receive time.
        key : tuple
            Key of the transfer's source, e.g. ``(dtid, source_node)``.
        data : bytes
            Frame data, 1..8 bytes, tail byte last.
        base_crc, max_payload : int
            CRC seed and largest payload [bytes] of the data type.
        """
        tail = data[-1]
        tid = tail & TID_MASK
        partial = self._partial.get(key)
        if partial is not None and t - partial.t_start > self.timeout_s:
            del self._partial[key]
            self.drops.drop("timeout")
            partial = None

        if tail & SOT:
            if tail & TOGGLE:
                self.drops.drop("toggle")
                return None
            last = self._last.get(key)
            if last is not None and last[0] == tid and t - last[1] <= self.timeout_s:
                self.drops.drop("duplicate")
                return None
            if partial is not None:
                del self._partial[key]
                self.drops.drop("truncated")
            if tail & EOT:  # single-frame transfer
                if len(data) - 1 > max_payload:
                    self.drops.drop("too_long")
                    return None
                self._last[key] = (tid, t)
                return bytes(data[:-1])
            if len(data) != 8:
                self.drops.drop("short_frame")
                return None
            self._partial[key] = _Partial(tid, TOGGLE, data[0] | (data[1] << 8), bytearray(data[2:7]), t)
            return None

        if partial is None:
            self.drops.drop("missing_start")
            return None
        if tid != partial.transfer_id:
            self.drops.drop("transfer_id")
            return None
        if (tail & TOGGLE) != partial.toggle:
            self.drops.drop("toggle")
            return None
        end = bool(tail & EOT)
        if not end and len(data) != 8:
            self.drops.drop("short_frame")
            return None
        partial.buf += data[:-1]
        partial.toggle ^= TOGGLE
        if len(partial.buf) > max_payload:
            del self._partial[key]
            self.drops.drop("too_long")
            return None
        if not end:
            return None
        del self._partial[key]
        payload = bytes(partial.buf)
        if crc16(payload, base_crc) != partial.crc:
            self.drops.drop("crc")
            return None
        self._last[key] = (tid, t)
        return payload

    def expire(self, t: float) -> None:
        """Drop (and count as ``timeout``) transfers older than the timeout at time ``t``."""
        stale = [k for k, s in self._partial.items() if t - s.t_start > self.timeout_s]
        for k in stale:
            del self._partial[k]
            self.drops.drop("timeout")
