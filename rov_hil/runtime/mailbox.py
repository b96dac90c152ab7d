"""Where Zenoh samples wait for the loop: a latest-value slot or a bounded ring per key.

Zenoh calls :meth:`Mailbox.on_sample` on its own thread. The callback does only bounded, non-blocking
work: it looks the key up, decodes the contract payload (a ``struct.unpack``), checks the order
against the previous sample of that key and appends to a ``deque`` under a lock held for a few
dictionary operations. Everything else (age checks, building :class:`~rov_hil.runtime.inputs.Inputs`)
happens when the loop calls :meth:`Mailbox.take_inputs` with its own time.

Nothing a publisher sends can raise into the loop. A payload is dropped and counted under one reason:

``malformed``     shorter than the header, the wrong size for its type, or a field outside its
                  range (a thruster command whose ``armed`` is neither 0 nor 1)
``version``       contract version byte is not :data:`~rov_hil.contract.messages.CONTRACT_VERSION`
``wrong_type``    a payload type other than the one the key carries
``non_finite``    a NaN or infinity in any float
``duplicate``     the same ``seq`` as the previous accepted sample of the key from the same publisher
``out_of_order``  ``seq`` (modulo 2**32, serial-number arithmetic) or ``t_sample`` went backwards
                  within one publisher's stream
``stale``         at take time, older than the channel's ``max_age`` (``t - t_sample > max_age``)
``future``        at take time, ``t_sample - t > max_future`` (a publisher on another time base)
``overflow``      a ring of depth > 1 was full and its oldest sample was pushed out

Sequence numbers are scoped to the publishing session. Each publisher of the stack
(:class:`~rov_hil.runtime.zenoh_session.ContractPublisher`) sends Zenoh's source info with every
sample: its entity's global id (session id and publisher id) and the payload's ``seq``. The mailbox
checks the order per key *and* source, so a restarted publisher (a new session id) starts a stream of
its own at once, and a second publisher on the key (a forged one, if the hub's access list ever let
it through) cannot push a genuine stream's numbers forward and have its samples dropped as out of
order. Samples without source info (other tools) form one stream of their own. At most
:data:`MAX_STREAMS` sources are followed per key; a new one then replaces the one heard from
longest ago. Within one stream, after ``resync_after`` consecutive order rejections the mailbox
accepts the newest sample as the start of a new stream (counted in :attr:`Mailbox.resyncs`). A bug inside the callback (not a bad payload) is kept and raised as
:class:`MailboxFault` by the next take, so no thread error vanishes.

Order across keys: subscribe with one wildcard key expression (``keys.vehicle_all(v)``) and Zenoh
hands every sample of that vehicle to one callback in arrival order, so a lockstep ``sim/clock``
tick is seen only after the sensor samples published before it (:mod:`rov_hil.runtime.lockstep`).
"""

from __future__ import annotations

import math
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass, field, fields
from typing import Iterable

from rov_hil.contract.keys import key_for
from rov_hil.contract.messages import (
    CONTRACT_VERSION,
    HEADER_SIZE,
    ArmJoints,
    DepthSample,
    GcsHeartbeat,
    ImuSample,
    LeakStatus,
    OperatorInput,
    OperatorRequest,
    ParamSet,
    Payload,
    Setpoint,
    SimClock,
    SimTruth,
    ThrusterCommand,
    ThrusterStatus,
    decode,
)
from rov_hil.errors import ContractError
from rov_hil.runtime.inputs import INPUT_FIELDS, Inputs, add_payloads

DROP_REASONS = (
    "malformed",
    "version",
    "wrong_type",
    "non_finite",
    "duplicate",
    "out_of_order",
    "stale",
    "future",
    "overflow",
)
MAX_STREAMS = 8  # publishing sources followed per key
_SEQ_MOD = 1 << 32
_SEQ_HALF = 1 << 31


class MailboxFault(RuntimeError):
    """The mailbox's own callback failed (a bug, not a bad payload)."""


