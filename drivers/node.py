"""A thruster / sensor bus driver as a node on the Zenoh contract (``rov-hil driver --config FILE``).

The node owns one bus driver (:func:`drivers.factory.make_thruster_bus`: DroneCAN over python-can
or the MAVLink I/O board) and turns it into the contract keys:

* bus → ``sensor/arm``, ``sensor/imu``, ``sensor/depth`` and ``actuator/thrusters/status``, each
  published as soon as the driver decoded it, stamped ``t_publish`` on the node's time base (the
  host's monotonic clock on a vehicle, as the driver stamps ``t_sample``);
* ``actuator/thrusters/cmd`` → the bus, one bus write for every command received.

One loop thread does all bus I/O (the drivers are not thread-safe): it sleeps in ``select`` until
the bus has data (the driver's ``fileno``), a command arrives (the command subscriber writes one
byte to a wake-up pipe) or ``poll_period`` passes (the drivers' own timers: heartbeats, status
timeouts, the node's neutral commands); then it reads the bus, publishes what it decoded and
writes the newest command. Either direction costs a thread wake-up, and nothing while idle. A
driver without a file descriptor is polled every ``poll_period``.

Safety. The node watches the control node's liveliness token. While the control node is gone (its
token, once seen, vanished) or its newest command is older than ``command_timeout`` — and before
any command ever came — the node writes neutral, disarmed commands itself every ``neutral_period``,
so the ESCs stop now instead of at their own timeout and stay stopped. Stopping the node
(``deactivate``) writes one neutral command last.

Lockstep (loop tests against the simulated bus, ``lockstep_period``). The simulator closes each
tick's frames with its bus time master's sync (DroneCAN ``GlobalTimeSync``, MAVLink ``SYSTEM_TIME``),
which the driver reports as a :class:`~rov_hil.contract.messages.SimClock`. The node then runs on
simulated time: it reads the bus at ``t_k`` of the tick it expects (``t_k = k·T``, as
:class:`~rov_hil.runtime.clock.LockstepClock` computes it), publishes what it decoded, and on the
sync of tick ``k`` publishes ``sim/clock`` tick ``k`` after them (after everything the read that took
the sync returned: the thruster status comes at the end of a read), from the same session — the
lockstep protocol of :mod:`rov_hil.runtime.lockstep`, so the control node has the tick's samples
when it sees the tick. Every command goes to the bus, in order, at the time of the tick being
answered; the one numbered ``k`` answers tick ``k``. Time waits for the control node, so commands
cannot go stale: the node writes neutral on its own only when the control node is gone, and then
stops. Outside lockstep a sync is counted and dropped.

Lifecycle as the control node's: ``configure`` (bus open, subscriber and publishers declared, then
the liveliness token ``rov/<id>/alive/<name>``) → ``activate`` → ``run`` → ``deactivate`` →
``shutdown``.
"""

from __future__ import annotations

import dataclasses
import math
import os
import select
import time
from dataclasses import dataclass, field
from typing import Callable

from rov_hil.contract import keys
from rov_hil.contract.messages import (ArmJoints, DepthSample, ImuSample, SimClock, ThrusterCommand, ThrusterStatus,
                                      neutral_command)
from rov_hil.runtime.clock import LockstepClock
from rov_hil.runtime.lifecycle import ServingNode, close_all
from rov_hil.runtime.liveliness import AliveToken, LivelinessWatcher
from rov_hil.runtime.lockstep import LockstepTimeout
from rov_hil.runtime.loop_stats import LatencyStats
from rov_hil.runtime.mailbox import Mailbox, simulator_channels
from rov_hil.runtime.zenoh_session import Outbox

PUBLISHED = (ArmJoints, ImuSample, DepthSample, ThrusterStatus)
_MAX_EVENTS = 256


@dataclass
class DriverReport:
    """What a driver node did, for its summary and the loop test's."""

    stop_reason: str = ""
    loops: int = 0
    commands_received: int = 0
    commands_written: int = 0  # control-node commands written to the bus
    neutral_written: int = 0  # neutral commands the node wrote on its own (no fresh command)
    published: dict = field(default_factory=dict)  # payload type → count
    neutral_events: list = field(default_factory=list)  # [(t, reason)] when the node took over with neutral
    command_age: dict = field(default_factory=dict)  # [s] command t_publish → written to the bus (lockstep:
    #                                                   sim/clock published → its answer written, wall time)
    bus_drops: dict = field(default_factory=dict)
    dropped_commands: dict = field(default_factory=dict)
    ticks: int = 0  # lockstep: sim/clock ticks published
    tick_gaps: int = 0  # lockstep: syncs that were not the tick expected
    gaps: list = field(default_factory=list)  # lockstep: [(tick expected, tick the sync had)] of each, the first ones
    syncs_ignored: int = 0  # bus time syncs outside lockstep (not published)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


