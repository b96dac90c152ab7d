"""Flight recorder: every tick of the loop to an MCAP file.

Why MCAP
--------
MCAP is the log container of Foxglove (and of ROS 2 bags since Iron): a user opens the file in a
tool they already know and plots ``/control/status.rho[0]`` against time without a converter. It is
self-describing (every channel carries its schema), it appends records sequentially, and its chunks
can be flushed one by one: a file whose writer was killed has no summary or footer but every chunk
written before the kill is intact and readable front to back. A MAVLink tlog would also open in a
known tool (MAVExplorer), but it carries only MAVLink messages, so the estimate with its σ, the
sliding-surface norm, ρ̂ and the loop timing would have to be squeezed into debug messages.

Encodings
---------
The numeric channels (estimate, status, thruster command, reference, loop timing, truth) are ROS 1
messages with ``ros1msg`` schemas whose comments carry the contract's units
(:mod:`rov_hil.runtime.log_ros1`): a message is one ``struct.pack``, where the shortest text of its
floats was most of what the writer thread cost. A payload's message is ``t_tick`` and then the
payload as the contract encodes it for the wire (its header, then its fields). The thruster
command is recorded as it was published (its publisher's ``seq`` and ``t_publish``); the estimate
and the status as the core made them (the core's ``seq``, ``t_publish`` = the tick's time), not as
their publishers stamp them. ``/control/health`` (its dropped inputs and events
are text) and Foxglove's well-known schemas below are JSON with JSON Schema
(:mod:`rov_hil.runtime.log_json`). Both are well-known MCAP encodings (the MCAP project's ROS 1
decoder reads the numeric channels: the tests); :func:`read_log` returns rows of either as dicts.

Durability
----------
The loop never touches the file. :meth:`FlightRecorder.record_tick` puts references to the tick's
immutable payloads on a bounded queue (O(1), never blocks; a full queue is counted in
:attr:`FlightRecorder.dropped`; a ``lossless`` recorder, for lockstep runs only, waits for room
instead). A writer thread encodes them (above), adds them to the current chunk
(:mod:`rov_hil.runtime.mcap_writer`) and, every ``flush_period`` (0.5 s by default, must be ≤ 1 s),
closes the chunk and flushes it to the operating system, optionally with ``fsync`` as well. A
``kill -9`` therefore loses at most the last ``flush_period`` plus the queue's latency. After every flush
the file is a valid MCAP file (:mod:`rov_hil.runtime.valid_mcap`: it ends with a footer without
summary), so what was flushed before a kill opens with the ``mcap`` package's default reader without
a recovery step (Foxglove itself was not tried); :func:`read_log` reads it too.
The writer thread never swallows an error: it stops, and the next ``record_*`` or ``close`` raises
:class:`RecorderError` from it.

Times
-----
Every message's MCAP log time is the wall clock, in ns since the Unix epoch, read when the loop
handed the tick over (:class:`UnixClock`: the monotonic clock, aligned once with the system clock,
so it never steps backwards), which lines the log up with a tlog, a candump log or a camera. The
loop's own time of the tick (simulated in lockstep, ``CLOCK_MONOTONIC`` since the run's epoch on
the wall clock) is the field ``t_tick`` [s] of every message of the project's channels
(:func:`read_log` adds it as ``_tick_time`` [ns]); their MCAP publish time stays the payload's
``t_publish`` on that same loop time base. A lockstep run faster than real time therefore spans
less wall time than simulated time, and Foxglove plays it back at the speed it ran.

Topics: the project's channels
------------------------------
``/state/estimate``          :class:`~rov_hil.contract.messages.Estimate` (pose, velocity, σ, health)
``/control/status``          :class:`~rov_hil.contract.messages.ControlStatus` (wrench τ, unallocated,
                             ρ̂, ‖s‖, mode, armed, failsafe, core-side timing)
``/actuator/thrusters/cmd``  :class:`~rov_hil.contract.messages.ThrusterCommand`
``/control/reference``       the reference sample (η_d, η̇_d, η̈_d)
``/control/loop``            :class:`~rov_hil.runtime.loop_stats.LoopSample` (period, lateness,
                             compute, overruns, trigger wait) as measured by the loop
``/control/health``          estimate health, sensor flags, failsafe bits, drops by reason, events
``/sim/truth``               :class:`~rov_hil.contract.messages.SimTruth`, simulation runs only

Topics: Foxglove's well-known schemas (:mod:`rov_hil.runtime.foxglove_messages`)
----------------------------------------------------------------------------------
``/tf/world``       ``foxglove.FrameTransform`` world → ned (z up → NED), at the first tick and
                    once a second (a live client that joins later gets it too)
``/tf/estimate``    ``foxglove.FrameTransform`` ned → base_link, the estimate η̂, every tick
``/tf/truth``       ``foxglove.FrameTransform`` ned → base_link_truth, simulation runs, every tick
``/tf/reference``   ``foxglove.FrameTransform`` ned → base_link_reference, η_d, every tick with one
``/log``            ``foxglove.Log`` the loop's events (mode changes, failsafes, refusals: what the
                    operator gets as STATUSTEXT), prefixed with their tick time: WARNING on a tick
                    with a failsafe active or the thrusters neutral while armed, else INFO; and one
                    INFO message at the first tick

A pose with a non-finite value writes no transform. In Foxglove, the 3D panel (display frame
``world``) shows the three body frames moving; the Log panel lists ``/log``; the Plot panel plots
any field of the project's channels against the wall-clock time.

Live view
---------
With ``live=`` (:class:`rov_hil.runtime.live_view.LiveView`) the writer thread also publishes every
message on a Foxglove WebSocket server, after writing it; ``path=None`` writes no file (the live
view only). The loop's side is unchanged: one non-blocking put per tick.
"""

