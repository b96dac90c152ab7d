"""DroneCAN transfers over classic CAN: segmentation into frames and reassembly with checks.

Every frame ends in a tail byte::

    bit 7  start of transfer    bit 6  end of transfer    bit 5  toggle    bits 4..0  transfer id

A payload of ≤ 7 bytes is a single frame (start and end set, toggle 0). A longer one is prefixed
with the 16-bit transfer CRC (little-endian, :mod:`drivers.can.crc`) and cut into 7-byte pieces;
the toggle bit alternates from 0, every frame but the last is a full 8 bytes, and every frame of the
transfer carries the same transfer id (incremented modulo 32 per data type and sender).

The :class:`Reassembler` keeps the transfers in progress per (data type, source node) and transfer id.
Frames that cannot belong to a valid transfer are dropped and counted by reason, never raised:

==================  ===========================================================================
``missing_start``   a continuation frame while no transfer of its source and data type is in progress
``transfer_id``     a continuation frame whose transfer id is none of the transfers in progress
``toggle``          a frame whose toggle bit fits nowhere in its transfer (or set on a first frame)
``short_frame``     a non-final frame of a multi-frame transfer shorter than 8 bytes
``too_long``        a frame that would take the transfer beyond the data type's largest payload
``too_short``       a transfer shorter than the data type's smallest payload (e.g. a single frame
                    of a type that never fits in one)
``crc``             an end frame that completes no way of assembling the transfer with a matching
                    transfer CRC (the transfer stays open for an end frame that does)
``duplicate``       a transfer id repeated within the timeout, or a frame repeated within a transfer
                    (a frame duplicated on the bus)
``conflict``        a frame that claimed a place in a transfer (its source, data type, transfer id and
                    toggle) and was not part of it when the transfer completed, or one more than
                    ``MAX_CANDIDATES`` ways of assembling a transfer can hold
``ambiguous``       a transfer dropped because two different payloads both passed its CRC
``truncated``       a transfer abandoned: another one from the same source and data type completed
``timeout``         a transfer that did not complete within the transfer timeout
==================  ===========================================================================

A transfer dropped as a whole (``truncated``, ``timeout``) is counted once, and not at all after
one of its end frames was already counted as ``crc``.

DroneCAN v0 has no authentication: any node can send frames with any source node id. A frame with
the right source, data type, transfer id and toggle bit is indistinguishable from the genuine next
frame until the transfer CRC is checked at the end. So the reassembler does not let one frame
decide: where two frames compete for one place in a transfer (the second one's toggle bit repeats
the first one's), it keeps both ways of assembling it, up to ``MAX_CANDIDATES``, and the transfer
CRC at the end frame picks the one that checks. A start frame for a transfer already in progress
opens another candidate rather than resetting it, and an end frame that fails the CRC is dropped
without closing the transfer. One forged frame anywhere in a genuine multi-frame transfer therefore
neither destroys it nor changes what it delivers; it is counted (``conflict``, ``crc``, ``toggle``,
``transfer_id``, ``duplicate``). What cannot be defended: a forged *complete* transfer (a single
frame of a type that fits in one, or frames whose transfer CRC the forger computed: the CRC is an
integrity check, not a signature) is delivered like a genuine one; a random forged frame completes
a transfer whose CRC checks 1 time in 65 536; two or more forged frames that fit the toggle
sequence one after the other can make the genuine transfer fail its CRC (it is then counted, and
dropped); and a flood of frames in a transfer's name can push it past ``MAX_CANDIDATES``
(``conflict``) or the timeout. ``docs/vehicle_bringup.md`` has the whole picture.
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


MAX_CANDIDATES = 8  # ways of assembling one transfer kept at once (each forged frame that fits can double them)


@dataclass
class _Candidate:
    """One way of assembling a transfer from the frames received so far."""

    crc: int  # transfer CRC its start frame carries
    buf: bytearray  # payload so far
    toggle: int  # toggle expected of the next frame (0 or TOGGLE)
    prev: int  # len(buf) before its last frame; -1 while the last frame is the start frame
    frames: int  # frames in it
    t_start: float  # [s] receive time of its start frame


@dataclass
class _Transfer:
    """A transfer in progress: one transfer id of one (data type, source)."""

    candidates: list
    t_first: float  # [s] the oldest candidate's start
    frames: int = 1  # frames taken in (dropped frames excluded)
    crc_failed: bool = False  # an end frame was counted as ``crc``: not counted again when dropped


def _same(a: _Candidate, b: _Candidate) -> bool:
    return a.toggle == b.toggle and a.crc == b.crc and a.buf == b.buf


class Reassembler:
    """Reassembles transfers from frames, per (data type, source) key and transfer id.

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
        self._open: dict[tuple, dict[int, _Transfer]] = {}
        self._last: dict[tuple, tuple[int, float]] = {}

    @property
    def in_progress(self) -> int:
        """Transfers started and not yet complete (or dropped)."""
        return sum(len(v) for v in self._open.values())

    def push(self, t: float, key: tuple, data: bytes, base_crc: int, max_payload: int,
             min_payload: int = 0) -> bytes | None:
        """Feed one frame; returns the payload when it completes a valid transfer, else ``None``.

        Parameters
        ----------
        t : float
            [s] receive time.
        key : tuple
            Key of the transfer's source, e.g. ``(dtid, source_node)``.
        data : bytes
            Frame data, 1..8 bytes, tail byte last.
        base_crc, max_payload, min_payload : int
            CRC seed, largest and smallest payload [bytes] of the data type.
        """
        tail = data[-1]
        tid = tail & TID_MASK
        transfers = self._open.get(key)
        if transfers:
            self._expire_key(t, key, transfers)
            transfers = self._open.get(key)
        if tail & SOT:
            return self._start(t, key, transfers, tid, tail, data, max_payload, min_payload)
        tr = transfers.get(tid) if transfers else None
        if tr is None:
            self.drops.drop("transfer_id" if transfers else "missing_start")
            return None
        end = tail & EOT
        if not end and len(data) != 8:
            self.drops.drop("short_frame")
            return None
        toggle = tail & TOGGLE
        chunk = data[:-1]
        if end:
            return self._end(t, key, tid, tr, toggle, chunk, base_crc, max_payload, min_payload)
        took = too_long = False
        forks = []
        for c in tr.candidates:
            if toggle == c.toggle:  # c's next frame
                if len(c.buf) + FRAME_DATA > max_payload:
                    too_long = True
                    continue
                c.prev = len(c.buf)
                c.buf += chunk
                c.toggle ^= TOGGLE
                c.frames += 1
                took = True
            elif c.prev >= 0:  # in the place of c's last frame: one of the two is not genuine
                forks.append(_Candidate(c.crc, c.buf[: c.prev] + chunk, c.toggle, c.prev, c.frames, c.t_start))
        full = repeated = False
        for f in forks:
            if any(_same(f, c) for c in tr.candidates):
                repeated = True
            elif len(tr.candidates) >= MAX_CANDIDATES:
                full = True
            else:
                tr.candidates.append(f)
                took = True
        if took:
            tr.frames += 1
        else:
            self.drops.drop("too_long" if too_long else "conflict" if full else "duplicate" if repeated else "toggle")
        return None

    def _start(self, t, key, transfers, tid, tail, data, max_payload, min_payload) -> bytes | None:
        if tail & TOGGLE:
            self.drops.drop("toggle")
            return None
        last = self._last.get(key)
        if last is not None and last[0] == tid and t - last[1] <= self.timeout_s:
            self.drops.drop("duplicate")
            return None
        if tail & EOT:  # single-frame transfer; transfers in progress are left alone
            n = len(data) - 1
            if n > max_payload or n < min_payload:
                self.drops.drop("too_long" if n > max_payload else "too_short")
                return None
            self._last[key] = (tid, t)
            return bytes(data[:-1])
        if len(data) != 8:
            self.drops.drop("short_frame")
            return None
        cand = _Candidate(data[0] | (data[1] << 8), bytearray(data[2:7]), TOGGLE, -1, 1, t)
        tr = transfers.get(tid) if transfers else None
        if tr is None:
            self._open.setdefault(key, {})[tid] = _Transfer([cand], t)
        elif any(c.crc == cand.crc and c.buf[:5] == cand.buf for c in tr.candidates):  # that start, again
            self.drops.drop("duplicate")
        elif len(tr.candidates) >= MAX_CANDIDATES:
            self.drops.drop("conflict")
        else:  # another start of a transfer in progress: keep both, the CRC decides
            tr.candidates.append(cand)
            tr.frames += 1
        return None

    def _end(self, t, key, tid, tr, toggle, chunk, base_crc, max_payload, min_payload) -> bytes | None:
        found: list[tuple[bytes, int]] = []
        reason = "toggle"
        for c in tr.candidates:
            if toggle == c.toggle:
                buf, frames = c.buf + chunk, c.frames + 1
            elif c.prev >= 0:
                buf, frames = c.buf[: c.prev] + chunk, c.frames
            else:
                continue
            if len(buf) > max_payload:
                reason = "too_long" if reason == "toggle" else reason
            elif len(buf) < min_payload:
                reason = "too_short" if reason == "toggle" else reason
            elif crc16(buf, base_crc) != c.crc:
                reason = "crc"
            elif all(p != buf for p, _ in found):
                found.append((bytes(buf), frames))
        if not found:
            self.drops.drop(reason)
            tr.crc_failed |= reason == "crc"
            return None
        transfers = self._open.pop(key)
        del transfers[tid]
        if len(found) > 1:
            self.drops.drop("ambiguous")
            if transfers:
                self._open[key] = transfers
            return None
        payload, frames = found[0]
        if tr.frames + 1 > frames:  # frames taken in that the transfer did not use
            self.drops.drop("conflict", tr.frames + 1 - frames)
        for other in transfers.values():
            if not other.crc_failed:
                self.drops.drop("truncated")
        self._last[key] = (tid, t)
        return payload

    def _expire_key(self, t: float, key: tuple, transfers: dict) -> None:
        limit = self.timeout_s
        for tid, tr in list(transfers.items()):
            if t - tr.t_first <= limit:
                continue
            tr.candidates = [c for c in tr.candidates if t - c.t_start <= limit]
            if tr.candidates:
                tr.t_first = min(c.t_start for c in tr.candidates)
                continue
            del transfers[tid]
            if not tr.crc_failed:
                self.drops.drop("timeout")
        if not transfers:
            del self._open[key]

    def expire(self, t: float) -> None:
        """Drop (and count as ``timeout``) transfers older than the timeout at time ``t``."""
        for key in list(self._open):
            self._expire_key(t, key, self._open[key])
