"""Transports of the simulated MAVLink I/O board: a UDP socket on loopback or a serial port on a pty.

Both have the same small interface the board uses: ``receive() -> list[bytes]`` (datagrams, or
stream chunks for serial), ``write(bytes)``, ``datagrams`` (True for UDP), ``close()``, and the
address a driver connects to (``url``).
"""

from __future__ import annotations

import socket
from pathlib import Path

from drivers.failures import DropCounter
from firmware_sim.bus.pty_link import PtyLink


class UdpEndpoint:
    """The board's UDP socket: bound to ``host:port`` (0 = any free port), answers the last sender.

    The driver uses ``url`` (``udpout:HOST:PORT``).
    """

    datagrams = True

    def __init__(self, host: str = "127.0.0.1", port: int = 0, max_datagrams: int = 10_000):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.sock.bind((host, port))
        self.host, self.port = self.sock.getsockname()
        self.peer = None
        self.max_datagrams = max_datagrams
        self.drops = DropCounter()

    @property
    def url(self) -> str:
        """The driver's ``bus.mavlink.url``."""
        return f"udpout:{self.host}:{self.port}"

    def receive(self) -> list[bytes]:
        out = []
        for _ in range(self.max_datagrams):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:
                continue
            out.append(data)
            self.peer = addr
        return out

    def write(self, data: bytes) -> None:
        if self.peer is None:
            self.drops.drop("no_peer")
            return
        try:
            self.sock.sendto(data, self.peer)
        except (BlockingIOError, ConnectionRefusedError):
            self.drops.drop("tx_error")

    def close(self) -> None:
        self.sock.close()


class PtySerialEndpoint:
    """The board's serial port, emulated on a pseudo-terminal; the driver uses ``url`` (``serial:PATH``)."""

    datagrams = False

    def __init__(self, link_path: str | Path | None = None):
        self.link = PtyLink(link_path)
        self.drops = self.link.drops

    @property
    def url(self) -> str:
        return f"serial:{self.link.path}"

    def receive(self) -> list[bytes]:
        data = self.link.read()
        return [data] if data else []

    def write(self, data: bytes) -> None:
        self.link.write(data)

    def close(self) -> None:
        self.link.close()
