"""DroneCAN (UAVCAN v0) bit-level serialization: field order, byte order and float16.

Fields follow each other without alignment in one bit stream; the stream fills bytes from the most
significant bit down. A field of ``n`` bits goes in little-endian byte order: its low 8 bits first,
then the next 8, and last the remaining ``n mod 8`` high bits. The stream is zero-padded to a whole
byte. Out-of-range values saturate (the DSDL default cast mode); ``truncated`` fields keep their low
``n`` bits.

float16 conversion follows the reference implementation's rounding (ties away from zero, overflow to
infinity after saturation at ±65504), so encoded bytes match the ``dronecan`` package bit for bit.
"""

from __future__ import annotations

import math
import struct

FLOAT16_MAX = 65504.0
FLOAT32_MAX = 3.4028234663852886e38

_F32 = struct.Struct("<f")
_U32 = struct.Struct("<I")
_F16 = struct.Struct("<e")
_U16 = struct.Struct("<H")


class DecodeError(ValueError):
    """A payload is too short for its data type, or otherwise not decodable."""


def saturate_signed(value: int, bitlen: int) -> int:
    """Clamp to the range of a signed ``bitlen``-bit integer."""
    hi = (1 << (bitlen - 1)) - 1
    return -hi - 1 if value < -hi - 1 else hi if value > hi else value


def saturate_unsigned(value: int, bitlen: int) -> int:
    """Clamp to the range of an unsigned ``bitlen``-bit integer."""
    hi = (1 << bitlen) - 1
    return 0 if value < 0 else hi if value > hi else value


def float32_bits(value: float) -> int:
    """IEEE binary32 bits of a saturated float32 field."""
    if value > FLOAT32_MAX:
        value = FLOAT32_MAX
    elif value < -FLOAT32_MAX:
        value = -FLOAT32_MAX
    return _U32.unpack(_F32.pack(value))[0]


def float16_bits(value: float) -> int:
    """Binary16 bits of a saturated float16 field.

    The value is clamped to ±65504 and rounded to float32 first; then the 13 dropped mantissa bits
    are rounded half away from zero (the reference codec's rule, not IEEE ties-to-even).
    """
    if value > FLOAT16_MAX:
        value = FLOAT16_MAX
    elif value < -FLOAT16_MAX:
        value = -FLOAT16_MAX
    u = _U32.unpack(_F32.pack(value))[0]
    sign = u & 0x80000000
    u ^= sign
    if u >= 0x7F800000:  # inf or NaN in float32
        out = 0x7FFF if u > 0x7F800000 else 0x7C00
    else:
        # keep the rounding bit, rescale the exponent by 2**-112 (float32 → float16 bias) ...
        scaled = _F32.unpack(_U32.pack(u & 0xFFFFF000))[0] * 2.0**-112
        # ... and add half a float16 ulp before dropping 13 bits
        u = _U32.unpack(_F32.pack(scaled))[0] + 0x1000
        if u > 0x0F800000:  # beyond the largest finite float16 → infinity
            u = 0x0F800000
        out = (u >> 13) & 0xFFFF
    return out | (sign >> 16)


def float16_value(bits: int) -> float:
    """The value of binary16 ``bits`` (exact)."""
    return _F16.unpack(_U16.pack(bits & 0xFFFF))[0]


def float32_value(bits: int) -> float:
    """The value of binary32 ``bits``."""
    return _F32.unpack(_U32.pack(bits & 0xFFFFFFFF))[0]


class BitWriter:
    """Accumulates fields into a DroneCAN bit stream."""

    __slots__ = ("_acc", "_bits")

    def __init__(self) -> None:
        self._acc = 0
        self._bits = 0

    @property
    def bit_length(self) -> int:
        """Bits written so far."""
        return self._bits

    def uint(self, value: int, bitlen: int) -> None:
        """Append the low ``bitlen`` bits of a non-negative ``value``."""
        value &= (1 << bitlen) - 1
        acc = self._acc
        full, rest = divmod(bitlen, 8)
        for _ in range(full):
            acc = (acc << 8) | (value & 0xFF)
            value >>= 8
        if rest:
            acc = (acc << rest) | value
        self._acc = acc
        self._bits += bitlen

    def sint(self, value: int, bitlen: int) -> None:
        """Append a saturated signed integer (two's complement)."""
        self.uint(saturate_signed(value, bitlen), bitlen)

    def usat(self, value: int, bitlen: int) -> None:
        """Append a saturated unsigned integer."""
        self.uint(saturate_unsigned(value, bitlen), bitlen)

    def f16(self, value: float) -> None:
        """Append a saturated float16."""
        self.uint(float16_bits(value), 16)

    def f32(self, value: float) -> None:
        """Append a saturated float32."""
        self.uint(float32_bits(value), 32)

    def to_bytes(self) -> bytes:
        """The stream, zero-padded to whole bytes."""
        pad = -self._bits % 8
        n = (self._bits + pad) // 8
        return (self._acc << pad).to_bytes(n, "big")


class BitReader:
    """Reads fields from a DroneCAN bit stream; reading past the end raises :class:`DecodeError`."""

    __slots__ = ("_data", "_value", "_total", "_pos")

    def __init__(self, data: bytes | bytearray | memoryview) -> None:
        self._data = bytes(data)
        self._value = int.from_bytes(self._data, "big")
        self._total = 8 * len(self._data)
        self._pos = 0

    @property
    def remaining(self) -> int:
        """Bits not yet read."""
        return self._total - self._pos

    def uint(self, bitlen: int) -> int:
        """Read an unsigned integer of ``bitlen`` bits."""
        pos = self._pos
        end = pos + bitlen
        if end > self._total:
            raise DecodeError(f"payload ends at bit {self._total}, field needs bits {pos}..{end}")
        self._pos = end
        if not (pos | bitlen) & 7:  # byte-aligned whole bytes: plain little-endian
            return int.from_bytes(self._data[pos >> 3 : end >> 3], "little")
        raw = (self._value >> (self._total - end)) & ((1 << bitlen) - 1)  # in stream order
        full, rest = divmod(bitlen, 8)
        # stream order: the low byte first, then the next bytes, then the ``rest`` high bits
        value = (raw & ((1 << rest) - 1)) << (8 * full)
        raw >>= rest
        for j in range(full - 1, -1, -1):
            value |= (raw & 0xFF) << (8 * j)
            raw >>= 8
        return value

    def sint(self, bitlen: int) -> int:
        """Read a signed (two's complement) integer of ``bitlen`` bits."""
        v = self.uint(bitlen)
        return v - (1 << bitlen) if v >> (bitlen - 1) else v

    def f16(self) -> float:
        """Read a float16."""
        return float16_value(self.uint(16))

    def f32(self) -> float:
        """Read a float32."""
        return float32_value(self.uint(32))


def is_finite(*values: float) -> bool:
    """True if every value is finite (decoded floats may be NaN or infinite)."""
    return all(math.isfinite(v) for v in values)
