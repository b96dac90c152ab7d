"""The cross-process lockstep handshake between the simulated vehicle and the control node.

As in ArduPilot SITL and PX4 lockstep, the simulator owns time and advances only when the controller
has answered. Per tick ``k`` at simulated time ``t_k = t0 + k·T``:

=====  =====================================================  ============================================
step   simulator (:class:`LockstepLeader`)                     control node (:class:`LockstepFollower`)
=====  =====================================================  ============================================
1      publishes the sensor samples due at ``t_k``
2      publishes ``SimClock(tick=k, seq=k, t_sample=t_k)``
3                                                              ``wait()`` returns ``Tick(k, t_k)``
4                                                              reads the mailbox, runs the core at ``t_k``
5                                                              publishes ``ThrusterCommand(seq=k)``
6      ``wait_command(k)`` returns that command
7      integrates the plant from ``t_k`` to ``t_k+1`` with it
=====  =====================================================  ============================================

Why the sensors of tick ``k`` are in the control node's mailbox when it sees tick ``k``: the simulator
publishes them and the clock from one session, with one priority and one ``express`` setting, so
they travel in order on one link; the control node subscribes to all keys of its vehicle with *one*
wildcard subscriber (:meth:`rov_hil.runtime.mailbox.Mailbox.subscribe`), whose callback sees them in
that order. Matching: the control node numbers the command with the tick it answers
(``seq = k mod 2**32``); the simulator drops commands for older ticks (counted) and waits, bounded by
a timeout, for the one it needs. Lockstep keys use blocking congestion control, so nothing is dropped
on a full queue. Start: the simulator waits until its clock publisher has a matching subscriber
(:meth:`LockstepLeader.wait_ready`) before publishing tick 0, so no tick is published into the void.

On a simulated bus (``rov-hil sil --bus``) the bus carries the tick: the simulator ends the tick's
frames with its time master's sync, and the driver node publishes ``sim/clock`` after the samples it
decoded from them, from its own session (:mod:`drivers.node`, :mod:`firmware_sim.bus_link`). The
simulator's own Zenoh samples of the tick (``sim/truth``, last) come from another session, so the
follower is given that channel too (``after``) and returns tick ``k`` only once its sample of
``t_k`` has arrived. With one publisher of both (the Zenoh simulator) it is already there.

Timeouts raise :class:`LockstepTimeout` (a :class:`TimeoutError`); what to do then (stop the run,
zero the thrusters) is the node's policy. The simulator takes ``t_k`` from a
:class:`rov_hil.runtime.clock.LockstepClock` (``t0 + k·T``, as the in-process loop does) and the
follower hands the loop exactly the ``t_k`` it received (a float64 crosses the wire bit for bit), so a
lockstep run over Zenoh sees the same times as an in-process one.
"""

from __future__ import annotations

import time

from typing import cast

from rov_hil.contract.messages import SimClock, ThrusterCommand
from rov_hil.runtime.clock import Tick
from rov_hil.runtime.mailbox import Mailbox
from rov_hil.runtime.zenoh_session import ContractPublisher

_SEQ_MASK = 0xFFFFFFFF


class LockstepTimeout(TimeoutError):
    """The other side of the lockstep did not answer in time."""


