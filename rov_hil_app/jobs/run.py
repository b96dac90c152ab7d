"""``rov-hil run`` and ``rov-hil firmware-sim``: one node process each, built from a node config file.

``rov-hil run --config FILE [--foxglove [HOST:]PORT]``
    The vehicle-computer runtime: the control node (:class:`rov_hil.runtime.node.ControlNode`) on a
    Zenoh session, with the MCAP flight recorder, in lockstep with a simulator or on the wall clock;
    with ``--foxglove`` the recorder's messages are also served live (:mod:`rov_hil.runtime.live_view`).
``rov-hil firmware-sim --config FILE``
    The simulated vehicle (:class:`firmware_sim.node.SimulatorNode`) behind the same keys. This
    process owns the Zenoh session and builds the simulator's link
    (:class:`~rov_hil.runtime.zenoh_hardware.SimulatorLink`); the simulator comes from the hardware
    registry (:mod:`rov_hil_app.hardware`), as for ``rov-hil sim``.

Both read ``config/runtime/*.toml`` style files (:mod:`rov_hil.runtime.node_config`). A launcher
(``rov-hil sil``) starts them with ``--start-on-stdin``: each prints one line ``ready {...}`` once
its subscribers, publishers and liveliness token exist, then waits for ``start <epoch_ns>`` on stdin.
``epoch_ns`` (``CLOCK_MONOTONIC``) is ``t = 0`` of both wall clocks, so the run starts at ``t = 0`` in
both processes and every time stamp is comparable across them. Without it a wall-clock node uses the
host's monotonic clock as its time base (``t`` = seconds since boot, as the drivers stamp) and the
scenario reference starts at the node's first tick.

SIGINT and SIGTERM end the run after the current tick: the node disarms, sends one neutral command
and closes its flight log with its footer.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import math
import select
import signal
import sys
import time
from pathlib import Path

import numpy as np

from rov_hil.config import load_vehicle
from rov_hil.errors import ConfigError
from rov_hil.runtime.realtime import apply_process
from rov_hil_app.hardware import load_backend
from rov_hil_app.options import MAX_DURATION_S, number
from rov_hil_app.report.text import json_default, ms

log = logging.getLogger(__name__)

READY = "ready"
PROGRESS = "progress"  # the simulator's progress line for a launcher: "progress <t>"
START = "start"


class TimeBase:
    """Seconds on ``CLOCK_MONOTONIC`` since ``epoch_ns``: the time base of a wall-clock run.

    Used for ``t_publish`` stamps; the loop's :class:`~rov_hil.runtime.clock.WallClock` is built on
    the same epoch, so stamps and tick times compare.
    """

    def __init__(self, epoch_ns: int = 0):
        self.epoch_ns = int(epoch_ns)

    def now(self) -> float:
        """[s] now on this time base."""
        return (time.monotonic_ns() - self.epoch_ns) / 1e9


def build_core(cfg, vehicle, rate_hz: float, *, wall: bool):
    """The control core of a node config (:func:`rov_hil.runtime.assembly.build_core`).

    The truth estimator is degraded after ``input_timeout_periods`` control periods without
    ``sim/truth``; with ``control.operator`` the core runs the mode machine.
    """
    from rov_hil.runtime.assembly import CoreSpec  # noqa: PLC0415
    from rov_hil.runtime.assembly import build_core as assemble  # noqa: PLC0415

    spec = CoreSpec(controller=cfg.controller, adaptation_sign=cfg.adaptation_sign, scenario=cfg.scenario,
                    reference=cfg.reference, estimator=cfg.estimator, operator=cfg.operator, truth_stale_s=cfg.input_timeout_periods / rate_hz,
                    wall=wall)
    try:
        return assemble(spec, vehicle)
    except ConfigError as exc:
        raise ConfigError(f"{cfg.label}: control: {exc}") from exc


class StartCancelled(Exception):
    """SIGINT / SIGTERM came while the node waited for the launcher's ``start``: it never runs."""


