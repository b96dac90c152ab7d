"""python-can's slcan interface with bulk, non-blocking serial I/O: the same protocol, 15× less time per frame.

python-can's ``slcanBus`` reads the serial port one byte per system call (select + read), about 30
calls per frame: measured 140-290 µs a frame through a pseudo-terminal, which at the 3 400 frames/s
of a 200 Hz loop is more than half a core. Writing goes through pyserial, which with a zero write
timeout spins for as long as the port is full, and with a positive one can report a timeout for a
line it has in fact written completely (it checks the clock after the write).

:class:`BulkSlcanBus` keeps python-can's protocol handling (opening, bit rate, frame text, parsing)
and replaces the two I/O paths:

- reading takes everything waiting in one call and cuts lines from its buffer (17-20 µs a frame);
- writing appends the line to an output queue and writes what the port takes now, without waiting;
  the rest goes out on the next call. Lines are never torn. A queue beyond ``tx_queue_bytes``
  (the adapter has stopped reading) raises ``CanOperationError`` for that frame, which the driver
  counts as ``tx_error``.

Select it with ``interface = "slcan_bulk"`` in ``[bus.can]``; the options are those of ``slcan`` plus
``tx_queue_bytes``. It serves real USB adapters (CANable, CANUSB) as well as the simulator's pty.
Ports without a file descriptor (pyserial URL handlers) fall back to python-can's writer.
"""

from __future__ import annotations

import os
from typing import Any, Optional

import serial
from can import CanOperationError
from can.interfaces.slcan import slcanBus


class BulkSlcanBus(slcanBus):
    """``slcanBus`` with a bulk line reader and a non-blocking, queued writer."""

    def __init__(self, channel: str, *args: Any, tx_queue_bytes: int = 1 << 14, **kwargs: Any) -> None:
        self._tx_queue = bytearray()
        self._tx_queue_bytes = tx_queue_bytes
        super().__init__(channel, *args, **kwargs)

    # --- writing ------------------------------------------------------------------------------
    def _fd(self) -> Optional[int]:
        try:
            return self.serialPortOrig.fileno()
        except (AttributeError, OSError, ValueError, serial.SerialException):
            return None

    def _write(self, string: str) -> None:
        fd = self._fd()
        if fd is None:
            super()._write(string)
            return
        line = string.encode() + self.LINE_TERMINATOR
        self._drain(fd)
        if len(self._tx_queue) + len(line) > self._tx_queue_bytes:
            raise CanOperationError(f"slcan transmit queue full ({len(self._tx_queue)} bytes): the adapter does not read")
        self._tx_queue += line
        self._drain(fd)

    def _drain(self, fd: int) -> None:
        queue = self._tx_queue
        while queue:
            try:
                n = os.write(fd, queue)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                raise CanOperationError(f"could not write to serial device: {exc}") from exc
            if n <= 0:
                return
            del queue[:n]

    def send(self, msg, timeout: Optional[float] = None) -> None:
        # the queued writer never waits: keep pyserial's write timeout as it is (setting it reconfigures the port)
        super().send(msg, self.serialPortOrig.write_timeout)

    # --- reading ------------------------------------------------------------------------------
    def _take_line(self) -> Optional[str]:
        buf = self._buffer
        ends = [i for i in (buf.find(b"\r"), buf.find(b"\a")) if i >= 0]
        if not ends:
            return None
        end = min(ends) + 1
        line = bytes(buf[:end]).decode("ascii", errors="replace")
        del buf[:end]
        return line

    def _read(self, timeout: Optional[float]) -> Optional[str]:
        fd = self._fd()
        if fd is not None and self._tx_queue:
            self._drain(fd)
        deadline = serial.Timeout(timeout)
        port = self.serialPortOrig
        while True:
            line = self._take_line()
            if line is not None:
                return line
            waiting = port.in_waiting
            if waiting:
                self._buffer += port.read(waiting)
                continue
            if deadline.expired():
                return None
            byte = port.read(1)  # waits at most the port's own timeout
            if byte:
                self._buffer += byte
            elif deadline.expired():
                return None
