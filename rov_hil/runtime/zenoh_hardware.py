"""The vehicle over Zenoh, in the same shape as the in-process simulator.

:class:`ZenohHardware` is what the control node's loop talks to: ``configure / activate /
read(t, dt) -> Inputs / write(t, dt, command) / deactivate / shutdown``, exactly the calls of
:class:`firmware_sim.inprocess.InProcessVehicle`, so one loop runs against either. ``read`` empties the
:class:`~rov_hil.runtime.mailbox.Mailbox` that Zenoh callbacks fill; ``write`` publishes the
thruster command. Neither blocks on I/O.

:class:`SimulatorLink` is the other end, for the simulated vehicle node: it publishes the sensor,
ESC-status, truth and lockstep-clock keys and collects the thruster commands.

Both number their publications themselves (one ``seq`` counter per key) and stamp ``t_publish`` with
the injected ``now`` (the loop's clock) or, without one, with the time passed in; ``t_sample`` is
always the producer's. In lockstep the command's ``seq`` is the tick it answers
(:mod:`rov_hil.runtime.lockstep`).

Typical control node (lockstep)::

    with open_session(settings) as session, ZenohHardware(session, "rov1", lockstep_period=dt) as hw, \\
            AliveToken(session, "rov1", "control"):
        hw.activate()
        while running:
            tick = hw.clock.wait()                 # LockstepFollower: the simulator's tick
            inputs = hw.read(tick.t, tick.dt)
            out = core.update(tick.t, tick.dt, inputs)
            hw.write(tick.t, tick.dt, out.command)
            hw.publish_telemetry(tick.t, out.estimate, out.status)

and the simulated vehicle's node around the in-process simulator (same ``t_k = k·T`` as
``run_in_process``; measured: the truth of a 10 s circle run this way equals the in-process run bit for
bit)::

    with open_session(settings) as session, SimulatorLink(session, "rov1", lockstep=True) as link:
        sim.configure(); sim.activate(); clock = LockstepClock(dt)
        link.lockstep.wait_ready()
        for _ in range(n):
            tick = clock.wait()
            link.publish_inputs(sim.read(tick.t, dt))      # sensors, ESC status, truth
            link.lockstep.publish_tick(tick.index, tick.t)  # after them
            sim.write(tick.t, dt, link.lockstep.wait_command(tick.index))
"""

from __future__ import annotations

from typing import Callable, Sequence, cast

import zenoh

from rov_hil.contract import keys
from rov_hil.contract.messages import (
    ArmJoints,
    ControlEvent,
    ControlStatus,
    DepthSample,
    Estimate,
    GcsHeartbeat,
    ImuSample,
    LeakStatus,
    OperatorInput,
    OperatorRequest,
    ParamValue,
    Payload,
    RequestResult,
    SimClock,
    SimTruth,
    ThrusterCommand,
    ThrusterStatus,
    neutral_command,
)
from rov_hil.runtime.inputs import Inputs, add_payloads
from rov_hil.runtime.liveliness import LivelinessWatcher
from rov_hil.runtime.lockstep import LockstepFollower, LockstepLeader
from rov_hil.runtime.mailbox import Channel, Mailbox, simulator_channels, vehicle_channels
from rov_hil.runtime.zenoh_session import Outbox

#: what the control node publishes for the operator-link node besides its telemetry
FOR_LINK = (RequestResult, ControlEvent, ParamValue)


