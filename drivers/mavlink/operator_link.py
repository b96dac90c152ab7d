"""MAVLink 2 operator link, shaped like ArduSub so QGroundControl and MAVProxy work unchanged.

The link turns ground-station traffic into the contract payloads (:class:`~rov_hil.contract.messages.OperatorInput`, ``OperatorRequest``,
``Setpoint``) and the control side's ``Estimate`` / ``ControlStatus`` / ``ThrusterCommand`` into
telemetry. It never blocks and never reads a clock for control: the loop passes ``t`` in.

Per tick the loop calls::

    poll = link.poll(t)                   # inputs, requests, setpoint, GCS heartbeat time, parameter sets
    decision = modes.update(...)          # mode logic (rov_hil.supervisor), control, allocation
    link.acknowledge(t, decision.request_results)
    link.send_telemetry(t, estimate, status, command, decision.events)

Vehicle side, as ArduSub presents itself:

- HEARTBEAT: ``MAV_TYPE_SUBMARINE``, ``MAV_AUTOPILOT_ARDUPILOTMEGA``, base_mode with
  ``CUSTOM_MODE_ENABLED`` and ``SAFETY_ARMED`` when armed, custom_mode = ArduSub mode number.
- Operator input: ``MANUAL_CONTROL`` (x, y, r ±1000; z 0..1000 with 500 neutral, 1000 = up;
  INT16_MAX = axis unused → neutral) and ``RC_CHANNELS_OVERRIDE`` with ArduSub's channel map
  (1 pitch, 2 roll, 3 throttle, 4 yaw, 5 forward, 6 lateral; 1100..1900 µs, 1500 neutral;
  UINT16_MAX = ignore, keep the previous value; 0 = released, back to neutral). The contract's
  axes are x forward, y right, z *down*, r yaw right, each −1..1, so throttle up is z < 0.
  Channels 1 and 2 (pitch, roll) have no axis in the contract and are not used.
- Requests: ``SET_MODE``, ``MAV_CMD_DO_SET_MODE`` and ``MAV_CMD_COMPONENT_ARM_DISARM`` (COMMAND_LONG
  or COMMAND_INT) become ``OperatorRequest``; the mode logic decides on the next tick and the loop
  hands its verdicts back with :meth:`OperatorLink.acknowledge`, which sends ``COMMAND_ACK``
  accepted or denied (the reason reaches the GCS as a STATUSTEXT from the tick's events). A request
  nobody answers within ``ack_timeout_s`` is acknowledged ``MAV_RESULT_FAILED``; one beyond 16
  waiting is ``MAV_RESULT_TEMPORARILY_REJECTED``. Malformed requests are denied at once; every other
  command is answered ``MAV_RESULT_UNSUPPORTED``.
- ``SET_POSITION_TARGET_LOCAL_NED`` (MAV_FRAME_LOCAL_NED) → ``Setpoint``.
- Parameter protocol (PARAM_REQUEST_LIST / _READ / PARAM_SET → PARAM_VALUE; codes and counts
  INT32 with the value cast, as ArduPilot, the rest REAL32) over a table the control side provides,
  plus the link's own read-only SYSID_THISMAV and SYSID_MYGCS; out-of-range or rejected values keep the old value, which is
  sent back, and a STATUSTEXT says why (:func:`rov_hil.contract.parameters.set_parameter`); so do
  names read-only by the operator policy (the failsafe ``FS_*`` ones while signing is off,
  :class:`~drivers.mavlink.operator_policy.ParameterPolicy`), which never reach the table. With
  ``remote_parameters`` the table lives in another process: a PARAM_SET leaves with the poll as a
  ``ParamSet`` and PARAM_VALUE goes out when :meth:`OperatorLink.parameter_answers` hands back the
  owner's ``ParamValue`` (or, after ``ack_timeout_s``, with the old value and a STATUSTEXT).
- Telemetry: one stream per message (:mod:`drivers.mavlink.telemetry_streams`: ATTITUDE(_QUATERNION),
  LOCAL_POSITION_NED, GLOBAL_POSITION_INT, HOME_POSITION, GPS_GLOBAL_ORIGIN, VFR_HUD,
  SCALED_PRESSURE2, SYS_STATUS, BATTERY_STATUS, EXTENDED_SYS_STATE, SYSTEM_TIME, SERVO_OUTPUT_RAW,
  NAMED_VALUE_FLOAT rho0..2 and s_norm), rates set by MAV_CMD_SET_MESSAGE_INTERVAL, one message
  by MAV_CMD_REQUEST_MESSAGE, AUTOPILOT_VERSION on request, STATUSTEXT for events, and a HEARTBEAT
  as soon as the status shows an accepted arming, disarming or mode change.
- ``tlog_path``: the traffic both ways in a ``.tlog`` (:mod:`drivers.mavlink.tlog`).

Security: with a signing key every packet must carry a valid MAVLink 2 signature (unsigned, badly
signed and replayed packets are dropped and counted; outgoing packets are signed). Only packets
from the allow-listed GCS system ids are acted on; anything else neither commands nor counts as a
GCS heartbeat, and on a ``udpin`` link only addresses that sent an accepted packet receive
telemetry. ``SETUP_SIGNING`` is refused: the key is installed on the vehicle from its key file.
Malformed input is counted in :attr:`OperatorLink.drops` by reason, never raised.

Refusals are visible and bounded: every refusal (COMMAND_ACK that is not ACCEPTED, PARAM_VALUE of a
refused set, the STATUSTEXT with its reason) passes one :class:`~drivers.mavlink.operator_policy.RefusalLimiter`.
A packet from a system id not on the allow-list (COMMAND_ACK DENIED for a command; a HEARTBEAT and
STATUSTEXT saying why for anything), and a signed packet whose timestamp is behind (a ground
station whose clock is late), are answered to the sender's address only, at most once per second
per address (and command); unsigned or badly signed packets get nothing. The allow-list defaults
to 255 (QGroundControl, MAVProxy) and 245 (MAVSDK); signing is what protects the vehicle.
"""

from __future__ import annotations

import functools
import hashlib
import math
import struct
import time
from collections import Counter, deque
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Hashable, NamedTuple, Protocol, Sequence, cast

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drivers.failures import DropCounter
from drivers.mavlink import telemetry_streams as tx
from drivers.mavlink.link_transport import Datagrams, PacketWriter, TcpStream, parse_url
from drivers.mavlink.signing import SecureMAVLink
from drivers.mavlink.operator_policy import ParameterPolicy, RefusalLimiter, check_read_only_names
from drivers.mavlink.telemetry_streams import Origin, StreamSchedule, default_periods, message_id
from drivers.mavlink.tlog import Tlog
from rov_hil.config import Section, find_config, parse_toml
from rov_hil.contract.messages import (ControlStatus, Estimate, OperatorInput, OperatorRequest, ParamSet, ParamValue,
                                       Setpoint, ThrusterCommand, events_warn)
from rov_hil.contract.parameters import TunableParameter, check_table, f32, set_parameter
from rov_hil.errors import ConfigError