def wait_for_start(timeout: float, stream=None, cancelled=lambda: False) -> int:
    """Read ``start <epoch_ns>`` from ``stream`` (stdin), bounded by ``timeout`` [s].

    The wait is cut into 0.1 s slices so that ``cancelled()`` (a stop signal arrived) ends it.

    Raises
    ------
    TimeoutError
        If no line arrives in time; ValueError for any other line.
    StartCancelled
        If ``cancelled()`` became true first, or stdin closed (the launcher is gone).
    """
    stream = sys.stdin if stream is None else stream
    deadline = time.monotonic() + timeout
    while True:
        if cancelled():
            raise StartCancelled("stopped before the start")
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise TimeoutError(f"no '{START} <epoch_ns>' line on stdin within {timeout} s")
        ready, _, _ = select.select([stream], [], [], min(0.1, remaining))
        if ready:
            break
    raw = stream.readline()
    if not raw:
        raise StartCancelled("the launcher closed stdin before the start")
    line = raw.split()
    if len(line) != 2 or line[0] != START:
        raise ValueError(f"expected '{START} <epoch_ns>' on stdin, got {' '.join(line)!r}")
    return int(line[1])


#: Exit code of ``rov-hil run`` when the loop ran to its end but its flight log failed on the way.
EXIT_RECORDER_FAILED = 3


def announce(node: str, **info) -> None:
    print(f"{READY} {json.dumps({'node': node, **info})}", flush=True)


def first_deadline_ns(epoch_ns: int, period: float, phase: float, handshake: bool) -> int:
    """Deadline 0: the epoch (launcher) or the next period boundary after a short margin, plus the phase."""
    period_ns = int(round(period * 1e9))
    if handshake:
        base = epoch_ns
    else:
        soon = time.monotonic_ns() + 2 * period_ns
        base = -(-soon // period_ns) * period_ns
    return base + int(round(phase * 1e9))


class StopOnSignal:
    """SIGINT / SIGTERM → ``request_stop()`` of a node, for the duration of a ``with`` block."""

    def __init__(self, node):
        self.node = node
        self.signalled = False
        self._old = {}

    def _on_signal(self, *_):
        self.signalled = True
        self.node.request_stop()

    def __enter__(self):
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._on_signal)
        return self

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)


def serve_node(node, name: str, vehicle_id: str, *, start_on_stdin: bool, start_timeout_s: float, duration: float,
               tb: "TimeBase", linger_s: float, info=dict) -> None:
    """Run a serving node (driver, link) to its end: configure, activate, the launcher's start, run, shutdown.

    With ``start_on_stdin`` it announces itself (``info()`` adds to the ready line, read after
    configure), takes ``t = 0`` from the launcher and serves until ``duration + linger_s`` on that
    base, outliving the control node's last tick; otherwise ``duration`` from now (0 = until
    stopped). SIGINT / SIGTERM stop it; shutdown runs whatever happens.
    """
    from rov_hil.contract import keys  # noqa: PLC0415

    try:
        with StopOnSignal(node) as stop:
            node.configure()
            node.activate()
            if start_on_stdin:
                announce(name, vehicle_id=vehicle_id, key=keys.alive(vehicle_id, name), **info())
                tb.epoch_ns = wait_for_start(start_timeout_s, cancelled=lambda: stop.signalled)
            if duration <= 0:
                until = None
            elif start_on_stdin:
                until = duration + linger_s
            else:
                until = tb.now() + duration
            node.run(until=until)
    except StartCancelled:
        node.report.stop_reason = "stopped_before_start"
    finally:
        node.shutdown()


