"""Loop timing statistics: period, lateness, compute time, overruns.

The loop records one sample per tick, :meth:`LoopStats.record`, with the :class:`~rov_hil.runtime.clock.Tick`
the clock returned and the compute time it measured. Recording is O(1) into preallocated arrays; the
percentiles (:func:`percentile`, :meth:`LoopStats.summary`) are computed over the last ``capacity``
ticks when asked, for ``control/status`` and ``summary.json``.

Definitions (per tick k, on the clock's time base):

* period    = start_k − start_{k−1}, start = deadline + wait + lateness (measured, not nominal)
* wait      = release_k − deadline_k: a sample-triggered tick's wait for its trigger sample (else 0)
* lateness  = start_k − release_k (release = deadline for a plain deadline)
* compute   = what the loop measured from start_k to the end of its write
* overruns  = deadlines that passed while the previous tick was still running (the clock's count)
* miss ratio = overruns / deadlines elapsed, deadlines elapsed = last index − first index + 1
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from rov_hil.runtime.clock import Tick


def percentile(values, q: float) -> float:
    """The q-th percentile (0..100) of ``values``, linear interpolation; NaN when empty."""
    a = np.asarray(values, dtype=float).ravel()
    if a.size == 0:
        return math.nan
    return float(np.percentile(a, q))


def p50(values) -> float:
    """Median."""
    return percentile(values, 50.0)


def p99(values) -> float:
    """99th percentile."""
    return percentile(values, 99.0)


@dataclass(frozen=True)
class LoopSample:
    """Timing of one tick, as published in ``control/status`` and recorded."""

    index: int  # [-] tick index
    t: float  # [s] tick time (deadline)
    period: float  # [s] measured start-to-start period (nan for the first tick)
    lateness: float  # [s] start after release (the deadline, or the trigger sample's arrival)
    compute: float  # [s] compute time of this tick
    overruns: int  # [-] deadlines missed so far
    ticks: int  # [-] ticks run so far
    wait: float = 0.0  # [s] release after deadline (sample-triggered ticks)


@dataclass(frozen=True)
class LoopSummary:
    """Loop timing over a run (or over the last ``capacity`` ticks for the percentiles)."""

    nominal_period: float  # [s]
    ticks: int  # [-] ticks run
    deadlines: int  # [-] deadlines elapsed (ticks + skipped)
    overruns: int  # [-] deadlines missed
    skipped: int  # [-] deadlines skipped without a tick
    miss_ratio: float  # [-] overruns / deadlines
    period_mean: float  # [s]
    period_p50: float  # [s]
    period_p99: float  # [s]
    lateness_p50: float  # [s]
    lateness_p99: float  # [s]
    lateness_max: float  # [s]
    compute_p50: float  # [s]
    compute_p99: float  # [s]
    compute_max: float  # [s]
    wait_p50: float  # [s] sample-triggered ticks: deadline → trigger sample (0 without a trigger)
    wait_p99: float  # [s]
    wait_max: float  # [s]
    window: int  # [-] ticks the percentiles are computed over

    def as_dict(self) -> dict:
        """Plain dict with unit-suffixed keys for ``summary.json``."""
        d = asdict(self)
        out = {}
        for k, v in d.items():
            if isinstance(v, float) and k not in ("miss_ratio",):
                out[f"{k}_s"] = None if math.isnan(v) else v
            else:
                out[k] = None if isinstance(v, float) and math.isnan(v) else v
        return out


class LoopStats:
    """Accumulates per-tick timing.

    Parameters
    ----------
    period : float
        [s] nominal period.
    capacity : int
        Ticks kept for the percentiles (the counts cover the whole run).
    """

    def __init__(self, period: float, capacity: int = 1 << 17):
        if not period > 0:
            raise ValueError(f"period {period!r} must be > 0 s")
        if capacity < 1:
            raise ValueError(f"capacity {capacity!r} must be ≥ 1")
        self.period = float(period)
        self.capacity = int(capacity)
        self._period = np.full(self.capacity, np.nan)
        self._late = np.zeros(self.capacity)
        self._compute = np.zeros(self.capacity)
        self._wait = np.zeros(self.capacity)
        self._n = 0
        self._first_index: int | None = None
        self._last_index = -1
        self._last_start: float | None = None
        self.overruns = 0
        self.skipped = 0
        self._late_max = 0.0
        self._compute_max = 0.0
        self._wait_max = 0.0

    @property
    def ticks(self) -> int:
        return self._n

    def record(self, tick: Tick, compute: float) -> LoopSample:
        """Record one tick and return its :class:`LoopSample`."""
        start = tick.start
        period = math.nan if self._last_start is None else start - self._last_start
        i = self._n % self.capacity
        self._period[i] = period
        self._late[i] = tick.lateness
        self._compute[i] = compute
        self._wait[i] = tick.wait
        self._n += 1
        if self._first_index is None:
            self._first_index = tick.index
        self._last_index = tick.index
        self._last_start = start
        self.overruns = tick.overruns
        self.skipped += tick.skipped
        self._late_max = max(self._late_max, tick.lateness)
        self._compute_max = max(self._compute_max, compute)
        self._wait_max = max(self._wait_max, tick.wait)
        return LoopSample(tick.index, tick.t, period, tick.lateness, compute, self.overruns, self._n, tick.wait)

    def _window(self, a: np.ndarray) -> np.ndarray:
        return a[: min(self._n, self.capacity)]

    def summary(self) -> LoopSummary:
        """Counts over the run, percentiles over the last ``capacity`` ticks."""
        period = self._window(self._period)
        period = period[np.isfinite(period)]
        late, comp, wait = self._window(self._late), self._window(self._compute), self._window(self._wait)
        deadlines = 0 if self._first_index is None else self._last_index - self._first_index + 1
        return LoopSummary(
            nominal_period=self.period,
            ticks=self._n,
            deadlines=deadlines,
            overruns=self.overruns,
            skipped=self.skipped,
            miss_ratio=(self.overruns / deadlines) if deadlines else 0.0,
            period_mean=float(period.mean()) if period.size else math.nan,
            period_p50=p50(period),
            period_p99=p99(period),
            lateness_p50=p50(late),
            lateness_p99=p99(late),
            lateness_max=self._late_max if self._n else math.nan,
            compute_p50=p50(comp),
            compute_p99=p99(comp),
            compute_max=self._compute_max if self._n else math.nan,
            wait_p50=p50(wait),
            wait_p99=p99(wait),
            wait_max=self._wait_max if self._n else math.nan,
            window=int(min(self._n, self.capacity)),
        )


class LatencyStats:
    """Samples of one latency [s] in a preallocated ring; percentiles on request.

    Parameters
    ----------
    capacity : int
        Samples kept (the count covers all).
    """

    def __init__(self, capacity: int = 1 << 17):
        self._a = np.zeros(int(capacity))
        self.count = 0

    def add(self, value: float) -> None:
        self._a[self.count % self._a.size] = value
        self.count += 1

    def values(self) -> np.ndarray:
        return self._a[: min(self.count, self._a.size)]

    def summary(self) -> dict:
        """``{"n", "p50_s", "p99_s", "max_s"}`` (None when empty)."""
        v = self.values()
        if v.size == 0:
            return {"n": 0, "p50_s": None, "p99_s": None, "max_s": None}
        return {"n": int(self.count), "p50_s": percentile(v, 50), "p99_s": percentile(v, 99), "max_s": float(v.max())}
