"""Forged DroneCAN frames in the name of a genuine multi-frame transfer, and what the reassembler counts.

DroneCAN v0 has no authentication: a forger puts frames on the bus with the genuine sender's source
node id and data type, any tail byte (start / end / toggle / transfer id) and any data. Used by the
reassembly unit tests and the forged-frame fuzz.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

from drivers.can.crc import crc16
from drivers.can.transfer import EOT, FRAME_DATA, SOT, TID_MASK, TOGGLE


@dataclass(frozen=True)
class Forged:
    """One forged frame, put on the bus just before genuine frame ``at`` of a transfer."""

    at: int
    data: bytes  # frame data, tail byte last


def forged_frame(rng: random.Random, n_genuine: int, tid: int) -> Forged:
    """A random forged frame somewhere before the end frame of an ``n_genuine``-frame transfer.

    The tail byte is random (start / end bits, toggle; the genuine transfer id 60 % of the time), the
    data random, 8 bytes long 80 % of the time.
    """
    tail = ((SOT if rng.random() < 0.3 else 0) | (EOT if rng.random() < 0.3 else 0) | rng.choice((0, TOGGLE))
            | (tid if rng.random() < 0.6 else (tid + rng.randrange(1, 32)) & TID_MASK))
    n = 8 if rng.random() < 0.8 else rng.randint(1, 7)
    return Forged(rng.randrange(n_genuine), rng.randbytes(n - 1) + bytes((tail,)))


def interleave(genuine: list[bytes], forged: list[Forged]) -> list[bytes]:
    """The frames in bus order: each forged frame just before the genuine frame it names."""
    out = []
    for k, g in enumerate(genuine):
        out += [f.data for f in forged if f.at == k]
        out.append(g)
    return out


def _stream(genuine: list[bytes]) -> bytes:
    return b"".join(g[:-1] for g in genuine)


def rival_payloads(genuine: list[bytes], f: Forged) -> list[tuple[int, bytes]]:
    """(claimed CRC, payload) of every other way of assembling the transfer with ``f`` in it.

    ``f`` either takes the place of genuine frame ``at`` (its toggle bit is that frame's) or of frame
    ``at − 1`` (the other toggle bit), and as an end frame it ends the transfer there. A start frame
    is followed by the next genuine frame with the toggle bit set and the ones after it.
    """
    tail = f.data[-1]
    if (tail & TID_MASK) != (genuine[0][-1] & TID_MASK) or len(f.data) != 8 and not tail & EOT:
        return []
    s = _stream(genuine)
    k = f.at
    if tail & SOT:
        j = k if k % 2 else k + 1  # the first genuine frame after it with the toggle bit set
        if tail & (EOT | TOGGLE) or j >= len(genuine):
            return []
        alt = f.data[:-1] + s[FRAME_DATA * j:]
        return [(alt[0] | alt[1] << 8, alt[2:])]
    if k == 0:
        return []
    place = k if (tail & TOGGLE) == (TOGGLE if k % 2 else 0) else k - 1
    if place == 0:
        return []
    head = s[: FRAME_DATA * place] + f.data[:-1]
    alt = head if tail & EOT else head + s[FRAME_DATA * (place + 1):]
    return [(alt[0] | alt[1] << 8, alt[2:])]


def forms_a_valid_transfer(genuine: list[bytes], f: Forged, base_crc: int, min_payload: int, max_payload: int) -> bool:
    """Whether ``f`` makes another transfer that passes the CRC (1 in 65 536 for random data): such a
    frame is a forged transfer, which no receiver can tell from a genuine one."""
    return any(min_payload <= len(p) <= max_payload and crc16(p, base_crc) == crc
               for crc, p in rival_payloads(genuine, f))


def expected_drop(f: Forged, tid: int, prev_tid: int | None, min_payload: int, max_payload: int) -> str:
    """The one reason counted for forged frame ``f`` in a genuine transfer (transfer id ``tid``,
    frames intact, the previous transfer of the sender ``prev_tid`` or None) that ``f`` cannot complete
    with a valid CRC (:func:`forms_a_valid_transfer` is False); the genuine transfer is delivered."""
    d, k = f.data, f.at
    tail = d[-1]
    ftid, toggle, n_data = tail & TID_MASK, tail & TOGGLE, len(d) - 1
    if tail & SOT:
        if toggle:
            return "toggle"
        if ftid == prev_tid:
            return "duplicate"
        if tail & EOT:
            return "too_long" if n_data > max_payload else "too_short"
        if len(d) != 8:
            return "short_frame"
        return "conflict" if ftid == tid else "truncated"
    if ftid != tid or k == 0:
        return "transfer_id" if k >= 1 and ftid != tid else "missing_start"
    if not tail & EOT and len(d) != 8:
        return "short_frame"
    held = 5 + FRAME_DATA * (k - 1)  # payload bytes of genuine frames 0..k-1
    if toggle == (TOGGLE if k % 2 else 0):  # fits after frame k − 1
        if not tail & EOT:
            return "too_long" if held + FRAME_DATA > max_payload else "conflict"
        n = held + n_data
    elif k == 1:  # would take the place of the start frame
        return "toggle"
    else:  # in the place of frame k − 1
        if not tail & EOT:
            return "conflict"
        n = held - FRAME_DATA + n_data
    return "too_long" if n > max_payload else "too_short" if n < min_payload else "crc"