def serve_node_process(cfg, a, make_node, *, linger_s: float, info=lambda node: {}, summary=dict,
                       until_stopped: bool = False):
    """A serving node's process (``rov-hil driver``, ``rov-hil link``) from its config ``cfg``.

    Applies the process's real-time settings, opens its Zenoh session, builds the node with
    ``make_node(session, now)``, serves it (:func:`serve_node`; ``until_stopped``: no duration, the
    node ends itself) and writes its summary JSON (the common fields, ``summary()`` and the node's
    report). Returns the report.
    """
    from rov_hil.runtime.zenoh_session import open_session  # noqa: PLC0415

    process_report = start_process(cfg)
    duration = 0.0 if until_stopped else node_duration(cfg, a)
    vid, name = cfg.node.vehicle_id, cfg.node.name
    tb = TimeBase()
    t_wall0 = time.perf_counter()
    with open_session(node_session(cfg)) as session:
        node = make_node(session, tb.now)
        serve_node(node, name, vid, start_on_stdin=a.start_on_stdin, start_timeout_s=cfg.start_timeout_s,
                   duration=duration, tb=tb, linger_s=linger_s, info=lambda: info(node))
    report = node.finish_report()
    write_json(cfg.summary_path, {"node": name, "config": cfg.label, "vehicle_id": vid, **summary(),
                                  "epoch_ns": tb.epoch_ns, "wall_time_s": time.perf_counter() - t_wall0,
                                  "process": process_report.as_dict(), "report": report.as_dict()})
    return report


def start_process(cfg):
    """A node process's first step, before it starts any thread: the process's CPUs and FIFO
    priority (``[runtime]``; every later thread inherits them) and the interpreter's switch
    interval. Returns the report of the real-time settings."""
    report = apply_process(cfg.runtime.process_cpus, cfg.runtime.process_fifo_priority)
    if cfg.runtime.gil_switch_interval_s > 0:
        sys.setswitchinterval(cfg.runtime.gil_switch_interval_s)
    return report


def node_duration(cfg, a) -> float:
    """[s] how long the node runs: ``--duration``, else its config's (0: until stopped)."""
    return cfg.node.duration_s if a.duration is None else float(a.duration)


def node_session(cfg):
    """The Zenoh settings of a node process, checked: authenticated under the node's own name, and
    the hub with its access list (:func:`rov_hil.runtime.zenoh_access.check_node_identity`)."""
    from rov_hil.runtime.zenoh_access import check_node_identity  # noqa: PLC0415

    check_node_identity(cfg.zenoh, cfg.node.name, cfg.label)
    return cfg.zenoh


def write_json(path: Path | None, obj: dict) -> None:
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(obj, indent=2, default=json_default) + "\n")


def _ticks(duration: float, rate: float) -> int | None:
    """Ticks k = 0 .. round(duration · rate), as ``run_in_process``; None = until stopped."""
    return int(round(duration * rate)) + 1 if duration > 0 else None