from __future__ import annotations

import json
import logging
import operator
import queue
import struct
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from rov_hil.contract.messages import (
    CONTRACT_VERSION,
    HEADER_FIELDS,
    ControlStatus,
    Estimate,
    Payload,
    SimTruth,
    ThrusterCommand,
    events_warn,
)
from rov_hil.errors import ContractError
from rov_hil.runtime import foxglove_messages as fox
from rov_hil.runtime.inputs import TickOutput
from rov_hil.runtime.log_json import Layout, clean, dumps, encode, layout
from rov_hil.runtime.log_ros1 import (
    CODE_TYPES,
    MESSAGE_ENCODING,
    PACKAGE,
    SCHEMA_ENCODING,
    Field,
    Record,
    parse_schema,
)
from rov_hil.runtime.loop_stats import LoopSample
from rov_hil.runtime.mcap_writer import COMPRESSIONS, McapWriter
from rov_hil.runtime.realtime import RealtimeReport, RealtimeSettings, apply_realtime
from rov_hil.runtime.valid_mcap import ValidTailFile

log = logging.getLogger(__name__)

PROFILE = ""  # no profile: ROS 1 and JSON channels side by side
LIBRARY = "rov_hil flight recorder"
_STOP = object()
LOSSLESS_WAIT_S = 10.0  # [s] a lossless recorder's loop waits this long for room, then drops and counts
BURST_PERIOD_S = 0.02  # [s] a lossless recorder's writer takes what was queued this often


class RecorderError(RuntimeError):
    """The flight recorder cannot write (its thread stopped on an error, or it is closed)."""


_T_TICK = Field("t_tick", "float64", 0, "[s] the loop's time of the tick (the log time is the wall clock)")


_TICK_TIME = struct.Struct("<d")  # t_tick in front of a payload's own encoding


def payload_record(cls: type[Payload]) -> Record:
    """The ROS 1 record of a contract payload as logged: ``t_tick``, then the payload as the contract
    encodes it (:meth:`~rov_hil.contract.messages.Payload.encode`: its header and fields, little-endian
    and unpadded, which is ROS 1's serialization of these fields), each field's unit and purpose as
    the schema's comment (:mod:`rov_hil.runtime.log_ros1`).

    Raises
    ------
    TypeError
        If a field has no ROS 1 number type (a text field), so the encoding is not that schema's.
    """
    fields = [_T_TICK]
    for name, code, n, doc in (*((name, code, 1, doc) for name, code, doc in HEADER_FIELDS), *cls.FIELDS):
        if code not in CODE_TYPES:
            raise TypeError(f"{cls.__name__}.{name}: struct code {code!r} has no ROS 1 number type")
        fields.append(Field(name, CODE_TYPES[code], 0 if n == 1 else n, doc))
    about = (cls.__doc__ or cls.__name__).strip().splitlines()[0]
    record = Record(f"{PACKAGE}/{cls.__name__}", tuple(fields), about)
    if record.size != _TICK_TIME.size + cls.size():
        raise TypeError(f"{cls.__name__}: its encoding is {cls.size()} bytes, its schema's {record.size - _TICK_TIME.size}")
    return record


