"""Opening a Zenoh session from configuration, with the stack's network rules as defaults.

Defaults
--------
* ``mode = "peer"``: an embedded peer, no router process needed on one host.
* **Multicast scouting off**, always. A configuration that turns it on is refused with
  :class:`~rov_hil.errors.ConfigError`; there is no switch to allow it.
* Endpoints on loopback (``tcp/127.0.0.1:PORT``). With ``loopback_only`` (the default) any other
  listen or connect address is refused; multi-host deployments set it to false and go through a
  Zenoh router (``docs/deployment.md``).
* Finding each other without multicast: one process *listens* on a known port (the hub, a peer),
  every other process connects to it as a Zenoh *client* (:meth:`ZenohSettings.listener`,
  :meth:`ZenohSettings.connector`). The hub routes between its clients, and a client listens on
  nothing, so the hub is the vehicle's only door: with ``access`` it checks every session that
  connects (user and password) and what each may put (:mod:`rov_hil.runtime.zenoh_access`).
* A client may start before the hub: opening its session waits until the hub answers, at most
  ``connect_timeout_s`` (60 s by default); a hub restarted later is reconnected in the background.
  A hub peer's own connect endpoints (a router across hosts) are retried in the background
  (``connect/exit_on_failure = false``), and :func:`wait_for_peers` waits, with a bound, until a
  session is connected.
* Authentication: a client's ``credentials`` name its credentials file (its Zenoh user and
  password), the hub's ``access`` its users dictionary and access-control list; both are made by
  ``rov-hil credentials``. The hub presents no credentials itself. A session opened without them
  (tests inside one process) is unauthenticated.

Sessions are context managers (``with open_session(settings) as session: ...``). Publishers owned by
this package are :class:`ContractPublisher` objects: declared once, closed explicitly or by ``with``.
"""

from __future__ import annotations

import dataclasses
import ipaddress
import json
import socket
import time
from dataclasses import dataclass
from pathlib import Path

import zenoh

from rov_hil.config import Section
from rov_hil.contract.keys import key_for
from rov_hil.contract.messages import Payload
from rov_hil.errors import ConfigError
from rov_hil.runtime.zenoh_access import load_access, usrpwd_config

MODES = ("peer", "client", "router")
LOOPBACK_HOST = "127.0.0.1"
_LOCAL_PROTOCOLS = ("unixsock-stream", "unixpipe")


class ZenohSessionError(ConnectionError):
    """A Zenoh session or entity could not be opened or declared."""


def loopback_endpoint(port: int, host: str = LOOPBACK_HOST, protocol: str = "tcp") -> str:
    """A Zenoh endpoint on loopback, e.g. ``tcp/127.0.0.1:7447`` (``[::1]`` for IPv6)."""
    if not 0 <= int(port) <= 65535:
        raise ConfigError(f"zenoh port {port!r} is outside 0..65535")
    h = f"[{host}]" if ":" in host else host
    return f"{protocol}/{h}:{int(port)}"


def free_loopback_port(udp: bool = False) -> int:
    """A TCP (or, with ``udp``, UDP) port on 127.0.0.1 that is free right now (the OS picks it).

    The port is released before returning, so another process could take it; callers that start a
    listener on it report the clash as :class:`ZenohSessionError`.
    """
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM if udp else socket.SOCK_STREAM) as s:
        s.bind((LOOPBACK_HOST, 0))
        return int(s.getsockname()[1])


def _endpoint_host(endpoint: str) -> str | None:
    """The host part of ``proto/host:port[#...]``, or None for local-only protocols."""
    locator = endpoint.split("#", 1)[0].split("?", 1)[0]
    if "/" not in locator:
        raise ConfigError(f"zenoh endpoint {endpoint!r} must look like 'tcp/127.0.0.1:7447'")
    proto, address = locator.split("/", 1)
    if proto in _LOCAL_PROTOCOLS:
        return None
    if address.startswith("["):
        host, _, rest = address[1:].partition("]")
        if not rest.startswith(":"):
            raise ConfigError(f"zenoh endpoint {endpoint!r}: missing port after [{host}]")
        return host
    host, sep, port = address.rpartition(":")
    if not sep or not port:
        raise ConfigError(f"zenoh endpoint {endpoint!r}: missing ':port'")
    return host


