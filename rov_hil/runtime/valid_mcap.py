"""An MCAP output file that is a valid MCAP file after every flush, so a ``kill -9`` loses no log.

The ``mcap`` package's default reader (``make_reader(f).iter_messages()``) first reads the footer at
the end of the file. A writer that is killed leaves chunks but no footer, and that reader then yields
nothing. :class:`ValidTailFile` is the stream the :class:`mcap.writer.Writer` writes into: it keeps
what the writer wrote since the last flush, and :meth:`flush` puts it on disk followed by a *tail*,
a footer without a summary (``summary_start = 0``, which tells readers to read the data section
front to back) and the closing magic.

The next flush must not overwrite that tail in place: a kill in the middle of a write could leave a
file that ends without one (readers look for the footer at the very end). So it writes, in this
order, the new tail where the file will end, the new data between the old tail and it, and last
turns the old tail into a record of a private opcode that readers skip (the MCAP specification
reserves opcodes ``0x80``–``0xFF`` for that and tells readers to ignore records they do not know).
At every instant the file ends with a tail; until the last of the three writes the old tail is
still in the middle and readers stop there, at the end of the previous flush. A kill loses at most
the last flush period. Offsets the writer
asks for (:meth:`tell`) are those on disk, padding included, so the summary's chunk indexes of a
cleanly finished file are right. :meth:`finish` writes the writer's own summary and footer last and
cuts the file there.
"""

from __future__ import annotations

import os
import struct

from mcap.data_stream import RecordBuilder
from mcap.records import Footer
from mcap.writer import MCAP0_MAGIC

PAD_OPCODE = 0xF0  # private record type: skipped by readers


def _tail() -> bytes:
    b = RecordBuilder()
    Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(b)
    return bytes(b.end()) + MCAP0_MAGIC


TAIL = _tail()
PAD = struct.pack("<BQ", PAD_OPCODE, len(TAIL) - 9) + bytes(len(TAIL) - 9)  # a record as long as the tail


class ValidTailFile:
    """A write-only binary stream for :class:`mcap.writer.Writer` (module docstring).

    Parameters
    ----------
    path : str or Path
        Created or truncated.
    fsync : bool
        ``os.fsync`` after every flush.
    """

    def __init__(self, path, *, fsync: bool = False):
        self._fd = os.open(os.fspath(path), os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._fsync = fsync
        self._buf = bytearray()
        self._end = 0  # where the data on disk ends (the tail starts there)
        self._tail = False  # whether a tail is on disk
        self.closed = False

    def write(self, data) -> int:
        self._buf += data
        return len(data)

    def tell(self) -> int:
        """The offset the next byte written will have on disk."""
        return self._end + (len(TAIL) if self._tail else 0) + len(self._buf)

    def flush(self) -> None:
        """Put what was written on disk, followed by a tail: the file is a valid MCAP file now."""
        if self._tail and not self._buf:
            return
        self._put(TAIL)

    def finish(self) -> None:
        """Put the rest (the writer's summary, footer and magic) on disk, without a tail, and cut there."""
        self._put(b"")
        os.ftruncate(self._fd, self._end)
        self._sync()

    def _put(self, tail: bytes) -> None:
        """The buffered data, then ``tail`` after it (module docstring for the order of the writes)."""
        data = bytes(self._buf)
        if self._tail:
            start = self._end + len(TAIL)  # past the old tail
            if tail:
                os.pwrite(self._fd, tail, start + len(data))  # the new end first
                self._sync()
            os.pwrite(self._fd, data, start)
            self._sync()
            os.pwrite(self._fd, PAD, self._end)  # then the old tail becomes padding
            self._end = start + len(data)
        else:
            os.pwrite(self._fd, data + tail, self._end)
            self._end += len(data)
        self._buf.clear()
        self._tail = bool(tail)
        self._sync()

    def _sync(self) -> None:
        if self._fsync:
            os.fsync(self._fd)

    def fileno(self) -> int:
        return self._fd

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            os.close(self._fd)