def _payload_encoder(t: float, payload: Any) -> bytes:
    """``t_tick``, then the payload's own encoding (ContractError, or AttributeError for no payload)."""
    return _TICK_TIME.pack(t) + payload.encode()


def _record_encoder(record: Record) -> Callable[[float, object], bytes | None]:
    """``(t, obj) → message``: ``t_tick`` and the fields of ``obj`` named as the record's."""
    get = operator.attrgetter(*(f.name for f in record.fields[1:]))
    return lambda t, obj: record.pack((t, *get(obj)))


REFERENCE_RECORD = Record(f"{PACKAGE}/ReferenceSample", (
    _T_TICK,
    Field("eta", "float64", 6, "[m, rad] desired pose (earth frame)"),
    Field("eta_dot", "float64", 6, "[m/s, rad/s] desired pose rate"),
    Field("eta_ddot", "float64", 6, "[m/s^2, rad/s^2] desired pose acceleration"),
), "Reference eta_d, eta_dot_d, eta_ddot_d (earth frame)")
LOOP_RECORD = Record(f"{PACKAGE}/LoopSample", (
    _T_TICK,
    Field("index", "uint64", 0, "[-] tick index"),
    Field("t", "float64", 0, "[s] tick time (deadline)"),
    Field("period", "float64", 0, "[s] measured start-to-start period (none for the first tick)"),
    Field("lateness", "float64", 0, "[s] start after release (deadline, or trigger sample)"),
    Field("compute", "float64", 0, "[s] compute time"),
    Field("overruns", "uint64", 0, "[-] deadlines missed so far"),
    Field("ticks", "uint64", 0, "[-] ticks run so far"),
    Field("wait", "float64", 0, "[s] release after deadline (sample-triggered ticks)"),
), "Loop timing of one tick, as measured by the loop")
HEALTH_SCHEMA = {
    "title": "Health",
    "description": "Estimate health, failsafes, dropped inputs and events of one tick",
    "type": "object",
    "properties": {
        "t_tick": {"type": "number", "description": _T_TICK.doc},
        "estimate_health": {"type": "integer", "description": "[-] 0 ok, 1 degraded (coasting), 2 bad"},
        "sensor_flags": {"type": "integer", "description": "[-] why: bit0 arm, bit1 imu, bit2 depth stale"},
        "sensor_age": {"type": "array", "items": {"type": "number"},
                       "description": "[s] age of the last accepted arm, imu, depth sample"},
        "failsafe": {"type": "integer", "description": "[-] bit field of active failsafes"},
        "armed": {"type": "integer", "description": "[-] 1 armed"},
        "dropped": {"type": "object", "description": "[-] inputs dropped since the previous tick, by reason"},
        "events": {"type": "array", "items": {"type": "string"}, "description": "events of this tick"},
    },
}

#: topic → the contract payload it carries
PAYLOAD_CHANNELS: dict[str, type[Payload]] = {
    "/state/estimate": Estimate,
    "/control/status": ControlStatus,
    "/actuator/thrusters/cmd": ThrusterCommand,
    "/sim/truth": SimTruth,
}
#: topic → its ROS 1 record: the project's numeric channels, a fixed layout of numbers each
RECORDS: dict[str, Record] = {
    **{topic: payload_record(cls) for topic, cls in PAYLOAD_CHANNELS.items()},
    "/control/reference": REFERENCE_RECORD,
    "/control/loop": LOOP_RECORD,
}
#: the project's channels: the numeric ones and /control/health (JSON: its events are text)
TOPICS: tuple[str, ...] = (*RECORDS, "/control/health")
#: topic → ``(t_tick, object) → message`` of a numeric channel (None, or an error, for an object that
#: does not fit): the contract's own encoding for payloads
ENCODERS: dict[str, Callable[[float, object], bytes | None]] = {
    **dict.fromkeys(PAYLOAD_CHANNELS, _payload_encoder),
    "/control/reference": _record_encoder(REFERENCE_RECORD),
    "/control/loop": _record_encoder(LOOP_RECORD),
}


#: the MCAP encodings of the JSON channels (/control/health, Foxglove's transforms and log)
JSON_SCHEMA_ENCODING, JSON_ENCODING = "jsonschema", "json"