def is_loopback_endpoint(endpoint: str) -> bool:
    """True if the endpoint stays on this host (127.0.0.0/8, ::1, ``localhost`` or a local socket)."""
    host = _endpoint_host(endpoint)
    if host is None or host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class ZenohSettings:
    """How a node joins the Zenoh network.

    Attributes
    ----------
    mode : str
        ``peer`` (default), ``client`` (through a router only) or ``router``.
    listen : tuple of str, optional
        Endpoints to listen on. None keeps the base config's (``config_file``) or, without one,
        an ephemeral loopback port ``tcp/127.0.0.1:0``. Zenoh's own default (all interfaces) is never
        used.
    connect : tuple of str, optional
        Endpoints to connect to; None keeps the base config's (none without one).
    gossip_scouting : bool, optional
        Gossip over established unicast sessions so that peers of one hub link to each other
        (the stack's nodes are clients of their hub and need none). None keeps the base config's
        or, without one, turns it off.
    loopback_only : bool
        Refuse endpoints that leave this host (the default; tests and single-host runs).
    config_file : str, optional
        A Zenoh JSON5 file (TLS, ACL, router address) used as the base; the fields above override
        it. Multicast scouting in it must be off or absent.
    connect_retry_ms : float, optional
        [ms] initial period of the background connect retry; None keeps the base config's or,
        without one, 50 ms.
    connect_timeout_s : float, optional
        [s] client: how long opening the session waits for the hub; None keeps the base config's
        or, without one, 60 s.
    credentials : str, optional
        A client's credentials file (``user``, ``password``; :func:`~rov_hil.runtime.zenoh_access.load_credentials`).
    access : str, optional
        The hub's ``access.json`` (users dictionary and access-control list,
        :func:`~rov_hil.runtime.zenoh_access.load_access`); not with ``credentials``.

    Without a base file the session also starts at once (``scouting/delay = 0``) and a peer keeps
    retrying its connect endpoints instead of failing (``connect/exit_on_failure = false``); with a
    base file only the fields set here override it, except multicast scouting, which is always off.
    """

    mode: str = "peer"
    listen: tuple[str, ...] | None = None
    connect: tuple[str, ...] | None = None
    gossip_scouting: bool | None = None
    loopback_only: bool = True
    config_file: str | None = None
    connect_retry_ms: float | None = None
    connect_timeout_s: float | None = None
    credentials: str | None = None
    access: str | None = None

    def __post_init__(self):
        if self.mode not in MODES:
            raise ConfigError(f"zenoh.mode {self.mode!r} must be one of {', '.join(MODES)}")
        for name in ("listen", "connect"):
            v = getattr(self, name)
            if v is None:
                continue
            if isinstance(v, str) or not all(isinstance(e, str) for e in v):
                raise ConfigError(f"zenoh.{name} must be a list of endpoint strings, got {v!r}")
            object.__setattr__(self, name, tuple(v))
            self._check_endpoints(name, v)
        if self.connect_retry_ms is not None and not self.connect_retry_ms > 0:
            raise ConfigError(f"zenoh.connect_retry_ms {self.connect_retry_ms!r} must be > 0")
        if self.connect_timeout_s is not None and not self.connect_timeout_s > 0:
            raise ConfigError(f"zenoh.connect_timeout_s {self.connect_timeout_s!r} must be > 0")
        if self.access is not None and self.mode == "client":
            raise ConfigError("zenoh.access is the hub's: a client listens on nothing and checks no one")
        if self.access is not None and self.credentials is not None:
            raise ConfigError("zenoh.credentials beside zenoh.access: the hub checks the sessions that connect and "
                              "presents no credentials itself (Zenoh would then ask them of a router it connects to)")

    @property
    def listens(self) -> bool:
        """Whether the session accepts connections (a peer or router listens on loopback by default)."""
        return self.mode != "client" and (self.listen is None or bool(self.listen))

    def _check_endpoints(self, name: str, endpoints) -> None:
        for e in endpoints:
            if self.loopback_only and not is_loopback_endpoint(e):
                raise ConfigError(
                    f"zenoh.{name}: endpoint {e!r} leaves this host; set zenoh.loopback_only = false "
                    "for a multi-host deployment (docs/deployment.md)"
                )

    # --- constructors ----------------------------------------------------------------------
    @classmethod
    def listener(cls, port: int, **kw) -> "ZenohSettings":
        """The hub of one host: a peer listening on ``tcp/127.0.0.1:port``."""
        return cls(listen=(loopback_endpoint(port),), connect=(), **kw)

    @classmethod
    def connector(cls, port: int, **kw) -> "ZenohSettings":
        """A spoke: a client of the hub on ``tcp/127.0.0.1:port`` (it listens on nothing)."""
        return cls(mode="client", listen=(), connect=(loopback_endpoint(port),), **kw)

    @classmethod
    def from_section(cls, section: Section) -> "ZenohSettings":
        """Read a ``[zenoh]`` config table (every key optional).

        Keys: ``mode``, ``listen`` and ``connect`` (lists of endpoints), ``gossip_scouting``,
        ``loopback_only``, ``config_file``, ``connect_retry_ms``, ``connect_timeout_s``,
        ``credentials`` and ``access`` (paths). ``multicast_scouting`` may appear only as ``false``.
        """
        if section.has("multicast_scouting") and section.raw("multicast_scouting") is not False:
            raise ConfigError(
                f"{section.label}: {section.path}.multicast_scouting = {section.raw('multicast_scouting')!r}: "
                "multicast scouting stays off"
            )
        known = {"mode", "listen", "connect", "gossip_scouting", "loopback_only", "config_file",
                 "connect_retry_ms", "connect_timeout_s", "credentials", "access", "multicast_scouting"}
        section.check_keys(known)

        def endpoints(key):
            if not section.has(key):
                return None
            v = section.raw(key)
            if not isinstance(v, list) or not all(isinstance(e, str) for e in v):
                raise ConfigError(f"{section.label}: {section.path}.{key} must be a list of strings, got {v!r}")
            return tuple(v)

        cfg_file = str(section.file("config_file")) if section.has("config_file") else None
        path = {k: str(section.file(k)) if section.has(k) else None for k in ("credentials", "access")}
        try:
            return cls(
                mode=section.string("mode", "peer"),
                listen=endpoints("listen"),
                connect=endpoints("connect"),
                gossip_scouting=section.boolean("gossip_scouting") if section.has("gossip_scouting") else None,
                loopback_only=section.boolean("loopback_only", True),
                config_file=cfg_file,
                connect_retry_ms=(section.number("connect_retry_ms", lo=0.0, strict_lo=True)
                                  if section.has("connect_retry_ms") else None),
                connect_timeout_s=(section.number("connect_timeout_s", lo=0.0, strict_lo=True)
                                   if section.has("connect_timeout_s") else None),
                **path,
            )
        except ConfigError as exc:
            raise ConfigError(f"{section.label}: [{section.path}] {exc}") from exc

    def replace(self, **changes) -> "ZenohSettings":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    # --- the zenoh config ------------------------------------------------------------------
    def to_config(self) -> zenoh.Config:
        """Build the :class:`zenoh.Config`, multicast scouting forced off.

        Raises
        ------
        ConfigError
            If the base file enables multicast scouting, cannot be parsed, or names endpoints that
            leave the host while ``loopback_only`` is set.
        """
        if self.config_file is not None:
            path = Path(self.config_file)
            if not path.is_file():
                raise ConfigError(f"zenoh.config_file {self.config_file!r} does not exist")
            try:
                cfg = zenoh.Config.from_file(str(path))
            except Exception as exc:  # zenoh raises its own ZError for syntax and schema errors
                raise ConfigError(f"zenoh.config_file {self.config_file!r}: {exc}") from exc
            scouting_on = json.loads(cfg.get_json("scouting/multicast/enabled"))
            if scouting_on is True:
                raise ConfigError(
                    f"zenoh.config_file {self.config_file!r} switches multicast scouting on; "
                    "it stays off"
                )
        else:
            cfg = zenoh.Config()
        own = self.config_file is None  # no base file: our defaults fill every gap
        _insert(cfg, "mode", self.mode)
        _insert(cfg, "scouting/multicast/enabled", False)
        gossip = False if (own and self.gossip_scouting is None) else self.gossip_scouting
        if gossip is not None:
            _insert(cfg, "scouting/gossip/enabled", gossip)
        listen = self.listen
        if listen is None and own:
            listen = (loopback_endpoint(0),) if self.mode != "client" else ()
        if listen is not None:
            _insert(cfg, "listen/endpoints", list(listen))
        if self.connect is not None:
            _insert(cfg, "connect/endpoints", list(self.connect))
        retry_ms = 50.0 if (own and self.connect_retry_ms is None) else self.connect_retry_ms
        if retry_ms is not None:
            retry = {"period_init_ms": int(round(retry_ms)), "period_max_ms": max(1000, int(round(retry_ms))),
                     "period_increase_factor": 2}
            _insert(cfg, "connect/retry", retry)
        if own:
            _insert(cfg, "scouting/delay", 0)
            if self.mode == "peer":
                _insert(cfg, "connect/exit_on_failure", False)
        timeout_s = 60.0 if (own and self.connect_timeout_s is None) else self.connect_timeout_s
        if timeout_s is not None and self.mode == "client":
            _insert(cfg, "connect/timeout_ms", int(round(1000 * timeout_s)))
        usrpwd = usrpwd_config(self.credentials, self.access)
        if usrpwd:
            _insert(cfg, "transport/auth/usrpwd", usrpwd)
        if self.access is not None:
            _insert(cfg, "access_control", load_access(self.access).access_control)
        for name, key in (("listen", "listen/endpoints"), ("connect", "connect/endpoints")):
            self._check_endpoints(name, _mode_value(json.loads(cfg.get_json(key)), self.mode) or [])
        return cfg


