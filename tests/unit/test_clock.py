"""Clocks and loop statistics: absolute deadlines, overruns without catch-up, lockstep time."""

import time

import numpy as np
import pytest

from rov_hil.runtime.clock import MAX_SPIN_SHARE, LockstepClock, Tick, WallClock, check_spin
from rov_hil.runtime.loop_stats import LoopStats, p50, p99, percentile

T_NS = 5_000_000  # 200 Hz


class FakeTime:
    """A monotonic clock the test advances; sleeping advances it by the request plus an oversleep."""

    def __init__(self, start_ns=7_000_000_123, oversleep_ns=0):
        self.ns = start_ns
        self.oversleep_ns = oversleep_ns
        self.sleeps = 0

    def now_ns(self):
        return self.ns

    def sleep(self, seconds):
        self.sleeps += 1
        self.ns += int(round(seconds * 1e9)) + self.oversleep_ns

    def work(self, ns):
        self.ns += int(ns)


def fake_clock(ft, **kw):
    return WallClock(T_NS / 1e9, now_ns=ft.now_ns, sleep=ft.sleep, **kw)


def test_deadlines_are_absolute_and_do_not_drift(rng):
    ft = FakeTime(oversleep_ns=60_000)
    clk = fake_clock(ft)
    clk.start()
    t0 = clk.deadline_ns(0)
    ticks = []
    for _ in range(2000):
        tick = clk.wait()
        ticks.append(tick)
        ft.work(rng.uniform(0.0, 0.8) * (T_NS - 60_000))  # compute that always fits
    idx = np.array([k.index for k in ticks])
    assert np.array_equal(idx, np.arange(2000))
    # t_k = (t0 + k·T) / 1e9 exactly, whatever the compute time and the sleep error
    assert all(k.t == (t0 + k.index * T_NS) / 1e9 for k in ticks)
    late = np.array([k.lateness for k in ticks[1:]])
    assert np.allclose(late, 60e-6, atol=1e-12)  # only the oversleep, never accumulated
    assert ticks[-1].overruns == 0 and clk.overruns == 0


def test_overrun_runs_the_next_tick_late_and_counts_it():
    ft = FakeTime()
    clk = fake_clock(ft)
    a = clk.wait()
    ft.work(1.2 * T_NS)  # spills 0.2 T into the next period
    b = clk.wait()
    assert (b.index, b.skipped, b.overruns) == (a.index + 1, 0, 1)
    assert b.lateness == pytest.approx(0.2 * T_NS / 1e9, abs=1e-12)
    assert ft.sleeps == 0  # started at once, no sleep
    ft.work(0.1 * T_NS)
    c = clk.wait()
    assert (c.index, c.lateness, c.overruns) == (b.index + 1, 0.0, 1)  # back on the grid


def test_long_overrun_skips_deadlines_without_a_catch_up_burst():
    ft = FakeTime()
    clk = fake_clock(ft)
    a = clk.wait()
    ft.work(3.5 * T_NS)  # deadlines a+1, a+2, a+3 pass while computing
    b = clk.wait()
    assert b.index == a.index + 3 and b.skipped == 2 and b.overruns == 3
    assert b.lateness == pytest.approx(0.5 * T_NS / 1e9, abs=1e-12)
    ft.work(0.1 * T_NS)
    c = clk.wait()  # the next tick waits for its own deadline: no burst of late ticks
    assert c.index == b.index + 1 and c.lateness == 0.0 and c.skipped == 0
    assert ft.ns == clk.deadline_ns(c.index)
    stats = LoopStats(T_NS / 1e9)
    for k in (a, b, c):
        stats.record(k, 0.0)
    s = stats.summary()
    assert (s.ticks, s.deadlines, s.overruns, s.skipped) == (3, 5, 3, 2)
    assert s.miss_ratio == pytest.approx(3 / 5)


def test_a_late_first_tick_starts_the_run_it_skips_nothing():
    """A busy host may run the first tick deadlines after the clock started: the run starts there,
    so ticks + skipped = deadlines holds from the first tick on."""
    ft = FakeTime()
    clk = fake_clock(ft)
    clk.start()
    ft.work(19.3 * T_NS)  # the loop thread gets its CPU 19 deadlines late
    a = clk.wait()
    assert a.index >= 19 and a.skipped == 0 and a.overruns == 0
    ft.work(2.5 * T_NS)
    b = clk.wait()
    stats = LoopStats(T_NS / 1e9)
    for k in (a, b):
        stats.record(k, 0.0)
    s = stats.summary()
    assert s.ticks + s.skipped == s.deadlines == b.index - a.index + 1 and s.skipped == b.skipped == 1


def test_stall_while_sleeping_skips_deadlines():
    ft = FakeTime()
    clk = fake_clock(ft)
    a = clk.wait()
    ft.work(0.5 * T_NS)
    ft.oversleep_ns = int(2.3 * T_NS)  # the process was descheduled during the sleep
    b = clk.wait()
    assert b.index == a.index + 3 and b.skipped == 2 and b.overruns == 2
    assert b.lateness == pytest.approx(0.3 * T_NS / 1e9, abs=1e-9)


def test_start_alignment_and_epoch():
    ft = FakeTime(start_ns=12_345_678)
    clk = fake_clock(ft, align=True, epoch_ns=10_000_000)
    clk.start()
    assert clk.deadline_ns(0) == 15_000_000  # rounded up to a multiple of the period
    tick = clk.wait()
    assert tick.t == pytest.approx(0.005, abs=0) and tick.lateness == 0.0
    assert clk.now() == (ft.ns - 10_000_000) / 1e9


