"""Typed, versioned, compact payloads of the contract.

Every payload is little-endian: a common header followed by the fixed-size body of its type::

    u8  version      # CONTRACT_VERSION; anything else is rejected
    u8  type_id      # which payload this is
    u32 seq          # [-] sequence number per publisher, wraps at 2**32
    f64 t_sample     # [s] time the data was sampled (loop / simulation time base)
    f64 t_publish    # [s] time it was published (same time base); t_publish - t_sample = age

Bodies are declared per class in ``FIELDS`` as ``(name, struct code, count, unit/purpose)``; code
``s`` is one text field of ``count`` bytes (UTF-8, NUL-padded, cut at a character boundary).
:func:`decode` rejects a wrong version, an unknown type, a wrong size and any non-finite float with
:class:`~rov_hil.errors.ContractError`; the receiving loop counts such drops, never raises them.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field, fields
from typing import ClassVar

import numpy as np

from rov_hil.errors import ContractError

CONTRACT_VERSION = 3
#: the header every encoded payload starts with, as ``(name, struct code, unit/purpose)``
HEADER_FIELDS: tuple[tuple[str, str, str], ...] = (
    ("contract_version", "B", "[-] CONTRACT_VERSION of the encoding"),
    ("type_id", "B", "[-] the payload type's TYPE_ID"),
    ("seq", "I", "[-] sequence number per publisher (wraps at 2**32)"),
    ("t_sample", "d", "[s] time of the data sample"),
    ("t_publish", "d", "[s] time of publication"),
)
_HEADER = "<" + "".join(code for _, code, _ in HEADER_FIELDS)
HEADER_SIZE = struct.calcsize(_HEADER)

PAYLOAD_TYPES: dict[int, type["Payload"]] = {}


@dataclass(frozen=True)
class Payload:
    """Base of every payload: sequence number and the two time stamps.

    Subclasses declare ``TYPE_ID`` and ``FIELDS``; array fields are numpy arrays of fixed length.
    """

    seq: int = 0
    t_sample: float = 0.0  # [s] time of the data sample this message is based on
    t_publish: float = 0.0  # [s] time of publication

    TYPE_ID: ClassVar[int] = 0
    FIELDS: ClassVar[tuple] = ()
    _STRUCT: ClassVar[struct.Struct]

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        if cls.TYPE_ID in PAYLOAD_TYPES:
            raise TypeError(f"duplicate payload TYPE_ID {cls.TYPE_ID}")
        body = "".join(f"{n}{code}" for _, code, n, _ in cls.FIELDS)
        cls._STRUCT = struct.Struct(_HEADER + body)
        PAYLOAD_TYPES[cls.TYPE_ID] = cls

    # --- encoding -------------------------------------------------------------------------
    def encode(self) -> bytes:
        """Serialize to bytes (header + body)."""
        values: list = [CONTRACT_VERSION, self.TYPE_ID, self.seq & 0xFFFFFFFF, self.t_sample, self.t_publish]
        for name, code, n, _ in self.FIELDS:
            v = getattr(self, name)
            if code == "s":
                values.append(_text_bytes(v, n))
            elif n == 1:
                values.append(v)
            else:
                arr = np.asarray(v).ravel()
                if arr.size != n:
                    raise ContractError(f"{type(self).__name__}.{name}: expected {n} values, got {arr.size}")
                values.extend(arr.tolist())
        try:
            return self._STRUCT.pack(*values)
        except struct.error as exc:
            raise ContractError(f"{type(self).__name__}: cannot encode ({exc})") from exc

    @classmethod
    def size(cls) -> int:
        """Encoded size in bytes."""
        return cls._STRUCT.size

    def check_range(self) -> None:
        """Raise :class:`~rov_hil.errors.ContractError` for a field outside the contract's range
        (:func:`decode` calls it; the base has no ranges)."""

    @classmethod
    def _from_values(cls, values: tuple) -> "Payload":
        kw = {"seq": values[2], "t_sample": values[3], "t_publish": values[4]}
        i = 5
        for name, code, n, _ in cls.FIELDS:
            if code == "s":
                kw[name] = values[i].rstrip(b"\0").decode("utf-8", "replace")
                i += 1
                continue
            if n == 1:
                kw[name] = values[i]
            else:
                kw[name] = np.array(values[i : i + n], dtype=float if code in "fde" else np.int64)
            i += n
        return cls(**kw)


def decode(data: bytes | bytearray | memoryview, expected: type[Payload] | None = None) -> Payload:
    """Decode one payload, checking version, type, size and finiteness.

    Parameters
    ----------
    data : bytes-like
        The encoded payload.
    expected : Payload subclass, optional
        If given, any other type is rejected.

    Raises
    ------
    ContractError
        With a message naming what was wrong (also a field out of its range,
        :meth:`Payload.check_range`).
    """
    data = bytes(data)
    if len(data) < HEADER_SIZE:
        raise ContractError(f"payload of {len(data)} bytes is shorter than the {HEADER_SIZE}-byte header")
    version, type_id = data[0], data[1]
    if version != CONTRACT_VERSION:
        raise ContractError(f"contract version {version} != {CONTRACT_VERSION}")
    cls = PAYLOAD_TYPES.get(type_id)
    if cls is None:
        raise ContractError(f"unknown payload type_id {type_id}")
    if expected is not None and cls is not expected:
        raise ContractError(f"expected {expected.__name__}, got {cls.__name__}")
    if len(data) != cls._STRUCT.size:
        raise ContractError(f"{cls.__name__}: size {len(data)} != {cls._STRUCT.size}")
    values = cls._STRUCT.unpack(data)
    for v in values[3:]:
        if isinstance(v, float) and not math.isfinite(v):
            raise ContractError(f"{cls.__name__}: non-finite value {v}")
    payload = cls._from_values(values)
    payload.check_range()
    return payload


def _text_bytes(text: str, n: int) -> bytes:
    """``text`` as at most ``n`` UTF-8 bytes, never cutting a character in two."""
    b = str(text).encode("utf-8")
    if len(b) <= n:
        return b
    return b[:n].decode("utf-8", "ignore").encode("utf-8")


def _arr(n: int):
    return field(default_factory=lambda: np.zeros(n))


# --- sensors --------------------------------------------------------------------------------
@dataclass(frozen=True)
class ArmJoints(Payload):
    """Passive-arm joint angles, base to tip."""

    TYPE_ID: ClassVar[int] = 1
    FIELDS: ClassVar[tuple] = (("joints", "d", 6, "[rad] joint angles q1..q6"),)
    joints: np.ndarray = _arr(6)


@dataclass(frozen=True)
class ImuSample(Payload):
    """Body-frame (FRD) angular rate and specific force f = v̇ + ω×v − Rᵀg_n."""

    TYPE_ID: ClassVar[int] = 2
    FIELDS: ClassVar[tuple] = (
        ("gyro", "d", 3, "[rad/s] angular rate p, q, r"),
        ("accel", "d", 3, "[m/s^2] specific force, body FRD"),
    )
    gyro: np.ndarray = _arr(3)
    accel: np.ndarray = _arr(3)


@dataclass(frozen=True)
class DepthSample(Payload):
    """Depth below the surface (NED z of the sensor) from the pressure sensor."""

    TYPE_ID: ClassVar[int] = 3
    FIELDS: ClassVar[tuple] = (("depth", "d", 1, "[m] depth, positive down"),)
    depth: float = 0.0


@dataclass(frozen=True)
class LeakStatus(Payload):
    """The hull's leak detector: which of its probes report water (ArduSub's LEAKn detectors).

    Published at a low rate whatever the state, so a silent detector is told apart from a dry one.
    """

    TYPE_ID: ClassVar[int] = 4
    FIELDS: ClassVar[tuple] = (("wet_mask", "B", 1, "[-] bit i set = probe i reports water; 0 = every probe dry"),)
    wet_mask: int = 0

    @property
    def wet(self) -> bool:
        """Any probe reports water."""
        return self.wet_mask != 0


# --- actuators ------------------------------------------------------------------------------
@dataclass(frozen=True)
class ThrusterCommand(Payload):
    """The eight thruster commands of one tick, in thruster order.

    ``normalized`` is what the ESC side speaks (−1..1, 0 = neutral); ``force`` the thrust the
    controller asked for, kept for logs and feedback checks. ``armed`` = 0 means every output is
    neutral, whatever the arrays say; any value but 0 or 1 is refused by :func:`decode`.
    """

    TYPE_ID: ClassVar[int] = 10
    FIELDS: ClassVar[tuple] = (
        ("armed", "B", 1, "[-] 1 armed, 0 disarmed (outputs neutral)"),
        ("normalized", "d", 8, "[-] normalized commands −1..1"),
        ("force", "d", 8, "[N] commanded thrust per thruster"),
    )
    armed: int = 0
    normalized: np.ndarray = _arr(8)
    force: np.ndarray = _arr(8)

    def check_range(self) -> None:
        if self.armed not in (0, 1):
            raise ContractError(f"ThrusterCommand: armed = {self.armed} is neither 0 nor 1")


@dataclass(frozen=True)
class ThrusterStatus(Payload):
    """ESC feedback: health bit per thruster and telemetry."""

    TYPE_ID: ClassVar[int] = 11
    FIELDS: ClassVar[tuple] = (
        ("healthy_mask", "H", 1, "[-] bit i set = thruster i healthy and reporting"),
        ("rpm", "d", 8, "[rev/min] signed propeller speed"),
        ("current", "d", 8, "[A] ESC current"),
        ("temperature", "d", 8, "[K] ESC temperature"),
    )
    healthy_mask: int = 0xFF
    rpm: np.ndarray = _arr(8)
    current: np.ndarray = _arr(8)
    temperature: np.ndarray = _arr(8)


# --- state and control ----------------------------------------------------------------------
@dataclass(frozen=True)
class Estimate(Payload):
    """Estimator output: pose, body velocity, 1-σ of the pose, health, its reason and the sensors' ages."""

    TYPE_ID: ClassVar[int] = 20
    FIELDS: ClassVar[tuple] = (
        ("eta", "d", 6, "[m, rad] x, y, z, φ, θ, ψ in NED"),
        ("nu", "d", 6, "[m/s, rad/s] u, v, w, p, q, r in body FRD"),
        ("sigma_eta", "d", 6, "[m, rad] 1-σ of η"),
        ("health", "B", 1, "[-] 0 ok, 1 degraded (coasting on the prediction), 2 bad (overall)"),
        ("sensor_flags", "B", 1, "[-] bit0 arm stale, bit1 imu stale, bit2 depth stale"),
        ("sensor_age", "d", 3, "[s] age of the last accepted arm, imu and depth sample"),
    )
    eta: np.ndarray = _arr(6)
    nu: np.ndarray = _arr(6)
    sigma_eta: np.ndarray = _arr(6)
    health: int = 0
    sensor_flags: int = 0
    sensor_age: np.ndarray = _arr(3)