def sample_source(sample):
    """The publishing entity of a Zenoh sample, ``(session id, entity id)``, or None without source info."""
    info = sample.source_info
    if info is None:
        return None
    sid = info.source_id
    return (str(sid.zid), int(sid.eid))


@dataclass(frozen=True)
class Channel:
    """One key the mailbox listens to.

    Attributes
    ----------
    name : str
        Slot name; the :class:`~rov_hil.runtime.inputs.Inputs` field it fills, if any.
    key : str
        Concrete key expression (from :mod:`rov_hil.contract.keys`).
    payload : Payload subclass
        The only type accepted on this key.
    depth : int
        1 = latest value (a newer sample replaces the older one, not a loss); > 1 = a ring that keeps
        the newest ``depth`` samples and counts what it pushes out as ``overflow``.
    max_age : float
        [s] samples older than this when taken are dropped as ``stale`` (inf = no check; for keys
        published on another host's time base).
    max_future : float
        [s] samples stamped further than this ahead of the taking time are dropped as ``future``.
    """

    name: str
    key: str
    payload: type[Payload]
    depth: int = 1
    max_age: float = math.inf
    max_future: float = math.inf

    def __post_init__(self):
        if int(self.depth) != self.depth or self.depth < 1:
            raise ValueError(f"channel {self.name!r}: depth {self.depth!r} must be an integer ≥ 1")
        for n in ("max_age", "max_future"):
            v = getattr(self, n)
            if not (v > 0):
                raise ValueError(f"channel {self.name!r}: {n} {v!r} must be > 0")


@dataclass
class _Stream:
    """Order state of one publisher's samples on one key."""

    last_seq: int
    last_t: float
    streak: int = 0


@dataclass
class _Slot:
    channel: Channel
    ring: deque
    streams: dict = field(default_factory=dict)  # source → _Stream, least recently accepted first
    last_t: float = -math.inf  # [s] t_sample of the newest accepted sample (any source)
    arrival_ns: int = 0  # [ns] monotonic time the newest accepted sample was accepted


def check_payload(data: bytes | bytearray | memoryview, expected: type[Payload]) -> tuple[Payload | None, str | None]:
    """Decode ``data`` as ``expected``; return ``(payload, None)`` or ``(None, reason)``.

    The reason is one of ``malformed``, ``version``, ``wrong_type``, ``non_finite`` (see the module
    docstring). Never raises for any byte string.
    """
    data = bytes(data)
    if len(data) < HEADER_SIZE:
        return None, "malformed"
    if data[0] != CONTRACT_VERSION:
        return None, "version"
    if data[1] != expected.TYPE_ID:
        return None, "wrong_type"
    if len(data) != expected.size():
        return None, "malformed"
    try:
        return decode(data, expected), None
    except ContractError as exc:
        return None, "non_finite" if "non-finite" in str(exc) else "malformed"


_INPUT_FIELDS = {f.name: f for f in fields(Inputs) if f.name != "dropped"}
#: channels whose arrival, not their content, fills an Inputs field: the time of the take
_ARRIVAL_FIELDS = {"gcs_heartbeat": "gcs_heartbeat_t"}