# --- rov-hil run ----------------------------------------------------------------------------
def cmd_run(a) -> int:
    """The control node process."""
    from rov_hil.contract import keys  # noqa: PLC0415
    from rov_hil.runtime.clock import WallClock  # noqa: PLC0415
    from rov_hil.runtime.node import ControlNode  # noqa: PLC0415
    from rov_hil.runtime.node_config import load_control_config  # noqa: PLC0415
    from rov_hil.runtime.recorder import FlightRecorder  # noqa: PLC0415
    from rov_hil.runtime.timeseries import TimeseriesRecorder  # noqa: PLC0415
    from rov_hil.runtime.trigger import TriggeredClock  # noqa: PLC0415
    from rov_hil.runtime.zenoh_session import open_session, wait_for_peers  # noqa: PLC0415

    cfg = load_control_config(a.config)
    process_report = start_process(cfg)
    duration = node_duration(cfg, a)
    vehicle = load_vehicle(cfg.node.vehicle)
    rate = cfg.rate_hz or vehicle.control_rate_hz
    dt = 1.0 / rate
    _check_clock(cfg, dt)
    lockstep = cfg.clock.lockstep
    core = build_core(cfg, vehicle, rate, wall=not lockstep)
    parameters = None
    if core.modes is not None:  # the table the operator-link node serves (gains, failsafe settings)
        from rov_hil.contract.parameters import ParameterTable  # noqa: PLC0415
        from rov_hil_app.jobs.operator import operator_parameters  # noqa: PLC0415

        parameters = ParameterTable(operator_parameters(core))
    n_ticks = _ticks(duration, rate)
    timeseries = None
    if cfg.timeseries_path is not None and n_ticks is not None:
        timeseries = TimeseriesRecorder(n_ticks, vehicle.thrusters.count)
        timeseries.set_adaptive(getattr(core.controller, "adaptive", False))
    trigger = _trigger_settings(cfg, vehicle, dt)
    tb = TimeBase()
    vid = cfg.node.vehicle_id
    t_wall0 = time.perf_counter()
    with open_session(node_session(cfg)) as session:
        hw = load_backend("zenoh")(session, vid, sensor_max_age=cfg.sensor_max_age_s,
                           truth=cfg.estimator == "truth" or timeseries is not None or cfg.clock.trigger == "truth",
                           lockstep_period=dt if lockstep else None, now=None if lockstep else tb.now,
                           lockstep_timeout=cfg.clock.lockstep_timeout_s, remote_only=True,
                           thruster_node=cfg.thruster_node, bus=_bus_hardware(cfg))
        live = start_live_view(a.foxglove, f"rov_hil {vid}/{cfg.node.name}")
        recorder = None
        if cfg.recorder_path is not None or live is not None:
            if cfg.recorder_path is not None:
                cfg.recorder_path.parent.mkdir(parents=True, exist_ok=True)
            try:  # the recorder's writer thread owns the live view from here on (closes it at its end)
                recorder = FlightRecorder(cfg.recorder_path, flush_period=cfg.flush_period_s, fsync=cfg.fsync,
                                          fifo_priority=cfg.runtime.recorder_fifo_priority, name=cfg.node.name,
                                          live=live,
                                          metadata={"vehicle_id": vid, "vehicle": vehicle.name, "rate_hz": rate,
                                                    "controller": cfg.controller, "scenario": cfg.scenario,
                                                    "estimator": cfg.estimator, "clock": cfg.clock.mode})
            except BaseException:
                if live is not None:
                    live.close()
                raise
        node = ControlNode(core, hw, period=dt, vehicle_id=vid, name=cfg.node.name, session=session,
                           recorder=recorder, recorder_on_error=cfg.recorder_on_error, timeseries=timeseries,
                           stamp=None if lockstep else tb.now,
                           arm_on_activate=cfg.arm_on_start, max_ticks=n_ticks,
                           stop_when_gone=cfg.clock.stop_when_gone, start_timeout=cfg.clock.start_timeout_s,
                           lockstep_timeout=cfg.clock.lockstep_timeout_s, realtime=cfg.runtime.realtime,
                           parameters=parameters)
        try:
            with StopOnSignal(node) as stop:
                node.configure()
                node.activate()
                # before announcing itself: locking the memory can take longer than the launcher's lead
                # to t = 0 on a busy host, and the first deadline must not start late
                node.apply_realtime()
                if a.start_on_stdin:
                    if not wait_for_peers(session, 1, cfg.clock.start_timeout_s):
                        raise TimeoutError(f"no Zenoh peer within {cfg.clock.start_timeout_s} s")
                    announce(cfg.node.name, vehicle_id=vid, key=keys.alive(vid, cfg.node.name),
                             **({"foxglove": live.url} if live is not None else {}))
                    tb.epoch_ns = wait_for_start(cfg.clock.start_timeout_s, cancelled=lambda: stop.signalled)
                if lockstep:
                    node.run(hw.clock)
                else:
                    wall_clock = WallClock(dt, epoch_ns=tb.epoch_ns, spin=cfg.clock.spin_s)
                    clock = wall_clock if trigger is None else TriggeredClock(wall_clock, hw.mailbox, trigger)
                    node.run(clock, start_at_ns=first_deadline_ns(tb.epoch_ns, dt, cfg.clock.phase_s,
                                                                   a.start_on_stdin))
        except StartCancelled:
            node.report.stop_reason = "stopped_before_start"
        finally:
            node.shutdown()
    report = node.finish_report()
    wall = time.perf_counter() - t_wall0
    if timeseries is not None and cfg.timeseries_path is not None:  # a recorder only with a path
        cfg.timeseries_path.parent.mkdir(parents=True, exist_ok=True)
        timeseries.write_csv(cfg.timeseries_path)
    write_json(cfg.summary_path, {
        "node": cfg.node.name, "config": cfg.label, "vehicle_id": vid, "vehicle": vehicle.name,
        "clock": cfg.clock.mode, "rate_hz": rate, "duration_s": duration, "phase_s": cfg.clock.phase_s,
        "epoch_ns": tb.epoch_ns, "controller": cfg.controller, "scenario": cfg.scenario,
        "estimator": cfg.estimator, "flight_log": str(cfg.recorder_path) if cfg.recorder_path else None,
        "timeseries": str(cfg.timeseries_path) if timeseries is not None else None,
        "wall_time_s": wall, "process": process_report.as_dict(), "report": report.as_dict()})
    loop = report.loop
    print(f"control node {vid}/{cfg.node.name}: {report.ticks} ticks ({cfg.clock.mode}, {rate:.0f} Hz), "
          f"stopped: {report.stop_reason}; overruns {loop.get('overruns')}, lateness p99 "
          f"{ms(loop.get('lateness_p99_s'))} ms, compute p99 {ms(loop.get('compute_p99_s'))} ms", flush=True)
    failed = (report.recorder or {}).get("error")
    if failed:  # [recorder] on_error = "continue": the loop ran on; say so, and end non-zero
        log.error("control node %s/%s: the flight log %s failed (t = %s s, %s ticks not recorded): %s", vid,
                  cfg.node.name, cfg.recorder_path, report.recorder.get("failed_at_s"),
                  report.recorder.get("ticks_not_recorded"), failed)
        return EXIT_RECORDER_FAILED
    return 0


