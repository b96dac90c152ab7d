"""MAVLink 2 thruster I/O: eight thruster commands to a board that owns the ESC outputs.

Two command forms, chosen by ``mode`` in ``[bus.mavlink]``:

- ``"actuator_control"`` — ``SET_ACTUATOR_CONTROL_TARGET``, group ``group_mlx``, ``controls[ch − 1] =``
  normalized command of the thruster on output ``ch`` (−1..1).
- ``"rc_override"`` — ``RC_CHANNELS_OVERRIDE`` with PWM 1100..1900 µs
  (:func:`rov_hil.allocation.thruster_map.normalized_to_pwm`) for ArduPilot boards whose outputs pass
  RC inputs through (``SERVOn_FUNCTION = RCINn``); unmapped channels are ``UINT16_MAX`` (ignored).
  ArduPilot accepts overrides only from its ``SYSID_MYGCS`` system id (default 255).

Disarmed sends neutral (0 / 1500 µs) every tick. ``SERVO_OUTPUT_RAW`` from the board is read back into
:attr:`MavlinkThrusterIO.feedback` and into :class:`~rov_hil.contract.messages.ThrusterStatus`: bit i
of ``healthy_mask`` is set while the board's output report is younger than ``feedback_timeout_s`` and
thruster i's output is enabled (non-zero pulse). The board measures no rpm, current or temperature:
those fields are 0. ``SYSTEM_TIME`` from the board becomes a :class:`~rov_hil.contract.messages.SimClock`
(``t_sample`` = its ``time_unix_usec``); what to do with it is the node's choice.

Same lifecycle as every driver (``configure / activate / read(t) / write(t, cmd) / deactivate /
shutdown``, see :mod:`drivers`); nothing blocks. Links: ``udpout:HOST:PORT`` (send to the board,
read its replies), ``udpin:HOST:PORT`` (listen, answer the last sender), ``serial:DEVICE[:BAUD]``.
On UDP every datagram is parsed on its own, so a garbage datagram cannot swallow the next good one;
on a serial stream :class:`MavlinkFramer` resynchronizes one byte after any bad candidate packet.

Only MAVLink 2 packets from the board (``target_system`` / ``target_component``) are used. The rest
is dropped and counted in :attr:`MavlinkThrusterIO.drops` (``bad_prefix``, ``crc``, ``length``,
``incompat_flags``, ``signature``, ``bad_packet``, ``unknown_msg``, ``overflow``, ``partial``,
``mavlink1``, ``foreign_source``, ``rx_error``, ``tx_error``, ``no_peer``, ``bad_command``).
:meth:`MavlinkThrusterIO.ingest_bytes` is the byte handler the read loop feeds; tests and fuzzers
call it directly.

Usage::

    io = make_thruster_bus(load_bus_config("sim_mavlink_udp"))   # drivers.factory
    io.configure(); io.activate()
    every tick: status = io.read(t); io.write(t, command)        # io.feedback: the board's outputs
    io.deactivate(); io.shutdown()
"""

from __future__ import annotations

import math
import socket
import struct
import time
from dataclasses import dataclass, field, fields

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drivers.failures import BusUnavailable, DropCounter
from drivers.mavlink.link_transport import refuse_broadcast
from rov_hil.allocation.thruster_map import normalized_to_pwm, pwm_to_normalized
from rov_hil.config import Section
from rov_hil.contract.messages import Payload, SimClock, ThrusterCommand, ThrusterStatus
from rov_hil.errors import ConfigError
from rov_hil.runtime.lifecycle import ACTIVE, INACTIVE, Lifecycle

N_THRUSTERS = ThrusterStatus.FIELDS[1][2]  # 8
UINT16_MAX = 65535
MODES = ("actuator_control", "rc_override")
_HELLO_S = 0.1  # [s] heartbeat period on wall time until the board has been heard (see _heartbeat)

