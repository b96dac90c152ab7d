"""A simulated arm-encoder node: joint angles → raw 14-bit counts in ``rovhil.ArmJointCounts``.

Each joint has a single-turn absolute encoder, 16384 counts per revolution::

    count = (zero_offset + direction · round(q · 16384 / 2π)) mod 16384

so the angle is quantized to 0.38 mrad exactly as real hardware quantizes it. ``zero_offset_counts``
and ``direction`` model how the encoders are mounted; the driver's bus config must carry the same
calibration. ``fault_mask`` (bit i = encoder i faulty) is the fault hook.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drivers.can import can_id as canid
from drivers.can import codec
from firmware_sim.devices.dronecan_node import Frame, SimNode

COUNTS_PER_REV = codec.ArmJointCounts.COUNTS_PER_REV


def angles_to_counts(joints, zero_offset, direction) -> tuple[int, ...]:
    """Joint angles [rad] → encoder counts 0..16383 (see the module docstring)."""
    steps = np.rint(np.asarray(joints, dtype=float) * (COUNTS_PER_REV / (2.0 * math.pi))).astype(np.int64)
    counts = (np.asarray(zero_offset, dtype=np.int64) + np.asarray(direction, dtype=np.int64) * steps) % COUNTS_PER_REV
    return tuple(int(c) for c in counts)


@dataclass
class SimArmEncoder(SimNode):
    """The passive arm's encoder node."""

    zero_offset_counts: tuple = (0,) * 6  # [counts] count at joint angle 0
    direction: tuple = (1,) * 6  # [-] +1 / −1 per joint
    fault_mask: int = 0  # [-] bit i: encoder i reports a fault
    samples: int = 0

    def sample(self, t: float, joints) -> list[Frame]:
        """Frames of one encoder reading of ``joints`` [rad] taken at ``t`` [s]."""
        self.samples += 1
        counts = angles_to_counts(joints, self.zero_offset_counts, self.direction)
        msg = codec.ArmJointCounts(timestamp_usec=int(round(t * 1e6)), fault_mask=self.fault_mask, count=counts)
        return self.emit(msg, canid.PRIORITY_HIGH)