def test_spin_ends_the_wait_without_sleeping_past_the_deadline():
    ft = FakeTime(oversleep_ns=0)
    calls = []

    def now_ns():
        calls.append(ft.ns)
        ft.ns += 1000 if len(calls) > 3 else 0  # time moves while spinning
        return ft.ns

    clk = WallClock(T_NS / 1e9, spin=200e-6, now_ns=now_ns, sleep=ft.sleep)
    clk.wait()
    ft.work(1_000_000)
    b = clk.wait()
    assert ft.sleeps == 1  # slept until 200 µs before the deadline, then spun
    assert 0.0 <= b.lateness < 2e-6


def test_a_spin_longer_than_its_share_of_the_period_is_refused():
    """A real-time loop that busy-waits much of each period starves its CPU's other real-time threads."""
    assert MAX_SPIN_SHARE == 0.2
    WallClock(0.001, spin=0.0002)  # 20 % of 1 kHz: accepted
    WallClock(0.005, spin=0.0003)  # the loop test's default at 200 Hz: 6 %
    with pytest.raises(ValueError, match=r"clock spin 0\.3 ms is 30\.0 % of the 1 ms period; at most 20 %"):
        WallClock(0.001, spin=0.0003)
    with pytest.raises(ValueError, match=r"0\.201 ms is 20\.1 %"):
        check_spin(0.000201, 0.001)
    for bad in (-1e-6, float("nan")):
        with pytest.raises(ValueError, match="must be ≥ 0"):
            check_spin(bad, 0.005)
    for period in (0.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="period"):
            check_spin(0.0, period)


def test_invalid_periods_are_refused():
    with pytest.raises(ValueError, match="period"):
        WallClock(0.0)
    with pytest.raises(ValueError, match="period"):
        LockstepClock(-1.0)


def test_lockstep_clock_matches_index_times_period():
    dt = 1.0 / 200.0
    clk = LockstepClock(dt)
    ticks = [clk.wait() for _ in range(20001)]
    assert all(k.t == k.index * dt for k in ticks)  # bit-identical to t = k·dt of the in-process loop
    assert [k.index for k in ticks[:3]] == [0, 1, 2] and ticks[-1].lateness == 0.0
    assert clk.now() == ticks[-1].t
    off = LockstepClock(0.01, t0=5.0)
    assert [off.wait().t for _ in range(3)] == [5.0, 5.01, 5.02]


def test_percentiles_against_closed_forms():
    assert p50(np.arange(1, 102)) == 51.0
    assert p99(np.arange(0, 101)) == 99.0
    assert percentile([2.0, 4.0], 25.0) == 2.5
    assert np.isnan(p99([]))


def test_loop_stats_periods_lateness_and_compute(rng):
    period = 0.005
    stats = LoopStats(period, capacity=1000)
    late = rng.uniform(0, 1e-4, 500)
    comp = rng.uniform(1e-4, 1e-3, 500)
    for k in range(500):
        sample = stats.record(Tick(k, k * period, period, late[k]), comp[k])
    assert sample.ticks == 500 and sample.index == 499
    s = stats.summary()
    starts = np.arange(500) * period + late
    assert s.period_p50 == pytest.approx(np.percentile(np.diff(starts), 50), abs=1e-15)
    assert s.period_mean == pytest.approx((starts[-1] - starts[0]) / 499, abs=1e-15)
    assert s.lateness_p99 == pytest.approx(np.percentile(late, 99), abs=0)
    assert s.compute_max == comp.max() and s.compute_p50 == np.percentile(comp, 50)
    assert s.miss_ratio == 0.0 and s.deadlines == 500
    d = s.as_dict()
    assert d["lateness_p99_s"] == s.lateness_p99 and d["ticks"] == 500 and "miss_ratio" in d


def test_loop_stats_window_is_bounded():
    stats = LoopStats(0.001, capacity=64)
    for k in range(1000):
        stats.record(Tick(k, k * 0.001, 0.001, 1e-6 * (k % 7)), 1e-5 * k)
    s = stats.summary()
    assert s.window == 64 and s.ticks == 1000
    assert s.compute_max == pytest.approx(1e-5 * 999)  # the max covers the whole run


def test_real_wall_clock_keeps_its_grid():
    """A short real run at 200 Hz: ticks on the absolute grid, never early, close to their deadlines."""
    clk = WallClock(0.005)
    seen = []
    for _ in range(60):
        tick = clk.wait()
        seen.append((tick, time.monotonic_ns()))
    for tick, woke in seen:
        assert tick.t == clk.deadline_ns(tick.index) / 1e9
        assert woke >= clk.deadline_ns(tick.index)  # never early
    idx = [tick.index for tick, _ in seen]
    assert idx[0] == 0 and all(b > a for a, b in zip(idx, idx[1:]))
    last = seen[-1][0]
    assert idx[-1] - 59 == last.skipped + sum(t.skipped for t, _ in seen[:-1])  # gaps are all counted
    lateness = np.array([t.lateness for t, _ in seen])
    assert np.median(lateness) < 2e-3


def test_two_clocks_on_one_epoch_tick_in_phase_from_zero():
    ft = FakeTime(start_ns=3_000_000_000)
    epoch = ft.ns + 250_000_000  # the launcher's t = 0, a quarter second ahead
    a = fake_clock(ft, epoch_ns=epoch)
    b = WallClock(T_NS / 1e9, epoch_ns=epoch, now_ns=ft.now_ns, sleep=ft.sleep)
    a.start(at_ns=epoch)
    b.start(at_ns=epoch)
    first = a.wait()
    assert ft.ns == epoch and first.t == 0.0 and first.index == 0
    assert b.wait().t == 0.0  # the second process wakes for the same deadline
    ft.work(1_000_000)
    assert a.wait().t == b.wait().t == T_NS / 1e9
