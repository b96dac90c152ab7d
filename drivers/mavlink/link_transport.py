"""The operator link's transports: UDP (``udpin`` answers the peers it trusts, ``udpout`` one
destination) and TCP through pymavlink, behind one small interface, and the file-like sink
pymavlink's codec writes its packets to. Broadcast and multicast addresses are refused."""

from __future__ import annotations

import ipaddress
import socket
from collections import deque

from rov_hil.errors import ConfigError

MAX_PEERS = 4  # udpin: trusted peer addresses telemetry goes to, the oldest forgotten first


def parse_url(url: str) -> tuple[str, str, int]:
    """Split ``udpin:HOST:PORT`` / ``udpout:HOST:PORT`` / ``udp:HOST:PORT`` (= udpin, as pymavlink)
    / ``tcp:HOST:PORT`` / ``tcpin:HOST:PORT`` into (kind, host, port).

    Broadcast and multicast are refused.
    """
    parts = url.split(":")
    if len(parts) != 3 or parts[0] not in ("udpin", "udpout", "udp", "tcp", "tcpin"):
        raise ConfigError(f"operator.url {url!r}: expected udpin:HOST:PORT, udpout:HOST:PORT, udp:HOST:PORT, "
                          "tcp:HOST:PORT or tcpin:HOST:PORT")
    kind, host, port_s = parts
    try:
        port = int(port_s)
    except ValueError:
        raise ConfigError(f"operator.url {url!r}: port {port_s!r} is not a number") from None
    if not 0 <= port <= 65535 or (port == 0 and kind in ("udpout", "tcp")):
        raise ConfigError(f"operator.url {url!r}: bad port {port}")
    refuse_broadcast(host, f"operator.url {url!r}")
    return ("udpin" if kind == "udp" else kind), host, port


def refuse_broadcast(host: str, what: str) -> None:
    """Raise :class:`ConfigError` for a multicast or broadcast address: a MAVLink link of this stack
    talks to one peer. Broadcast is IPv4 255.255.255.255 and any x.y.z.255 (a /24's; on a wider
    network such a host must be named by another address); an IPv4-mapped IPv6 address is checked
    as its IPv4 one. A host name is not resolved here: it names one peer by convention."""
    try:
        ip = ipaddress.ip_address(host.strip("[]"))
    except ValueError:
        return
    if ip.version == 6 and ip.ipv4_mapped is not None:
        ip = ip.ipv4_mapped
    if ip.is_multicast or (ip.version == 4 and str(ip).endswith(".255")):
        raise ConfigError(f"{what}: broadcast and multicast addresses are not allowed")


class Datagrams:
    """UDP: ``udpin`` binds and answers the trusted peers; ``udpout`` talks to one destination."""

    datagram = True

    def __init__(self, kind: str, host: str, port: int):
        self.kind = kind
        self.sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.peers: deque = deque(maxlen=MAX_PEERS)
        if kind == "udpin":
            self.sock.bind((host, port))
        else:
            self.dest = socket.getaddrinfo(host, port, self.sock.family, socket.SOCK_DGRAM)[0][4][:2]
            self.peers.append(self.dest)

    @property
    def local_address(self):
        return self.sock.getsockname()[:2]

    def fileno(self) -> int:
        return self.sock.fileno()

    def recv(self):
        """(bytes, address) or None when nothing is waiting."""
        try:
            data, addr = self.sock.recvfrom(65535)
        except (BlockingIOError, InterruptedError):
            return None
        except ConnectionRefusedError:  # ICMP from a udpout peer that is not listening (yet)
            return b"", None
        return data, addr[:2]

    def accepted_from(self, addr) -> bool:
        """May ``addr`` talk to us? (udpout: only the destination)."""
        return self.kind == "udpin" or addr == self.dest

    def trust(self, addr) -> None:
        if self.kind == "udpin" and addr is not None and addr not in self.peers:
            self.peers.append(addr)

    def write_to(self, buf: bytes, addr) -> int:
        """Send to ``addr`` only (a refusal to a sender that is not a trusted peer)."""
        try:
            self.sock.sendto(buf, addr)
        except OSError:
            return 1
        return 0

    def write(self, buf: bytes) -> int:
        errors = 0
        for peer in list(self.peers):
            try:
                self.sock.sendto(buf, peer)
            except OSError:
                errors += 1
        return errors

    def close(self):
        self.sock.close()


class TcpStream:
    """TCP via pymavlink's transports (one peer; ``tcpin`` listens, ``tcp`` connects)."""

    datagram = False

    def __init__(self, kind: str, host: str, port: int, sysid: int, compid: int):
        from pymavlink import mavutil  # imported here: pulls in the whole dialect table

        self.conn = mavutil.mavlink_connection(f"{kind}:{host}:{port}", source_system=sysid,
                                               source_component=compid, autoreconnect=True)

    @property
    def local_address(self):
        sock = getattr(self.conn, "listen", None) or getattr(self.conn, "port", None)  # tcpin / tcp
        try:
            return sock.getsockname()[:2]
        except (AttributeError, OSError):
            return None

    def recv(self):
        try:
            data = self.conn.recv(4096)
        except OSError:
            return None
        if not data:
            return None
        return bytes(data), None

    def accepted_from(self, addr) -> bool:
        return True

    def trust(self, addr) -> None:
        pass

    def write(self, buf: bytes) -> int:
        try:
            self.conn.write(buf)
        except OSError:
            return 1
        return 0

    def write_to(self, buf: bytes, addr) -> int:
        return self.write(buf)  # one peer

    def close(self):
        self.conn.close()


class PacketWriter:
    """File-like sink for pymavlink's ``MAVLink.send``; counts send errors.

    ``to`` set: packets go to that address only, not to the trusted peers.
    """

    def __init__(self):
        self.transport = None
        self.errors = 0
        self.to = None
        self.tlog = None  # drivers.mavlink.tlog.Tlog: every packet sent is logged

    def write(self, buf):
        if self.transport is None:
            return
        if self.tlog is not None:
            self.tlog.write(buf, sent=True)
        if self.to is not None:
            self.errors += self.transport.write_to(bytes(buf), self.to)
        else:
            self.errors += self.transport.write(bytes(buf))