class Mailbox:
    """Latest-value slots and bounded rings filled by Zenoh callbacks, emptied by the loop.

    Parameters
    ----------
    channels : iterable of Channel
        Names and keys must be unique.
    resync_after : int
        Consecutive order rejections on one key after which the newest sample starts a new stream.
    now_ns : callable
        ``now_ns() -> int`` [ns] monotonic, stamps each accepted sample's arrival (for
        :meth:`wait_due`; injectable for tests).
    """

    def __init__(self, channels: Iterable[Channel], *, resync_after: int = 3,
                 now_ns=time.monotonic_ns):
        self._now_ns = now_ns
        self._lock = threading.Lock()
        self._arrived = threading.Condition(self._lock)  # every accepted sample
        self._due = threading.Condition(self._lock)  # only the sample wait_due waits for
        self._awaited: tuple[str, float] | None = None  # (channel, t_min) of the wait_due in progress
        self._slots: dict[str, _Slot] = {}
        self._by_key: dict[str, _Slot] = {}
        for ch in channels:
            if ch.name in self._slots or ch.key in self._by_key:
                raise ValueError(f"channel {ch.name!r} on {ch.key!r}: name or key used twice")
            slot = _Slot(ch, deque(maxlen=ch.depth))
            self._slots[ch.name] = slot
            self._by_key[ch.key] = slot
        if resync_after < 1:
            raise ValueError(f"resync_after {resync_after!r} must be ≥ 1")
        self._resync_after = int(resync_after)
        self._dropped: dict[str, Counter] = {n: Counter() for n in self._slots}
        self._pending: Counter = Counter()
        self.resyncs: Counter = Counter()
        self.accepted: Counter = Counter()
        self.ignored = 0  # samples on keys the mailbox has no channel for (wildcard subscriptions)
        self._fault: BaseException | None = None
        self._subscribers: list = []

    # --- description -----------------------------------------------------------------------
    @property
    def channels(self) -> dict[str, Channel]:
        """Channels by name."""
        return {n: s.channel for n, s in self._slots.items()}

    # --- producer side (Zenoh threads) -----------------------------------------------------
    def offer(self, name: str, data: bytes | bytearray | memoryview, source=None) -> str | None:
        """Hand one encoded payload to channel ``name``; returns the drop reason or None if kept.

        ``source`` (hashable) names the publisher the payload came from; ``seq`` order is checked per
        source (module docstring). None is the stream of samples without a known source.
        """
        slot = self._slots[name]
        payload, reason = check_payload(data, slot.channel.payload)
        with self._lock:
            if reason is None and payload is not None:
                reason = self._order(slot, payload, source)
            if reason is not None:
                self._count(name, reason)
                return reason
            assert payload is not None  # no drop reason: decoded
            if slot.channel.depth > 1 and len(slot.ring) == slot.channel.depth:
                self._count(name, "overflow")
            slot.ring.append(payload)
            slot.arrival_ns = self._now_ns()
            self.accepted[name] += 1
            self._arrived.notify_all()
            awaited = self._awaited
            if awaited is not None and awaited[0] == name and payload.t_sample >= awaited[1]:
                self._due.notify_all()  # wake the loop once, not on every sample before its trigger
        return None

    def offer_key(self, key: str, data: bytes | bytearray | memoryview, source=None) -> str | None:
        """Like :meth:`offer`, by key; a key without a channel is ignored (returns ``"ignored"``)."""
        slot = self._by_key.get(key)
        if slot is None:
            with self._lock:
                self.ignored += 1
            return "ignored"
        return self.offer(slot.channel.name, data, source)

    def on_sample(self, sample) -> None:
        """The Zenoh subscriber callback. Never raises: a bug is kept for the next take."""
        try:
            self.offer_key(str(sample.key_expr), sample.payload.to_bytes(), sample_source(sample))
        except Exception as exc:  # noqa: BLE001 - handed to the loop, see take()
            with self._lock:
                if self._fault is None:
                    self._fault = exc
                self._arrived.notify_all()
                self._due.notify_all()

    def _order(self, slot: _Slot, p: Payload, source) -> str | None:
        stream = slot.streams.get(source)
        if stream is not None:
            d = (p.seq - stream.last_seq) % _SEQ_MOD
            reason = None
            if d == 0:
                reason = "duplicate"
            elif d >= _SEQ_HALF or p.t_sample < stream.last_t:
                reason = "out_of_order"
            if reason is not None:
                stream.streak += 1
                if stream.streak < self._resync_after:
                    return reason
                self.resyncs[slot.channel.name] += 1
            del slot.streams[source]  # re-inserted last: the most recently accepted source
        elif len(slot.streams) >= MAX_STREAMS:
            del slot.streams[next(iter(slot.streams))]  # the source accepted longest ago
        slot.streams[source] = _Stream(p.seq, p.t_sample)
        slot.last_t = p.t_sample
        return None

    def _count(self, name: str, reason: str) -> None:
        self._dropped[name][reason] += 1
        self._pending[reason] += 1

    # --- consumer side (the loop) ----------------------------------------------------------
    def _raise_fault(self) -> None:
        if self._fault is not None:
            exc, self._fault = self._fault, None
            raise MailboxFault(f"mailbox callback failed: {exc!r}") from exc

    def _take_locked(self, slot: _Slot, t: float | None) -> list[Payload]:
        items = list(slot.ring)
        slot.ring.clear()
        if t is None:
            return items
        ch = slot.channel
        kept = []
        for p in items:
            if t - p.t_sample > ch.max_age:
                self._count(ch.name, "stale")
            elif p.t_sample - t > ch.max_future:
                self._count(ch.name, "future")
            else:
                kept.append(p)
        return kept

    def take_channel(self, name: str, t: float | None = None) -> list[Payload]:
        """Everything waiting on one channel, oldest first; with ``t`` [s], age checks applied."""
        with self._lock:
            self._raise_fault()
            return self._take_locked(self._slots[name], t)

    def take(self, t: float | None, names: Iterable[str] | None = None) -> dict[str, list[Payload]]:
        """Everything waiting on the named channels (all by default), with age checks at ``t`` [s]
        (None: none)."""
        with self._lock:
            self._raise_fault()
            return {n: self._take_locked(self._slots[n], t) for n in (self._slots if names is None else names)}

    def take_inputs(self, t: float) -> Inputs:
        """Empty every channel named after an :class:`Inputs` field into one :class:`Inputs`.

        List fields receive all kept samples, oldest first; single-value fields the newest. A
        ``gcs_heartbeat`` sample sets ``Inputs.gcs_heartbeat_t = t``: the link stamps on its own
        time base, so the loop times the GCS failsafe from when the heartbeat reached it.
        ``Inputs.dropped`` holds the drops of every channel since the previous call, by reason.
        Channels with other names (``clock``) are left alone.

        Raises
        ------
        MailboxFault
            If the callback itself failed since the previous take.
        """
        names = [n for n in self._slots if n in _INPUT_FIELDS or n in _ARRIVAL_FIELDS]
        got = self.take(t, names)
        inputs = Inputs(dropped=self.take_dropped())
        for n, items in got.items():
            if n in _ARRIVAL_FIELDS:
                if items:
                    setattr(inputs, _ARRIVAL_FIELDS[n], t)
            else:
                add_payloads(inputs, items)
        return inputs

    def take_dropped(self) -> dict[str, int]:
        """Drops by reason since the previous call (all channels)."""
        with self._lock:
            out = dict(self._pending)
            self._pending.clear()
        return out

    def dropped(self) -> dict[str, dict[str, int]]:
        """Drops since creation, per channel and reason."""
        with self._lock:
            return {n: dict(c) for n, c in self._dropped.items() if c}

    def pending(self, name: str) -> int:
        """How many samples wait on a channel."""
        with self._lock:
            return len(self._slots[name].ring)

    def wait(self, name: str, timeout: float) -> bool:
        """Block (never from a callback) until channel ``name`` holds a sample or ``timeout`` [s] passes."""
        slot = self._slots[name]
        with self._arrived:
            return self._arrived.wait_for(lambda: bool(slot.ring) or self._fault is not None, timeout)

    def wait_due(self, name: str, t_min: float, until_ns: int) -> int | None:
        """Block (never from a callback) until channel ``name`` has accepted a sample stamped
        ``t_sample ≥ t_min`` [s], or the monotonic clock reaches ``until_ns`` [ns].

        The test is on the newest sample *accepted*, taken or not, so a sample that came before the
        call counts. Returns the monotonic arrival time [ns] of that newest sample, or None on
        timeout (a fault in the callback also ends the wait; the next take raises it). Meant for
        one waiter, the loop thread: the callback wakes it only for the sample it waits for.
        """
        slot = self._slots[name]
        with self._due:
            self._awaited = (name, t_min)
            try:
                while slot.last_t < t_min and self._fault is None:
                    remaining = until_ns - self._now_ns()
                    if remaining <= 0:
                        return None
                    self._due.wait(remaining / 1e9)
            finally:
                self._awaited = None
            return slot.arrival_ns if slot.last_t >= t_min else None

    # --- Zenoh wiring ----------------------------------------------------------------------
    def subscribe(self, session, key_expr: str | None = None, *, origin=None, direct: bool = False) -> "Mailbox":
        """Declare the Zenoh subscriber(s) that feed this mailbox.

        Parameters
        ----------
        session : zenoh.Session
        key_expr : str, optional
            One wildcard (e.g. ``keys.vehicle_all(v)``) dispatched by key, which keeps the order of
            samples across keys; default: one subscriber per channel key (no order across keys).
        origin : zenoh.Locality, optional
            ``zenoh.Locality.REMOTE`` to ignore this session's own publications.
        direct : bool
            Run the callback on Zenoh's network thread instead of zenoh-python's callback thread
            (less latency; the network thread then waits for the interpreter while Python code runs).
        """
        import zenoh  # noqa: PLC0415 - the mailbox itself works without Zenoh (tests, replay)

        kw = {} if origin is None else {"allowed_origin": origin}
        exprs = [key_expr] if key_expr is not None else list(self._by_key)
        for expr in exprs:
            handler = zenoh.handlers.Callback(self.on_sample, indirect=False) if direct else self.on_sample
            self._subscribers.append(session.declare_subscriber(expr, handler, **kw))
        return self

    def close(self) -> None:
        """Undeclare the subscribers (idempotent)."""
        while self._subscribers:
            self._subscribers.pop().undeclare()

    def __enter__(self) -> "Mailbox":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# --- the stack's channel sets ---------------------------------------------------------------