def start_live_view(address: str | None, name: str):
    """The Foxglove live view on ``address`` (``[HOST:]PORT``), or None without one.

    Its URL goes to stderr (the node's log) and into the ``ready`` line. Raises
    :class:`~rov_hil.runtime.live_view.LiveViewError` (an ``OSError``: exit code 2) if foxglove-sdk
    is missing or the address cannot be bound.
    """
    if not address:
        return None
    from rov_hil.runtime.live_view import LiveView, parse_address  # noqa: PLC0415

    host, port = parse_address(address)
    live = LiveView(host, port, name=name)
    print(f"{name}: Foxglove live view on {live.url} (Foxglove: Open connection, Foxglove WebSocket)",
          file=sys.stderr, flush=True)
    return live


def _bus_hardware(cfg):
    """The bus driver in this process (``[driver] in_process = true``), or None (a driver node has it)."""
    if cfg.bus is None:
        return None
    from drivers.factory import make_thruster_bus  # noqa: PLC0415

    return load_backend("bus")(make_thruster_bus(cfg.bus))


def _check_clock(cfg, dt: float) -> None:
    """Refuse, before the node starts, a wall clock's busy-wait too long for the period
    (:func:`rov_hil.runtime.clock.check_spin`); lockstep never spins."""
    from rov_hil.runtime.clock import check_spin  # noqa: PLC0415

    if not cfg.clock.lockstep:
        try:
            check_spin(cfg.clock.spin_s, dt, name="spin_s")
        except ValueError as exc:
            raise ConfigError(f"{cfg.label}: [clock] {exc}") from None


def _trigger_settings(cfg, vehicle, dt: float):
    """The ``[clock]`` trigger of a wall-clock control node, or None (lockstep, or no trigger)."""
    from rov_hil.estimation.specs import SensorSpecs  # noqa: PLC0415
    from rov_hil.runtime.trigger import TriggerSettings, trigger_window  # noqa: PLC0415

    c = cfg.clock
    if c.lockstep or not c.trigger:
        return None
    window = c.trigger_window_s or trigger_window(c.trigger, SensorSpecs.from_config(vehicle), dt)
    try:
        settings = TriggerSettings(c.trigger, window, c.trigger_timeout_s)
    except ValueError as exc:
        raise ConfigError(f"{cfg.label}: [clock] {exc}") from None
    if not settings.timeout < dt:
        raise ConfigError(f"{cfg.label}: [clock] trigger_timeout_s = {settings.timeout} must be shorter than "
                          f"the period {dt} s")
    return settings


