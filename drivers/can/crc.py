"""CRC-16-CCITT-FALSE of DroneCAN multi-frame transfers (UAVCAN v0 specification, "Transfer CRC").

polynomial 0x1021, initial value 0xFFFF, no reflection, no final xor. The transfer CRC of a
multi-frame transfer is seeded with the data type's base CRC, the CRC of its 64-bit data type
signature in little-endian byte order, and then runs over the payload::

    base_crc     = crc16(signature.to_bytes(8, "little"))
    transfer_crc = crc16(payload, initial=base_crc)
"""

from __future__ import annotations


def _make_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_TABLE = _make_table()


def crc16(data: bytes | bytearray | memoryview, initial: int = 0xFFFF) -> int:
    """CRC-16-CCITT-FALSE of ``data`` starting from ``initial``."""
    crc = initial
    table = _TABLE
    for b in data:
        crc = ((crc << 8) & 0xFFFF) ^ table[(crc >> 8) ^ b]
    return crc


def base_crc(signature: int) -> int:
    """Seed of the transfer CRC for a data type with the 64-bit ``signature``."""
    return crc16(signature.to_bytes(8, "little"))