#: ArduSub custom_mode numbers (the names QGroundControl and MAVProxy show for MAV_TYPE_SUBMARINE)
ARDUSUB_MODES = {"STABILIZE": 0, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "SURFACE": 9, "POSHOLD": 16, "MANUAL": 19}
#: MAV_CMD_COMPONENT_ARM_DISARM param2 magic that forces arm/disarm past the checks (ArduPilot)
FORCE_MAGIC = 21196
_SIGNING_EPOCH = 1420070400  # 2015-01-01T00:00:00Z, the MAVLink 2 signing epoch [s]
_MAX_PENDING = 16  # requests awaiting the control loop's verdict; more are TEMPORARILY_REJECTED
_PWM_NEUTRAL, _PWM_SPAN = tx.PWM_NEUTRAL, tx.PWM_SPAN  # [µs] RC_CHANNELS_OVERRIDE, as SERVO_OUTPUT_RAW
_LINK_PARAMETERS = frozenset({"SYSID_THISMAV", "SYSID_MYGCS"})  # the link's own table entries, read-only


# --- settings -------------------------------------------------------------------------------
@dataclass(frozen=True)
class LinkSettings:
    """The ``[operator]`` table (see ``config/operator/default.toml`` for units and meaning)."""

    url: str = "udpin:127.0.0.1:14550"
    sysid: int = 1
    compid: int = 1
    gcs_sysids: frozenset = frozenset({255, 245})  # QGroundControl / MAVProxy, MAVSDK
    signing_key: bytes | None = None
    signing_link_id: int = 0
    heartbeat_rate_hz: float = 1.0
    telemetry_rate_hz: float = 10.0
    sys_status_rate_hz: float = 2.0
    param_burst: int = 20
    max_datagrams_per_poll: int = 200
    statustext_queue: int = 32
    ack_timeout_s: float = 1.0
    failsafe_parameters_read_only: str | bool = "auto"  # "auto": read-only while signing is off
    read_only_parameters: tuple = ()  # names, or prefixes ending in "*"
    refusal_rate_hz: float = 10.0
    refusal_burst: int = 20
    origin: Origin = Origin()  # HOME_POSITION / GPS_GLOBAL_ORIGIN: the geodetic point of NED (0, 0, 0)
    water_density_kg_m3: float = 1025.0  # SCALED_PRESSURE2 from the depth
    uid: int = 0  # AUTOPILOT_VERSION.uid; 0: derived from sysid and compid

    def __post_init__(self):
        if not 1 <= self.sysid <= 255 or not 0 <= self.compid <= 255:
            raise ConfigError(f"operator.sysid/compid out of range: {self.sysid}/{self.compid}")
        if not self.gcs_sysids or not all(isinstance(i, int) and 1 <= i <= 255 for i in self.gcs_sysids):
            raise ConfigError(f"operator.gcs_sysids must be system ids in 1..255, got {sorted(self.gcs_sysids)!r}")
        if self.sysid in self.gcs_sysids:
            raise ConfigError(f"operator.gcs_sysids must not contain the vehicle's own sysid {self.sysid}")
        if self.signing_key is not None and len(self.signing_key) != 32:
            raise ConfigError(f"operator signing key must be 32 bytes, got {len(self.signing_key)}")
        if not 0 <= self.signing_link_id <= 255:
            raise ConfigError(f"operator.signing_link_id must be in 0..255, got {self.signing_link_id}")
        for name in ("heartbeat_rate_hz", "telemetry_rate_hz", "sys_status_rate_hz"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0 < v <= 1000):
                raise ConfigError(f"operator.{name} must be in (0, 1000] Hz, got {v!r}")
        ro = self.failsafe_parameters_read_only
        if not (isinstance(ro, bool) or ro == "auto"):
            raise ConfigError(f'operator.failsafe_parameters_read_only must be "auto", true or false, got {ro!r}')
        object.__setattr__(self, "read_only_parameters", check_read_only_names(self.read_only_parameters))
        if not (math.isfinite(self.refusal_rate_hz) and 0 < self.refusal_rate_hz <= 1000):
            raise ConfigError(f"operator.refusal_rate_hz must be in (0, 1000] Hz, got {self.refusal_rate_hz!r}")
        if not (math.isfinite(self.ack_timeout_s) and self.ack_timeout_s > 0):
            raise ConfigError(f"operator.ack_timeout_s must be > 0, got {self.ack_timeout_s!r}")
        for name in ("param_burst", "max_datagrams_per_poll", "statustext_queue", "refusal_burst"):
            if getattr(self, name) < 1:
                raise ConfigError(f"operator.{name} must be ≥ 1, got {getattr(self, name)!r}")
        if not (math.isfinite(self.water_density_kg_m3) and 900.0 <= self.water_density_kg_m3 <= 1100.0):
            raise ConfigError(f"operator.water_density_kg_m3 must be in [900, 1100], got {self.water_density_kg_m3!r}")
        if not 0 <= self.uid < 2 ** 64:
            raise ConfigError(f"operator.uid must be in 0..2^64-1, got {self.uid!r}")
        parse_url(self.url)

    @property
    def vehicle_uid(self) -> int:
        """AUTOPILOT_VERSION.uid: ``uid``, or (0) a stable one from the vehicle's system and component ids."""
        if self.uid:
            return self.uid
        return int.from_bytes(hashlib.sha256(f"rov_hil:{self.sysid}:{self.compid}".encode()).digest()[:8], "big") or 1

    @property
    def parameter_policy(self) -> ParameterPolicy:
        """The PARAM_SET names refused over the link (``auto``: the failsafe ones while signing is off)."""
        ro = self.failsafe_parameters_read_only
        signing = self.signing_key is not None
        return ParameterPolicy(self.read_only_parameters, (not signing) if ro == "auto" else bool(ro), signing)


_OPERATOR_KEYS = frozenset({
    "url", "sysid", "compid", "gcs_sysids", "signing_passphrase_file", "signing_link_id", "heartbeat_rate_hz",
    "telemetry_rate_hz", "sys_status_rate_hz", "param_burst", "max_datagrams_per_poll", "statustext_queue",
    "ack_timeout_s", "failsafe_parameters_read_only", "read_only_parameters", "refusal_rate_hz", "refusal_burst",
    "origin_lat_deg", "origin_lon_deg", "origin_alt_m", "water_density_kg_m3", "uid"})


def key_from_passphrase(passphrase: str) -> bytes:
    """32-byte signing key = SHA-256 of the passphrase (MAVProxy ``signing key``/``setup``)."""
    return hashlib.sha256(passphrase.encode("ascii")).digest()