_BAD_DATA_REASONS = (
    ("invalid MAVLink CRC", "crc"),
    ("invalid MAVLink message length", "length"),
    ("invalid incompat_flags", "incompat_flags"),
    ("signature", "signature"),
)


# --- configuration ----------------------------------------------------------------------------
@dataclass(frozen=True)
class MavlinkIoConfig:
    """Validated ``[bus.mavlink]`` settings."""

    url: str = "udpout:127.0.0.1:14660"  # link to the board (udpout / udpin / serial)
    mode: str = "actuator_control"  # "actuator_control" or "rc_override"
    system_id: int = 1  # [-] our MAVLink system id (255 = GCS id ArduPilot takes overrides from)
    component_id: int = 191  # [-] our component id (MAV_COMP_ID_ONBOARD_COMPUTER)
    target_system: int = 1  # [-] the board's system id
    target_component: int = 1  # [-] the board's component id
    channels: tuple = tuple(range(1, N_THRUSTERS + 1))  # [-] output channel (1-based) of thruster i
    group_mlx: int = 0  # [-] actuator control group of SET_ACTUATOR_CONTROL_TARGET
    feedback_timeout_s: float = 0.5  # [s] outputs unhealthy when SERVO_OUTPUT_RAW is older
    thruster_status_period_s: float = 0.1  # [s] ThrusterStatus period (and on every health change)
    heartbeat_period_s: float = 1.0  # [s] our HEARTBEAT period
    max_bytes_per_read: int = 1 << 16  # [bytes] taken from the link per read() at most
    serial_baud: int = 921_600  # [bit/s] serial links without a baud rate in the url

    @classmethod
    def from_table(cls, bus: dict, label: str = "bus config") -> "MavlinkIoConfig":
        """Build from a ``[bus]`` table (reads its ``mavlink`` sub-table)."""
        m = Section(bus, "bus", label).section("mavlink")
        known = {f.name for f in fields(cls)}
        m.check_keys(known)

        def integer(key: str, default: int, lo: int, hi: int) -> int:
            v = m.number(key, float(default), lo=lo, hi=hi)
            if v != int(v):
                raise ConfigError(f"{label}: bus.mavlink.{key}: expected an integer, got {v}")
            return int(v)

        mode = m.string("mode", "actuator_control")
        if mode not in MODES:
            raise ConfigError(f"{label}: bus.mavlink.mode: {mode!r} is not one of {', '.join(MODES)}")
        channels = m.array("channels", (N_THRUSTERS,), default=list(range(1, N_THRUSTERS + 1)))
        hi = 8 if mode == "actuator_control" else 18
        if np.any(channels != np.round(channels)) or np.any(channels < 1) or np.any(channels > hi) \
                or len(set(channels.tolist())) != N_THRUSTERS:
            raise ConfigError(f"{label}: bus.mavlink.channels must be {N_THRUSTERS} distinct integers 1..{hi} "
                              f"for mode {mode!r}, got {channels.tolist()}")
        url = m.string("url")
        parse_url(url, label)
        return cls(
            url=url, mode=mode,
            system_id=integer("system_id", 1, 1, 255), component_id=integer("component_id", 191, 0, 255),
            target_system=integer("target_system", 1, 1, 255), target_component=integer("target_component", 1, 0, 255),
            channels=tuple(int(c) for c in channels), group_mlx=integer("group_mlx", 0, 0, 255),
            feedback_timeout_s=m.number("feedback_timeout_s", 0.5, lo=0.0, strict_lo=True),
            thruster_status_period_s=m.number("thruster_status_period_s", 0.1, lo=0.0, strict_lo=True),
            heartbeat_period_s=m.number("heartbeat_period_s", 1.0, lo=0.0, strict_lo=True),
            max_bytes_per_read=integer("max_bytes_per_read", 1 << 16, 280, 1 << 24),
            serial_baud=integer("serial_baud", 921_600, 1200, 12_000_000),
        )


