"""The simulated devices on a python-can bus (``virtual`` within one process, or socketcan ``vcan``).

The same role as :class:`~firmware_sim.bus.slcan_adapter.SlcanAdapter`, for buses python-can already
connects: the driver opens the same ``interface`` / ``channel``.
"""

from __future__ import annotations

import can

from drivers.failures import DropCounter
from firmware_sim.bus.slcan_adapter import HostFrame


class PythonCanAdapter:
    """Bridges the simulated devices to a python-can bus.

    Parameters
    ----------
    interface, channel : str
        Passed to ``can.Bus`` (e.g. ``"virtual"``, ``"sim0"``).
    bus : can.BusABC, optional
        An open bus to use instead.
    """

    def __init__(self, interface: str = "virtual", channel: str = "rov_hil_sim", *, bus: can.BusABC | None = None,
                 max_frames: int = 10_000):
        self.interface = interface
        self._channel = channel
        self.bus = bus if bus is not None else can.Bus(interface=interface, channel=channel)
        self.drops = DropCounter()
        self.max_frames = max_frames

    @property
    def channel(self) -> str:
        """What the driver gives python-can as ``channel``."""
        return self._channel

    def receive(self) -> list[HostFrame]:
        """Frames other nodes (the driver) put on the bus since the last call."""
        out = []
        for _ in range(self.max_frames):
            try:
                msg = self.bus.recv(timeout=0)
            except (can.CanError, OSError):
                self.drops.drop("rx_error")
                break
            if msg is None:
                break
            if msg.is_error_frame:
                self.drops.drop("error_frame")
                continue
            out.append(HostFrame(msg.arbitration_id, bytes(msg.data), msg.is_extended_id, msg.is_remote_frame))
        return out

    def send(self, frames) -> None:
        """Put device frames ``(can_id, data)`` on the bus."""
        for can_id, data in frames:
            try:
                self.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=True), timeout=0)
            except (can.CanError, OSError):
                self.drops.drop("tx_error")

    def close(self) -> None:
        """Shut the bus down."""
        self.bus.shutdown()