@dataclass(frozen=True)
class ChannelSpec:
    """How one channel is written: its schema (name, encoding, data) and its messages' encoding;
    the file's channels and the live view's are the same."""

    schema_name: str
    schema_encoding: str
    schema_data: bytes
    message_encoding: str

    @classmethod
    def ros1(cls, record: Record) -> "ChannelSpec":
        return cls(record.name, SCHEMA_ENCODING, record.schema_text().encode(), MESSAGE_ENCODING)

    @classmethod
    def json(cls, schema: dict) -> "ChannelSpec":
        return cls(schema["title"], JSON_SCHEMA_ENCODING, json.dumps(schema).encode(), JSON_ENCODING)


#: topic → its Foxglove well-known JSON Schema (the schema name is the title)
FOXGLOVE_TOPICS: dict[str, dict] = {
    "/tf/world": fox.FRAME_TRANSFORM_SCHEMA,
    "/tf/estimate": fox.FRAME_TRANSFORM_SCHEMA,
    "/tf/truth": fox.FRAME_TRANSFORM_SCHEMA,
    "/tf/reference": fox.FRAME_TRANSFORM_SCHEMA,
    "/log": fox.LOG_SCHEMA,
}
WORLD_PERIOD_NS = 1_000_000_000  # [ns] /tf/world is repeated this often (wall clock)

#: topic → how it is written, every channel of a flight log
CHANNELS: dict[str, ChannelSpec] = {
    **{topic: ChannelSpec.ros1(record) for topic, record in RECORDS.items()},
    "/control/health": ChannelSpec.json(HEALTH_SCHEMA),
    **{topic: ChannelSpec.json(schema) for topic, schema in FOXGLOVE_TOPICS.items()},
}


class UnixClock:
    """[ns] since the Unix epoch, from the monotonic clock aligned once with the system clock.

    It never steps backwards (an NTP correction during a run does not reorder the log) and costs
    the loop one ``monotonic_ns`` call.
    """

    def __init__(self):
        self._offset = time.time_ns() - time.monotonic_ns()

    def __call__(self) -> int:
        return time.monotonic_ns() + self._offset


def _ns(t: float) -> int:
    """[ns] a log time from seconds; negative, non-finite and absurd (≥ 10¹⁰ s) times are 0 (MCAP
    times are unsigned 64-bit ns)."""
    return int(round(t * 1e9)) if 0.0 < t < 1e10 else 0


#: the numeric members of a /control/health message, in order (dropped and events follow them)
_HEALTH_NUMBERS = ("t_tick", "estimate_health", "sensor_flags", "sensor_age", "failsafe", "armed")


@dataclass(frozen=True)
class _Tick:
    t: float
    wall: int  # [ns] log time
    output: TickOutput
    loop: LoopSample | None
    truth: SimTruth | None
    dropped: dict | None