def parse_url(url: str, label: str = "bus config") -> tuple[str, str, int]:
    """``udpin:HOST:PORT`` / ``udpout:HOST:PORT`` / ``serial:DEVICE[:BAUD]`` → (kind, host or device, port or baud).

    Broadcast and multicast hosts are refused, as on the operator link
    (:func:`drivers.mavlink.link_transport.refuse_broadcast`).
    """
    kind, _, rest = url.partition(":")
    if kind in ("udpin", "udpout"):
        host, _, port = rest.rpartition(":")
        if host and port.isdigit() and 0 < int(port) < 65536:
            refuse_broadcast(host, f"{label}: bus.mavlink.url {url!r}")
            return kind, host, int(port)
    elif kind == "serial" and rest:
        device, _, baud = rest.rpartition(":")
        if device and baud.isdigit():
            return kind, device, int(baud)
        return kind, rest, 0
    raise ConfigError(f"{label}: bus.mavlink.url: {url!r} is not udpin:HOST:PORT, udpout:HOST:PORT or serial:DEVICE[:BAUD]")


# --- links ------------------------------------------------------------------------------------
class _UdpLink:
    """A non-blocking UDP socket; ``udpin`` binds and answers the last sender, ``udpout`` sends to a fixed peer."""

    datagrams = True

    def __init__(self, kind: str, host: str, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.answer_last = kind == "udpin"
        if self.answer_last:
            self.sock.bind((host, port))
            self.peer = None
        else:
            self.peer = (host, port)

    def receive(self, max_bytes: int) -> list[bytes]:
        out, total = [], 0
        while total < max_bytes:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:  # ICMP port unreachable from an earlier send: nobody listens yet
                continue
            out.append(data)
            total += len(data)
            if self.answer_last:
                self.peer = addr
        return out

    def write(self, data: bytes) -> bool:
        if self.peer is None:
            return False
        try:
            self.sock.sendto(data, self.peer)
        except (BlockingIOError, ConnectionRefusedError):
            return False
        return True

    def fileno(self) -> int:
        return self.sock.fileno()

    def close(self) -> None:
        self.sock.close()


class _SerialLink:
    """pyserial with zero read and write timeouts: a byte stream."""

    datagrams = False

    def __init__(self, device: str, baud: int):
        import serial

        self.port = serial.Serial(device, baud, timeout=0, write_timeout=0)
        self._timeout_error = serial.SerialTimeoutException

    def receive(self, max_bytes: int) -> list[bytes]:
        n = min(self.port.in_waiting, max_bytes)
        return [self.port.read(n)] if n else []

    def write(self, data: bytes) -> bool:
        try:
            return self.port.write(data) == len(data)
        except self._timeout_error:
            return False

    def fileno(self) -> int:
        return self.port.fileno()

    def close(self) -> None:
        self.port.close()


def open_link(url: str, serial_baud: int = 921_600):
    """Open the link a url names (see :func:`parse_url`)."""
    kind, where, num = parse_url(url)
    if kind in ("udpin", "udpout"):
        return _UdpLink(kind, where, num)
    return _SerialLink(where, num or serial_baud)


# --- framing ----------------------------------------------------------------------------------
class MavlinkFramer:
    """Cuts MAVLink 1 and 2 packets out of bytes, resynchronizing one byte after any bad candidate.

    pymavlink's own parser, on a bad CRC, discards the whole candidate (up to 280 bytes), and with it
    any good packets inside; on a noisy serial line that loses packets after every false start
    marker. This framer only skips the false marker byte and rescans, so a good packet is found
    whatever garbage precedes it. Packets are checked by pymavlink's ``decode`` (length, CRC with
    CRC_EXTRA, signature); an id it does not know cannot be checked and is treated as garbage too.

    Parameters
    ----------
    mav : pymavlink MAVLink
        Decoder (its dialect and signing state).
    drops : DropCounter
        Where rejected bytes are counted (``bad_prefix`` once per run of garbage bytes, ``crc``,
        ``length``, ``incompat_flags``, ``signature``, ``bad_packet``, ``unknown_msg``).
    max_buffer : int
        [bytes] incomplete input beyond this is discarded (``overflow``).
    """

    def __init__(self, mav: "mavlink.MAVLink", drops: DropCounter, max_buffer: int = 1 << 16):
        self.mav = mav
        self.drops = drops
        self.max_buffer = max_buffer
        self.buf = bytearray()

    def feed(self, data: bytes) -> list:
        """Append ``data``; return every packet now complete and valid."""
        buf = self.buf
        buf += data
        out = []
        garbage = False
        while buf:
            if buf[0] not in (_V1, _V2):
                i = _next_marker(buf)
                del buf[: i if i >= 0 else len(buf)]
                garbage = True
                continue
            v2 = buf[0] == _V2
            head = 10 if v2 else 6
            if len(buf) < 3:
                break
            total = head + buf[1] + 2 + (13 if v2 and buf[2] & 1 else 0)
            if v2 and buf[2] & ~1:
                self.drops.drop("incompat_flags")
                del buf[:1]
                continue
            if len(buf) < total:
                break
            try:
                msg = self.mav.decode(bytearray(buf[:total]))
            except (mavlink.MAVError, struct.error, ValueError, IndexError, TypeError) as exc:
                text = str(getattr(exc, "message", exc))
                self.drops.drop(next((r for key, r in _BAD_DATA_REASONS if key in text), "bad_packet"))
                del buf[:1]
                continue
            if isinstance(msg, mavlink.MAVLink_unknown):
                self.drops.drop("unknown_msg")
                del buf[:1]
                continue
            del buf[:total]
            out.append(msg)
        if garbage:
            self.drops.drop("bad_prefix")
        if len(buf) > self.max_buffer:
            self.drops.drop("overflow")
            buf.clear()
        return out

    def reset(self) -> bool:
        """Forget incomplete input (end of a datagram); True if there was some."""
        had = bool(self.buf)
        self.buf.clear()
        return had


_V1 = mavlink.PROTOCOL_MARKER_V1
_V2 = mavlink.PROTOCOL_MARKER_V2


def _next_marker(buf: bytearray) -> int:
    a, b = buf.find(_V1), buf.find(_V2)
    return b if a < 0 else a if b < 0 else min(a, b)


# --- feedback ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class ServoFeedback:
    """The board's output report (``SERVO_OUTPUT_RAW``) in thruster order."""

    t: float = -math.inf  # [s] receive time
    pwm: np.ndarray = field(default_factory=lambda: np.zeros(N_THRUSTERS))  # [µs] 0 = output disabled
    time_usec: int = 0  # [µs] the board's time stamp (its own time base, wraps at 2**32)

    @property
    def normalized(self) -> np.ndarray:
        """Output −1..1 per thruster (a disabled output reads as neutral)."""
        return np.where(self.pwm > 0, pwm_to_normalized(self.pwm), 0.0)


# --- the driver -------------------------------------------------------------------------------
class MavlinkThrusterIO(Lifecycle):
    """Thruster commands to, and output feedback from, a MAVLink I/O board.

    Parameters
    ----------
    config : MavlinkIoConfig
        Link, command form, ids and channel map.
    link : object, optional
        An open link (``receive(max_bytes) -> list[bytes]``, ``write(bytes) -> bool``, ``close()``,
        ``datagrams``) to use instead of opening ``config.url`` (tests).
    """

    def __init__(self, config: MavlinkIoConfig, *, link=None):
        self.config = config
        self.drops = DropCounter()
        self.feedback = ServoFeedback()
        self.board_heartbeat_t = -math.inf
        self.packets_rx = 0
        self.commands_sent = 0
        self.last_command = np.zeros(N_THRUSTERS)  # normalized values of the last command sent
        self._link = link
        self._own_link = link is None
        self._tx = mavlink.MAVLink(_Sender(self), srcSystem=config.system_id, srcComponent=config.component_id)
        self._framer = MavlinkFramer(mavlink.MAVLink(None), self.drops)
        self._seq = 0
        self._syncs = 0  # SYSTEM_TIME messages taken
        self._t_seen = 0.0
        self._t_heartbeat = -math.inf
        self._t_hello = -math.inf  # [s] monotonic time of the last heartbeat sent before the board was heard
        self._t_status = -math.inf
        self._last_mask = -1
        self._pending: list[Payload] = []
        self._channel_index = np.array(config.channels, dtype=int) - 1

    @classmethod
    def from_config(cls, bus_table: dict, label: str = "bus config") -> "MavlinkThrusterIO":
        """Build from a ``[bus]`` table with a ``mavlink`` sub-table."""
        return cls(MavlinkIoConfig.from_table(bus_table, label))

    # --- lifecycle ------------------------------------------------------------------------------
    def on_configure(self) -> None:
        """Open the link.

        Raises
        ------
        BusUnavailable
            The socket cannot be bound or the serial device opened; the message names it.
        """
        if self._link is None:
            try:
                self._link = open_link(self.config.url, self.config.serial_baud)
            except (OSError, ValueError, ImportError) as exc:
                raise BusUnavailable(f"cannot open MAVLink link {self.config.url!r}: {exc}") from exc

    def on_activate(self) -> None:
        """Start commanding: from now on :meth:`write` transmits."""

    def on_deactivate(self, t: float | None = None) -> None:
        """Send one neutral command and stop commanding."""
        self._send_command(self._t_seen if t is None else t, np.zeros(N_THRUSTERS))

    def on_shutdown(self) -> None:
        """Close the link; the driver cannot be used afterwards."""
        if self._link is not None and self._own_link:
            self._link.close()
        self._link = None

    # --- loop interface -------------------------------------------------------------------------
    def read(self, t: float) -> list[Payload]:
        """Parse what the board sent since the last call; returns ThrusterStatus payloads when due."""
        if self.state not in (INACTIVE, ACTIVE):
            return []
        self._t_seen = t
        try:
            chunks = self._link.receive(self.config.max_bytes_per_read)
        except OSError:
            self.drops.drop("rx_error")
            chunks = []
        for chunk in chunks:
            self.ingest_bytes(t, chunk)
        self._heartbeat(t)
        self._thruster_status(t)
        out, self._pending = self._pending, []
        return out

    def write(self, t: float, cmd: ThrusterCommand) -> None:
        """Send this tick's command (only while active); disarmed or invalid sends neutral."""
        if self.state != ACTIVE:
            return
        self._t_seen = t
        values = np.zeros(N_THRUSTERS)
        if cmd.armed:
            x = np.asarray(cmd.normalized, dtype=float)
            if x.shape != (N_THRUSTERS,) or not np.all(np.isfinite(x)):
                self.drops.drop("bad_command")
            else:
                values = np.clip(x, -1.0, 1.0)
        self._send_command(t, values)
        self._heartbeat(t)

    @property
    def local_address(self) -> tuple[str, int] | None:
        """(host, port) the UDP socket is bound to (udpout: known after the first send); None otherwise."""
        sock = getattr(self._link, "sock", None)
        return sock.getsockname() if sock is not None else None

    def fileno(self) -> int | None:
        """File descriptor that becomes readable when the board sends (None before configure)."""
        return self._link.fileno() if self._link is not None else None

    def health_mask(self, t: float) -> int:
        """Bit i set = thruster i's output reported enabled within the feedback timeout."""
        fb = self.feedback
        if t - fb.t > self.config.feedback_timeout_s:
            return 0
        return sum(1 << i for i in range(N_THRUSTERS) if fb.pwm[i] > 0)

    # --- byte handler ---------------------------------------------------------------------------
    def ingest_bytes(self, t: float, data: bytes) -> None:
        """Parse one datagram (UDP) or stream chunk (serial). Never raises."""
        for msg in self._framer.feed(data):
            self._on_message(t, msg)
        datagrams = self._link.datagrams if self._link is not None else True
        if datagrams and self._framer.reset():
            self.drops.drop("partial")  # a datagram never continues in the next one

    def _on_message(self, t: float, msg) -> None:
        if msg.get_msgbuf()[0] != mavlink.PROTOCOL_MARKER_V2:
            self.drops.drop("mavlink1")
            return
        c = self.config
        if msg.get_srcSystem() != c.target_system or msg.get_srcComponent() != c.target_component:
            self.drops.drop("foreign_source")
            return
        self.packets_rx += 1
        mid = msg.get_msgId()
        if mid == mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW:
            self._on_servo_output(t, msg)
        elif mid == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            self.board_heartbeat_t = t
        elif mid == mavlink.MAVLINK_MSG_ID_SYSTEM_TIME:
            self._syncs += 1
            self._pending.append(SimClock(seq=self._syncs - 1, t_sample=msg.time_unix_usec * 1e-6, t_publish=t))

    def _on_servo_output(self, t: float, msg) -> None:
        port = int(msg.port)
        pwm = self.feedback.pwm.copy()
        for i, ch in enumerate(self.config.channels):
            k = ch - 8 * port  # legacy boards report outputs 9..16 as port 1, fields servo1..8
            if 1 <= k <= 16:
                pwm[i] = float(getattr(msg, f"servo{k}_raw"))
        self.feedback = ServoFeedback(t=t, pwm=pwm, time_usec=int(msg.time_usec))

    # --- transmit -------------------------------------------------------------------------------
    def _write_bytes(self, data: bytes) -> None:
        link = self._link
        if link is None:
            self.drops.drop("tx_error")
            return
        try:
            ok = link.write(data)
        except OSError:
            ok = False
        if not ok:
            self.drops.drop("no_peer" if getattr(link, "peer", True) is None else "tx_error")

    def _send_command(self, t: float, values: np.ndarray) -> None:
        c = self.config
        if c.mode == "actuator_control":
            controls = [0.0] * 8
            for i, ch in enumerate(self._channel_index):
                controls[ch] = float(values[i])
            self._tx.set_actuator_control_target_send(max(0, int(t * 1e6)), c.group_mlx, c.target_system,
                                                      c.target_component, controls)
        else:
            chans = [UINT16_MAX] * 8 + [0] * 10  # 1..8: UINT16_MAX = ignore; 9..18: 0 = ignore
            pwm = normalized_to_pwm(values)
            for i, ch in enumerate(self._channel_index):
                chans[ch] = int(round(float(pwm[i])))
            self._tx.rc_channels_override_send(c.target_system, c.target_component, *chans)
        self.commands_sent += 1
        self.last_command = np.asarray(values, dtype=float).copy()

    def _heartbeat(self, t: float) -> None:
        due = t - self._t_heartbeat >= self.config.heartbeat_period_s - 1e-9
        # until the board has been heard, also every _HELLO_S of wall time: the first heartbeat can
        # be lost when the board was not listening yet, and on simulated time (lockstep) t does not
        # move until the board speaks, so the t-based period alone would never send another
        hello = self.packets_rx == 0 and time.monotonic() - self._t_hello >= _HELLO_S
        if not (due or hello):
            return
        self._t_heartbeat = t
        self._t_hello = time.monotonic()
        state = mavlink.MAV_STATE_ACTIVE if self.state == ACTIVE else mavlink.MAV_STATE_STANDBY
        self._tx.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, state)

    def _thruster_status(self, t: float) -> None:
        mask = self.health_mask(t)
        if mask == self._last_mask and t - self._t_status < self.config.thruster_status_period_s - 1e-9:
            return
        self._last_mask, self._t_status = mask, t
        self._pending.append(ThrusterStatus(seq=self._seq, t_sample=t, t_publish=t, healthy_mask=mask))
        self._seq += 1


class _Sender:
    """The file object pymavlink's sender writes packets to: the driver's link, failures counted."""

    def __init__(self, driver: MavlinkThrusterIO):
        self._driver = driver

    def write(self, data: bytes) -> None:
        self._driver._write_bytes(data)