class ZenohHardware:
    """The control node's hardware interface over Zenoh.

    Parameters
    ----------
    session : zenoh.Session
    vehicle : str
        Vehicle id; only keys ``rov/<vehicle>/...`` are heard or written.
    channels : list of Channel, optional
        Default: :func:`~rov_hil.runtime.mailbox.vehicle_channels` with ``sensor_max_age``,
        ``truth`` and, in lockstep, the clock.
    sensor_max_age : float
        [s] staleness bound of the sensor keys (default channels only).
    truth : bool
        Listen to ``sim/truth`` (simulation runs with ``--estimator truth``).
    lockstep_period : float, optional
        [s] run in lockstep: :attr:`clock` is a :class:`LockstepFollower` of the simulator, commands
        carry the tick they answer, lockstep keys block instead of dropping.
    now : callable, optional
        ``now() -> float`` [s] on the loop's time base, for ``t_publish``; default: the ``t`` passed in.
    lockstep_timeout : float
        [s] how long :attr:`clock` waits for a tick.
    thruster_node : str
        Name of the driver node that owns the thrusters ("" = none: a simulator on the keys). Once
        its liveliness token has been seen, every :meth:`read` while it is gone reports every
        thruster failed (``ThrusterStatus.healthy_mask = 0``), and the core goes neutral on that
        tick: a killed driver is noticed when its Zenoh link drops, not at a status timeout.
    remote_only : bool
        Hear only other sessions (a node in its own process: saves the callbacks for its own
        publications, which the wildcard subscriber would otherwise see and ignore). Leave False
        when both ends share one session (in-process tests).
    bus : object, optional
        The one-process vehicle: the bus driver's hardware in this process
        (:class:`drivers.bus_hardware.BusDriverHardware`, with the same lifecycle and
        ``read``/``write``). Its sensors and thruster status join each read; each command goes
        to the bus first, then onto ``actuator/thrusters/cmd`` as always (logs, the link's
        telemetry). The operator keys still come over Zenoh.
    """

    def __init__(self, session: zenoh.Session, vehicle: str, *, channels: list[Channel] | None = None,
                 sensor_max_age: float = 0.1, truth: bool = False, lockstep_period: float | None = None,
                 now: Callable[[], float] | None = None, lockstep_timeout: float = 5.0,
                 remote_only: bool = False, thruster_node: str = "", bus=None):
        self.session = session
        self.bus = bus
        self.thruster_node = thruster_node
        self._watcher: LivelinessWatcher | None = None
        self.thrusters_lost_reads = 0  # reads at which the driver node was gone
        self.vehicle = vehicle
        lockstep = lockstep_period is not None
        if channels is None:
            channels = vehicle_channels(vehicle, sensor_max_age=sensor_max_age, truth=truth, clock=lockstep)
        self.mailbox = Mailbox(channels)
        self.clock = (LockstepFollower(self.mailbox, float(lockstep_period or 0.0), timeout=lockstep_timeout,
                                       after="truth" if "truth" in self.mailbox.channels else None)
                      if lockstep else None)
        self._now = now
        self._lockstep = lockstep
        self._origin = zenoh.Locality.REMOTE if remote_only else None
        self._outbox: Outbox | None = None
        self.active = False
        self.commands_sent = 0
        self.last_sent: ThrusterCommand | None = None  # the newest command as published (seq, t_publish)
        self._last_t = 0.0

    def _stamp(self, t: float) -> float:
        return self._now() if self._now is not None else t

    # --- lifecycle ---------------------------------------------------------------------------
    def configure(self) -> None:
        """Declare the subscriber (one wildcard over the vehicle's keys) and the publishers.

        Idempotent, so a loop that configures its hardware may be handed one opened by ``with``.
        """
        if self._outbox is not None:
            return
        if self.bus is not None:
            self.bus.configure()
        self.mailbox.subscribe(self.session, keys.vehicle_all(self.vehicle), origin=self._origin)
        try:
            if self.thruster_node:
                self._watcher = LivelinessWatcher(self.session, self.vehicle)
            self._outbox = Outbox(self.session, self.vehicle, (ThrusterCommand, Estimate, ControlStatus) + FOR_LINK,
                                  block=self._lockstep)
        except BaseException:
            self.mailbox.close()
            if self._watcher is not None:
                self._watcher.close()
                self._watcher = None
            raise

    def activate(self) -> None:
        """From now on :meth:`write` publishes."""
        if self._outbox is None:
            raise RuntimeError(f"ZenohHardware({self.vehicle!r}): configure() before activate()")
        if self.bus is not None:
            self.bus.activate()
        self.active = True

    def deactivate(self, t: float | None = None) -> None:
        """Publish one neutral, disarmed command (the ESCs stop now, not after their timeout).

        ``t`` [s] is its sample time; default: that of the last command written (never earlier, so
        the receiver does not reject it as out of order).
        """
        if self.active and self._outbox is not None:
            t_cmd = self._last_t if t is None else t
            if self.bus is not None:
                self.bus.deactivate(t_cmd)
            self._outbox.put(neutral_command(t_cmd), t_publish=self._stamp(t_cmd))
        self.active = False

    def shutdown(self) -> None:
        """Deactivate, then undeclare everything (idempotent)."""
        self.deactivate()
        if self.bus is not None:
            self.bus.shutdown()
        if self._outbox is not None:
            self._outbox.close()
            self._outbox = None
        if self._watcher is not None:
            self._watcher.close()
            self._watcher = None
        self.mailbox.close()

    def __enter__(self) -> "ZenohHardware":
        self.configure()
        return self

    def __exit__(self, *exc) -> None:
        self.shutdown()

    # --- I/O ---------------------------------------------------------------------------------
    def read(self, t: float, dt: float) -> Inputs:
        """Everything that arrived since the previous read, aged at ``t`` [s]; drops by reason.

        Raises
        ------
        MailboxFault
            Only if the mailbox's own callback failed (a bug); bad payloads never raise.
        """
        inputs = self.mailbox.take_inputs(t)
        if self.bus is not None:
            b = self.bus.read(t, dt)
            add_payloads(inputs, (*b.arm, *b.imu, *b.depth, *b.leak,
                                  *(() if b.thruster_status is None else (b.thruster_status,))))
            for reason, n in b.dropped.items():
                inputs.dropped[reason] = inputs.dropped.get(reason, 0) + n
        if self._watcher is not None and self._watcher.gone(self.thruster_node):
            inputs.thruster_status = ThrusterStatus(t_sample=t, t_publish=self._stamp(t), healthy_mask=0)
            self.thrusters_lost_reads += 1
        return inputs

    def write(self, t: float, dt: float, command: ThrusterCommand) -> None:
        """Publish the thruster command of the tick at ``t`` [s].

        Raises
        ------
        RuntimeError
            If the hardware is not active (a lifecycle error of the caller).
        """
        if not self.active or self._outbox is None:
            raise RuntimeError(f"ZenohHardware({self.vehicle!r}).write() while not active")
        if self.bus is not None:
            self.bus.write(t, dt, command)
        seq = self.clock.command_seq() if self.clock is not None else None
        self.last_sent = cast(ThrusterCommand, self._outbox.put(command, t_publish=self._stamp(t), seq=seq))
        self._last_t = max(self._last_t, command.t_sample)
        self.commands_sent += 1

    def publish_telemetry(self, t: float, estimate: Estimate | None = None, status: ControlStatus | None = None,
                          extra: Sequence[Payload] = ()) -> None:
        """Publish ``state/estimate`` and ``control/status`` of the tick at ``t`` [s], then ``extra``
        (what the operator link answers with: :data:`FOR_LINK` payloads)."""
        if self._outbox is None:
            raise RuntimeError(f"ZenohHardware({self.vehicle!r}) is not configured")
        for p in (estimate, status, *extra):
            if p is not None:
                self._outbox.put(p, t_publish=self._stamp(t))


