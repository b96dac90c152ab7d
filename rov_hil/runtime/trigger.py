"""Sample-triggered ticks: start each period when its sensor sample has arrived.

A plain :class:`~rov_hil.runtime.clock.WallClock` tick runs at its deadline. When the sensor samples
of a period are published at that same deadline by another process (the simulator, a driver node),
they reach the mailbox some hundreds of microseconds later; a loop running at the deadline would
use the previous period's samples, and a loop running a fixed phase later waits for the worst case
every period. :class:`TriggeredClock` does what PX4's rate controller does with the gyro topic: the
tick of deadline ``D_k`` starts as soon as the *trigger* sample due at ``D_k`` has arrived, and at
the latest ``D_k + timeout``, so a lost sensor never stops the loop (the tick then runs on what it
has, and the estimator's staleness checks apply as before).

Which sample is due. A sensor sampled every ``P`` seconds and published ``L`` seconds after
sampling has, at ``t_k``, published every sample stamped ``t_sample ≤ t_k − L``; the newest of them
lies in ``(t_k − L − P, t_k − L]`` whatever the sensor's phase. The tick therefore waits for a sample
with ``t_sample > t_k − window``, ``window = L + P`` (less 1 µs, so that a grid sample exactly on the
boundary is not mistaken for the newest). The window comes from the vehicle's ``[sensors]`` spec
(:func:`trigger_window`). A sample that arrived before the deadline counts at once: with a sensor
faster than the loop, the tick runs at its deadline as with a plain clock.

Timing (:class:`~rov_hil.runtime.clock.Tick`): the tick keeps ``t = D_k`` (the sample grid, the same
time base as before); ``wait`` = release − deadline, where release = max(deadline, arrival of the
trigger sample), capped at deadline + timeout (also when the sample did not come), so
``wait ≤ timeout``; ``lateness`` = start − release, the scheduling delay the loop itself is
responsible for. Deadline misses are the wall clock's: a tick still running at the next deadline is
an overrun, its trigger wait included.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from rov_hil.runtime.clock import Tick, WallClock

TRIGGER_CHANNELS = ("imu", "arm", "depth", "truth")
_GRID_TOLERANCE = 1e-6  # [s] sample stamps are on a nanosecond grid; keeps the previous sample out


def trigger_window(channel: str, sensor_specs=None, loop_period: float | None = None) -> float:
    """[s] ``L + P`` of the trigger channel (module docstring).

    Parameters
    ----------
    channel : str
        ``imu``, ``arm`` or ``depth`` (from ``sensor_specs``), or ``truth`` (published every simulator
        tick at its own time: ``L = 0``, ``P = loop_period``).
    sensor_specs : SensorSpecs, optional
        :class:`rov_hil.estimation.specs.SensorSpecs` of the vehicle (its ``[sensors]`` tables).
    loop_period : float, optional
        [s] for ``truth``.

    Raises
    ------
    ValueError
        Unknown channel, or the spec it needs is missing.
    """
    if channel not in TRIGGER_CHANNELS:
        raise ValueError(f"trigger channel {channel!r}: known are {', '.join(TRIGGER_CHANNELS)}")
    if channel == "truth":
        if loop_period is None or not loop_period > 0:
            raise ValueError("trigger 'truth' needs the loop period")
        return float(loop_period)
    if sensor_specs is None:
        raise ValueError(f"trigger {channel!r} needs the vehicle's [sensors] spec")
    spec = getattr(sensor_specs, channel)
    return float(spec.latency_s) + 1.0 / float(spec.rate_hz)


@dataclass(frozen=True)
class TriggerSettings:
    """Which channel releases a tick, and how long a tick waits for it.

    Attributes
    ----------
    channel : str
        Mailbox channel of the trigger sample (``imu`` on a vehicle).
    window : float
        [s] the due sample is the one with ``t_sample > t − window`` (:func:`trigger_window`).
    timeout : float
        [s] the tick runs at ``deadline + timeout`` at the latest, > 0 and below the period.
    """

    channel: str
    window: float
    timeout: float

    def __post_init__(self):
        if self.channel not in TRIGGER_CHANNELS:
            raise ValueError(f"trigger channel {self.channel!r}: known are {', '.join(TRIGGER_CHANNELS)}")
        if not (math.isfinite(self.window) and self.window > _GRID_TOLERANCE):
            raise ValueError(f"trigger window {self.window!r} must be > {_GRID_TOLERANCE} s")
        if not (math.isfinite(self.timeout) and self.timeout > 0):
            raise ValueError(f"trigger timeout {self.timeout!r} must be > 0 s")


class TriggeredClock:
    """A :class:`~rov_hil.runtime.clock.WallClock` whose ticks also wait for a due sample.

    Parameters
    ----------
    base : WallClock
        Deadlines, overrun and skip counting (unchanged).
    mailbox : Mailbox
        Its :meth:`~rov_hil.runtime.mailbox.Mailbox.wait_due` is the wait; it must stamp arrivals
        on the same monotonic clock as ``base`` (both default to ``time.monotonic_ns``).
    settings : TriggerSettings
        Must not wait a whole period: ``timeout < base.period``.

    Attributes
    ----------
    triggered, timeouts : int
        Ticks released by their sample, and ticks that ran at ``deadline + timeout`` without it.
    """

    def __init__(self, base: WallClock, mailbox, settings: TriggerSettings):
        if not settings.timeout < base.period:
            raise ValueError(f"trigger timeout {settings.timeout} s must be shorter than the period {base.period} s")
        self.base = base
        self.mailbox = mailbox
        self.settings = settings
        self._now_ns = base.now_ns
        self._timeout_ns = int(round(settings.timeout * 1e9))
        self._offset = settings.window - _GRID_TOLERANCE
        self.triggered = 0
        self.timeouts = 0

    # the WallClock interface the loop and the launchers use
    @property
    def period(self) -> float:
        return self.base.period

    @property
    def epoch_ns(self) -> int:
        return self.base.epoch_ns

    @property
    def overruns(self) -> int:
        return self.base.overruns

    @property
    def started(self) -> bool:
        return self.base.started

    def start(self, at_ns: int | None = None) -> None:
        self.base.start(at_ns)
        self.triggered = self.timeouts = 0

    def now(self) -> float:
        return self.base.now()

    def deadline_ns(self, index: int) -> int:
        return self.base.deadline_ns(index)

    def wait(self) -> Tick:
        """The next deadline's tick, released by its trigger sample or by the timeout."""
        tick = self.base.wait()
        deadline = self.base.deadline_ns(tick.index)
        arrival = self.mailbox.wait_due(self.settings.channel, tick.t - self._offset, deadline + self._timeout_ns)
        start = self._now_ns()
        if arrival is None:
            self.timeouts += 1
            release = deadline + self._timeout_ns
        else:
            self.triggered += 1
            # the tick was due at the bound at the latest: a sample that came after it, while this
            # thread waited for a CPU, does not move the release (the delay is lateness)
            release = min(max(deadline, arrival), deadline + self._timeout_ns)
        release = min(release, start)  # (arrival stamps come from another thread: never after start)
        return Tick(tick.index, tick.t, tick.dt, max(0, start - release) / 1e9, tick.skipped, tick.overruns,
                    (release - deadline) / 1e9)

    def report(self) -> dict:
        """Counts for the node's report."""
        s = self.settings
        return {"channel": s.channel, "window_s": s.window, "timeout_s": s.timeout,
                "triggered": self.triggered, "timeouts": self.timeouts}