def vehicle_channels(vehicle: str, *, sensor_max_age: float = 0.1, ring_depth: int = 32,
                     truth: bool = False, clock: bool = False) -> list[Channel]:
    """What the control node listens to, named after the :class:`Inputs` fields.

    Parameters
    ----------
    vehicle : str
    sensor_max_age : float
        [s] staleness bound of the sensor and ESC-status keys (same host, same time base). It is
        also their ``max_future`` bound.
    ring_depth : int
        Ring size of the sensor keys and operator keys.
    truth : bool
        Also listen to ``sim/truth`` (tests, ``--estimator truth``).
    clock : bool
        Also listen to ``sim/clock`` (lockstep), as channel ``clock``.

    Operator keys come from topside over another host's clock: no age checks on them.
    """
    a, d, inf = sensor_max_age, ring_depth, math.inf
    spec = [  # (payload, depth, max_age, max_future); the key is the payload's, the name its Inputs field
        (ArmJoints, d, a, a),
        (ImuSample, d, a, a),
        (DepthSample, d, a, a),
        (LeakStatus, d, a, a),
        (ThrusterStatus, 1, a, a),
        (OperatorInput, d, inf, inf),
        (OperatorRequest, d, inf, inf),
        (Setpoint, 1, inf, inf),
        (ParamSet, d, inf, inf),
    ]
    if truth:
        spec.append((SimTruth, 1, a, a))
    out = [Channel(INPUT_FIELDS[tp], key_for(tp, vehicle), tp, depth, age, future) for tp, depth, age, future in spec]
    out.append(Channel("gcs_heartbeat", key_for(GcsHeartbeat, vehicle), GcsHeartbeat, 1))  # its arrival counts
    if clock:
        out.append(Channel("clock", key_for(SimClock, vehicle), SimClock, 8))
    return out


def simulator_channels(vehicle: str, *, depth: int = 8) -> list[Channel]:
    """What the simulated vehicle listens to: the thruster command key, as channel ``command``.

    No age check here: the simulated ESCs apply their own command timeout to the newest command.
    """
    return [Channel("command", key_for(ThrusterCommand, vehicle), ThrusterCommand, depth)]