class DriverNode(ServingNode):
    """The bus driver node (module docstring).

    Parameters
    ----------
    driver : DroneCanDriver or MavlinkThrusterIO
        Not yet configured.
    session : zenoh.Session
    vehicle_id : str
    name : str
        Liveliness token name.
    control_node : str
        Name of the control node whose liveliness token is watched.
    command_timeout : float
        [s] a command older than this is stale: neutral from then on.
    poll_period : float
        [s] longest sleep of the loop (its timers' resolution).
    neutral_period : float
        [s] period of the node's own neutral commands.
    now : callable
        ``now() -> float`` [s], the node's time base (``time.monotonic`` on a vehicle).
    n_thrusters : int
    lockstep_period : float, optional
        [s] run in lockstep with the simulated bus (module docstring); None = real time.
    start_timeout : float
        [s] lockstep: bound of the wait for the control node's clock subscriber.
    """

    def __init__(self, driver, session, vehicle_id: str, *, name: str = "driver", control_node: str = "control",
                 command_timeout: float = 0.1, poll_period: float = 0.002, neutral_period: float = 0.02,
                 now: Callable[[], float] = time.monotonic, n_thrusters: int = 8,
                 lockstep_period: float | None = None, start_timeout: float = 60.0):
        for label, v in (("command_timeout", command_timeout), ("poll_period", poll_period),
                         ("neutral_period", neutral_period)):
            if not v > 0:
                raise ValueError(f"driver node {label} {v!r} must be > 0 s")
        self.driver = driver
        self.session = session
        self.vehicle_id = vehicle_id
        self.name = name
        self.control_node = control_node
        self.command_timeout = float(command_timeout)
        self.poll_period = float(poll_period)
        self.neutral_period = float(neutral_period)
        self.now = now
        self.n = int(n_thrusters)
        self.report = DriverReport()
        self.command_age = LatencyStats()
        self._commands: Mailbox | None = None
        self._subscriber = None
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._fds: list[int] = [self._wake_r]
        self._outbox: Outbox | None = None
        self._token: AliveToken | None = None
        self._watcher: LivelinessWatcher | None = None
        self._t_command: float | None = None  # [s] when the newest command was written
        self._t_neutral = -math.inf  # [s] when the node last wrote neutral on its own
        self._neutral_reason = ""  # why the node is writing neutral now ("" = it is not)
        self._published = {tp.__name__: 0 for tp in PUBLISHED}
        self.lockstep = LockstepClock(lockstep_period) if lockstep_period is not None else None
        self.start_timeout = float(start_timeout)
        self._tick = 0  # lockstep: the tick whose frames are being read
        self._answering: int | None = None  # lockstep: the tick published on sim/clock, its command awaited
        self._clock_wall = 0.0  # [s] lockstep: monotonic time the clock of the awaited tick was published

    # --- lifecycle ---------------------------------------------------------------------------
    def on_configure(self) -> None:
        """Open the bus, declare the command subscriber and the publishers, then the token."""
        self.driver.configure()
        try:
            self._commands = Mailbox(simulator_channels(self.vehicle_id))
            self._subscriber = self.session.declare_subscriber(keys.key_for(ThrusterCommand, self.vehicle_id),
                                                               self._on_command)
            lockstep = self.lockstep is not None
            self._outbox = Outbox(self.session, self.vehicle_id, PUBLISHED + ((SimClock,) if lockstep else ()),
                                  block=lockstep)
            self._watcher = LivelinessWatcher(self.session, self.vehicle_id)
            self._token = AliveToken(self.session, self.vehicle_id, self.name)
        except BaseException:
            self._close_zenoh()
            self.driver.shutdown()
            raise
        fd = getattr(self.driver, "fileno", lambda: None)()
        self._fds = [self._wake_r] + ([fd] if fd is not None and fd >= 0 else [])

    def _on_command(self, sample) -> None:
        """Zenoh callback: into the mailbox (checked, ordered), then wake the loop."""
        assert self._commands is not None  # subscribed in on_configure, after the mailbox
        self._commands.on_sample(sample)
        try:
            os.write(self._wake_w, b"\0")
        except (BlockingIOError, OSError):
            pass  # the pipe is full: the loop is awake already

    def on_activate(self) -> None:
        """Start commanding; in lockstep first wait until the control node listens to ``sim/clock``.

        Raises
        ------
        LockstepTimeout
            Lockstep, and no control node subscribed within ``start_timeout``.
        """
        self.driver.activate()
        assert self._outbox is not None  # configured
        if self.lockstep is not None and not self._outbox.publisher(SimClock).wait_matched(self.start_timeout):
            raise LockstepTimeout(f"no control node on sim/clock within {self.start_timeout} s")

    def on_deactivate(self) -> None:
        """Write one neutral command last and stop writing."""
        t = self.now() if self.lockstep is None else self.lockstep.time_of(self._tick)
        self.driver.write(t, neutral_command(t, self.n))
        self.report.neutral_written += 1
        self.driver.deactivate(t)

    def on_shutdown(self) -> None:
        """Undeclare everything and close the bus."""
        try:
            self._close_zenoh()
            self.driver.shutdown()
        finally:
            for fd in (self._wake_r, self._wake_w):
                os.close(fd)

    def _close_zenoh(self) -> None:
        if self._subscriber is not None:
            self._subscriber.undeclare()
            self._subscriber = None
        close_all(self, "_token", "_watcher", "_outbox", "_commands")

    # --- the loop: ServingNode.run calls step() until stopped ---------------------------------
    def _wait(self) -> None:
        ready, _, _ = select.select(self._fds, [], [], self.poll_period)
        if self._wake_r in ready:
            try:
                os.read(self._wake_r, 4096)
            except BlockingIOError:
                pass

    def step(self) -> None:
        """One pass: wait for bus data or a command (bounded), read and publish the bus, write the bus."""
        if self.lockstep is not None:
            self._step_lockstep()
            return
        self._wait()
        t = self.now()
        self.report.syncs_ignored += len(self._publish_read(t, self.now))
        assert self._commands is not None  # configured
        commands = self._commands.take_channel("command")
        self.report.loops += 1
        if commands:
            cmd = commands[-1]
            self.report.commands_received += len(commands)
            self.driver.write(t, cmd)
            self.command_age.add(self.now() - cmd.t_publish)
            self.report.commands_written += 1
            self._t_command = t
        reason = self._stale(t)
        if reason:
            if reason != self._neutral_reason and len(self.report.neutral_events) < _MAX_EVENTS:
                self.report.neutral_events.append((float(t), reason))
            if commands or t - self._t_neutral >= self.neutral_period - 1e-9:
                self.driver.write(t, neutral_command(t, self.n))
                self.report.neutral_written += 1
                self._t_neutral = t
        self._neutral_reason = reason

    def _step_lockstep(self) -> None:
        """One lockstep pass (module docstring): the bus at the expected tick's time, the clock after
        the tick's frames, the answer to the bus."""
        self._wait()
        clock = self.lockstep
        assert clock is not None and self._outbox is not None and self._commands is not None  # configured
        assert self._watcher is not None
        t = clock.time_of(self._tick)
        syncs = self._publish_read(t, lambda: t)  # the clock after them: the thruster status ends a read
        if syncs:  # the bus's time is whole µs (both drivers): a finite tick
            k = int(round(syncs[-1].t_sample / clock.period))
            if k != self._tick:
                self.report.tick_gaps += 1
                if len(self.report.gaps) < _MAX_EVENTS:
                    self.report.gaps.append((self._tick, k))
                self._tick = k
            t = clock.time_of(k)
            self._outbox.put(SimClock(t_sample=t, tick=k), t_publish=t, seq=k)
            self._clock_wall = time.monotonic()
            self.report.ticks += 1
            self._answering = k
        self.report.loops += 1
        for cmd in self._commands.take_channel("command"):  # every one: time waits, none is stale
            self.report.commands_received += 1
            self.driver.write(t, cmd)
            self.report.commands_written += 1
            if self._answering is not None and cmd.seq == self._answering & 0xFFFFFFFF:
                self.command_age.add(time.monotonic() - self._clock_wall)
                self._tick, self._answering = self._answering + 1, None
        if self._watcher.gone(self.control_node):
            self.driver.write(t, neutral_command(t, self.n))
            self.report.neutral_written += 1
            if len(self.report.neutral_events) < _MAX_EVENTS:
                self.report.neutral_events.append((float(t), "control_gone"))
            self.request_stop("control_gone")

    def _publish_read(self, t: float, stamp: Callable[[], float]) -> list[SimClock]:
        """Read the bus at ``t``, publish what it decoded (``t_publish = stamp()``); return its time syncs."""
        syncs = []
        assert self._outbox is not None  # configured
        for p in self.driver.read(t):
            if isinstance(p, SimClock):
                syncs.append(p)
                continue
            self._outbox.put(p, t_publish=stamp())
            self._published[type(p).__name__] += 1
        return syncs

    def _stale(self, t: float) -> str:
        """Why the node must write neutral itself at ``t`` ("" = the control node's command stands)."""
        assert self._watcher is not None  # configured
        if self._watcher.gone(self.control_node):
            return "control_gone"
        if self._t_command is None:
            return "no_command_yet"
        if t - self._t_command >= self.command_timeout:
            return "command_timeout"
        return ""

    # --- report ------------------------------------------------------------------------------
    def finish_report(self) -> DriverReport:
        r = self.report
        r.published = dict(self._published)
        r.command_age = self.command_age.summary()
        r.bus_drops = dict(getattr(self.driver, "drops", {}))
        r.dropped_commands = self._commands.dropped() if self._commands is not None else {}
        return r
