"""Candump-format logs of CAN traffic (``--can-log FILE``) and reading them back with the reference codec.

:class:`CandumpLogger` writes through python-can's ``can.Logger``, which for a ``.log`` file writes the
format of Linux ``candump -L``::

    (12.345000) can0 0804060A#91A20103FBF03083

The time stamp is whatever time base the writer passes in (simulation time in a ``sil`` run, loop
time on the vehicle), so log lines line up with the run's other records tick by tick.

:func:`read_transfers` reassembles and decodes a log with the ``dronecan`` package, independently of
the driver's own codec: this is how a log is checked against what the controller commanded.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can

from drivers.can import reference


class CandumpLogger:
    """Appends CAN frames to a candump ``.log`` file.

    Parameters
    ----------
    path : str or Path
        Output file; must end in ``.log`` (the suffix selects python-can's candump writer).
    channel : str
        Channel name written on every line.
    """

    def __init__(self, path: str | Path, channel: str = "can0"):
        path = Path(path)
        if path.suffix != ".log":
            raise ValueError(f"candump log {str(path)!r} must have the suffix .log")
        self.path = path
        self.channel = channel
        self.frames = 0
        self._writer = can.Logger(str(path))

    def log(self, t: float, can_id: int, data: bytes, *, rx: bool = True) -> None:
        """Write one extended-id data frame seen at time ``t`` [s]; ``rx`` False marks a sent frame."""
        self._writer.on_message_received(
            can.Message(timestamp=t, arbitration_id=can_id, data=data, is_extended_id=True,
                        channel=self.channel, is_rx=rx)
        )
        self.frames += 1

    def close(self) -> None:
        """Flush and close the file."""
        self._writer.stop()

    def __enter__(self) -> "CandumpLogger":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass(frozen=True)
class LoggedTransfer:
    """One transfer decoded from a log."""

    t: float  # [s] time stamp of its first frame
    source: int  # [-] source node id
    dtid: int  # [-] data type id
    message: Any  # the decoded ``dronecan`` message object
    transfer_id: int


def read_transfers(path: str | Path, dtid: int | None = None) -> Iterator[LoggedTransfer]:
    """Decode every complete, valid message transfer in a candump log with ``dronecan``.

    Frames are grouped per (CAN id, transfer id) from a start frame to an end frame, then
    ``dronecan`` checks the tail bytes and the CRC and decodes. Invalid or unknown transfers are
    skipped. ``dtid`` keeps only one data type.
    """
    dc = reference.dronecan_module()
    pending: dict[tuple[int, int], list] = {}
    with can.LogReader(str(path)) as reader:
        for msg in reader:
            if msg.is_error_frame or msg.is_remote_frame or not msg.is_extended_id or not msg.data:
                continue
            can_id = msg.arbitration_id
            if can_id & 0x80 or (can_id & 0x7F) == 0:
                continue  # services and anonymous frames are not logged transfers of interest
            if dtid is not None and (can_id >> 8) & 0xFFFF != dtid:
                continue
            tail = msg.data[-1]
            key = (can_id, tail & 0x1F)
            if tail & 0x80:
                pending[key] = []
            frames = pending.get(key)
            if frames is None:
                continue
            frames.append((msg.timestamp, can_id, bytes(msg.data)))
            if not tail & 0x40:
                continue
            del pending[key]
            try:
                transfer = reference.decode_frames([(i, d) for _, i, d in frames])
            except (dc.transport.TransferError, ValueError, KeyError, IndexError):
                continue
            yield LoggedTransfer(frames[0][0], transfer.source_node_id, transfer.data_type_id, transfer.payload,
                                 transfer.transfer_id)