# --- rov-hil firmware-sim -------------------------------------------------------------------
def cmd_firmware_sim(a) -> int:
    """The simulated-vehicle process."""
    from rov_hil.contract import keys  # noqa: PLC0415
    from rov_hil.runtime.clock import WallClock  # noqa: PLC0415
    from rov_hil.runtime.node_config import load_simulator_config  # noqa: PLC0415
    from rov_hil.runtime.realtime import apply_realtime  # noqa: PLC0415
    from rov_hil.contract.messages import SimTruth  # noqa: PLC0415
    from rov_hil.runtime.zenoh_hardware import SimulatorLink  # noqa: PLC0415
    from rov_hil.runtime.zenoh_session import open_session, wait_for_peers  # noqa: PLC0415

    cfg = load_simulator_config(a.config)
    process_report = start_process(cfg)
    duration = node_duration(cfg, a)
    vehicle = load_vehicle(cfg.node.vehicle)
    rate = cfg.rate_hz or vehicle.control_rate_hz
    dt = 1.0 / rate
    _check_clock(cfg, dt)
    lockstep = cfg.clock.lockstep
    n_ticks = _ticks(duration, rate)
    from firmware_sim.faults import check_faults_for, faults_from_tables  # noqa: PLC0415

    faults = check_faults_for(faults_from_tables(list(cfg.fault), cfg.label), cfg.bus)
    sim = load_backend("inprocess")(vehicle, conditions=cfg.conditions, seed=cfg.seed, eta0=np.zeros(6),
                                    disturbance=cfg.disturbance, sensors="default" if cfg.sensors else None,
                                    faults=faults)
    from firmware_sim.node import SimulatorNode as node_cls  # noqa: PLC0415
    tb = TimeBase()
    vid = cfg.node.vehicle_id
    rt_report = None
    t_wall0 = time.perf_counter()
    with open_session(node_session(cfg)) as session, \
            SimulatorLink(session, vid, lockstep=lockstep, now=None if lockstep else tb.now,
                          lockstep_timeout=cfg.clock.lockstep_timeout_s, operator=cfg.operator_script) as zenoh_link, \
            _device_link(cfg, zenoh_link, vehicle, sim.faults) as link:
        node = node_cls(sim, link, vehicle_id=vid, period=dt, esc_timeout=cfg.esc_timeout_s, name=cfg.node.name,
                        session=session, stop_when_gone=cfg.clock.stop_when_gone,
                        max_catchup=cfg.max_catchup_periods,
                        trace_rows=(n_ticks or 0) if cfg.trace_path is not None else 0,
                        start_timeout=cfg.clock.start_timeout_s, lockstep_timeout=cfg.clock.lockstep_timeout_s,
                        operator=_operator_script(cfg, sim.faults),
                        on_tick=progress_lines(rate) if a.progress_lines else None)
        try:
            with StopOnSignal(node) as stop:
                node.configure()
                node.activate()
                if cfg.runtime.realtime.requested:  # this (main) thread is the simulator's loop thread;
                    rt_report = apply_realtime(cfg.runtime.realtime).as_dict()  # locked before t = 0
                if a.start_on_stdin:
                    # connected and heard: the control node's wildcard subscriber matches sim/truth
                    if not (wait_for_peers(session, 1, cfg.clock.start_timeout_s)
                            and zenoh_link.outbox.publisher(SimTruth).wait_matched(cfg.clock.start_timeout_s)):
                        raise TimeoutError(f"no control node subscribed within {cfg.clock.start_timeout_s} s")
                    announce(cfg.node.name, vehicle_id=vid, key=keys.alive(vid, cfg.node.name))
                    tb.epoch_ns = wait_for_start(cfg.clock.start_timeout_s, cancelled=lambda: stop.signalled)
                limit = n_ticks if n_ticks is not None else sys.maxsize
                if lockstep:
                    node.run_lockstep(limit)
                else:
                    clock = WallClock(dt, epoch_ns=tb.epoch_ns, spin=cfg.clock.spin_s)
                    clock.start(at_ns=first_deadline_ns(tb.epoch_ns, dt, 0.0, a.start_on_stdin))
                    node.run_wall(clock, limit)
        except StartCancelled:
            node.report.stop_reason = "stopped_before_start"
        finally:
            node.shutdown()
    report = node.finish_report()
    wall = time.perf_counter() - t_wall0
    if cfg.trace_path is not None:
        _write_trace(cfg.trace_path, node.trace.frame())
    write_json(cfg.summary_path, {
        "node": cfg.node.name, "config": cfg.label, "vehicle_id": vid, "vehicle": vehicle.name,
        "clock": cfg.clock.mode, "rate_hz": rate, "duration_s": duration, "epoch_ns": tb.epoch_ns,
        "conditions": cfg.conditions, "seed": cfg.seed, "disturbance": cfg.disturbance, "sensors": cfg.sensors,
        "faults": {"schedule": [f.label() for f in faults], "applied": dict(sim.faults.applied)},
        "wall_time_s": wall, "realtime": rt_report, "process": process_report.as_dict(),
        "report": dataclasses.asdict(report)})
    print(f"firmware_sim {vid}/{cfg.node.name}: {report.ticks} ticks ({cfg.clock.mode}, {rate:.0f} Hz), "
          f"stopped: {report.stop_reason}; commands {report.commands_received}, ESC stops "
          f"{len(report.esc_stops)}", flush=True)
    return 0