class SimulatorLink:
    """The simulated vehicle's end of the Zenoh contract.

    Publishes sensors (the leak detector too), ESC status, truth and (lockstep) the clock; collects
    thruster commands.

    Parameters
    ----------
    session : zenoh.Session
    vehicle : str
    lockstep : bool
        Provide :attr:`lockstep` (a :class:`LockstepLeader`) and block instead of dropping on a full queue.
    now : callable, optional
        ``now() -> float`` [s] for ``t_publish``; default: each payload's ``t_sample``.
    lockstep_timeout : float
        [s] bound of the leader's waits.
    operator : bool
        Also publish the scripted operator's keys (loop tests: the loop test's access list allows it).
    """

    PUBLISHED = (ArmJoints, ImuSample, DepthSample, LeakStatus, ThrusterStatus, SimTruth, SimClock)
    #: with ``operator``: the scripted operator's payloads (:mod:`firmware_sim.operator_script`)
    OPERATOR = (OperatorRequest, OperatorInput, GcsHeartbeat)

    def __init__(self, session: zenoh.Session, vehicle: str, *, lockstep: bool = False,
                 now: Callable[[], float] | None = None, lockstep_timeout: float = 5.0, operator: bool = False):
        self.vehicle = vehicle
        self._now = now
        self.commands = Mailbox(simulator_channels(vehicle))
        self.commands.subscribe(session)
        try:
            self.outbox = Outbox(session, vehicle, self.PUBLISHED + (self.OPERATOR if operator else ()),
                                 block=lockstep)
        except BaseException:
            self.commands.close()
            raise
        self.lockstep = (LockstepLeader(self.outbox.publisher(SimClock), self.commands, timeout=lockstep_timeout)
                         if lockstep else None)

    def publish(self, payload: Payload) -> Payload:
        """Publish one sensor / status / truth payload on its key."""
        t_pub = self._now() if self._now is not None else payload.t_sample
        return self.outbox.put(payload, t_publish=t_pub)

    def publish_inputs(self, inputs: Inputs) -> int:
        """Publish every payload an in-process simulator's ``read`` returned, in a fixed order
        (ESC status, leak detector, truth, then the arm, depth and IMU samples, each oldest first);
        returns how many.

        The IMU samples come last: a control node whose ticks are triggered by the IMU sample
        (:mod:`rov_hil.runtime.trigger`) then finds everything else of the period already in its
        mailbox (one wildcard subscriber keeps the order across keys); without sensors the truth
        sample is the last one.
        """
        n = 0
        for p in (inputs.thruster_status, *inputs.leak, inputs.truth, *inputs.arm, *inputs.depth, *inputs.imu):
            if p is not None:
                self.publish(p)
                n += 1
        return n

    def take_commands(self) -> list[ThrusterCommand]:
        """Commands received since the previous call, oldest first (free-running mode)."""
        return cast(list[ThrusterCommand], self.commands.take_channel("command"))

    def close(self) -> None:
        """Undeclare everything (idempotent)."""
        self.outbox.close()
        self.commands.close()

    def __enter__(self) -> "SimulatorLink":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
