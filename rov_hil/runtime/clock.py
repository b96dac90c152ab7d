"""Clocks that pace the loop.

The loop asks its clock for the next tick and passes the tick's time to ``read``, ``update`` and
``write``; no component reads the wall clock itself. Two clocks share one interface, ``wait() ->
Tick``:

:class:`WallClock`
    Fixed rate on ``time.monotonic_ns``. Deadlines are absolute, ``D_k = t0 + k·T`` in integer
    nanoseconds, so the period never drifts, whatever the compute time or the sleep error. When the
    loop is late by one or more whole periods, the clock does not run a burst of catch-up ticks: it
    jumps to the latest deadline that has passed and counts every deadline that passed during the
    previous tick as an overrun (the one that is now run late, and those skipped).

:class:`LockstepClock`
    Simulated time, ``t_k = t0 + k·T``, advanced by one period per ``wait()`` without sleeping: the
    in-process lockstep of ``rov-hil sim``. Across processes the simulator owns time and the control
    node follows it (:class:`rov_hil.runtime.lockstep.LockstepFollower`, same :class:`Tick`).

Time base: :class:`WallClock` times are seconds of ``CLOCK_MONOTONIC`` since ``epoch_ns`` (0 by
default). Every process of one host shares that clock, so a sensor's ``t_sample`` stamped by one node
can be aged by another. For a real-time run of several processes that should start at ``t = 0`` and
tick in phase, the launcher picks one instant ``E`` a little in the future and every process uses
``WallClock(T, epoch_ns=E)`` with ``start(at_ns=E)``: deadline 0 is then ``t = 0.0`` at the same
instant everywhere. Loop statistics over ticks live in :mod:`rov_hil.runtime.loop_stats`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

_NS = 1_000_000_000

#: the largest share of each period a :class:`WallClock` may busy-wait. A loop at SCHED_FIFO that
#: spins longer leaves its CPU's other real-time threads (Zenoh's, the flight recorder's) too little
#: time; once they all use more than the kernel's real-time budget (``sched_rt_runtime_us``, 95 % of
#: each second by default) the kernel stops every real-time thread of that CPU, the loop's too, for
#: the rest of the second (docs/deployment.md has what that did to a 1 kHz loop).
MAX_SPIN_SHARE = 0.2


def check_spin(spin: float, period: float, name: str = "clock spin") -> None:
    """Refuse a busy-wait that is negative or longer than :data:`MAX_SPIN_SHARE` of the period.

    Parameters
    ----------
    spin, period : float
        [s] the busy-wait at the end of each sleep, and the tick period (> 0).
    name : str
        What the message calls the spin (a config key, a command-line option).

    Raises
    ------
    ValueError
        Naming the spin, the period and the bound.
    """
    if not period > 0 or not math.isfinite(period):
        raise ValueError(f"clock period {period!r} must be > 0 s")
    if not spin >= 0:
        raise ValueError(f"{name} {spin!r} must be ≥ 0 s")
    if spin > MAX_SPIN_SHARE * period:
        raise ValueError(f"{name} {spin * 1e3:g} ms is {100 * spin / period:.1f} % of the {period * 1e3:g} ms period; "
                         f"at most {100 * MAX_SPIN_SHARE:.0f} % (a real-time loop spinning longer pushes its CPU "
                         "past the kernel's real-time budget, which then stops the loop)")


@dataclass(frozen=True)
class Tick:
    """One tick of the loop.

    Attributes
    ----------
    index : int
        [-] deadline number since the clock started (skipped deadlines keep their numbers).
    t : float
        [s] the tick's time: its deadline on the clock's time base.
    dt : float
        [s] nominal period.
    lateness : float
        [s] how long after its release the tick started (0 in lockstep). The release is the
        deadline, or for a sample-triggered tick the instant its trigger sample arrived (at the
        earliest the deadline, at the latest the deadline plus the trigger's bound).
    skipped : int
        [-] deadlines skipped just before this tick because the loop was late (no catch-up).
    overruns : int
        [-] deadlines missed since start: every deadline that passed while the previous tick was
        still running (including the skipped ones).
    wait : float
        [s] release − deadline: how long a sample-triggered tick waited for its trigger sample
        (0 for a plain deadline; :mod:`rov_hil.runtime.trigger`).
    """

    index: int
    t: float
    dt: float
    lateness: float = 0.0
    skipped: int = 0
    overruns: int = 0
    wait: float = 0.0

    @property
    def start(self) -> float:
        """[s] when the tick actually started: ``t + wait + lateness``."""
        return self.t + self.wait + self.lateness


class WallClock:
    """Fixed-rate ticks on the monotonic clock with absolute deadlines.

    Parameters
    ----------
    period : float
        [s] tick period T, > 0 (rounded to whole nanoseconds).
    epoch_ns : int
        [ns] the monotonic time that is ``t = 0``; default 0 (``t`` = ``time.monotonic()``).
    align : bool
        Start on a multiple of the period (two processes with the same period then tick in phase).
    spin : float
        [s] end each wait by busy-waiting this long instead of sleeping (lower lateness, costs CPU;
        0 by default), at most :data:`MAX_SPIN_SHARE` of the period.
    now_ns, sleep : callables
        Time source in nanoseconds and sleep in seconds (injectable for tests and replay).
    """

    def __init__(self, period: float, *, epoch_ns: int = 0, align: bool = False, spin: float = 0.0,
                 now_ns: Callable[[], int] = time.monotonic_ns, sleep: Callable[[float], None] = time.sleep):
        check_spin(spin, period)  # the period too
        self.period_ns = max(1, int(round(period * _NS)))
        self.period = self.period_ns / _NS
        self.epoch_ns = int(epoch_ns)
        self._align = align
        self._spin_ns = int(round(spin * _NS))
        self._now_ns = now_ns
        self._sleep = sleep
        self._t0: int | None = None
        self._next = 0
        self._ran = False
        self.overruns = 0
        self.skipped = 0

    @property
    def started(self) -> bool:
        return self._t0 is not None

    def start(self, at_ns: int | None = None) -> None:
        """Fix deadline 0 at ``at_ns`` (default: now, rounded up to the period if ``align``)."""
        t0 = self._now_ns() if at_ns is None else int(at_ns)
        if self._align and at_ns is None:
            t0 = -(-t0 // self.period_ns) * self.period_ns
        self._t0, self._next, self._ran = t0, 0, False
        self.overruns = self.skipped = 0

    def deadline_ns(self, index: int) -> int:
        """[ns] the absolute monotonic deadline of tick ``index``."""
        if self._t0 is None:
            raise RuntimeError("clock not started")
        return self._t0 + index * self.period_ns

    def now(self) -> float:
        """[s] current time on this clock's time base (for stamping ``t_publish``)."""
        return (self._now_ns() - self.epoch_ns) / _NS

    def now_ns(self) -> int:
        """[ns] the clock's monotonic time source, raw."""
        return self._now_ns()

    def wait(self) -> Tick:
        """Sleep until the next deadline and return its tick (see the module docstring)."""
        if self._t0 is None:
            self.start()
        assert self._t0 is not None  # started
        target = self._next
        deadline = self.deadline_ns(target)
        now = self._now_ns()
        spilled = self._ran and now >= deadline  # the previous tick ended after this deadline
        if now < deadline:
            self._sleep_until(deadline)
            now = self._now_ns()
        j = max(target, (now - self._t0) // self.period_ns)
        # deadlines before the first tick are not skipped ones: the run starts at its first tick
        # (a late start on a busy host must not count them against ticks + skipped = deadlines)
        skipped = j - target if self._ran else 0
        if self._ran:
            self.overruns += skipped + (1 if spilled else 0)
            self.skipped += skipped
        self._next, self._ran = j + 1, True
        d = self.deadline_ns(j)
        return Tick(j, (d - self.epoch_ns) / _NS, self.period, (now - d) / _NS, skipped, self.overruns)

    def _sleep_until(self, deadline: int) -> None:
        while True:  # a sleep may end early (signals); it never ends before it has slept at all
            remaining = deadline - self._now_ns() - self._spin_ns
            if remaining <= 0:
                break
            self._sleep(remaining / _NS)
        if self._spin_ns:
            while self._now_ns() < deadline:
                pass


class LockstepClock:
    """Simulated time advanced one period per :meth:`wait`, without sleeping.

    ``t_k = t0 + k·T`` is computed from the index, not accumulated, so it is bit-identical in every
    process and run that uses the same ``t0`` and ``period``.
    """

    def __init__(self, period: float, t0: float = 0.0):
        if not period > 0:
            raise ValueError(f"clock period {period!r} must be > 0 s")
        self.period = float(period)
        self.t0 = float(t0)
        self._next = 0
        self.overruns = 0

    def time_of(self, index: int) -> float:
        """[s] simulated time of tick ``index``."""
        return self.t0 + index * self.period

    def now(self) -> float:
        """[s] the time of the tick last returned (t0 before the first)."""
        return self.time_of(max(self._next - 1, 0))

    def wait(self) -> Tick:
        """The next tick, at once."""
        k = self._next
        self._next += 1
        return Tick(k, self.time_of(k), self.period)
