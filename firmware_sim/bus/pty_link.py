"""A pseudo-terminal standing in for a USB serial adapter, with no kernel module needed.

The simulator holds the master side; the driver opens the slave side by path, exactly as it would
open ``/dev/ttyACM0``. The slave is put in raw mode at once (no echo, no CR/LF translation) and kept
open by the simulator too, so the link survives the driver closing and reopening it. All I/O on the
master is non-blocking: :meth:`PtyLink.read` returns what is there, :meth:`PtyLink.write` queues
into a bounded buffer and drops (counted) what the driver does not read in time, as a real adapter's
FIFO would.
"""

from __future__ import annotations

import os
import tty
from pathlib import Path

from drivers.failures import DropCounter


class PtyLink:
    """Master side of a raw, non-blocking pseudo-terminal pair.

    Parameters
    ----------
    link_path : str or Path, optional
        If given, a symlink at this path points to the slave device (a stable name for configs);
        an existing symlink there is replaced, anything else is refused.
    out_buffer_bytes : int
        [bytes] output not yet taken by the driver beyond this is dropped (``overflow``).
    """

    def __init__(self, link_path: str | Path | None = None, out_buffer_bytes: int = 1 << 16):
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.port_path = os.ttyname(self._slave)
        self.link_path: Path | None = None
        self.out_buffer_bytes = out_buffer_bytes
        self.drops = DropCounter()
        self.bytes_in = 0
        self.bytes_out = 0
        self._out = bytearray()
        if link_path is not None:
            p = Path(link_path)
            if p.is_symlink():
                p.unlink()
            elif p.exists():
                os.close(self._master)
                os.close(self._slave)
                raise FileExistsError(f"{str(p)!r} exists and is not a symlink; refusing to replace it")
            p.symlink_to(self.port_path)
            self.link_path = p

    @property
    def path(self) -> str:
        """The path a driver opens: the symlink if there is one, else the slave device."""
        return str(self.link_path) if self.link_path is not None else self.port_path

    def read(self, max_bytes: int = 1 << 16) -> bytes:
        """Bytes the driver wrote since the last call (possibly none)."""
        chunks = []
        total = 0
        while total < max_bytes:
            try:
                chunk = os.read(self._master, max_bytes - total)
            except BlockingIOError:
                break
            except OSError:
                self.drops.drop("read_error")
                break
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
        self.bytes_in += total
        return b"".join(chunks)

    def write(self, data: bytes) -> None:
        """Queue ``data`` for the driver and push as much as the terminal takes now.

        Whole writes are refused (``overflow``) while the buffer is full, so what the driver reads is
        never a torn record of this call.
        """
        if len(self._out) + len(data) > self.out_buffer_bytes:
            self.flush()
            if len(self._out) + len(data) > self.out_buffer_bytes:
                self.drops.drop("overflow")
                return
        self._out += data
        self.flush()

    def fileno(self) -> int:
        """The master side: readable when the driver wrote."""
        return self._master

    def flush(self) -> None:
        """Push queued output into the terminal (non-blocking)."""
        while self._out:
            try:
                n = os.write(self._master, self._out)
            except BlockingIOError:
                return
            except OSError:
                self.drops.drop("write_error")
                return
            if n <= 0:
                return
            self.bytes_out += n
            del self._out[:n]

    def close(self) -> None:
        """Close both sides and remove the symlink."""
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
        if self.link_path is not None and self.link_path.is_symlink():
            self.link_path.unlink()
        self.link_path = None

    def __enter__(self) -> "PtyLink":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