# --- the recorder ---------------------------------------------------------------------------
class FlightRecorder:
    """Write every tick to an MCAP file from a background thread.

    Parameters
    ----------
    path : str or Path or None
        The ``.mcap`` file (created or truncated); None writes no file (a live view only).
    flush_period : float
        [s] at most this long between chunk flushes, 0 < flush_period ≤ 1.
    queue_size : int
        Ticks that may wait for the writer; beyond that, ticks are dropped and counted (or, with
        ``lossless``, waited for).
    lossless : bool
        For loops whose time does not depend on the wall clock (lockstep simulation): a full queue
        makes :meth:`record_tick` wait for room (back-pressure on the loop) instead of dropping the
        tick; only a writer that makes no room within ``LOSSLESS_WAIT_S`` gets the tick dropped and
        counted. Its writer works in bursts (what was queued, every ``BURST_PERIOD_S``) rather than
        tick by tick, so the two threads hand the interpreter over less often. A real-time loop keeps
        the default (False): it never waits for the log, and the writer yields after every tick.
    compression : str
        ``zstd`` (default), ``lz4`` or ``none``; per chunk.
    fsync : bool
        Also ``fsync`` at every flush (survives power loss, not only a killed process; slower).
    metadata : dict, optional
        Strings stored as an MCAP metadata record ``rov_hil`` (vehicle, rate, scenario, ...).
    fifo_priority : int, optional
        SCHED_FIFO priority the writer thread gives itself, where permitted (below the loop's, so a
        chunk flush never delays a tick; what was refused is in :attr:`realtime_report`).
    name : str
        The node's name in the ``foxglove.Log`` messages.
    wall_clock : callable, optional
        [ns] since the Unix epoch, read by :meth:`record_tick` for the log time (default
        :class:`UnixClock`; tests pass their own).
    live : LiveView, optional
        A Foxglove WebSocket server the writer thread publishes every message on as well
        (:mod:`rov_hil.runtime.live_view`); closed with the recorder.
    """

    def __init__(self, path: str | Path | None, *, flush_period: float = 0.5, queue_size: int = 4096,
                 lossless: bool = False, compression: str = "zstd", fsync: bool = False,
                 metadata: dict | None = None,
                 fifo_priority: int | None = None, name: str = "control",
                 wall_clock: Callable[[], int] | None = None, live=None):
        if not 0 < flush_period <= 1.0:
            raise ValueError(f"flush_period {flush_period!r} must be in (0, 1] s")
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression {compression!r} must be one of {', '.join(COMPRESSIONS)}")
        self.path = None if path is None else Path(path)
        self.flush_period = float(flush_period)
        self.lossless = bool(lossless)
        self.name = str(name)
        self.live = live
        self._wall = wall_clock or UnixClock()
        self._queue: queue.Queue = queue.Queue(maxsize=int(queue_size))
        meta = {"contract_version": str(CONTRACT_VERSION), **{str(k): str(v) for k, v in (metadata or {}).items()}}
        self._meta = meta
        self._channels: dict[str, int] = {}
        self._file: ValidTailFile | None = None
        self._writer: McapWriter | None = None
        if self.path is not None:
            self._file = ValidTailFile(self.path, fsync=fsync)  # owned by the writer thread, closed in close()
            self._writer = McapWriter(self._file, compression=compression)
            self._writer.start(profile=PROFILE, library=LIBRARY)
            self._writer.add_metadata("rov_hil", meta)
            schema_ids: dict[str, int] = {}
            for topic, spec in CHANNELS.items():
                if spec.schema_name not in schema_ids:
                    schema_ids[spec.schema_name] = self._writer.register_schema(
                        name=spec.schema_name, encoding=spec.schema_encoding, data=spec.schema_data)
                self._channels[topic] = self._writer.register_channel(
                    topic=topic, message_encoding=spec.message_encoding, schema_id=schema_ids[spec.schema_name])
            self._writer.flush()  # header, schemas and channels are on disk before the first tick
        if live is not None:
            for topic, spec in CHANNELS.items():
                live.advertise(topic, spec)
        self._world_due = 0  # [ns] wall time at which /tf/world is written next
        self._health_layout: Layout | None = None  # built from the first tick
        self._first = True
        self._seq = 0
        self.dropped = 0  # ticks not recorded because the queue was full
        self.waited = 0  # ticks a lossless recorder made the loop wait for room
        self.written = 0  # ticks written by the thread
        self.unfit = 0  # records that did not fit their channel's schema: written to /log as JSON instead
        self.flushes = 0
        self._error: BaseException | None = None
        self._closed = False
        self._fifo_priority = fifo_priority
        self.realtime_report: RealtimeReport | None = None
        self._thread = threading.Thread(target=self._run, name="flight-recorder", daemon=True)
        self._thread.start()

    # --- loop side ---------------------------------------------------------------------------
    def _check(self) -> None:
        if self._error is not None:
            raise RecorderError(f"flight recorder {self.path} stopped: {self._error!r}") from self._error
        if self._closed:
            raise RecorderError(f"flight recorder {self.path} is closed")

    def record_tick(self, t: float, output: TickOutput, *, loop: LoopSample | None = None,
                    truth: SimTruth | None = None, dropped: dict | None = None) -> bool:
        """Queue one tick for writing; never blocks. Returns False if it had to be dropped.

        Parameters
        ----------
        t : float
            [s] the tick's time on the loop's time base (``t_tick``; the log time is the wall clock,
            read now).
        output : TickOutput
            What the core returned (its payloads are immutable and recorded as they are).
        loop : LoopSample, optional
            The loop's timing of this tick.
        truth : SimTruth, optional
            Simulator truth, if any.
        dropped : dict, optional
            Inputs dropped since the previous tick, by reason (``Inputs.dropped``).

        Raises
        ------
        RecorderError
            If the writer thread has stopped on an error, or the recorder is closed.
        """
        self._check()
        item = _Tick(t, self._wall(), output, loop, truth, None if dropped is None else dict(dropped))
        try:
            self._queue.put_nowait(item)
            return True
        except queue.Full:
            if self.lossless and self._wait_for_room(item):
                return True
            self.dropped += 1
            return False

    def _wait_for_room(self, item: "_Tick") -> bool:
        """Put ``item`` on the full queue of a lossless recorder once the writer has emptied half of it
        (waiting for half, not for one place, hands the interpreter to the writer once, not per tick)."""
        self.waited += 1
        deadline = time.monotonic() + LOSSLESS_WAIT_S
        while self._queue.qsize() > self._queue.maxsize // 2:
            self._check_error()  # a writer that stopped on an error never makes room
            if not self._thread.is_alive() or time.monotonic() >= deadline:
                log.warning("flight recorder %s: no room in %.0f s, tick dropped", self.path, LOSSLESS_WAIT_S)
                return False
            time.sleep(0.001)
        try:
            self._queue.put_nowait(item)
            return True
        except queue.Full:  # another thread records too: it took the room
            return False

    def close(self, timeout: float = 10.0) -> None:
        """Write what is queued, add the summary and footer, close the file.

        A writer still working through a long queue (a lossless recorder's, on a busy host) is waited
        for as long as it writes ticks; one that writes none for ``timeout`` is given up on.

        Raises
        ------
        RecorderError
            If the writer thread failed at any time, or writes no tick for ``timeout`` [s].
        """
        if self._closed:
            self._check_error()
            return
        self._closed = True
        while True:  # the stop marker must get in even if the queue is full
            try:
                self._queue.put(_STOP, timeout=0.1)
                break
            except queue.Full:
                if not self._thread.is_alive():
                    break
        written = -1
        while self._thread.is_alive() and self.written != written:
            written = self.written
            self._thread.join(timeout)
        if self._thread.is_alive():
            raise RecorderError(f"flight recorder {self.path}: writer wrote nothing for {timeout} s and did not finish")
        self._check_error()

    def _check_error(self) -> None:
        if self._error is not None:
            raise RecorderError(f"flight recorder {self.path} stopped: {self._error!r}") from self._error

    def __enter__(self) -> "FlightRecorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- writer thread -----------------------------------------------------------------------
    def _run(self) -> None:
        if self._fifo_priority is not None:
            self.realtime_report = apply_realtime(RealtimeSettings(fifo_priority=self._fifo_priority))
        try:
            next_flush = time.monotonic() + self.flush_period
            while True:
                try:
                    if self.lossless:  # in bursts: what was queued since the last one
                        item = self._queue.get_nowait()
                    else:
                        item = self._queue.get(timeout=max(0.0, next_flush - time.monotonic()))
                except queue.Empty:
                    item = None
                    if self.lossless:
                        time.sleep(min(BURST_PERIOD_S, max(0.0, next_flush - time.monotonic())))
                if item is _STOP:
                    break
                if item is not None:
                    self._write_tick(item)
                    self.written += 1
                    if not self.lossless and not self._queue.empty():
                        time.sleep(0)  # let the loop thread have the interpreter between ticks
                if time.monotonic() >= next_flush:
                    self._flush()
                    next_flush = time.monotonic() + self.flush_period
            while True:  # anything queued after the stop marker (none expected)
                try:
                    item = self._queue.get_nowait()
                except queue.Empty:
                    break
                if item is not _STOP:
                    self._write_tick(item)
                    self.written += 1
            if self._writer is not None and self._file is not None:
                self._writer.finish()
                self._file.finish()
        except BaseException as exc:  # noqa: BLE001 - kept and raised by the loop's next call
            log.error("flight recorder %s stopped: %r", self.path, exc)
            self._error = exc
        finally:
            if self._file is not None:
                self._file.close()
            if self.live is not None:
                self.live.close()

    def _flush(self) -> None:
        if self._writer is not None:
            self._writer.flush()  # ends the chunk and flushes the file: data, then a valid tail (valid_mcap)
        self.flushes += 1

    def live_report(self) -> dict | None:
        """What the live view published (:meth:`LiveView.report`), or None without one."""
        return None if self.live is None else self.live.report()

    def _add(self, topic: str, log_time: int, publish_time: int, data: bytes) -> None:
        if self._writer is not None:
            self._writer.add_message(self._channels[topic], log_time=log_time, publish_time=publish_time,
                                     data=data, sequence=self._seq)
        if self.live is not None:
            self.live.publish(topic, log_time, data)
        self._seq = (self._seq + 1) & 0xFFFFFFFF

    def _add_record(self, topic: str, log_time: int, publish_time: int, t: float, obj) -> None:
        """One message of a numeric channel; a record that does not fit its schema (a value of
        another shape or type) goes to ``/log`` as a warning with its JSON text, counted in
        :attr:`unfit`, so no number is lost and the writer goes on."""
        try:
            data = ENCODERS[topic](t, obj)
        except (ContractError, AttributeError, TypeError, struct.error):  # a payload's refusal, not a payload, ...
            data = None
        if data is not None:
            self._add(topic, log_time, publish_time, data)
            return
        self.unfit += 1
        body = clean(obj)
        text = dumps({"t_tick": t, **body} if isinstance(body, dict) else {"t_tick": t, "value": body})
        self._add_log(log_time, fox.LOG_WARNING, f"t={t:.3f} s: {topic} does not fit {RECORDS[topic].name}: {text}")

    def _add_transform(self, topic: str, log_time: int, child: str, eta) -> None:
        text = fox.pose_transform_json(log_time, child, eta)
        if text is not None:
            self._add(topic, log_time, log_time, text.encode())

    def _add_log(self, log_time: int, level: int, text: str) -> None:
        self._add("/log", log_time, log_time, dumps(fox.log_message(log_time, level, text, self.name)).encode())

    def _health_text(self, t: float, out: TickOutput, dropped: dict | None) -> str:
        """The ``/control/health`` message: its numbers through a layout, dropped inputs and events
        (empty on most ticks) after them."""
        events = [str(e) for e in out.events]
        values = (t, int(out.estimate.health), int(out.estimate.sensor_flags), out.estimate.sensor_age,
                  int(out.status.failsafe), int(out.status.armed))
        if self._health_layout is None:
            self._health_layout = layout(_HEALTH_NUMBERS, (0.0, *values[1:]))
        if self._health_layout is not None:
            tail = (',"dropped":' + (dumps(dropped) if dropped else "{}")
                    + ',"events":' + (dumps(events) if events else "[]"))
            text = encode(self._health_layout, values, tail)
            if text is not None:
                return text
        return dumps(dict(zip(_HEALTH_NUMBERS, values), dropped=dropped or {}, events=events))

    def _write_tick(self, item: _Tick) -> None:
        lt, t = item.wall, float(item.t)
        tick_ns = _ns(t)
        out = item.output
        self._add_record("/state/estimate", lt, _ns(out.estimate.t_publish), t, out.estimate)
        self._add_record("/control/status", lt, _ns(out.status.t_publish), t, out.status)
        self._add_record("/actuator/thrusters/cmd", lt, _ns(out.command.t_publish), t, out.command)
        if out.reference is not None:
            self._add_record("/control/reference", lt, tick_ns, t, out.reference)
        if item.loop is not None:
            self._add_record("/control/loop", lt, tick_ns, t, item.loop)
        self._add("/control/health", lt, tick_ns, self._health_text(clean(t), out, item.dropped).encode())
        if item.truth is not None:
            self._add_record("/sim/truth", lt, _ns(item.truth.t_publish), t, item.truth)
        # Foxglove's well-known schemas: the frame tree and the events
        if lt >= self._world_due:
            self._add("/tf/world", lt, lt, dumps(fox.world_transform(lt)).encode())
            self._world_due = lt + WORLD_PERIOD_NS
        self._add_transform("/tf/estimate", lt, fox.FRAME_ESTIMATE, out.estimate.eta)
        if item.truth is not None:
            self._add_transform("/tf/truth", lt, fox.FRAME_TRUTH, item.truth.eta)
        eta_d = getattr(out.reference, "eta", None)
        if eta_d is not None:
            self._add_transform("/tf/reference", lt, fox.FRAME_REFERENCE, eta_d)
        if self._first:
            self._first = False
            about = ", ".join(f"{k} {self._meta[k]}" for k in ("vehicle", "clock", "scenario") if k in self._meta)
            self._add_log(lt, fox.LOG_INFO, f"t={item.t:.3f} s: first tick" + (f" ({about})" if about else ""))
        if out.events:
            level = fox.LOG_WARNING if events_warn(out.status, out.command) else fox.LOG_INFO
            for e in out.events:
                self._add_log(lt, level, f"t={item.t:.3f} s: {e}")