@dataclass(frozen=True)
class ControlStatus(Payload):
    """Mode, adaptation, wrench and loop-timing statistics of the control node."""

    TYPE_ID: ClassVar[int] = 21
    FIELDS: ClassVar[tuple] = (
        ("mode", "B", 1, "[-] ArduSub custom_mode number"),
        ("armed", "B", 1, "[-] 1 armed"),
        ("rho", "d", 3, "[-] adaptive bound estimates ρ̂0, ρ̂1, ρ̂2"),
        ("s_norm", "d", 1, "[-] ‖s‖ of the sliding surface"),
        ("tau", "d", 6, "[N, N·m] demanded body wrench"),
        ("unallocated", "d", 6, "[N, N·m] wrench the allocator could not produce"),
        ("period", "d", 1, "[s] measured period of the last tick"),
        ("lateness", "d", 1, "[s] start of the last tick after its deadline"),
        ("compute", "d", 1, "[s] compute time of the last tick"),
        ("overruns", "I", 1, "[-] ticks that missed their deadline so far"),
        ("ticks", "I", 1, "[-] ticks run so far"),
        ("failsafe", "H", 1, "[-] active failsafes: bit 0 gcs, 1 pilot input, 2 estimator, 3 thruster, 4 overrun, 5 leak"),
    )
    mode: int = 0
    armed: int = 0
    rho: np.ndarray = _arr(3)
    s_norm: float = 0.0
    tau: np.ndarray = _arr(6)
    unallocated: np.ndarray = _arr(6)
    period: float = 0.0
    lateness: float = 0.0
    compute: float = 0.0
    overruns: int = 0
    ticks: int = 0
    failsafe: int = 0


