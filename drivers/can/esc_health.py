"""Health of the ESCs from what they report: ``esc.Status`` and ``NodeStatus`` freshness and content.

ESC ``i`` is healthy at time ``t`` when all of these hold:

* an ``esc.Status`` with ``esc_index = i`` arrived within ``status_timeout_s``;
* the node that sent it published a ``NodeStatus`` within ``node_status_timeout_s``;
* that ``NodeStatus`` reports health below ERROR and a mode other than OFFLINE.

Until an ESC has reported both, it is not healthy: the mask starts at zero and fills as the ESCs come
up. The node id of each ESC is learned from its Status frames, so no node id table is configured.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drivers.can.codec import EscStatus, NodeStatus


@dataclass
class _Node:
    t: float = -math.inf
    health: int = NodeStatus.HEALTH_OK
    mode: int = NodeStatus.MODE_INITIALIZATION


class EscHealth:
    """Tracks telemetry and liveness of ``count`` ESCs.

    Parameters
    ----------
    count : int
        Number of ESCs (thrusters), esc_index 0..count-1.
    status_timeout_s : float
        [s] an ESC whose Status is older than this is failed.
    node_status_timeout_s : float
        [s] an ESC whose node's NodeStatus is older than this is failed (UAVCAN offline timeout 3 s).
    """

    def __init__(self, count: int, status_timeout_s: float, node_status_timeout_s: float):
        self.count = count
        self.status_timeout_s = status_timeout_s
        self.node_status_timeout_s = node_status_timeout_s
        self.t_status = np.full(count, -math.inf)
        self.node_of = np.zeros(count, dtype=int)  # learned node id per ESC (0 = not yet seen)
        self.rpm = np.zeros(count)
        self.current = np.zeros(count)
        self.voltage = np.zeros(count)
        self.temperature = np.zeros(count)
        self.error_count = np.zeros(count, dtype=np.int64)
        self._nodes: dict[int, _Node] = {}

    def on_status(self, t: float, source: int, msg: EscStatus) -> bool:
        """Record a Status; returns False (ignored) if its esc_index is out of range."""
        i = msg.esc_index
        if i >= self.count:
            return False
        self.t_status[i] = t
        self.node_of[i] = source
        self.rpm[i] = msg.rpm
        # Unknown telemetry is NaN on the bus; the contract carries finite numbers only (0 = unknown).
        self.current[i] = msg.current if math.isfinite(msg.current) else 0.0
        self.voltage[i] = msg.voltage if math.isfinite(msg.voltage) else 0.0
        self.temperature[i] = msg.temperature if math.isfinite(msg.temperature) else 0.0
        self.error_count[i] = msg.error_count
        return True

    def on_node_status(self, t: float, source: int, msg: NodeStatus) -> None:
        """Record a NodeStatus heartbeat of any node."""
        node = self._nodes.setdefault(source, _Node())
        node.t, node.health, node.mode = t, msg.health, msg.mode

    def node_alive(self, t: float, source: int) -> bool:
        """The node published a NodeStatus within the timeout and is not in error or offline."""
        node = self._nodes.get(source)
        return (
            node is not None
            and t - node.t <= self.node_status_timeout_s
            and node.health < NodeStatus.HEALTH_ERROR
            and node.mode != NodeStatus.MODE_OFFLINE
        )

    def mask(self, t: float) -> int:
        """Bit i set = ESC i healthy at time ``t``."""
        m = 0
        for i in range(self.count):
            if t - self.t_status[i] <= self.status_timeout_s and self.node_alive(t, int(self.node_of[i])):
                m |= 1 << i
        return m