def _operator_script(cfg, schedule):
    """The scripted operator of a loop test (``[sim] operator_script``), cut by the schedule's faults."""
    if not cfg.operator_script:
        from firmware_sim.faults import needs_operator_script  # noqa: PLC0415

        if needs_operator_script(schedule.faults, operator_link=True):  # the kinds acting on it
            raise ConfigError(f"{cfg.label}: an operator fault ([[sim.fault]]) needs sim.operator_script = true")
        return None
    from firmware_sim.operator_script import OperatorScript  # noqa: PLC0415

    return OperatorScript(faults=schedule)


def _device_link(cfg, zenoh_link, vehicle, schedule=None):
    """The simulator's link: its Zenoh link, or the device firmware on the simulated bus (``[sim] bus``)."""
    if not cfg.bus:
        return contextlib.nullcontext(zenoh_link)
    from firmware_sim.bus_link import BusFaults  # noqa: PLC0415

    kw = {"lockstep": cfg.clock.lockstep, "lockstep_timeout": cfg.clock.lockstep_timeout_s,
          "faults": BusFaults(**cfg.faults), "schedule": schedule}
    if cfg.bus == "can":
        from firmware_sim.bus.can_vehicle import SimulatedCanVehicle  # noqa: PLC0415
        from firmware_sim.bus_link import CanDevicesLink  # noqa: PLC0415

        cfg.bus_link.parent.mkdir(parents=True, exist_ok=True)
        devices = SimulatedCanVehicle.on_pty(cfg.bus_link, esc_count=vehicle.thrusters.count,
                                             esc_command_timeout_s=cfg.esc_timeout_s, can_log=cfg.can_log)
        return CanDevicesLink(zenoh_link, devices, vehicle.thrusters.count, **kw)
    from firmware_sim.bus.mavlink_endpoints import UdpEndpoint  # noqa: PLC0415
    from firmware_sim.bus_link import MavlinkBoardLink  # noqa: PLC0415
    from firmware_sim.devices.mavlink_io_board import MavlinkIoBoard  # noqa: PLC0415

    board = MavlinkIoBoard(UdpEndpoint("127.0.0.1", cfg.bus_port), command_timeout_s=cfg.esc_timeout_s)
    return MavlinkBoardLink(zenoh_link, board, vehicle.thrusters.count, **kw)


