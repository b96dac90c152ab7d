"""Time a CAN frame occupies on the wire, with bit stuffing, for bus-load figures (ISO 11898-1).

A classic data frame with a 29-bit identifier is, in transmission order::

    SOF 1 | ID[28:18] 11 | SRR 1 (recessive) | IDE 1 (recessive) | ID[17:0] 18 | RTR 1 | r1 1 | r0 1 |
    DLC 4 | data 8·n | CRC 15 | CRC delimiter 1 | ACK slot 1 | ACK delimiter 1 | EOF 7 | IFS 3

After five equal bits from SOF to the end of the CRC a complementary stuff bit is inserted (and
counts toward the next run). :func:`frame_bits` builds the real bit sequence of a frame, CRC-15
included, and counts the stuff bits it needs, so the load of a recorded traffic mix is exact rather
than a worst-case estimate. The ACK slot is counted as one bit time (driven dominant by receivers).
"""

from __future__ import annotations

from collections.abc import Iterable

_TRAILER_BITS = 1 + 1 + 1 + 7 + 3  # CRC delimiter, ACK slot, ACK delimiter, EOF, intermission


def _crc15(bits: list[int]) -> int:
    crc = 0
    for b in bits:
        nxt = b ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if nxt:
            crc ^= 0x4599
    return crc


def _bits_of(value: int, n: int) -> list[int]:
    return [(value >> (n - 1 - i)) & 1 for i in range(n)]


def stuffed_length(bits: list[int]) -> int:
    """Length of a bit sequence after inserting stuff bits."""
    out = 0
    run_bit, run = -1, 0
    for b in bits:
        out += 1
        if b == run_bit:
            run += 1
        else:
            run_bit, run = b, 1
        if run == 5:
            out += 1  # stuff bit of the opposite level starts a new run of length 1
            run_bit, run = 1 - b, 1
    return out


def frame_bits(can_id: int, data: bytes, extended: bool = True) -> int:
    """Bit times one classic CAN data frame occupies, stuffing and inter-frame space included."""
    n = len(data)
    if extended:
        head = [0] + _bits_of(can_id >> 18, 11) + [1, 1] + _bits_of(can_id & 0x3FFFF, 18) + [0, 0, 0]
    else:
        head = [0] + _bits_of(can_id, 11) + [0, 0, 0]
    bits = head + _bits_of(n, 4)
    for byte in data:
        bits += _bits_of(byte, 8)
    bits += _bits_of(_crc15(bits), 15)
    return stuffed_length(bits) + _TRAILER_BITS


def bus_load(frames: Iterable[tuple[int, bytes]], duration_s: float, bitrate_bit_s: float = 1e6) -> float:
    """Fraction of the bus time the ``frames`` occupy when sent within ``duration_s`` seconds."""
    total = sum(frame_bits(i, d) for i, d in frames)
    return total / (bitrate_bit_s * duration_s)
