"""The control node: one vehicle's fixed-rate loop on the Zenoh bus.

Per tick, the three calls of ros2_control and nothing else::

    tick    = clock.wait()                          # WallClock (absolute deadlines), TriggeredClock
                                                    # (deadline + its sensor sample) or LockstepFollower
    inputs  = hardware.read(tick.t, tick.dt)        # latest samples from the mailbox, drops counted
    output  = core.update(tick.t, tick.dt, inputs)  # estimate → control → allocate (safety policy inside)
    hardware.write(tick.t, tick.dt, output.command)

then the loop's own bookkeeping: the tick's timing goes into :class:`~rov_hil.runtime.loop_stats.LoopStats`
and into the ``control/status`` it publishes with ``state/estimate``; the flight recorder gets the
whole tick (a queue put, the writer thread does the file work); a time-series row is kept when asked.

Timing. ``compute`` is measured on ``wall`` from the moment the clock released the tick to the end of
``write`` (what delays the command); ``tick_busy`` to the end of the tick's bookkeeping (what the
loop thread spends per period). The wall clock never bursts to catch up: a late loop skips to the
latest deadline and the clock counts the missed ones (:class:`~rov_hil.runtime.clock.WallClock`);
the node hands the streak of late ticks to the core (``Inputs.overrun_streak``, the OVERRUN
failsafe). In lockstep the simulator's ``sim/clock`` paces the loop and lateness is zero by
definition.

Safety. The node adds no policy of its own: a stale or missing input makes the estimator report an
unhealthy estimate and the core commands neutral (``ControlCore``); the node publishes that estimate
every tick, so a listener sees the stale health on the same tick the thrusters go neutral, and it
keeps the health transitions for its report. ``deactivate`` disarms and sends one neutral command.

Lifecycle (ros2_control's): ``configure`` (declare subscribers and publishers, then the liveliness
token, so a peer that sees the token knows the node listens) → ``activate`` (outputs on, armed if
asked) → ``run`` → ``deactivate`` → ``shutdown``. ``run`` ends after ``max_ticks`` deadlines, on
:meth:`ControlNode.request_stop`, or when the node named ``stop_when_gone`` has been seen and its
liveliness token disappears (the simulator in lockstep).

The other nodes. The bus driver node turns the bus into the sensor keys and
``actuator/thrusters/status`` and takes ``actuator/thrusters/cmd``. The operator-link node
publishes ``operator/input``, ``operator/request``, ``setpoint``, ``operator/heartbeat`` and
``operator/param_set``, which arrive in ``Inputs`` for the core's mode machine (a core built with
``modes``). For the link the node publishes, after each tick, the verdicts on the tick's requests
(``operator/result``), its events (``control/event``) and the answers to parameter sets
(``control/param``); with a parameter table it serves the whole table on the
``control/parameters`` queryable. Sets are applied by the loop thread, before the tick's update.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

from rov_hil.contract import keys
from rov_hil.contract.messages import ControlEvent, Payload, RequestResult, SimTruth
from rov_hil.contract.parameters import ParameterTable, encode_table
from rov_hil.runtime.clock import LockstepClock, Tick
from rov_hil.runtime.inputs import Inputs, TickOutput
from rov_hil.runtime.lifecycle import ACTIVE, Lifecycle, LifecycleError
from rov_hil.runtime.liveliness import AliveToken, LivelinessWatcher
from rov_hil.runtime.lockstep import LockstepFollower, LockstepTimeout
from rov_hil.runtime.loop_stats import LatencyStats, LoopStats
from rov_hil.runtime.realtime import RealtimeReport, RealtimeSettings, apply_realtime
from rov_hil.runtime.recorder import RecorderError

log = logging.getLogger(__name__)

_WAIT_SLICE = 0.05  # [s] lockstep waits are cut into slices to check stop requests and liveliness
_MAX_TRANSITIONS = 256
_MAX_EVENTS_PER_TICK = 16  # events beyond these in one tick are counted, not published


@dataclass
class NodeReport:
    """What a control node did, for ``summary.json`` and the terminal."""

    ticks: int = 0
    stop_reason: str = ""
    loop: dict = field(default_factory=dict)
    sensor_to_command: dict = field(default_factory=dict)
    tick_busy: dict = field(default_factory=dict)  # [s] the loop thread's whole work per tick
    health_transitions: list = field(default_factory=list)  # [(t, health)] when the estimate's health changed
    thruster_health: list = field(default_factory=list)  # [(t, healthy_mask)] when the thruster status changed
    neutral_while_armed: int = 0  # ticks the core refused to command thrust while armed
    ticks_without_new_truth: int = 0  # ticks at which no new sim/truth had arrived (after the first one)
    dropped_inputs: dict = field(default_factory=dict)  # channel → reason → count
    counters: dict = field(default_factory=dict)
    recorder: dict = field(default_factory=dict)
    realtime: dict = field(default_factory=dict)
    trigger: dict = field(default_factory=dict)  # sample-triggered ticks: channel, window, timeout, counts
    timeseries_rows_lost: int = 0
    timeseries_rows_before_truth: int = 0  # ticks before the first sim/truth: no row (it would lack the true state)
    thrusters_lost_reads: int = 0  # reads while the driver node owning the thrusters was gone
    parameter_sets: int = 0  # parameter set requests answered (refused ones included)
    parameter_refused: int = 0
    events_not_published: int = 0  # events beyond the per-tick bound
    estimator: dict = field(default_factory=dict)  # per sensor: samples accepted, rejected (gate), late, invalid
    isolation: dict = field(default_factory=dict)  # the reversed-thruster check: isolated, lowest gain error

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


class ControlNode(Lifecycle):
    """The fixed-rate loop of one vehicle (module docstring).

    Parameters
    ----------
    core : ControlCore
    hardware : object
        ``configure / activate / read(t, dt) / write(t, dt, command) / deactivate / shutdown`` and,
        optionally, ``publish_telemetry(t, estimate, status)``, ``mailbox`` (for drop counts) and
        ``last_sent`` (the command as published, recorded with its ``seq`` and ``t_publish``):
        :class:`~rov_hil.runtime.zenoh_hardware.ZenohHardware`.
    period : float
        [s] nominal loop period T (the clock handed to :meth:`run` ticks at it).
    vehicle_id : str
    name : str
        Node name of the liveliness token ``rov/<vehicle_id>/alive/<name>``.
    session : zenoh.Session, optional
        For the liveliness token and watcher; without one neither is declared.
    recorder : FlightRecorder, optional
        Gets every tick.
    recorder_on_error : str
        What a failed flight recorder (full disk, I/O error) does to the loop: ``continue`` (the
        default: the vehicle keeps its control; the failure and the ticks no longer recorded are in
        the report, and :meth:`shutdown` does not raise) or ``stop`` (:meth:`run` raises
        :class:`~rov_hil.runtime.recorder.RecorderError`; the ESCs then stop on their timeout).
    timeseries : TimeseriesRecorder, optional
        Gets one row per tick while it has room (rows beyond are counted as lost). A tick at which
        no new ``sim/truth`` arrived gets the newest one received (real time: a simulator period old);
        ticks before the first one write no row (counted), so every row carries the true state.
    wall : callable
        ``wall() -> float`` [s], a monotonic clock for compute times.
    stamp : callable, optional
        ``stamp() -> float`` [s] on the loop's time base, for the sensor-to-command latency: per
        command, its publication time minus the ``t_publish`` of the newest sample (sensor or truth)
        received so far, i.e. the age of the newest information the command could use. Only
        meaningful when publishers stamp ``t_publish`` on the same base (wall clock on one host).
    arm_on_activate : bool
        Arm the core in :meth:`activate` (simulation runs; on a vehicle arming is an operator request).
    max_ticks : int, optional
        Stop once a tick with ``index >= max_ticks - 1`` has run (deadlines, so skipped ones count).
    stop_when_gone : str
        Stop when this node's liveliness token, once seen, disappears ("" = never).
    start_timeout, lockstep_timeout : float
        [s] lockstep: bound of the wait for the first tick and for each later one.
    realtime : RealtimeSettings, optional
        Applied to the loop thread at the start of :meth:`run`.
    parameters : ParameterTable, optional
        The live tunable table (gains, failsafe settings): ``Inputs.param_sets`` are applied to it
        and answered; with a session it is served on the ``control/parameters`` queryable.
    on_update : callable, optional
        ``on_update(tick, inputs, output)`` after the core's update, before the write: fault
        schedules and hooks of in-process runs (:func:`run_in_process`).
    """

    def __init__(self, core, hardware, *, period: float, vehicle_id: str, name: str = "control", session=None,
                 recorder=None, recorder_on_error: str = "continue", timeseries=None,
                 wall: Callable[[], float] = time.perf_counter,
                 stamp: Callable[[], float] | None = None, arm_on_activate: bool = False,
                 max_ticks: int | None = None, stop_when_gone: str = "", start_timeout: float = 60.0,
                 lockstep_timeout: float = 5.0, realtime: RealtimeSettings | None = None,
                 parameters: ParameterTable | None = None, on_update: Callable | None = None):
        self.core = core
        self.on_update = on_update
        # without a table every set is refused, visibly; only a real table is served to the link
        self.parameters = parameters if parameters is not None else ParameterTable(())
        self._queryable = None
        self.hardware = hardware
        self.clock: Any = None  # the clock run() ticks on
        self.vehicle_id = vehicle_id
        self.name = name
        self.session = session
        if recorder_on_error not in ("continue", "stop"):
            raise ValueError(f"recorder_on_error {recorder_on_error!r}: 'continue' or 'stop'")
        self.recorder = recorder
        self.recorder_on_error = recorder_on_error
        self._recorder_error: tuple[float, str] | None = None  # (tick time, error) of a failed recorder
        self._recorder_lost = 0  # ticks not recorded after the failure
        self.timeseries = timeseries
        self.wall = wall
        self.stamp = stamp
        self.arm_on_activate = arm_on_activate
        self.max_ticks = max_ticks
        self.stop_when_gone = stop_when_gone
        self.start_timeout = float(start_timeout)
        self.lockstep_timeout = float(lockstep_timeout)
        self.realtime = realtime
        self.lockstep = False
        self.stats = LoopStats(period)
        self.latency = LatencyStats()
        self.busy = LatencyStats()  # [s] whole tick: read → write plus telemetry, recording, bookkeeping
        self.report = NodeReport()
        self._stop = threading.Event()
        self._token: AliveToken | None = None
        self._watcher: LivelinessWatcher | None = None
        self._last_health: int | None = None
        self._last_mask: int | None = None  # the newest thruster status's healthy_mask
        self._realtime_report: RealtimeReport | None = None
        self._overruns = 0  # the clock's overrun count at the previous tick
        self._streak = 0  # consecutive ticks that came late
        self._truth: SimTruth | None = None  # newest sim/truth received (time-series rows of ticks without a new one)
        self._newest_publish: float | None = None  # [s] newest t_publish of any sensor or truth sample

    # --- lifecycle ---------------------------------------------------------------------------
    def on_configure(self) -> None:
        """Open the hardware (subscribers, publishers), then declare the liveliness token."""
        self.hardware.configure()
        if self.session is not None:
            if self.stop_when_gone:
                self._watcher = LivelinessWatcher(self.session, self.vehicle_id)
            if len(self.parameters):
                self._queryable = self.session.declare_queryable(keys.control_parameters(self.vehicle_id),
                                                                 self._on_parameter_query)
            self._token = AliveToken(self.session, self.vehicle_id, self.name)

    def _on_parameter_query(self, query) -> None:
        """Zenoh thread: reply with the whole table (values read as they stand; never raises)."""
        try:
            query.reply(keys.control_parameters(self.vehicle_id), encode_table(self.parameters.describe()))
        except Exception:  # noqa: BLE001 - a failed reply costs the asking link a retry, never the loop
            pass

    def on_activate(self) -> None:
        """Outputs on; arm the core if ``arm_on_activate``."""
        self.hardware.activate()
        if self.arm_on_activate:
            self.core.arm()

    def on_deactivate(self) -> None:
        """Disarm and send one neutral command."""
        self.core.disarm()
        self.hardware.deactivate()

    def on_shutdown(self) -> None:
        """Undeclare everything, close the flight recorder.

        Raises
        ------
        RecorderError
            With ``recorder_on_error = "stop"``, if the recorder's writer failed at any time (after
            everything else was closed); with ``continue`` the failure goes into the report.
        """
        try:
            if self._token is not None:
                self._token.close()
                self._token = None
            if self._queryable is not None:
                self._queryable.undeclare()
                self._queryable = None
            if self._watcher is not None:
                self._watcher.close()
                self._watcher = None
            self.hardware.shutdown()
        finally:
            if self.recorder is not None:
                try:
                    self.recorder.close()
                except RecorderError as exc:
                    if self.recorder_on_error == "stop":
                        raise
                    if self._recorder_error is None:
                        self._recorder_error = (math.nan, str(exc))

    def request_stop(self) -> None:
        """Ask :meth:`run` to return after the current tick (safe from signal handlers and threads)."""
        self._stop.set()

    def apply_realtime(self) -> RealtimeReport | None:
        """Apply the real-time settings to the calling thread, once (:meth:`run` calls it too).

        Call it from the loop's thread before choosing the first deadline: ``mlockall`` of a
        Python process can take tens of milliseconds.
        """
        if self._realtime_report is None and self.realtime is not None and self.realtime.requested:
            self._realtime_report = apply_realtime(self.realtime)
        return self._realtime_report

    # --- the loop ----------------------------------------------------------------------------
    def run(self, clock, start_at_ns: int | None = None) -> NodeReport:
        """Run ticks from ``clock`` until a stop condition (class docstring); returns the report.

        Parameters
        ----------
        clock : WallClock, TriggeredClock or LockstepFollower
            Where ticks come from.
        start_at_ns : int, optional
            [ns] wall clock: deadline 0 on ``CLOCK_MONOTONIC``; the clock is started here, after the
            real-time settings were applied (``mlockall`` can take tens of milliseconds). Without it
            a wall clock starts at its first ``wait``.

        Raises
        ------
        LockstepTimeout
            Lockstep: no tick within the timeout while the simulator is (still) alive.
        RecorderError
            The recorder failed (a full disk, an I/O error) and ``recorder_on_error = "stop"``.
        MailboxFault
            The mailbox's callback failed (a bug, never a bad payload).
        """
        if self.state != ACTIVE:
            raise LifecycleError(f"run() in state {self.state}")
        self.clock = clock
        self.lockstep = isinstance(clock, LockstepFollower)
        self.apply_realtime()
        if start_at_ns is not None and not self.lockstep:
            clock.start(at_ns=start_at_ns)
        reason = "stop_requested"
        while not self._stop.is_set():
            tick = self._next_tick()
            if tick is None:
                reason = "peer_gone" if self._peer_gone() else "stop_requested"
                break
            self.step(tick)
            if self.max_ticks is not None and tick.index >= self.max_ticks - 1:
                reason = "ticks"
                break
        self.report.stop_reason = reason
        report = self.finish_report()
        log.info("control node %s/%s: %d ticks, stopped: %s", self.vehicle_id, self.name, report.ticks, reason)
        return report

    def step(self, tick: Tick) -> TickOutput:
        """One tick: read → update → write, then timing, telemetry, recording."""
        w0 = self.wall()
        hw = self.hardware
        inputs = hw.read(tick.t, tick.dt)
        self._streak = self._streak + 1 if tick.overruns > self._overruns else 0
        self._overruns = tick.overruns
        inputs.overrun_streak = self._streak  # for the core's OVERRUN failsafe
        answers = self._apply_parameters(tick.t, inputs)
        out = self.core.update(tick.t, tick.dt, inputs)
        if self.on_update is not None:
            self.on_update(tick, inputs, out)
        hw.write(tick.t, tick.dt, out.command)
        compute = self.wall() - w0
        self._note_inputs(tick.t, inputs)
        if self.stamp is not None and self._newest_publish is not None:
            self.latency.add(self.stamp() - self._newest_publish)
        sample = self.stats.record(tick, compute)
        status = dataclasses.replace(
            out.status, period=0.0 if math.isnan(sample.period) else sample.period,  # the contract has no NaN
            lateness=max(0.0, tick.lateness), compute=compute, overruns=sample.overruns & 0xFFFFFFFF,
            ticks=sample.ticks & 0xFFFFFFFF)
        sent = getattr(hw, "last_sent", None)  # the command as published: its seq and publication time
        if sent is not None and sent.t_sample == out.command.t_sample:
            out = dataclasses.replace(out, status=status, command=sent)
        else:
            out = dataclasses.replace(out, status=status)
        publish = getattr(hw, "publish_telemetry", None)
        if publish is not None:
            publish(tick.t, out.estimate, status, self._for_link(tick.t, out, answers))
        if self.recorder is not None:
            self._record(tick.t, out, sample, inputs)
        if self.timeseries is not None:
            if self._truth is None:
                self.report.timeseries_rows_before_truth += 1  # a row carries the true state, or is not written
            elif self.timeseries.n < self.timeseries.data.shape[0]:
                row_inputs = inputs if inputs.truth is not None else dataclasses.replace(inputs, truth=self._truth)
                self.timeseries.add(tick.t, row_inputs, out)
            else:
                self.report.timeseries_rows_lost += 1
        self._track_health(tick.t, out)
        self.busy.add(self.wall() - w0)
        return out

    def _apply_parameters(self, t: float, inputs: Inputs) -> list:
        """Apply the tick's parameter sets (before its update); their answers for the link."""
        return [self.parameters.set(r, t) for r in inputs.param_sets]

    def _for_link(self, t: float, out: TickOutput, answers: list) -> list:
        """What the operator link answers with: request verdicts, events, parameter answers."""
        if not (out.request_results or out.events or answers):
            return answers
        extra: list[Payload] = [RequestResult(t_sample=t, source=int(src), request_seq=int(seq), accepted=int(reason is None))
                 for src, seq, reason in out.request_results]
        events = out.events[:_MAX_EVENTS_PER_TICK]
        self.report.events_not_published += len(out.events) - len(events)
        extra += [ControlEvent(t_sample=t, text=e) for e in events]
        return extra + answers

    def _record(self, t: float, out: TickOutput, sample, inputs: Inputs) -> None:
        """Hand the tick to the flight recorder; a failed recorder stops the loop or is noted."""
        if self._recorder_error is not None:
            self._recorder_lost += 1
            return
        try:
            self.recorder.record_tick(t, out, loop=sample, truth=inputs.truth, dropped=inputs.dropped)
        except RecorderError as exc:
            if self.recorder_on_error == "stop":
                raise
            self._recorder_error = (float(t), str(exc))
            self._recorder_lost += 1

    def _note_inputs(self, t: float, inputs: Inputs) -> None:
        """Keep the newest truth and the newest sensor publication time seen so far; note thruster
        health changes."""
        st = inputs.thruster_status
        if st is not None and int(st.healthy_mask) != self._last_mask:
            self._last_mask = int(st.healthy_mask)
            if len(self.report.thruster_health) < _MAX_TRANSITIONS:
                self.report.thruster_health.append((float(t), self._last_mask))
        if inputs.truth is not None:
            self._truth = inputs.truth
        else:
            self.report.ticks_without_new_truth += 1 if self._truth is not None else 0
        for p in (*inputs.arm, *inputs.imu, *inputs.depth, inputs.truth):
            if p is not None and (self._newest_publish is None or p.t_publish > self._newest_publish):
                self._newest_publish = p.t_publish

    def _track_health(self, t: float, out: TickOutput) -> None:
        h = int(out.estimate.health)
        if h != self._last_health:
            if len(self.report.health_transitions) < _MAX_TRANSITIONS:  # logged as kept: bounded
                log.log(logging.WARNING if h == 2 else logging.INFO, "t = %.3f s: estimate health %d (was %s)",
                        t, h, self._last_health)
                self.report.health_transitions.append((float(t), h))
            self._last_health = h
        if self.core.armed and not out.command.armed:
            self.report.neutral_while_armed += 1

    def _next_tick(self) -> Tick | None:
        if not self.lockstep:
            return self.clock.wait()
        bound = self.start_timeout if self.clock.current is None else self.lockstep_timeout
        deadline = time.monotonic() + bound
        while not self._stop.is_set():
            try:
                return self.clock.wait(timeout=_WAIT_SLICE)
            except LockstepTimeout:
                if self._peer_gone():
                    return None
                if time.monotonic() >= deadline:
                    raise
        return None

    def _peer_gone(self) -> bool:
        return self._watcher is not None and self._watcher.gone(self.stop_when_gone)

    # --- report ------------------------------------------------------------------------------
    def finish_report(self) -> NodeReport:
        """Fill the report from the statistics and counters gathered so far."""
        r = self.report
        r.ticks = self.stats.ticks
        r.loop = self.stats.summary().as_dict()
        r.sensor_to_command = self.latency.summary()
        r.tick_busy = self.busy.summary()
        mailbox = getattr(self.hardware, "mailbox", None)
        r.dropped_inputs = mailbox.dropped() if mailbox is not None else {}
        r.thrusters_lost_reads = int(getattr(self.hardware, "thrusters_lost_reads", 0))
        r.parameter_sets, r.parameter_refused = self.parameters.sets, self.parameters.refused
        r.counters = dataclasses.asdict(self.core.counters)
        r.estimator = dict(getattr(self.core.estimator, "counters", {}))
        iso = getattr(self.core, "isolation", None)
        r.isolation = iso.report() if iso is not None else {}
        if self.recorder is not None:
            failed = self._recorder_error
            r.recorder = {"path": None if self.recorder.path is None else str(self.recorder.path),
                          "written": self.recorder.written,
                          "dropped": self.recorder.dropped, "flushes": self.recorder.flushes,
                          "unfit": self.recorder.unfit,
                          "flush_period_s": self.recorder.flush_period,
                          "error": None if failed is None else failed[1],
                          "failed_at_s": None if failed is None or math.isnan(failed[0]) else failed[0],
                          "ticks_not_recorded": self._recorder_lost,
                          "realtime": None if self.recorder.realtime_report is None
                          else self.recorder.realtime_report.as_dict(),
                          "live": self.recorder.live_report()}
        if self._realtime_report is not None:
            r.realtime = self._realtime_report.as_dict()
        trigger_report = getattr(self.clock, "report", None)
        if trigger_report is not None:
            r.trigger = trigger_report()
        return r


def run_in_process(core, hardware, rate_hz: float, duration: float, *, on_tick: Callable | None = None,
                   arm: bool = True, timeseries=None, recorder=None, vehicle_id: str = "sim") -> NodeReport:
    """The control node's loop on a :class:`~rov_hil.runtime.clock.LockstepClock`, in one process.

    Ticks k = 0 .. round(duration · rate) at t = k / rate, as fast as the machine allows and
    deterministic: simulated time advances only after the core answered the tick (ArduPilot SITL's
    and PX4's lockstep, both sides in one process). ``on_tick(k, t, inputs, output)`` runs after
    each update, before the write; ``timeseries`` and ``recorder`` get every tick as on the vehicle.
    """
    dt = 1.0 / rate_hz
    n = int(round(duration * rate_hz)) + 1
    hook = None if on_tick is None else (lambda tick, inputs, out: on_tick(tick.index, tick.t, inputs, out))
    node = ControlNode(core, hardware, period=dt, vehicle_id=vehicle_id, timeseries=timeseries, recorder=recorder,
                       arm_on_activate=arm, max_ticks=n, on_update=hook)
    node.configure()
    try:
        node.activate()
        node.run(LockstepClock(dt))
    finally:
        node.shutdown()
    return node.finish_report()
