"""A telemetry log (``.tlog``) of the operator link's traffic, both ways, as MAVProxy writes one.

The format pymavlink reads (``mavutil.mavlink_connection("x.tlog")``, ``mavlogdump.py``,
MAVExplorer) and QGroundControl and MAVProxy write: each MAVLink packet, whole and as it went on
the wire (signature included), preceded by its time as an 8-byte big-endian count of microseconds
since the Unix epoch. The link logs every packet it sends and every packet it received that
decoded (also those it then refused: a foreign system id, not for this vehicle); garbage and
packets that failed the signature check are counted by the link, not logged. Packets from a system
id that is not an allowed ground station's are logged up to ``foreign_per_s`` a second (the token
bucket of the link's refusals, :class:`~drivers.mavlink.operator_policy.RefusalLimiter`, on the wall
clock, one second's worth of burst) and only counted beyond it, so a flood under
a refused id cannot fill the vehicle's disk through the log. A sender that claims an allowed id is
logged in full: with signing on, its unsigned or badly signed packets never get this far.

A write that fails (disk full, file gone) closes the log and is counted with its reason
(:attr:`Tlog.error`, in the link node's report and its last line); the link goes on.
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import BinaryIO, Callable

from drivers.mavlink.operator_policy import RefusalLimiter

_STAMP = struct.Struct(">Q")


class Tlog:
    """An open ``.tlog`` file (a new file: an existing one is replaced).

    Parameters
    ----------
    path : str or Path
        Its parent folder is created.

    Raises
    ------
    OSError
        The file cannot be created ("cannot write the tlog PATH: why"), before any traffic.
    wall_clock : callable() -> float
        [s] Unix time, the stamp of each packet (the tlog format's).
    foreign_per_s : float
        [1/s] packets from foreign systems logged at most, on average (module docstring); > 0.

    Raises
    ------
    ValueError
        ``foreign_per_s`` not a positive finite number.

    Attributes
    ----------
    received, sent : int
        Packets logged each way.
    foreign_not_logged : int
        Packets from foreign systems beyond ``foreign_per_s``: counted, not logged (property).
    errors : int
        Failed writes (the first one closes the log).
    error : str
        Why the first one failed ("" while none has).
    """

    def __init__(self, path: str | Path, wall_clock: Callable[[], float], foreign_per_s: float = 50.0):
        try:  # the bucket checks its rate; before the file opens, so a bad rate leaves no file behind
            self._foreign = RefusalLimiter(foreign_per_s, max(1, int(foreign_per_s)))  # one second's worth at once
        except (ValueError, OverflowError) as exc:
            raise ValueError(f"tlog: foreign_per_s must be a positive number, got {foreign_per_s!r}") from exc
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._f: BinaryIO | None = open(self.path, "wb")  # noqa: SIM115 — closed by close(), the link's lifecycle
        except OSError as exc:  # the same error, saying which file it is about (the cause may name a parent)
            raise OSError(exc.errno, f"cannot write the tlog {self.path}: {exc.strerror}") from exc
        self._wall = wall_clock
        self.received = 0
        self.sent = 0
        self.errors = 0
        self.error = ""

    @property
    def closed(self) -> bool:
        return self._f is None

    def write(self, packet: bytes, sent: bool, foreign: bool = False) -> None:
        """Log one whole packet (``sent``: from the vehicle, else to it; ``foreign``: received from a
        system that is no allowed ground station, logged within its budget)."""
        if self._f is None:
            return
        now = self._wall()
        if foreign and not self._foreign.allow(now):
            return
        try:
            self._f.write(_STAMP.pack(max(int(now * 1e6), 0)) + bytes(packet))
        except (OSError, ValueError) as exc:
            self._failed(exc)
            return
        if sent:
            self.sent += 1
        else:
            self.received += 1

    @property
    def foreign_not_logged(self) -> int:
        """Packets from foreign systems beyond the budget: counted, not logged."""
        return self._foreign.suppressed

    def flush(self) -> None:
        if self._f is not None:
            try:
                self._f.flush()
            except OSError as exc:
                self._failed(exc)

    def _failed(self, exc: Exception) -> None:
        self.errors += 1
        self.error = self.error or f"{self.path}: {exc}"
        self.close()

    def close(self) -> None:
        f, self._f = self._f, None
        if f is not None:
            try:
                f.close()  # writes what is buffered
            except OSError as exc:
                self.errors += 1
                self.error = self.error or f"{self.path}: {exc}"
