"""The simulated vehicle as a node on the Zenoh bus.

:class:`SimulatorNode` wraps the in-process simulator (:func:`firmware_sim.inprocess.create`) and a
*link*, the simulator's end of the contract: it publishes what ``sim.read`` returns (sensor keys,
``actuator/thrusters/status``, ``sim/truth``) and hands thruster commands back. The link is
:class:`rov_hil.runtime.zenoh_hardware.SimulatorLink`, built by the process that owns the Zenoh
session (``rov-hil firmware-sim``) and passed in; anything with the same four members works:

``publish_inputs(inputs)``   publish every payload of an ``Inputs``
``take_commands()``          thruster commands received since the previous call, oldest first
``lockstep``                 a :class:`~rov_hil.runtime.lockstep.LockstepLeader` (lockstep runs only)
``commands``                 the command mailbox (for its drop counts)

Two ways to run, the same ``t_k = k·T`` in both:

**Lockstep** (:meth:`SimulatorNode.run_lockstep`), as ArduPilot SITL / PX4 lockstep and exactly the
order of :func:`rov_hil.runtime.node.run_in_process`: read the simulator at ``t_k``,
publish its payloads, publish ``sim/clock`` tick ``k``, wait for the command answering ``k``,
integrate ``[t_k, t_k+1)`` with it. Nothing is dropped and time waits for the controller, so the run
is deterministic and as fast as both processes allow.

**Real time** (:meth:`SimulatorNode.run_wall`) on a :class:`~rov_hil.runtime.clock.WallClock`: at each
deadline read and publish, take the commands that arrived, and integrate one period with the newest
command the simulated ESCs still accept (:class:`EscWatchdog`: no command for ``esc_timeout`` → zero
thrust, as ESC firmware does). If the simulator itself was late, the plant first integrates the
skipped periods (at most ``max_catchup`` of them, counted) so that simulated time stays wall time.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from rov_hil.contract.messages import ThrusterCommand
from rov_hil.runtime.clock import LockstepClock, Tick
from rov_hil.runtime.lifecycle import Lifecycle, close_all
from rov_hil.runtime.liveliness import AliveToken, LivelinessWatcher
from rov_hil.runtime.lockstep import LockstepTimeout
from rov_hil.runtime.loop_stats import LoopStats, percentile

_WAIT_SLICE = 0.05  # [s] lockstep waits are cut into slices to check stop requests and liveliness
_MAX_EVENTS = 256
_NS_TOLERANCE = 1e-9  # [s] tick times are whole nanoseconds: 0.295 - 0.195 must count as 0.1
TRACE_COLUMNS_HEAD = ["t", "cmd_age", "cmd_t_publish", "esc_on"]


def trace_columns(n: int = 8) -> list[str]:
    """Columns of the simulator's trace: tick time [s], age of the newest command at the tick [s]
    (empty if none yet), its ``t_publish`` [s], whether the ESCs apply it (1) or stopped (0), the
    normalized output applied per thruster [-] and the thrust produced at the tick [N]."""
    return TRACE_COLUMNS_HEAD + [f"out{i + 1}" for i in range(n)] + [f"thrust{i + 1}" for i in range(n)]


class EscWatchdog:
    """The simulated ESCs' command timeout.

    The newest command received is applied while it is younger than ``timeout``; from the first
    step at which its age reaches ``timeout`` the output is neutral until the next command.
    Receive times are the simulator's tick times, so the stop happens within one simulator period
    after ``timeout`` has passed since the command arrived.

    Parameters
    ----------
    timeout : float
        [s] command timeout, > 0.
    n : int
        Number of thrusters.
    """

    def __init__(self, timeout: float, n: int = 8):
        if not timeout > 0:
            raise ValueError(f"ESC command timeout {timeout!r} must be > 0 s")
        self.timeout = float(timeout)
        self.n = n
        self.last: ThrusterCommand | None = None
        self.t_rx = -math.inf
        self.received = 0
        self.stops: list[tuple[float, float]] = []  # (receive time of the last command, stop time)
        self._on = False

    def receive(self, command: ThrusterCommand, t: float) -> None:
        """A command arrived by time ``t`` [s]."""
        self.last = command
        self.t_rx = float(t)
        self.received += 1

    def fresh(self, t: float) -> bool:
        """Whether the newest command is still accepted at ``t`` [s] (age < timeout, to the nanosecond)."""
        return self.last is not None and t - self.t_rx < self.timeout - _NS_TOLERANCE

    def command(self, t: float) -> ThrusterCommand:
        """What the ESCs apply over the step starting at ``t`` [s]: the newest command or neutral."""
        if self.fresh(t):
            self._on = True
            assert self.last is not None  # fresh: there is one
            return self.last
        if self._on:
            self._on = False
            if len(self.stops) < _MAX_EVENTS:
                self.stops.append((self.t_rx, float(t)))
        return ThrusterCommand(t_sample=t, armed=0, normalized=np.zeros(self.n), force=np.zeros(self.n))


class _Trace:
    """Per-tick rows of the simulator, preallocated."""

    def __init__(self, rows: int, n: int):
        self.columns = trace_columns(n)
        self.data = np.full((max(0, int(rows)), len(self.columns)), np.nan)
        self.n = 0
        self.lost = 0

    def add(self, t: float, esc: EscWatchdog, applied: ThrusterCommand, thrust) -> None:
        if self.n >= self.data.shape[0]:
            self.lost += 1 if self.data.shape[0] else 0
            return
        row = self.data[self.n]
        k = len(TRACE_COLUMNS_HEAD)
        m = (row.size - k) // 2
        row[0] = t
        if esc.last is not None:
            row[1] = t - esc.t_rx
            row[2] = esc.last.t_publish
        row[3] = float(bool(applied.armed) and esc.fresh(t))
        row[k:k + m] = applied.normalized if applied.armed else 0.0
        row[k + m:k + 2 * m] = thrust
        self.n += 1

    def frame(self) -> dict[str, np.ndarray]:
        return {c: self.data[: self.n, i] for i, c in enumerate(self.columns)}


@dataclass
class SimulatorReport:
    """What the simulated vehicle did, for the run's summary."""

    ticks: int = 0
    stop_reason: str = ""
    run_wall_s: float = 0.0  # [s] wall time from the first tick (after the control node was ready) to the end
    loop: dict = field(default_factory=dict)
    commands_received: int = 0
    dropped_commands: dict = field(default_factory=dict)
    late_commands: int = 0  # lockstep: answers to an older tick
    round_trip: dict = field(default_factory=dict)  # lockstep: sensors of tick k published → its command back [s]
    esc_timeout_s: float = 0.0
    esc_stops: list = field(default_factory=list)  # [(receive time of the last command, stop time)] [s]
    catchup_steps: int = 0  # real time: plant periods integrated after a late tick
    time_jumps: int = 0  # real time: late ticks beyond max_catchup (plant time then lags)
    trace_rows_lost: int = 0
    operator_sent: dict = field(default_factory=dict)  # the scripted operator's payloads, by type (loop tests)
    devices: dict = field(default_factory=dict)  # a bus link's device counters (firmware_sim.bus_link)