def _insert(cfg: zenoh.Config, key: str, value) -> None:
    try:
        cfg.insert_json5(key, json.dumps(value))
    except Exception as exc:
        raise ConfigError(f"zenoh config {key} = {value!r}: {exc}") from exc


def _mode_value(v, mode: str):
    """Zenoh lets some values depend on the mode: ``{peer: [...], router: [...]}``."""
    if isinstance(v, dict):
        return v.get(mode)
    return v


def open_session(settings: ZenohSettings | None = None) -> zenoh.Session:
    """Open a Zenoh session (a context manager) with the stack's defaults.

    Raises
    ------
    ConfigError
        For an invalid configuration.
    ZenohSessionError
        If Zenoh cannot open the session (port in use, unreadable TLS files, ...).
    """
    cfg = (settings or ZenohSettings()).to_config()
    try:
        return zenoh.open(cfg)
    except Exception as exc:
        raise ZenohSessionError(f"cannot open zenoh session: {exc}") from exc


def wait_for_peers(session: zenoh.Session, count: int = 1, timeout: float = 5.0, poll: float = 0.01) -> bool:
    """Wait until the session has at least ``count`` sessions connected (peers, routers or, at the
    hub, clients).

    Startup only (it sleeps); bounded by ``timeout`` [s]. Returns whether the count was reached.
    """
    deadline = time.monotonic() + timeout
    while True:
        n = len(session.info.transports())
        if n >= count:
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(poll)