# --- operator -------------------------------------------------------------------------------
@dataclass(frozen=True)
class OperatorInput(Payload):
    """Pilot sticks, normalized: x forward, y right, z down, r yaw right, each −1..1."""

    TYPE_ID: ClassVar[int] = 30
    FIELDS: ClassVar[tuple] = (
        ("axes", "d", 4, "[-] x, y, z, r in −1..1 (z positive down)"),
        ("buttons", "I", 1, "[-] button bit field"),
        ("source", "B", 1, "[-] MAVLink system id of the GCS"),
    )
    axes: np.ndarray = _arr(4)
    buttons: int = 0
    source: int = 0


@dataclass(frozen=True)
class OperatorRequest(Payload):
    """A discrete operator request: arm, disarm or mode change."""

    TYPE_ID: ClassVar[int] = 31
    ARM: ClassVar[int] = 1
    DISARM: ClassVar[int] = 2
    SET_MODE: ClassVar[int] = 3
    FIELDS: ClassVar[tuple] = (
        ("kind", "B", 1, "[-] 1 arm, 2 disarm, 3 set mode"),
        ("mode", "B", 1, "[-] ArduSub custom_mode number (set mode only)"),
        ("source", "B", 1, "[-] MAVLink system id of the GCS"),
    )
    kind: int = 0
    mode: int = 0
    source: int = 0