def load_link_settings(name_or_path: str | Path = "default", url: str | None = None) -> LinkSettings:
    """Read ``[operator]`` of ``config/operator/<name>.toml`` (or a file), ``url`` overriding it.

    A non-empty ``signing_passphrase_file`` is read here; a missing or empty file is an error
    (a configured but absent key must not silently turn signing off).
    """
    label, text = find_config(name_or_path, "operator")
    op = Section(parse_toml(label, text), "", label).section("operator")
    op.check_keys(_OPERATOR_KEYS)
    d = LinkSettings()
    key = None
    kfile = str(op.file("signing_passphrase_file")) if op.string("signing_passphrase_file", "") else ""
    if kfile:
        p = Path(kfile)
        try:
            phrase = p.read_text().strip()
        except OSError as exc:
            raise ConfigError(f"{label}: operator.signing_passphrase_file {kfile!r}: {exc.strerror}") from None
        if not phrase:
            raise ConfigError(f"{label}: operator.signing_passphrase_file {kfile!r} is empty")
        key = key_from_passphrase(phrase)
    ids = op.raw("gcs_sysids", sorted(d.gcs_sysids))
    if not isinstance(ids, list) or not all(isinstance(i, int) and not isinstance(i, bool) for i in ids):
        raise ConfigError(f"{label}: operator.gcs_sysids must be a list of integers, got {ids!r}")

    def num(k: str, default, integer: bool = False):
        if not op.has(k):
            return default
        v = op.number(k, default)
        if integer:
            if v != int(v):
                raise ConfigError(f"{label}: operator.{k} must be an integer, got {v}")
            return int(v)
        return v

    try:
        return LinkSettings(
            url=url if url is not None else (op.string("url") if op.has("url") else d.url),
            sysid=num("sysid", d.sysid, True), compid=num("compid", d.compid, True),
            gcs_sysids=frozenset(ids), signing_key=key,
            signing_link_id=num("signing_link_id", d.signing_link_id, True),
            heartbeat_rate_hz=num("heartbeat_rate_hz", d.heartbeat_rate_hz),
            telemetry_rate_hz=num("telemetry_rate_hz", d.telemetry_rate_hz),
            sys_status_rate_hz=num("sys_status_rate_hz", d.sys_status_rate_hz),
            param_burst=num("param_burst", d.param_burst, True),
            max_datagrams_per_poll=num("max_datagrams_per_poll", d.max_datagrams_per_poll, True),
            statustext_queue=num("statustext_queue", d.statustext_queue, True),
            ack_timeout_s=num("ack_timeout_s", d.ack_timeout_s),
            failsafe_parameters_read_only=op.raw("failsafe_parameters_read_only", d.failsafe_parameters_read_only),
            read_only_parameters=op.raw("read_only_parameters", list(d.read_only_parameters)),
            refusal_rate_hz=num("refusal_rate_hz", d.refusal_rate_hz),
            refusal_burst=num("refusal_burst", d.refusal_burst, True),
            origin=Origin(num("origin_lat_deg", d.origin.lat_deg), num("origin_lon_deg", d.origin.lon_deg),
                          num("origin_alt_m", d.origin.alt_m)),
            water_density_kg_m3=num("water_density_kg_m3", d.water_density_kg_m3),
            uid=num("uid", d.uid, True),
        )
    except ConfigError as exc:
        raise ConfigError(f"{label}: {exc}") from None


# --- the parameter table --------------------------------------------------------------------
class ParameterLike(Protocol):
    """What the control side provides per parameter (``rov_hil.contract.parameters.TunableParameter``,
    or a ``ParamValue`` of a remote table)."""

    name: str
    value: float
    min: float
    max: float


class PollResult(NamedTuple):
    """What :meth:`OperatorLink.poll` returns (unpacks as a 4-tuple)."""

    inputs: list  # list[OperatorInput], oldest first
    requests: list  # list[OperatorRequest], oldest first; answer with OperatorLink.acknowledge
    setpoint: Setpoint | None  # newest external setpoint of this poll
    gcs_heartbeat_t: float | None  # [s] poll time of the newest allow-listed GCS heartbeat, None: never
    param_sets: list = []  # list[ParamSet] for the table's owner (remote_parameters only)