class ContractPublisher:
    """A declared Zenoh publisher for one key and one payload type.

    The publisher owns the payload's ``seq`` (one counter per publisher, wrapping at 2**32, as the
    contract says) unless the caller passes one (the counter then continues after it), and stamps
    ``t_publish``; ``t_sample`` and the body are the caller's. Every sample carries Zenoh's source
    info (this publisher's global id and the ``seq``), so receivers check the order per publisher
    (:func:`rov_hil.runtime.mailbox.sample_source`).

    Parameters
    ----------
    session : zenoh.Session
    key : str
        A concrete key from :mod:`rov_hil.contract.keys`.
    payload_type : Payload subclass
        Anything else is refused with TypeError.
    express : bool
        Send at once instead of batching (lower latency; keep one setting per node so that the
        order of its publications is kept across keys).
    block : bool
        Congestion control: block the caller when the link's queue is full (lockstep keys, where a
        lost message stalls the handshake) instead of dropping (real-time keys, which must never
        block the loop).
    """

    def __init__(self, session: zenoh.Session, key: str, payload_type: type[Payload], *,
                 express: bool = True, block: bool = False):
        self.key = key
        self.payload_type = payload_type
        self._seq = 0
        cc = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        try:
            self._pub: zenoh.Publisher | None = session.declare_publisher(key, congestion_control=cc,
                                                                          express=express)
        except Exception as exc:
            raise ZenohSessionError(f"cannot declare publisher on {key!r}: {exc}") from exc
        self._source = self._pub.id  # zenoh.EntityGlobalId: this session's id and the publisher's

    def put(self, payload: Payload, *, t_publish: float, seq: int | None = None) -> Payload:
        """Stamp and publish one payload; returns the payload as sent."""
        if self._pub is None:
            raise ZenohSessionError(f"{self.key}: publisher is closed")
        if not isinstance(payload, self.payload_type):
            raise TypeError(f"{self.key}: expected {self.payload_type.__name__}, got {type(payload).__name__}")
        seq = self._seq if seq is None else int(seq) & 0xFFFFFFFF
        self._seq = (seq + 1) & 0xFFFFFFFF  # an explicit seq moves the counter on, so it never goes back
        sent = dataclasses.replace(payload, seq=seq, t_publish=float(t_publish))
        self._pub.put(sent.encode(), source_info=zenoh.SourceInfo(self._source, seq))
        return sent

    def put_raw(self, data: bytes) -> None:
        """Publish bytes as they are, from this publisher (tests and fault injection of malformed payloads)."""
        if self._pub is None:
            raise ZenohSessionError(f"{self.key}: publisher is closed")
        self._pub.put(bytes(data), source_info=zenoh.SourceInfo(self._source, self._seq))

    @property
    def matched(self) -> bool:
        """Whether at least one subscriber currently matches this key."""
        if self._pub is None:
            return False
        # eclipse-zenoh's stub types matching_status as bool; it is a MatchingStatus (.matching)
        return bool(self._pub.matching_status.matching)  # type: ignore[attr-defined]

    def wait_matched(self, timeout: float, poll: float = 0.005) -> bool:
        """Wait (startup only, bounded) until a subscriber matches."""
        deadline = time.monotonic() + timeout
        while not self.matched:
            if time.monotonic() >= deadline:
                return False
            time.sleep(poll)
        return True

    def close(self) -> None:
        """Undeclare the publisher (idempotent)."""
        if self._pub is not None:
            self._pub.undeclare()
            self._pub = None

    def __enter__(self) -> "ContractPublisher":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class Outbox:
    """Declared publishers of one vehicle, one per payload type.

    Parameters
    ----------
    session : zenoh.Session
    vehicle : str
    types : iterable of Payload subclasses
        Declared up front (a type not listed is refused by :meth:`put`).
    express, block : bool
        See :class:`~rov_hil.runtime.zenoh_session.ContractPublisher`; one setting for all, so the
        node's publications keep their order across keys.
    """

    def __init__(self, session: zenoh.Session, vehicle: str, types, *, express: bool = True, block: bool = False):
        self.vehicle = vehicle
        self._pubs: dict[type[Payload], ContractPublisher] = {}
        try:
            for tp in types:
                self._pubs[tp] = ContractPublisher(session, key_for(tp, vehicle), tp, express=express, block=block)
        except BaseException:
            self.close()
            raise

    def publisher(self, payload_type: type[Payload]) -> ContractPublisher:
        """The publisher of one payload type."""
        try:
            return self._pubs[payload_type]
        except KeyError:
            raise TypeError(f"outbox of {self.vehicle!r} has no publisher for {payload_type.__name__}") from None

    def put(self, payload: Payload, *, t_publish: float, seq: int | None = None) -> Payload:
        """Publish one payload on its key; returns it as sent."""
        return self.publisher(type(payload)).put(payload, t_publish=t_publish, seq=seq)

    def close(self) -> None:
        """Undeclare every publisher (idempotent)."""
        while self._pubs:
            self._pubs.popitem()[1].close()