@dataclass(frozen=True)
class Setpoint(Payload):
    """External pose setpoint (GUIDED) with optional feed-forward velocity."""

    TYPE_ID: ClassVar[int] = 32
    FIELDS: ClassVar[tuple] = (
        ("eta", "d", 6, "[m, rad] desired pose in NED"),
        ("eta_dot", "d", 6, "[m/s, rad/s] desired pose rate (earth frame)"),
    )
    eta: np.ndarray = _arr(6)
    eta_dot: np.ndarray = _arr(6)


@dataclass(frozen=True)
class GcsHeartbeat(Payload):
    """An allow-listed ground station's HEARTBEAT reached the operator link.

    The control node times the GCS failsafe from when it takes this payload, on its own clock: the
    link's stamps are on the link node's time base.
    """

    TYPE_ID: ClassVar[int] = 33
    FIELDS: ClassVar[tuple] = (("source", "B", 1, "[-] MAVLink system id of the GCS"),)
    source: int = 0


@dataclass(frozen=True)
class RequestResult(Payload):
    """The mode machine's verdict on one :class:`OperatorRequest` (the link answers COMMAND_ACK)."""

    TYPE_ID: ClassVar[int] = 34
    FIELDS: ClassVar[tuple] = (
        ("source", "B", 1, "[-] system id of the request's sender"),
        ("request_seq", "I", 1, "[-] seq of the request answered"),
        ("accepted", "B", 1, "[-] 1 accepted, 0 refused (the reason follows as a ControlEvent)"),
    )
    source: int = 0
    request_seq: int = 0
    accepted: int = 0