def progress_lines(rate_hz: float, interval_s: float = 0.25):
    """The simulator's ``on_tick`` for a launcher: a ``progress <t>`` line on stdout at most every
    ``interval_s`` of wall time, the wall clock read once per :data:`~rov_hil_app.progress.TICK_STRIDE`
    ticks (what :class:`~rov_hil_app.progress.Progress` shows of a loop test)."""
    from rov_hil_app.progress import TICK_STRIDE  # noqa: PLC0415

    stride = TICK_STRIDE - 1
    next_at = [0.0]

    def on_tick(index: int, t: float) -> None:
        if index & stride == 0 and (now := time.monotonic()) >= next_at[0]:
            next_at[0] = now + interval_s
            print(f"{PROGRESS} {t!r}", flush=True)

    return on_tick


def _trace_schema(columns: list[str]) -> list[dict]:
    """Unit and meaning of the simulator trace's columns (:func:`firmware_sim.node.trace_columns`)."""
    head = {"t": ("s", "tick time"), "cmd_age": ("s", "age of the newest command at the tick (empty: none yet)"),
            "cmd_t_publish": ("s", "the newest command's t_publish"),
            "esc_on": ("1", "1 when the ESCs apply the command, 0 when they stopped (timeout or disarmed)")}
    out = []
    for c in columns:
        if c in head:
            unit, what = head[c]
        elif c.startswith("out"):
            unit, what = "1", f"normalized output applied to thruster {c[3:]} (−1..1)"
        else:
            unit, what = "N", f"thrust thruster {c[6:]} produced at the tick"
        out.append({"column": c, "unit": unit, "description": what})
    return out


def _write_trace(path: Path, frame: dict) -> None:
    from rov_hil.runtime.timeseries import write_schema  # noqa: PLC0415

    path.parent.mkdir(parents=True, exist_ok=True)
    cols = list(frame)
    data = np.column_stack([frame[c] for c in cols]) if cols else np.zeros((0, 0))
    with open(path, "w") as f:
        f.write(",".join(cols) + "\n")
        for row in data:
            f.write(",".join("" if math.isnan(v) else repr(float(v)) for v in row) + "\n")
    write_schema(path, _trace_schema(cols), "one row per simulator tick of a loop test")


# --- CLI registration -----------------------------------------------------------------------
def add_node_arguments(p) -> None:
    """``--config``, ``--duration``, ``--start-on-stdin``: every node process's command line."""
    p.add_argument("--config", required=True, help="node config file (config/runtime/*.toml)")
    p.add_argument("--duration", type=number(0.0, MAX_DURATION_S), default=None,
                   help=f"[s] 0..{MAX_DURATION_S:g}, overrides node.duration_s (0 = until stopped)")
    p.add_argument("--start-on-stdin", action="store_true",
                   help="print 'ready {...}' when listening, then wait for 'start <epoch_ns>' on stdin (launchers)")
    p.add_argument("--log-file", default=None, metavar="PATH",
                   help="also write the process's log records to this file, with timestamps (appended)")


def add_run_parser(subparsers) -> None:
    """``rov-hil run --config FILE``."""
    from rov_hil_app.options import add_live_argument  # noqa: PLC0415

    p = subparsers.add_parser("run", help="the vehicle-computer runtime: control node from a config file")
    add_node_arguments(p)
    add_live_argument(p)
    p.set_defaults(func=cmd_run)


def add_firmware_sim_parser(subparsers) -> None:
    """``rov-hil firmware-sim --config FILE``."""
    p = subparsers.add_parser("firmware-sim", help="the simulated vehicle node from a config file")
    add_node_arguments(p)
    p.add_argument("--progress-lines", action="store_true",
                   help=f"print '{PROGRESS} <t>' on stdout a few times a second (the loop test's status line)")
    p.set_defaults(func=cmd_firmware_sim)