# --- reading back ---------------------------------------------------------------------------
@dataclass
class FlightLog:
    """A flight log read back: rows per topic, in file order.

    Attributes
    ----------
    rows : dict
        topic → list of decoded messages (dicts, from ROS 1 or JSON; a ROS 1 channel's non-finite
        numbers are None, as JSON has them); each row also has ``_log_time`` [ns] (its
        MCAP log time: the wall clock) and, on the project's channels, ``_tick_time`` [ns] (the
        loop's time of its tick, from ``t_tick``; a log written before ``t_tick`` existed had its
        log time on the loop's time base, which is then taken).
    schemas : dict
        topic → the channel's JSON Schema, or a ROS 1 channel's fields as
        :meth:`~rov_hil.runtime.log_ros1.Record.describe` gives them (the same ``properties`` shape).
    metadata : dict
        name → metadata record.
    complete : bool
        True if the footer was reached (the writer closed the file); False for a file cut short,
        of which every message up to the last complete chunk is still returned.
    """

    rows: dict[str, list[dict]] = field(default_factory=dict)
    schemas: dict[str, dict] = field(default_factory=dict)
    metadata: dict[str, dict] = field(default_factory=dict)
    complete: bool = False

    def topic(self, name: str) -> list[dict]:
        """Rows of one topic (empty if none)."""
        return self.rows.get(name, [])

    def column(self, topic: str, name: str) -> np.ndarray:
        """One field of a topic as an array (rows × values); None entries become NaN."""
        vals = [r[name] for r in self.topic(topic)]
        return np.array([[np.nan if x is None else x for x in v] if isinstance(v, list)
                         else (np.nan if v is None else v) for v in vals], dtype=float)