@dataclass(frozen=True)
class ParamSet(Payload):
    """A ground station asks the control node to set one tunable parameter."""

    TYPE_ID: ClassVar[int] = 35
    FIELDS: ClassVar[tuple] = (
        ("name", "s", 16, "[-] parameter name (ArduPilot style, ≤ 16 ASCII characters)"),
        ("value", "d", 1, "[-] requested value, in the parameter's unit"),
    )
    name: str = ""
    value: float = 0.0


@dataclass(frozen=True)
class ParamValue(Payload):
    """One tunable parameter of the control node: an entry of its table, or the answer to a set."""

    TYPE_ID: ClassVar[int] = 23
    FIELDS: ClassVar[tuple] = (
        ("name", "s", 16, "[-] parameter name"),
        ("value", "d", 1, "[-] value now in force"),
        ("min", "d", 1, "[-] lowest value accepted"),
        ("max", "d", 1, "[-] highest value accepted"),
        ("accepted", "B", 1, "[-] answer to a set: 1 applied, 0 refused (value unchanged)"),
        ("reason", "s", 48, "[-] why a set was refused (empty otherwise)"),
        ("integer", "B", 1, "[-] 1: whole numbers only (a code, a count), MAVLink MAV_PARAM_TYPE_INT32"),
    )
    name: str = ""
    value: float = 0.0
    min: float = 0.0
    max: float = 0.0
    accepted: int = 1
    reason: str = ""
    integer: int = 0


@dataclass(frozen=True)
class ControlEvent(Payload):
    """A human-readable event of the control node (mode change, failsafe, refusal): STATUSTEXT."""

    TYPE_ID: ClassVar[int] = 22
    FIELDS: ClassVar[tuple] = (("text", "s", 50, "[-] the event, at most 50 bytes as MAVLink STATUSTEXT"),)
    text: str = ""


# --- simulation -----------------------------------------------------------------------------
@dataclass(frozen=True)
class SimClock(Payload):
    """Lockstep tick of the simulator: the sensors of tick ``tick`` are published."""

    TYPE_ID: ClassVar[int] = 40
    FIELDS: ClassVar[tuple] = (("tick", "Q", 1, "[-] tick index"),)
    tick: int = 0


@dataclass(frozen=True)
class SimTruth(Payload):
    """Ground truth of the simulated vehicle (tests and logs only, never used for control)."""

    TYPE_ID: ClassVar[int] = 41
    FIELDS: ClassVar[tuple] = (
        ("eta", "d", 6, "[m, rad] true pose in NED"),
        ("nu", "d", 6, "[m/s, rad/s] true body velocity"),
        ("thrust", "d", 8, "[N] thrust each thruster produced"),
    )
    eta: np.ndarray = _arr(6)
    nu: np.ndarray = _arr(6)
    thrust: np.ndarray = _arr(8)


def payload_fields(cls: type[Payload]) -> list[str]:
    """Names of the body fields of a payload type (for recorders and docs)."""
    return [f.name for f in fields(cls) if f.name not in ("seq", "t_sample", "t_publish")]


def events_warn(status: ControlStatus, command: ThrusterCommand | None) -> bool:
    """Are the events of a tick with this status warnings? Yes while a failsafe is active or the
    thrusters are held neutral while armed: the operator's STATUSTEXT severity and the flight
    log's ``foxglove.Log`` level follow this one rule."""
    return bool(status.failsafe) or bool(status.armed and command is not None and not command.armed)


def neutral_command(t: float, n: int = 8) -> ThrusterCommand:
    """Disarmed, every output neutral, sampled at ``t`` [s]."""
    return ThrusterCommand(t_sample=t, armed=0, normalized=np.zeros(n), force=np.zeros(n))