class LockstepFollower:
    """The control node's clock in lockstep: ticks come from the simulator's ``sim/clock``.

    Parameters
    ----------
    mailbox : Mailbox
        The control node's mailbox, with a channel ``channel`` on ``sim/clock``.
    period : float
        [s] nominal period (``Tick.dt``).
    timeout : float
        [s] default bound of :meth:`wait`.
    channel : str
        Name of the clock channel in the mailbox.
    after : str, optional
        A channel whose sample stamped ``t_k`` must have arrived too before tick ``k`` is returned
        (module docstring).
    """

    def __init__(self, mailbox: Mailbox, period: float, *, timeout: float = 5.0, channel: str = "clock",
                 after: str | None = None):
        if channel not in mailbox.channels or mailbox.channels[channel].payload is not SimClock:
            raise ValueError(f"mailbox has no SimClock channel {channel!r}")
        if after is not None and after not in mailbox.channels:
            raise ValueError(f"mailbox has no channel {after!r}")
        self._after = after
        if not period > 0:
            raise ValueError(f"period {period!r} must be > 0 s")
        self._mailbox = mailbox
        self._channel = channel
        self.period = float(period)
        self.timeout = float(timeout)
        self.current: Tick | None = None
        self._queue: list[SimClock] = []
        self.gaps = 0  # ticks that did not follow the previous one by exactly one
        self.overruns = 0  # always 0: simulated time waits for the loop (same attribute as WallClock)

    def wait(self, timeout: float | None = None) -> Tick:
        """Block until the next ``SimClock`` and return it as a :class:`Tick`.

        Raises
        ------
        LockstepTimeout
            If no tick arrives within ``timeout`` [s] (default: the constructor's).
        """
        if not self._queue:
            bound = self.timeout if timeout is None else timeout
            if not self._mailbox.wait(self._channel, bound):
                after = "start" if self.current is None else f"tick {self.current.index}"
                raise LockstepTimeout(f"no sim/clock tick within {bound} s after {after}")
            self._queue.extend(cast(list[SimClock], self._mailbox.take_channel(self._channel)))
        msg = self._queue.pop(0)
        if self.current is not None and msg.tick != self.current.index + 1:
            self.gaps += 1
        if self._after is not None:
            bound = self.timeout if timeout is None else timeout
            if self._mailbox.wait_due(self._after, msg.t_sample, time.monotonic_ns() + int(bound * 1e9)) is None:
                self._queue.insert(0, msg)
                raise LockstepTimeout(f"no {self._after} sample of tick {msg.tick} within {bound} s")
        self.current = Tick(int(msg.tick), float(msg.t_sample), self.period)
        return self.current

    def now(self) -> float:
        """[s] time of the current tick (for stamping; lockstep time does not move between ticks)."""
        return 0.0 if self.current is None else self.current.t

    def command_seq(self) -> int:
        """The ``seq`` the answer to the current tick carries."""
        if self.current is None:
            raise RuntimeError("no lockstep tick received yet")
        return self.current.index & _SEQ_MASK


class LockstepLeader:
    """The simulator's side: publish a tick, wait for the command that answers it.

    Parameters
    ----------
    clock_publisher : ContractPublisher
        On ``sim/clock``, for :class:`SimClock`.
    commands : Mailbox
        The simulator's mailbox with a channel ``channel`` on the thruster command key.
    timeout : float
        [s] default bound of :meth:`wait_command` and :meth:`wait_ready`.
    """

    def __init__(self, clock_publisher: ContractPublisher, commands: Mailbox, *, timeout: float = 5.0,
                 channel: str = "command"):
        if clock_publisher.payload_type is not SimClock:
            raise ValueError("the lockstep clock publisher must carry SimClock")
        if channel not in commands.channels or commands.channels[channel].payload is not ThrusterCommand:
            raise ValueError(f"mailbox has no ThrusterCommand channel {channel!r}")
        self._pub = clock_publisher
        self._commands = commands
        self._channel = channel
        self.timeout = float(timeout)
        self.late_commands = 0  # commands that answered an older tick (dropped)
        self._early: list[ThrusterCommand] = []

    def wait_ready(self, timeout: float | None = None) -> None:
        """Block until a control node subscribes to the clock key.

        Raises
        ------
        LockstepTimeout
        """
        bound = self.timeout if timeout is None else timeout
        if not self._pub.wait_matched(bound):
            raise LockstepTimeout(f"no subscriber on {self._pub.key} within {bound} s")

    def publish_tick(self, tick: int, t: float) -> SimClock:
        """Publish ``SimClock(tick)`` for simulated time ``t`` [s] (after the tick's sensors)."""
        return cast(SimClock, self._pub.put(SimClock(t_sample=t, tick=int(tick)), t_publish=t,
                                            seq=int(tick) & _SEQ_MASK))

    def wait_command(self, tick: int, timeout: float | None = None) -> ThrusterCommand:
        """Block until the command answering ``tick`` arrives; older answers are dropped and counted.

        Raises
        ------
        LockstepTimeout
            If it does not arrive within ``timeout`` [s].
        """
        want = int(tick) & _SEQ_MASK
        bound = self.timeout if timeout is None else timeout
        deadline = time.monotonic() + bound
        while True:
            while self._early:
                cmd = self._early.pop(0)
                if cmd.seq == want:
                    return cmd
                if (cmd.seq - want) % (1 << 32) < (1 << 31):
                    self._early.insert(0, cmd)  # answers a tick not published yet: keep it
                    break
                self.late_commands += 1
            remaining = deadline - time.monotonic()
            if remaining <= 0 or not self._commands.wait(self._channel, remaining):
                raise LockstepTimeout(f"no thruster command for tick {tick} within {bound} s")
            self._early.extend(cast(list[ThrusterCommand], self._commands.take_channel(self._channel)))