def _json_row(data: bytes) -> dict:
    """A JSON message as a row; ValueError for one that is not a JSON object."""
    row = json.loads(data)
    if not isinstance(row, dict):
        raise ValueError(f"a JSON {type(row).__name__}, not an object")
    return row


def read_log(path: str | Path) -> FlightLog:
    """Read a flight log front to back, without relying on its summary or footer.

    A file whose writer was killed ends with the tail of its last flush, a footer without a summary
    (:mod:`rov_hil.runtime.valid_mcap`), or, written by another writer, inside a record; reading stops
    there and :attr:`FlightLog.complete` is False (a closed log's footer points at its summary).
    Any other inconsistency (bad magic, a message on an unknown channel, a corrupt record, a
    message encoding other than ROS 1 and JSON, a ROS 1 message of the wrong size) raises
    :class:`mcap.exceptions.McapError`. Logs whose project channels were JSON read as they did.
    """
    log = FlightLog()
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    decoders: dict[int, Callable[[bytes], dict]] = {}  # channel id → message → row
    with open(path, "rb") as f:
        reader = StreamReader(f, skip_magic=False)
        try:
            for rec in reader.records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                    schema = schemas.get(rec.schema_id)
                    if rec.message_encoding == MESSAGE_ENCODING:
                        if schema is None or schema.encoding != SCHEMA_ENCODING:
                            raise McapError(f"{path}: ROS 1 channel {rec.topic} without its ros1msg schema")
                        try:
                            record = parse_schema(schema.name, schema.data.decode())
                        except ValueError as exc:
                            raise McapError(f"{path}: channel {rec.topic}: {exc}") from exc
                        decoders[rec.id] = record.unpack
                        log.schemas[rec.topic] = record.describe()
                    elif rec.message_encoding == JSON_ENCODING:
                        decoders[rec.id] = _json_row
                        if schema is not None:
                            try:
                                log.schemas[rec.topic] = json.loads(schema.data)
                            except ValueError as exc:
                                raise McapError(f"{path}: channel {rec.topic}: its schema is not JSON ({exc})") from exc
                    else:
                        raise McapError(f"{path}: channel {rec.topic}: message encoding {rec.message_encoding!r} "
                                        f"is neither {MESSAGE_ENCODING} nor {JSON_ENCODING}")
                elif isinstance(rec, Message):
                    ch = channels.get(rec.channel_id)
                    if ch is None:
                        raise McapError(f"{path}: message on unknown channel {rec.channel_id}")
                    try:
                        row = decoders[rec.channel_id](rec.data)
                    except ValueError as exc:
                        raise McapError(f"{path}: a message on {ch.topic}: {exc}") from exc
                    row["_log_time"] = rec.log_time
                    if "t_tick" in row:
                        tick = row["t_tick"]
                        if tick is not None and (isinstance(tick, bool) or not isinstance(tick, (int, float))):
                            raise McapError(f"{path}: a message on {ch.topic}: t_tick {tick!r} is not a number")
                        row["_tick_time"] = None if tick is None else _ns(tick)
                    elif ch.topic in TOPICS:
                        row["_tick_time"] = rec.log_time
                    log.rows.setdefault(ch.topic, []).append(row)
                elif isinstance(rec, Footer):
                    log.complete = rec.summary_start > 0
                    break
                elif isinstance(rec, Metadata):
                    log.metadata[rec.name] = dict(rec.metadata)
        except (EndOfFile, struct.error):  # the cut-off tail of a killed writer: keep what was read
            log.complete = False
    return log
