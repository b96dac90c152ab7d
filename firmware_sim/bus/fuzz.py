"""Random and mutated CAN frames to put on the simulated bus beside the devices' own (fuzzing the driver)."""

from __future__ import annotations

import random


def fuzz_frames(rng: random.Random, genuine: list, n: int, device_nodes: set, known_dtids: list) -> list:
    """``n`` random or mutated classic CAN frames ``(can_id, data)`` to put on the bus beside ``genuine``.

    Half are random (any 29-bit id, 0..8 random bytes; a fifth aimed at a data type the driver
    decodes), half mutations of this tick's genuine frames (bit flips, byte changes, truncation,
    growth, tail-byte flips, another data type, a replay). Everything aimed at a known data type
    comes from a node id no device uses, and never as a complete single-frame transfer: CAN has no
    authentication, so a well-formed transfer from a device's own node id is genuine traffic to any
    receiver, not a malformed frame.
    """
    out = []
    foreign = [i for i in range(1, 128) if i not in device_nodes]
    for _ in range(n):
        if genuine and rng.random() < 0.5:
            can_id, data = rng.choice(genuine)
            d = bytearray(data)
            kind = rng.randrange(7)
            if kind == 0 and d:
                for _ in range(rng.randint(1, 3)):
                    i = rng.randrange(len(d))
                    d[i] ^= 1 << rng.randrange(8)
            elif kind == 1 and d:
                d[rng.randrange(len(d))] = rng.randrange(256)
            elif kind == 2:
                d = d[: rng.randrange(len(d) + 1)]
            elif kind == 3:
                d = (d + bytes(rng.randrange(256) for _ in range(rng.randint(1, 4))))[:8]
            elif kind == 4 and d:
                d[-1] ^= rng.choice((0x80, 0x40, 0x20, 0x01, 0x1F, 0xE0))
            elif kind == 5:
                can_id = (can_id & ~(0xFFFF << 8)) | (rng.choice(known_dtids) << 8)
            can_id = (can_id & ~0x7F) | rng.choice(foreign)
        else:
            can_id = rng.getrandbits(29)
            d = bytearray(rng.randbytes(rng.randint(0, 8)))
            if rng.random() < 0.2:
                can_id = (can_id & ~(0xFFFF << 8)) | (rng.choice(known_dtids) << 8)
            if (can_id >> 8) & 0xFFFF in known_dtids and not can_id & 0x80:
                can_id = (can_id & ~0x7F) | rng.choice(foreign)
        if d and (d[-1] & 0xC0) == 0xC0 and (can_id >> 8) & 0xFFFF in known_dtids:
            d[-1] &= ~0x40  # a start frame that never ends, not a forged single-frame transfer
        out.append((can_id & 0x1FFFFFFF, bytes(d)))
    return out