# --- the link -------------------------------------------------------------------------------
class OperatorLink:
    """Non-blocking MAVLink 2 operator link (one GCS connection string).

    Parameters
    ----------
    settings : LinkSettings
    parameters : sequence of ParameterLike
        The live parameter table (gains, failsafe settings). Local (the default): a PARAM_SET is
        decided here by :func:`~rov_hil.contract.parameters.set_parameter`, which calls the
        entry's ``apply``. Remote: see ``remote_parameters``.
    remote_parameters : bool
        The table belongs to another process (the control node): PARAM_SET requests leave in
        :attr:`PollResult.param_sets`, answers come back through :meth:`parameter_answers`, and
        :meth:`set_parameters` replaces the table when the owner's arrives.
    wall_clock : callable() -> float
        [s] Unix time, used only for MAVLink 2 signing timestamps and SYSTEM_TIME (protocol requirements).
    software_version : str
        The vehicle software's version ("0.1.0"), reported in AUTOPILOT_VERSION (empty: 0, unknown).
    tlog_path : str or Path, optional
        Log the link's traffic both ways there while it is open (:class:`~drivers.mavlink.tlog.Tlog`).
    """

    def __init__(self, settings: LinkSettings | None = None, parameters: Sequence[ParameterLike] = (),
                 wall_clock: Callable[[], float] = time.time, remote_parameters: bool = False,
                 software_version: str = "", tlog_path: str | Path | None = None):
        self.settings = settings or LinkSettings()
        self.software_version = str(software_version)
        self.tlog_path = Path(tlog_path) if tlog_path else None
        self.tlog: Tlog | None = None
        self._pending: dict[tuple[int, int], tuple] = {}  # (source, seq) -> (command, sysid, compid, what, t)
        self._wall = wall_clock
        self.remote_parameters = bool(remote_parameters)
        self._params: list = []
        self._param_index: dict[str, int] = {}
        self._param_queue: deque[int] = deque()
        self._param_sets: list[ParamSet] = []
        self._param_pending: dict[str, float] = {}  # name -> t of a PARAM_SET sent to the table's owner
        self._list_wanted = False  # PARAM_REQUEST_LIST while the remote table had not arrived
        self.set_parameters(parameters)
        self._writer = PacketWriter()
        s = self.settings
        #: which PARAM_SET names are refused (LinkSettings.parameter_policy)
        self.policy = s.parameter_policy
        #: the one limiter every refusal passes (operator_policy.RefusalLimiter)
        self.refusals = RefusalLimiter(s.refusal_rate_hz, s.refusal_burst)
        self.mav = SecureMAVLink(self._writer, srcSystem=s.sysid, srcComponent=s.compid)
        self.mav.robust_parsing = True
        if s.signing_key is not None:
            self.mav.signing.secret_key = s.signing_key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = s.signing_link_id
            self.mav.signing.allow_unsigned_callback = None
            self.mav.signing.timestamp = self._signing_now()
        self.transport: Datagrams | TcpStream | None = None
        #: dropped input by reason (the drivers' one failure policy, :class:`drivers.failures.DropCounter`)
        self.drops = DropCounter()
        #: traffic that was not dropped: datagrams, packets, accepted, ignored (no handler),
        #: unsupported_command, param_refused, param_read_only, poll_limit (a poll stopped at
        #: max_datagrams_per_poll), refused (refusals decided) and refusal_suppressed (of them not sent:
        #: the refusal limiter)
        self.stats: Counter = Counter()
        self._seq = 0
        self._gcs_hb_t: float | None = None
        self.gcs_heartbeat_source = 0  # system id of the newest allow-listed GCS heartbeat
        self._rc: dict[int, list[int]] = {}
        self._t0: float | None = None
        #: one stream per telemetry message (rates changed by MAV_CMD_SET_MESSAGE_INTERVAL)
        self.streams = StreamSchedule(default_periods(s))
        self._tx = self._senders()
        self._streamed = [n for n in self._tx if message_id(n) in self.streams]  # in sending order
        self._tx_names = {float(message_id(n)): n for n in self._tx}  # REQUEST_MESSAGE's param1 → name
        self._hb_expect: tuple[float, int, int] | None = None  # (t, kind, mode) of an accepted request whose HEARTBEAT goes out as it shows
        self._text: deque = deque()
        self._estimate: Estimate | None = None
        self._status: ControlStatus | None = None
        self._command: ThrusterCommand | None = None
        self._last_setpoint: Setpoint | None = None
        self._text_id = 0

    # --- lifecycle ---------------------------------------------------------------------------
    def open(self) -> "OperatorLink":
        """Open the transport (bind / connect). Idempotent."""
        if self.transport is None:
            kind, host, port = parse_url(self.settings.url)
            if kind in ("udpin", "udpout"):
                self.transport = Datagrams(kind, host, port)
            else:
                self.transport = TcpStream(kind, host, port, self.settings.sysid, self.settings.compid)
            self._writer.transport = self.transport
            if self.tlog_path is not None:
                try:
                    self.tlog = self._writer.tlog = Tlog(self.tlog_path, self._wall)
                except BaseException:
                    self.close()
                    raise
        return self

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()
            self.transport = None
            self._writer.transport = None
        if self.tlog is not None:
            self.tlog.close()
            self._writer.tlog = None

    def __enter__(self) -> "OperatorLink":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def local_address(self):
        """(host, port) the link is bound to (useful with port 0)."""
        return None if self.transport is None else self.transport.local_address

    def fileno(self) -> int | None:
        """File descriptor to wait on for input (UDP), or None: poll periodically (TCP)."""
        get = getattr(self.transport, "fileno", None)
        return None if get is None else get()

    # --- receive -----------------------------------------------------------------------------
    def poll(self, t: float) -> PollResult:
        """Read everything waiting (at most ``max_datagrams_per_poll``) and return what it means.

        Parameters
        ----------
        t : float
            [s] loop time; stamps the payloads (t_sample = t_publish = t) and heartbeat times.
        """
        self._clock(t)
        inputs: list[OperatorInput] = []
        requests: list[OperatorRequest] = []
        setpoints: list[Setpoint] = []
        self._param_sets = []
        if self.transport is None:
            return PollResult(inputs, requests, None, self._gcs_hb_t, [])
        for _ in range(self.settings.max_datagrams_per_poll):
            try:
                got = self.transport.recv()
            except OSError:
                self.drops.drop("recv_error")
                got = None
            if got is None:
                break
            data, addr = got
            if not data:
                continue
            self.stats["datagrams"] += 1
            if not self.transport.accepted_from(addr):
                self.drops.drop("foreign_address")
                continue
            for msg in self._parse(data):
                self._handle(t, msg, addr, inputs, requests, setpoints)
            behind, self.mav.behind = self.mav.behind, []
            if any(src in self.settings.gcs_sysids for src in behind):
                # authentic but late: a replay, or a ground station whose clock is behind. The signed
                # answer carries our timestamp, which a MAVLink 2 receiver adopts when it is newer
                self._refuse_sender(t, addr, text="Signing timestamp behind: check the GCS clock")
        else:
            self.stats["poll_limit"] += 1
        self._stream_params()
        self._expire(t)
        return PollResult(inputs, requests, setpoints[-1] if setpoints else None, self._gcs_hb_t, self._param_sets)

    def _parse(self, data: bytes) -> list:
        """Decode one chunk; count what is dropped. Datagrams never carry a packet over."""
        sig_before = (self.mav.bad_signatures, self.mav.replays, self.mav.stale)
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception:  # pymavlink raises odd things on hostile input; a driver never dies of it
            self.drops.drop("malformed")
            msgs = []
            self._reset_parser()
        out = []
        rejected_sig = 0
        for m in msgs:
            self.stats["packets"] += 1
            kind = m.get_type()
            if kind == "BAD_DATA":
                if "signature" in str(getattr(m, "reason", "")).lower():
                    rejected_sig += 1
                else:
                    self.drops.drop("malformed")
            elif kind == "UNKNOWN" or kind.startswith("UNKNOWN_"):
                self.drops.drop("unknown_msgid")
            else:
                out.append(m)
                if self.tlog is not None:
                    self.tlog.write(m.get_msgbuf(), sent=False, foreign=m.get_srcSystem() not in self.settings.gcs_sysids)
        bad = self.mav.bad_signatures - sig_before[0]
        replay = self.mav.replays - sig_before[1]
        behind = self.mav.stale - sig_before[2]
        unsigned = rejected_sig - bad - replay - behind
        for reason, n in (("bad_signature", bad), ("replayed", replay), ("timestamp_behind", behind),
                          ("unsigned", unsigned)):
            if n > 0:
                self.drops.drop(reason, n)
        if self.transport is not None and self.transport.datagram and self.mav.buf_len() > 0:
            self.drops.drop("truncated")
            self._reset_parser()
        return out

    def _reset_parser(self) -> None:
        self.mav.buf = bytearray()
        self.mav.buf_index = 0
        self.mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        self.mav.have_prefix_error = False

    def _for_us(self, target_system: int, target_component: int | None = None) -> bool:
        ok = target_system in (0, self.settings.sysid) and (
            target_component is None or target_component in (0, self.settings.compid))
        if not ok:
            self.drops.drop("not_for_us")
        return ok

    def _handle(self, t, msg, addr, inputs, requests, setpoints) -> None:
        """Act on one authenticated packet from ``addr``; an allow-listed sender's address is trusted
        (receives telemetry) before any answer to this packet goes out."""
        src = msg.get_srcSystem()
        if src not in self.settings.gcs_sysids:
            self.drops.drop("not_allowed_sysid")
            self._refuse_not_allowed(t, msg, src, addr)
            return
        assert self.transport is not None  # a packet came in: the link is open
        self.transport.trust(addr)
        self.stats["accepted"] += 1
        kind = msg.get_type()
        try:
            if kind == "HEARTBEAT":
                self._gcs_hb_t = t
                self.gcs_heartbeat_source = src
            elif kind == "MANUAL_CONTROL":
                if self._for_us(msg.target):
                    inputs.append(self._manual_control(t, msg, src))
            elif kind == "RC_CHANNELS_OVERRIDE":
                if self._for_us(msg.target_system, msg.target_component):
                    inputs.append(self._rc_override(t, msg, src))
            elif kind == "SET_MODE":
                if self._for_us(msg.target_system):
                    self._set_mode_msg(t, msg, src, requests)
            elif kind in ("COMMAND_LONG", "COMMAND_INT"):
                if self._for_us(msg.target_system, msg.target_component):
                    self._command_msg(t, msg, src, requests)
            elif kind == "SET_POSITION_TARGET_LOCAL_NED":
                if self._for_us(msg.target_system, msg.target_component):
                    sp = self._setpoint(t, msg)
                    if sp is not None:
                        setpoints.append(sp)
            elif kind == "PARAM_REQUEST_LIST":
                if self._for_us(msg.target_system, msg.target_component):
                    self._list_wanted = not self._have_table
                    self._param_queue = deque(() if self._list_wanted else range(len(self._params)))
            elif kind == "PARAM_REQUEST_READ":
                if self._for_us(msg.target_system, msg.target_component):
                    self._param_read(msg)
            elif kind == "PARAM_SET":
                if self._for_us(msg.target_system, msg.target_component):
                    self._param_set(t, msg)
            elif kind in ("MISSION_REQUEST_LIST", "MISSION_COUNT", "MISSION_CLEAR_ALL"):
                if self._for_us(msg.target_system, msg.target_component):
                    self._mission(t, msg, src)
            elif kind == "SETUP_SIGNING":
                if self._for_us(msg.target_system, msg.target_component):
                    self.stats["unsupported_command"] += 1
                    self._refuse(t, text="SETUP_SIGNING refused: install the key on the vehicle")
            else:
                self.stats["ignored"] += 1
        except (ValueError, TypeError, OverflowError, AttributeError):
            self.drops.drop("malformed")

    # --- refusals ----------------------------------------------------------------------------
    def _refuse(self, t: float, reply: Callable[[], None] | None = None, text: str | None = None) -> bool:
        """One refusal to an allow-listed GCS, if the refusal limiter lets it out (counted either way).

        ``reply`` sends the protocol's answer (COMMAND_ACK, PARAM_VALUE) at once; ``text`` (the reason
        for a human) is queued as a STATUSTEXT. Both reach the trusted peers.
        """
        self.stats["refused"] += 1
        if not self.refusals.allow(t):
            self.stats["refusal_suppressed"] += 1
            return False
        if reply is not None:
            reply()
        if text is not None:
            self.send_statustext(text, mavlink.MAV_SEVERITY_WARNING)
        return True

    def _refuse_sender(self, t: float, addr, reply: Callable[[], None] | None = None, text: str | None = None,
                       what: Hashable = None) -> bool:
        """A refusal to the address a packet came from, which is no trusted peer and may be forged.

        Sent at once to that address only, at most once per second per (address, ``what``) and
        within the same limiter as every other refusal, so it can be no amplifier; it says only
        what the sender already knows (its packet was not obeyed) and why, never the key or our
        timestamp in words (the signature carries it, as on every signed packet). ``what`` keeps
        the answer to one command from being held back by the answer to another (or to a
        heartbeat) within the same second.
        """
        self.stats["refused"] += 1
        if not self.refusals.allow(t, sender=("addr", addr, what)):
            self.stats["refusal_suppressed"] += 1
            return False
        errors0 = self._writer.errors
        self._writer.to = addr
        try:
            if reply is not None:
                reply()
            if text is not None:
                self._statustext_now(text, mavlink.MAV_SEVERITY_WARNING)
        finally:
            self._writer.to = None
        if self._writer.errors > errors0:
            self.drops.drop("send_error", self._writer.errors - errors0)
        return True

    def _refuse_not_allowed(self, t, msg, src, addr) -> None:
        """Anything from a system id not on the allow-list: to its address only, a COMMAND_ACK DENIED
        for a command or mode change addressed to this vehicle (or to all), and for any packet a
        HEARTBEAT with a STATUSTEXT *Refused: sysid N is not an allowed GCS* (at most once a second
        per address), so a ground station with another id finds the vehicle (MAVSDK and
        QGroundControl show nothing of a system before its heartbeat) and learns why it is not
        obeyed instead of timing out. It is sent no other telemetry."""
        kind = msg.get_type()
        target = getattr(msg, "target_system", getattr(msg, "target", 0))
        if target not in (0, self.settings.sysid):
            return  # meant for another vehicle: not ours to answer
        command = None
        if kind == "SET_MODE":
            command = mavlink.MAVLINK_MSG_ID_SET_MODE
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            command = int(msg.command)
        text = f"Refused: sysid {src} is not an allowed GCS"
        if command is None:
            self._refuse_sender(t, addr, self._heartbeat, text, what="text")
            return
        comp = msg.get_srcComponent()
        self._refuse_sender(t, addr, lambda: self._ack(command, mavlink.MAV_RESULT_DENIED, src, comp), text,
                            what=("command", command))

    # --- operator input ----------------------------------------------------------------------
    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) & 0xFFFFFFFF
        return self._seq

    def _manual_control(self, t, msg, src) -> OperatorInput:
        def axis(v, scale, offset=0.0):
            if v == 32767:  # INT16_MAX: axis not in use
                return 0.0
            return float(np.clip((v - offset) / scale, -1.0, 1.0))

        x, y, r = axis(msg.x, 1000.0), axis(msg.y, 1000.0), axis(msg.r, 1000.0)
        z = -axis(msg.z, 500.0, 500.0)  # ArduSub throttle: 1000 = up; contract z positive down
        buttons = (int(msg.buttons) & 0xFFFF) | ((int(getattr(msg, "buttons2", 0)) & 0xFFFF) << 16)
        return OperatorInput(seq=self._next_seq(), t_sample=t, t_publish=t, axes=np.array([x, y, z, r]),
                             buttons=buttons, source=src)

    def _rc_override(self, t, msg, src) -> OperatorInput:
        ch = self._rc.setdefault(src, [_PWM_NEUTRAL] * 6)
        for i in range(6):
            raw = int(getattr(msg, f"chan{i + 1}_raw"))
            if raw == 65535:  # UINT16_MAX: ignore this field
                continue
            ch[i] = _PWM_NEUTRAL if raw == 0 else raw  # 0: released back to (absent) RC → neutral

        def norm(pwm):
            return float(np.clip((pwm - _PWM_NEUTRAL) / _PWM_SPAN, -1.0, 1.0))

        # ArduSub map: 3 throttle (up +), 4 yaw, 5 forward, 6 lateral
        axes = np.array([norm(ch[4]), norm(ch[5]), -norm(ch[2]), norm(ch[3])])
        return OperatorInput(seq=self._next_seq(), t_sample=t, t_publish=t, axes=axes, buttons=0, source=src)

    # --- requests ----------------------------------------------------------------------------
    def _request(self, t, kind, mode, src, comp, requests, ack_command, what) -> None:
        if len(self._pending) >= _MAX_PENDING:  # the control loop has this many still to answer
            self.stats["busy"] += 1
            self._deny(t, ack_command, mavlink.MAV_RESULT_TEMPORARILY_REJECTED, src, comp, what,
                       "busy, try again")
            return
        req = OperatorRequest(seq=self._next_seq(), t_sample=t, t_publish=t, kind=kind, mode=mode, source=src)
        requests.append(req)
        self._pending[(src, req.seq)] = (ack_command, src, comp, what, t, kind, mode)

    def acknowledge(self, t: float, results) -> None:
        """Answer the requests of a poll with the mode logic's verdicts.

        Parameters
        ----------
        t : float
            [s] loop time.
        results : iterable of (source, seq, reason)
            ``ModeDecision.request_results``: reason None = accepted, else the refusal; results for
            requests that did not come through this link are ignored.
        """
        for source, seq, reason in results:
            entry = self._pending.pop((int(source), int(seq)), None)
            if entry is None:
                continue
            command, src, comp, what, _, kind, mode = entry
            if reason is None:
                self._ack(command, mavlink.MAV_RESULT_ACCEPTED, src, comp)
                self._hb_expect = (t, kind, mode)  # a HEARTBEAT as soon as the status shows it
            else:  # the reason reaches the GCS as a STATUSTEXT through ModeDecision.events
                self._deny(t, command, mavlink.MAV_RESULT_DENIED, src, comp)
        self._expire(t)

    def _expire(self, t: float) -> None:
        for key, (command, src, comp, what, t_req, *_) in list(self._pending.items()):
            if t - t_req > self.settings.ack_timeout_s:
                del self._pending[key]
                self.stats["ack_timeout"] += 1
                self._deny(t, command, mavlink.MAV_RESULT_FAILED, src, comp, what, "no answer from the control loop")

    def _ack(self, command: int, result: int, src: int, comp: int) -> None:
        self.mav.command_ack_send(command, result, 0, 0, src, comp)

    def _deny(self, t: float, command: int, result: int, src: int, comp: int, what: str | None = None,
              reason: str | None = None) -> None:
        """COMMAND_ACK ``result`` and, with a ``reason``, a STATUSTEXT "what: reason" (one refusal)."""
        self._refuse(t, lambda: self._ack(command, result, src, comp),
                     None if reason is None else f"{what}: {reason}")

    def _set_mode_msg(self, t, msg, src, requests) -> None:
        comp = msg.get_srcComponent()
        if not msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self._deny(t, mavlink.MAVLINK_MSG_ID_SET_MODE, mavlink.MAV_RESULT_DENIED, src, comp, "Mode change",
                       "only custom modes are supported")
            return
        self._mode_request(t, int(msg.custom_mode), src, comp, requests, mavlink.MAVLINK_MSG_ID_SET_MODE)

    def _mode_request(self, t, mode, src, comp, requests, ack_command) -> None:
        if mode not in ARDUSUB_MODES.values():
            self._deny(t, ack_command, mavlink.MAV_RESULT_DENIED, src, comp, "Mode change", f"unknown mode {mode}")
            return
        self._request(t, OperatorRequest.SET_MODE, mode, src, comp, requests, ack_command, "Mode change")

    def _command_msg(self, t, msg, src, requests) -> None:
        cmd, comp = int(msg.command), msg.get_srcComponent()
        p = [float(getattr(msg, f"param{i}")) for i in range(1, 5)]
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] not in (0.0, 1.0):
                self._deny(t, cmd, mavlink.MAV_RESULT_DENIED, src, comp, "Arm", f"param1 must be 0 or 1, got {p[0]}")
                return
            arm = p[0] == 1.0
            kind = OperatorRequest.ARM if arm else OperatorRequest.DISARM
            self._request(t, kind, 0, src, comp, requests, cmd, "Arm" if arm else "Disarm")
        elif cmd == mavlink.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                self._deny(t, cmd, mavlink.MAV_RESULT_DENIED, src, comp, "Mode change",
                           "only custom modes are supported")
                return
            if not math.isfinite(p[1]) or p[1] != int(p[1]):
                self._deny(t, cmd, mavlink.MAV_RESULT_DENIED, src, comp, "Mode change", f"bad mode {p[1]}")
                return
            self._mode_request(t, int(p[1]), src, comp, requests, cmd)
        elif cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(cmd, mavlink.MAV_RESULT_ACCEPTED, src, comp)
            self._send_now("AUTOPILOT_VERSION", t)
        elif cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            name = self._tx_names.get(p[0]) if math.isfinite(p[0]) else None
            if name is None:
                self.stats["unsupported_message"] += 1
                self._deny(t, cmd, mavlink.MAV_RESULT_UNSUPPORTED, src, comp)
            elif not self._can_send(name):
                self._deny(t, cmd, mavlink.MAV_RESULT_TEMPORARILY_REJECTED, src, comp)  # no data for it yet
            else:
                self._ack(cmd, mavlink.MAV_RESULT_ACCEPTED, src, comp)
                self._send_now(name, t)
        elif cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            why = self.streams.set_interval(p[0], p[1])
            if why is not None:
                self._deny(t, cmd, mavlink.MAV_RESULT_DENIED, src, comp, "Message interval", why)
            else:
                self._ack(cmd, mavlink.MAV_RESULT_ACCEPTED, src, comp)
        elif cmd == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
            if not (math.isfinite(p[0]) and p[0] == int(p[0]) and 0 <= p[0] <= 0xFFFF):  # MESSAGE_INTERVAL's uint16
                self._deny(t, cmd, mavlink.MAV_RESULT_DENIED, src, comp, "Message interval", f"bad message id {p[0]:g}")
            else:
                self._ack(cmd, mavlink.MAV_RESULT_ACCEPTED, src, comp)
                self.mav.message_interval_send(int(p[0]), self.streams.interval_us(p[0]))
        else:
            self.stats["unsupported_command"] += 1
            self._deny(t, cmd, mavlink.MAV_RESULT_UNSUPPORTED, src, comp)  # the result says it all

    # --- missions: none on board ----------------------------------------------------------------
    def _mission(self, t: float, msg, src: int) -> None:
        """The mission protocol's answers for a vehicle that holds no mission (AUTO flies the core's
        trajectories): a download is an empty list, a clear is done, an upload is refused."""
        comp, kind, mtype = msg.get_srcComponent(), msg.get_type(), int(getattr(msg, "mission_type", 0))
        if kind == "MISSION_REQUEST_LIST":
            self.mav.mission_count_send(src, comp, 0, mtype)
        elif kind == "MISSION_CLEAR_ALL":
            self.mav.mission_ack_send(src, comp, mavlink.MAV_MISSION_ACCEPTED, mtype)
        else:  # MISSION_COUNT: an upload
            self.stats["unsupported_command"] += 1
            self._refuse(t, lambda: self.mav.mission_ack_send(src, comp, mavlink.MAV_MISSION_UNSUPPORTED, mtype),
                         "Mission upload refused: AUTO flies the scenario trajectory")

    # --- setpoint ----------------------------------------------------------------------------
    def _setpoint(self, t, msg) -> Setpoint | None:
        if msg.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED:
            self.drops.drop("setpoint_rejected")
            self._refuse(t, text=f"Setpoint frame {msg.coordinate_frame} unsupported (use LOCAL_NED)")
            return None
        mask = int(msg.type_mask)
        prev = self._last_setpoint
        base = prev.eta if prev is not None else (self._estimate.eta if self._estimate is not None else None)
        pos_ignored = [bool(mask & b) for b in (1, 2, 4)]
        yaw_ignored = bool(mask & 1024)
        if base is None and (any(pos_ignored) or yaw_ignored):
            self.drops.drop("setpoint_rejected")
            return None
        eta = np.zeros(6) if base is None else np.array(base, dtype=float)
        eta[3:5] = 0.0  # level
        for i, name in enumerate(("x", "y", "z")):
            if not pos_ignored[i]:
                eta[i] = float(getattr(msg, name))
        if not yaw_ignored:
            eta[5] = float(msg.yaw)
        eta_dot = np.zeros(6)
        for i, (name, bit) in enumerate((("vx", 8), ("vy", 16), ("vz", 32))):
            if not mask & bit:
                eta_dot[i] = float(getattr(msg, name))
        if not mask & 2048:
            eta_dot[5] = float(msg.yaw_rate)
        if not (np.all(np.isfinite(eta)) and np.all(np.isfinite(eta_dot))):
            self.drops.drop("setpoint_rejected")
            return None
        sp = Setpoint(seq=self._next_seq(), t_sample=t, t_publish=t, eta=eta, eta_dot=eta_dot)
        self._last_setpoint = sp
        return sp

    # --- parameters --------------------------------------------------------------------------
    def set_parameters(self, parameters: Sequence[ParameterLike]) -> None:
        """Serve this table from now on (a remote owner's table arrived, or it changed).

        Raises
        ------
        ValueError
            A name that is not unique ASCII of 1..16 characters, or a value outside its range.
        """
        if self.remote_parameters:  # a copy the link may update; the owner applies
            parameters = [TunableParameter(p.name, f32(p.value), p.min, p.max, integer=bool(getattr(p, "integer", 0)))
                          for p in parameters]
        own = list(cast(Sequence[TunableParameter], parameters))  # ParameterLike: duck-typed
        self._have_table = bool(own) or not self.remote_parameters
        self._params = check_table(own + self._link_parameters())
        self._param_index = {p.name: i for i, p in enumerate(self._params)}
        self._param_queue.clear()
        if self._list_wanted and self._have_table:  # a list request came before the owner's table
            self._list_wanted = False
            self._param_queue.extend(range(len(self._params)))

    def _link_parameters(self) -> list[TunableParameter]:
        """The link's own entries, ArduSub's names, read-only (set in ``[operator]``): SYSID_THISMAV,
        and SYSID_MYGCS = 255 when it is allow-listed (QGroundControl, MAVProxy), else the lowest id."""
        s = self.settings
        mygcs = 255 if 255 in s.gcs_sysids else min(s.gcs_sysids)
        return [TunableParameter("SYSID_THISMAV", float(s.sysid), 1.0, 255.0, description="[-] sysid", integer=True),
                TunableParameter("SYSID_MYGCS", float(mygcs), 1.0, 255.0, description="[-] gcs_sysids",
                                 integer=True)]

    @property
    def parameters(self) -> dict[str, float]:
        """Current parameter values as the link reports them (float32)."""
        return {p.name: f32(p.value) for p in self._params}

    def _param_value(self, i: int) -> None:
        p = self._params[i]
        # an integer as its value cast to float (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST, as ArduPilot)
        kind = mavlink.MAV_PARAM_TYPE_INT32 if p.integer else mavlink.MAV_PARAM_TYPE_REAL32
        self.mav.param_value_send(p.name.encode("ascii"), f32(p.value), kind, len(self._params), i)

    def _stream_params(self) -> None:
        for _ in range(min(self.settings.param_burst, len(self._param_queue))):
            self._param_value(self._param_queue.popleft())

    def _param_read(self, msg) -> None:
        i = int(msg.param_index)
        if i < 0:
            i = self._param_index.get(str(msg.param_id), -1)
        if 0 <= i < len(self._params):
            self._param_value(i)
        else:
            self.stats["ignored"] += 1

    def _param_set(self, t: float, msg) -> None:
        name = str(msg.param_id)
        i = self._param_index.get(name)
        if i is None:
            self.stats["ignored"] += 1
            self._refuse(t, text=f"PARAM_SET {name}: unknown parameter")
            return
        v = float(msg.param_value)  # any type: its value cast to float (C_CAST encoding)
        why = "read-only, set in the operator config" if name in _LINK_PARAMETERS else self.policy.refusal(name)
        if why is not None:  # neither applied nor sent to the table's owner; the value in force goes back
            self.stats["param_read_only"] += 1
            self.stats["param_refused"] += 1
            self._refuse(t, lambda: self._param_value(i), f"PARAM_SET {name}: {why}")
            return
        if self.remote_parameters:
            self._param_sets.append(ParamSet(t_sample=t, t_publish=t, name=name, value=v))
            self._param_pending[name] = t
            return
        reason = set_parameter(self._params[i], v)
        if reason is not None:
            self._param_refused(t, i, v, reason)
        else:
            self._param_value(i)

    def _param_refused(self, t: float, i: int, v: float, reason: str) -> None:
        """PARAM_VALUE with the value in force and a STATUSTEXT why (one refusal)."""
        self.stats["param_refused"] += 1
        self._refuse(t, lambda: self._param_value(i), f"PARAM_SET {self._params[i].name}={v:g} refused: {reason}")

    def parameter_answers(self, t: float, answers: Sequence[ParamValue]) -> None:
        """The remote owner's answers to PARAM_SET: PARAM_VALUE for each, a STATUSTEXT per refusal.

        Answers for names this link did not ask about (another link's) update the table silently.
        Sets unanswered for ``ack_timeout_s`` get the old value back and a STATUSTEXT.
        """
        for a in answers:
            i = self._param_index.get(a.name)
            if i is None:
                continue
            p = self._params[i]
            if a.accepted:
                p.value = f32(a.value)
            asked = self._param_pending.pop(a.name, None) is not None
            if asked:
                if not a.accepted:
                    self._param_refused(t, i, a.value, a.reason or "refused")
                else:
                    self._param_value(i)
        for name, t_set in list(self._param_pending.items()):
            if t - t_set > self.settings.ack_timeout_s:
                del self._param_pending[name]
                self.stats["param_timeout"] += 1
                i = self._param_index.get(name)  # a newer table of the owner may lack it
                self._refuse(t, None if i is None else functools.partial(self._param_value, i),
                             f"PARAM_SET {name}: no answer from the control node")

    # --- telemetry ---------------------------------------------------------------------------
    def _clock(self, t: float) -> None:
        if self._t0 is None:
            self._t0 = t

    def _boot_ms(self, t: float) -> int:
        return int(max(t - (self._t0 if self._t0 is not None else t), 0.0) * 1000) & 0xFFFFFFFF

    def _signing_now(self) -> int:
        return int(max(self._wall() - _SIGNING_EPOCH, 0.0) * 100_000)

    def send_statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        """Queue a STATUSTEXT (sent on the next :meth:`send_telemetry`, chunked at 50 bytes)."""
        if len(self._text) >= self.settings.statustext_queue:
            self._text.popleft()
            self.drops.drop("statustext_dropped")
        self._text.append((str(text), int(severity)))

    def _flush_text(self) -> None:
        while self._text:
            self._statustext_now(*self._text.popleft())

    def _statustext_now(self, text: str, severity: int) -> None:
        raw = text.encode("ascii", "replace")
        chunks = [raw[i:i + 50] for i in range(0, max(len(raw), 1), 50)]
        if len(chunks) > 1 and len(chunks[-1]) == 50:  # a chunk with a NUL ends the text: an empty one
            chunks.append(b"")
        if len(chunks) == 1:
            self.mav.statustext_send(severity, chunks[0], 0, 0)
            return
        self._text_id = self._text_id % 65535 + 1
        for n, c in enumerate(chunks):
            self.mav.statustext_send(severity, c, self._text_id, n)

    def _heartbeat(self) -> None:
        st = self._status
        armed = bool(st is not None and st.armed)
        mode = int(st.mode) if st is not None else ARDUSUB_MODES["MANUAL"]
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if mode != ARDUSUB_MODES["MANUAL"]:
            base |= mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if mode in (ARDUSUB_MODES["GUIDED"], ARDUSUB_MODES["AUTO"]):
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_AUTO_ENABLED
        if armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if not armed:
            state = mavlink.MAV_STATE_STANDBY
        elif st is not None and st.failsafe:  # armed: there is a status
            state = mavlink.MAV_STATE_CRITICAL
        else:
            state = mavlink.MAV_STATE_ACTIVE
        self.mav.heartbeat_send(mavlink.MAV_TYPE_SUBMARINE, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, base, mode, state)

    def send_telemetry(self, t: float, estimate: Estimate | None = None, status: ControlStatus | None = None,
                       command: ThrusterCommand | None = None, events: Sequence[str] = ()) -> None:
        """Send what is due at ``t``: HEARTBEAT, telemetry at its rates, queued STATUSTEXT, parameters.

        Any argument may be None (the last one given is reused). ``events`` are sent as STATUSTEXT,
        MAV_SEVERITY_WARNING while a failsafe is active or the outputs are held neutral while armed
        (:func:`~rov_hil.contract.messages.events_warn`), else NOTICE.
        """
        self._clock(t)
        if estimate is not None:
            self._estimate = estimate
        if status is not None:
            self._status = status
        if command is not None:
            self._command = command
        warn = self._status is not None and events_warn(self._status, self._command)
        for e in events:  # a failsafe active or outputs held neutral while armed: a ground station's warning
            self.send_statustext(e, mavlink.MAV_SEVERITY_WARNING if warn else mavlink.MAV_SEVERITY_NOTICE)
        if self.transport is None:
            return
        errors0 = self._writer.errors
        self._heartbeat_on_change(t)
        for name in self._streamed:
            if self._can_send(name) and self.streams.due(name, t):
                self._send_now(name, t)
        self._flush_text()
        self._stream_params()
        if self._writer.errors > errors0:
            self.drops.drop("send_error", self._writer.errors - errors0)

    def _heartbeat_on_change(self, t: float) -> None:
        """An accepted arming, disarming or mode change: HEARTBEAT now if the status shows it (it may
        arrive a tick after the verdict), else at its next time; given up after ``ack_timeout_s``."""
        if self._hb_expect is None:
            return
        t_acc, kind, mode = self._hb_expect
        st = self._status
        shown = st is not None and (
            (kind == OperatorRequest.ARM and st.armed) or (kind == OperatorRequest.DISARM and not st.armed)
            or (kind == OperatorRequest.SET_MODE and st.mode == mode))
        if shown:
            self.streams.send_next_now("HEARTBEAT")
        if shown or t - t_acc > self.settings.ack_timeout_s:
            self._hb_expect = None

    # --- one sender per message ---------------------------------------------------------------
    def _senders(self) -> dict:
        """Message name → send it now (``f(t)``); :meth:`_can_send` says whether there is data for it."""
        return {"HEARTBEAT": self._tx_heartbeat,
                "ATTITUDE": lambda t: tx.send_attitude(self.mav, self._boot_ms(t), self._estimate),
                "ATTITUDE_QUATERNION": lambda t: tx.send_attitude_quaternion(self.mav, self._boot_ms(t), self._estimate),
                "LOCAL_POSITION_NED": lambda t: tx.send_local_position(self.mav, self._boot_ms(t), self._estimate,
                                                                       self._velocity_ned()),
                "GLOBAL_POSITION_INT": lambda t: tx.send_global_position(
                    self.mav, self._boot_ms(t), self._estimate, self.settings.origin, self._velocity_ned()),
                "VFR_HUD": lambda t: tx.send_vfr_hud(self.mav, self._estimate, self._velocity_ned(), self._command),
                "SERVO_OUTPUT_RAW": lambda t: tx.send_servo_output(self.mav, t, self._command),
                "NAMED_VALUE_FLOAT": lambda t: tx.send_named_values(self.mav, self._boot_ms(t), self._status),
                "SCALED_PRESSURE2": lambda t: tx.send_scaled_pressure2(self.mav, self._boot_ms(t), self._estimate,
                                                                     self.settings.water_density_kg_m3),
                "SYS_STATUS": lambda t: self._sys_status(),
                "BATTERY_STATUS": lambda t: tx.send_battery_unknown(self.mav),
                "EXTENDED_SYS_STATE": lambda t: tx.send_extended_sys_state(
                    self.mav, bool(self._status is not None and self._status.armed)),
                "SYSTEM_TIME": lambda t: self.mav.system_time_send(int(self._wall() * 1e6), self._boot_ms(t)),
                "HOME_POSITION": lambda t: tx.send_home(self.mav, self.settings.origin, self._boot_ms(t) * 1000),
                "GPS_GLOBAL_ORIGIN": lambda t: tx.send_origin(self.mav, self.settings.origin, self._boot_ms(t) * 1000),
                "AUTOPILOT_VERSION": lambda t: tx.send_autopilot_version(self.mav, self.software_version,
                                                                         self.settings.vehicle_uid)}

    _NEEDS = {"ATTITUDE": "_estimate", "ATTITUDE_QUATERNION": "_estimate", "LOCAL_POSITION_NED": "_estimate",
              "GLOBAL_POSITION_INT": "_estimate", "VFR_HUD": "_estimate", "SCALED_PRESSURE2": "_estimate",
              "SERVO_OUTPUT_RAW": "_command", "NAMED_VALUE_FLOAT": "_status"}

    def _can_send(self, name: str) -> bool:
        need = self._NEEDS.get(name)
        return need is None or getattr(self, need) is not None

    def _send_now(self, name: str, t: float) -> None:
        """A requested message (MAV_CMD_REQUEST_MESSAGE), outside its stream's schedule."""
        self._clock(t)
        try:
            self._tx[name](t)
        except (struct.error, OverflowError, ValueError):  # a finite value beyond the field (a diverged estimate)
            self.drops.drop("unsendable")

    def _tx_heartbeat(self, t: float) -> None:
        if self.settings.signing_key is not None:  # keep the signing clock at least at wall time
            self.mav.signing.timestamp = max(self.mav.signing.timestamp, self._signing_now())
        self._heartbeat()
        if self.tlog is not None:
            self.tlog.flush()  # once a second: a log read while the link runs is at most that old

    def _velocity_ned(self) -> np.ndarray:
        return tx.velocity_ned(self._estimate)

    def _sys_status(self) -> None:
        dropped = sum(self.drops[k] for k in ("malformed", "truncated", "unsigned", "bad_signature", "replayed",
                                              "timestamp_behind"))
        tx.send_sys_status(self.mav, self._estimate, self._status, dropped,
                           self.stats["packets"] + self.drops["truncated"])