class SimulatorNode(Lifecycle):
    """The simulated vehicle node (module docstring).

    Parameters
    ----------
    sim : InProcessVehicle
        From :func:`firmware_sim.inprocess.create`.
    link : SimulatorLink-like
        See the module docstring.
    vehicle_id : str
    period : float
        [s] simulator tick T (the plant takes ``sim.conditions.substeps`` RK4 steps per tick).
    esc_timeout : float
        [s] command timeout of the simulated ESCs (real time).
    name : str
        Liveliness token name ``rov/<vehicle_id>/alive/<name>``.
    session : zenoh.Session, optional
        For the token and the liveliness watcher.
    stop_when_gone : str
        Stop when this node's token, once seen, disappears ("" = never).
    wall : callable
        ``wall() -> float`` [s] monotonic, for the lockstep round-trip time.
    max_catchup : int
        Real time: skipped periods integrated at most per late tick.
    trace_rows : int
        Rows of the per-tick trace to keep (0 = no trace).
    start_timeout, lockstep_timeout : float
        [s] lockstep: bound of the wait for the control node at start and for each command.
    operator : OperatorScript, optional
        Loop tests: the scripted operator (:mod:`firmware_sim.operator_script`), whose payloads go
        out on Zenoh each tick before the simulator's (so before the lockstep tick).
    on_tick : callable, optional
        ``on_tick(index, t)`` at the end of each tick (a launcher's progress line).
    """

    def __init__(self, sim, link, *, vehicle_id: str, period: float, esc_timeout: float = 0.1,
                 name: str = "firmware_sim", session=None, stop_when_gone: str = "",
                 wall: Callable[[], float] = time.perf_counter, max_catchup: int = 20, trace_rows: int = 0,
                 start_timeout: float = 60.0, lockstep_timeout: float = 5.0, operator=None,
                 on_tick: Callable[[int, float], None] | None = None):
        if not period > 0:
            raise ValueError(f"simulator period {period!r} must be > 0 s")
        self.sim = sim
        self.link = link
        self.vehicle_id = vehicle_id
        self.period = float(period)
        self.name = name
        self.session = session
        self.stop_when_gone = stop_when_gone
        self.wall = wall
        self.max_catchup = int(max_catchup)
        self.start_timeout = float(start_timeout)
        self.lockstep_timeout = float(lockstep_timeout)
        self.operator = operator
        self.on_tick = on_tick
        n = sim.thrusters.n
        self.esc = EscWatchdog(esc_timeout, n)
        self.trace = _Trace(trace_rows, n)
        self.stats = LoopStats(self.period)
        self.report = SimulatorReport(esc_timeout_s=float(esc_timeout))
        self._rtt: list[float] = []
        self._stop = threading.Event()
        self._token: AliveToken | None = None
        self._watcher: LivelinessWatcher | None = None

    # --- lifecycle ---------------------------------------------------------------------------
    def on_configure(self) -> None:
        """Configure the simulator, then declare the liveliness token (the link already listens)."""
        self.sim.configure()
        if self.session is not None:
            if self.stop_when_gone:
                self._watcher = LivelinessWatcher(self.session, self.vehicle_id)
            self._token = AliveToken(self.session, self.vehicle_id, self.name)

    def on_activate(self) -> None:
        self.sim.activate()

    def on_deactivate(self) -> None:
        self.sim.deactivate()

    def on_shutdown(self) -> None:
        """Stop the simulator and undeclare the token and watcher (the link is the owner's)."""
        self.sim.shutdown()
        close_all(self, "_token", "_watcher")

    def __enter__(self) -> "SimulatorNode":
        super().__enter__()
        self.activate()
        return self

    def request_stop(self) -> None:
        """Ask the run to return after the current tick (safe from signal handlers and threads)."""
        self._stop.set()

    def _peer_gone(self) -> bool:
        return self._watcher is not None and self._watcher.gone(self.stop_when_gone)

    # --- lockstep ----------------------------------------------------------------------------
    def run_lockstep(self, n_ticks: int) -> SimulatorReport:
        """Ticks k = 0 .. n_ticks − 1 in lockstep with the control node.

        Raises
        ------
        LockstepTimeout
            If no control node subscribes within ``start_timeout`` or a command does not come within
            ``lockstep_timeout`` while the control node is (still) alive.
        """
        leader = self.link.lockstep
        if leader is None:
            raise RuntimeError("run_lockstep needs a link built with lockstep=True")
        leader.wait_ready(self.start_timeout)
        w_start = self.wall()
        clock = LockstepClock(self.period)
        dt = self.period
        reason = "ticks"
        for _ in range(int(n_ticks)):
            if self._stop.is_set():
                reason = "stop_requested"
                break
            tick = clock.wait()
            w0 = self.wall()
            inputs = self.sim.read(tick.t, dt)
            w_pub = self.wall()
            self._publish_operator(tick.t)
            self.link.publish_inputs(inputs)
            leader.publish_tick(tick.index, tick.t)
            cmd = self._wait_command(leader, tick.index)
            if cmd is None:
                reason = "peer_gone" if self._peer_gone() else "stop_requested"
                break
            w_rx = self.wall()
            self._rtt.append(w_rx - w_pub)
            self.esc.receive(cmd, tick.t)
            self.sim.write(tick.t, dt, cmd)
            self.stats.record(tick, (w_pub - w0) + (self.wall() - w_rx))  # own work, not the wait
            self.trace.add(tick.t, self.esc, cmd, inputs.truth.thrust)
            if self.on_tick is not None:
                self.on_tick(tick.index, tick.t)
        self.report.run_wall_s = self.wall() - w_start
        self.report.stop_reason = reason
        return self.finish_report()

    def _publish_operator(self, t: float) -> None:
        """The scripted operator's payloads of tick ``t``, on Zenoh (a bus link's too), before the
        tick's samples: the tick's last sample (the truth, or the IMU) finds them in the mailbox."""
        if self.operator is not None:
            zenoh_link = getattr(self.link, "zenoh", self.link)
            for p in self.operator.payloads(t):
                zenoh_link.publish(p)

    def _wait_command(self, leader, index: int) -> ThrusterCommand | None:
        bound = self.start_timeout if index == 0 else self.lockstep_timeout
        deadline = time.monotonic() + bound
        while not self._stop.is_set():
            try:
                return leader.wait_command(index, timeout=_WAIT_SLICE)
            except LockstepTimeout:
                if self._peer_gone():
                    return None
                if time.monotonic() >= deadline:
                    raise
        return None

    # --- real time ---------------------------------------------------------------------------
    def run_wall(self, clock, n_ticks: int) -> SimulatorReport:
        """Run on ``clock`` (a started :class:`~rov_hil.runtime.clock.WallClock`) until deadline
        ``n_ticks − 1`` has been served, a stop request, or the watched peer is gone."""
        dt = self.period
        plant_index: int | None = None  # the tick index the plant has been integrated up to
        reason = "ticks"
        w_start = None
        while True:
            if self._stop.is_set():
                reason = "stop_requested"
                break
            if self._peer_gone():
                reason = "peer_gone"
                break
            tick = clock.wait()
            w0 = self.wall()
            w_start = w0 if w_start is None else w_start
            if plant_index is not None:
                plant_index = self._catch_up(plant_index, tick)
            inputs = self.sim.read(tick.t, dt)
            self._publish_operator(tick.t)
            self.link.publish_inputs(inputs)
            for c in self.link.take_commands():
                self.esc.receive(c, tick.t)
            cmd = self.esc.command(tick.t)
            self.sim.write(tick.t, dt, cmd)
            plant_index = tick.index + 1
            self.stats.record(tick, self.wall() - w0)
            self.trace.add(tick.t, self.esc, cmd, inputs.truth.thrust)
            if self.on_tick is not None:
                self.on_tick(tick.index, tick.t)
            if tick.index >= n_ticks - 1:
                break
        self.report.run_wall_s = 0.0 if w_start is None else self.wall() - w_start
        self.report.stop_reason = reason
        return self.finish_report()

    def _catch_up(self, plant_index: int, tick: Tick) -> int:
        """Integrate the periods the clock skipped, with what the ESCs applied then; returns the new index."""
        missing = tick.index - plant_index
        if missing <= 0:
            return plant_index
        steps = min(missing, self.max_catchup)
        if steps < missing:
            self.report.time_jumps += 1
        for j in range(tick.index - steps, tick.index):
            t = tick.t - (tick.index - j) * self.period
            self.sim.write(t, self.period, self.esc.command(t))
        self.report.catchup_steps += steps
        return tick.index

    # --- report ------------------------------------------------------------------------------
    def finish_report(self) -> SimulatorReport:
        r = self.report
        r.ticks = self.stats.ticks
        r.loop = self.stats.summary().as_dict()
        r.commands_received = self.esc.received
        commands = getattr(self.link, "commands", None)
        r.dropped_commands = commands.dropped() if commands is not None else {}
        leader = getattr(self.link, "lockstep", None)
        r.late_commands = leader.late_commands if leader is not None else 0
        if self._rtt:
            a = np.asarray(self._rtt)
            r.round_trip = {"n": int(a.size), "p50_s": percentile(a, 50), "p99_s": percentile(a, 99),
                            "max_s": float(a.max())}
        r.esc_stops = list(self.esc.stops)
        r.trace_rows_lost = self.trace.lost
        r.operator_sent = dict(self.operator.sent) if self.operator is not None else {}
        devices = getattr(self.link, "report", None)
        r.devices = devices() if devices is not None else {}
        return r
