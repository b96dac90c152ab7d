"""An emulated slcan (LAWICEL ASCII) USB-CAN adapter on a pseudo-terminal.

python-can's ``slcan`` interface opened on :attr:`SlcanAdapter.channel` talks to this exactly as to
a CANable or a Lawicel CANUSB, so the driver's real I/O path is in the loop. Lines end in ``\\r``:

=================  ==========================================================================
host → adapter
``O`` / ``L``      open the channel (normal / listen-only); frames flow only while open
``C``              close the channel
``Sn`` / ``sXXYY`` bit rate (standard code / BTR registers); accepted while closed
``Tiiiiiiiildd..`` transmit an extended frame (8 hex id, dlc, 2·dlc hex data)
``tiiildd..``      transmit a standard frame; ``R``/``r`` remote frames
``V``, ``v``,      version, serial number, status flags, time stamps on/off: answered
``N``, ``F``,
``Z``
adapter → host
``\\r`` / ``\\a``  OK / error (BEL) answer to a command
``Tiiiiiiiildd..`` a frame received from the bus
=================  ==========================================================================

Lines that are not valid commands are answered with BEL and counted (``bad_line``), overlong input
without a terminator is discarded (``overlong``). Transmit answers (``z``/``Z``) are not sent, as with
the CANable firmware.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from drivers.failures import DropCounter
from firmware_sim.bus.pty_link import PtyLink

_OK = b"\r"
_ERR = b"\a"
_HEX = frozenset(b"0123456789abcdefABCDEF")
_MAX_LINE = 64  # the longest classic line is 1 + 8 + 1 + 16 = 26 characters


@dataclass(frozen=True)
class HostFrame:
    """A frame the host (driver) transmitted."""

    can_id: int
    data: bytes
    extended: bool = True
    remote: bool = False


class SlcanAdapter:
    """slcan protocol engine on a :class:`PtyLink`.

    Parameters
    ----------
    link_path : str or Path, optional
        Stable symlink to the pty (see :class:`PtyLink`).
    link : PtyLink, optional
        An existing link to use instead of creating one.
    """

    def __init__(self, link_path: str | Path | None = None, *, link: PtyLink | None = None):
        self.link = link if link is not None else PtyLink(link_path)
        self.drops = DropCounter()
        self.is_open = False
        self.listen_only = False
        self.bitrate_code = "S8"
        self._buf = bytearray()

    @property
    def channel(self) -> str:
        """What to give python-can as ``channel`` (interface ``slcan``)."""
        return self.link.path

    def receive(self) -> list[HostFrame]:
        """Process every complete line the host sent; return the frames it transmitted."""
        data = self.link.read()
        if not data:
            return []
        self._buf += data
        frames: list[HostFrame] = []
        replies = bytearray()
        while True:
            i = self._buf.find(b"\r")
            if i < 0:
                if len(self._buf) > _MAX_LINE:
                    self.drops.drop("overlong")
                    self._buf.clear()
                break
            line = bytes(self._buf[:i]).lstrip(b"\n")
            del self._buf[: i + 1]
            reply = self._line(line, frames)
            if reply:
                replies += reply
        if replies:
            self.link.write(bytes(replies))
        return frames

    def send(self, frames) -> None:
        """Deliver bus frames ``(can_id, data)`` to the host (only while the channel is open)."""
        if not self.is_open:
            if frames:
                self.drops.drop("closed", len(frames))
            return
        out = bytearray()
        for can_id, data in frames:
            out += b"T%08X%d%s\r" % (can_id & 0x1FFFFFFF, len(data), data.hex().upper().encode())
        if out:
            self.link.write(bytes(out))

    def close(self) -> None:
        """Close the pty."""
        self.link.close()

    # --- one command line ------------------------------------------------------------------------
    def _bad(self) -> bytes:
        self.drops.drop("bad_line")
        return _ERR

    def _line(self, line: bytes, frames: list[HostFrame]) -> bytes:
        if not line:
            return _OK
        cmd = line[:1]
        if cmd in (b"T", b"t", b"R", b"r"):
            if not self.is_open or self.listen_only:
                self.drops.drop("tx_while_closed")
                return _ERR
            frame = self._parse_frame(line)
            if frame is None:
                return self._bad()
            frames.append(frame)
            return b""
        if cmd in (b"O", b"L") and len(line) == 1:
            if self.is_open:
                return _ERR
            self.is_open, self.listen_only = True, cmd == b"L"
            return _OK
        if cmd == b"C" and len(line) == 1:
            self.is_open = False
            return _OK
        if cmd == b"S" and len(line) == 2 and line[1:2] in b"012345678":
            if self.is_open:
                return _ERR
            self.bitrate_code = line.decode()
            return _OK
        if cmd == b"s" and len(line) == 5 and all(c in _HEX for c in line[1:]):
            return _ERR if self.is_open else _OK
        if line == b"V":
            return b"V1013\r"
        if line == b"v":
            return b"v1013\r"
        if line == b"N":
            return b"NSIM0\r"
        if line == b"F":
            return b"F00\r"
        if cmd == b"Z" and line[1:] in (b"0", b"1"):
            return _OK
        return self._bad()

    @staticmethod
    def _parse_frame(line: bytes) -> HostFrame | None:
        extended = line[:1] in (b"T", b"R")
        remote = line[:1] in (b"R", b"r")
        n_id = 8 if extended else 3
        head = line[1 : 1 + n_id]
        dlc_c = line[1 + n_id : 2 + n_id]
        if len(head) != n_id or not all(c in _HEX for c in head) or dlc_c not in b"012345678" or not dlc_c:
            return None
        can_id = int(head, 16)
        if can_id > (0x1FFFFFFF if extended else 0x7FF):
            return None
        dlc = int(dlc_c)
        body = line[2 + n_id :]
        if remote:
            return HostFrame(can_id, b"", extended, True) if not body else None
        if len(body) != 2 * dlc or not all(c in _HEX for c in body):
            return None
        return HostFrame(can_id, bytes.fromhex(body.decode()), extended, False)
