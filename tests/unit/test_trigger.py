"""Sample-triggered ticks: the due-sample window, the wait and its bound, lateness from the release."""

import threading
import time

import pytest

from rov_hil.contract.messages import ImuSample
from rov_hil.estimation.specs import ImuSpec, SensorSpecs
from rov_hil.runtime.clock import Tick, WallClock
from rov_hil.runtime.loop_stats import LoopStats
from rov_hil.runtime.mailbox import Channel, Mailbox
from rov_hil.runtime.trigger import TriggeredClock, TriggerSettings, trigger_window

T_NS = 5_000_000  # 200 Hz
T = T_NS / 1e9


class FakeTime:
    def __init__(self, start_ns=3_000_000_000):
        self.ns = start_ns

    def now_ns(self):
        return self.ns

    def sleep(self, seconds):
        self.ns += int(round(seconds * 1e9))


class ScriptedMailbox:
    """``wait_due`` that moves the fake time: the sample arrives ``arrive_after_ns`` after the
    deadline (None = never), and the waiting thread runs ``wake_ns`` after that."""

    def __init__(self, ft, arrive_after_ns, wake_ns=0):
        self.ft = ft
        self.arrive_after_ns = arrive_after_ns
        self.wake_ns = wake_ns
        self.calls = []

    def wait_due(self, name, t_min, until_ns):
        self.calls.append((name, t_min, until_ns))
        deadline = until_ns - 1_500_000
        if self.arrive_after_ns is None:
            self.ft.ns = max(self.ft.ns, until_ns) + self.wake_ns
            return None
        arrival = deadline + self.arrive_after_ns
        self.ft.ns = max(self.ft.ns, arrival) + self.wake_ns
        return arrival


def triggered(ft, mailbox, window=0.0035, timeout=0.0015):
    base = WallClock(T, now_ns=ft.now_ns, sleep=ft.sleep)
    return TriggeredClock(base, mailbox, TriggerSettings("imu", window, timeout))


def imu(seq, t):
    return ImuSample(seq=seq, t_sample=t, t_publish=t).encode()


def test_window_is_latency_plus_sample_period():
    specs = SensorSpecs(imu=ImuSpec(rate_hz=400.0, latency_s=0.001))
    assert trigger_window("imu", specs) == pytest.approx(0.0035)
    assert trigger_window("arm", specs) == pytest.approx(specs.arm.latency_s + 1.0 / specs.arm.rate_hz)
    assert trigger_window("truth", loop_period=T) == T
    with pytest.raises(ValueError, match="known are"):
        trigger_window("gps", specs)
    with pytest.raises(ValueError, match="sensors"):
        trigger_window("imu")
    with pytest.raises(ValueError, match="loop period"):
        trigger_window("truth")


@pytest.mark.parametrize("kw, match", [({"channel": "sonar"}, "known are"), ({"window": 0.0}, "window"),
                                       ({"timeout": 0.0}, "timeout"), ({"timeout": float("nan")}, "timeout")])
def test_settings_refuse_bad_values(kw, match):
    args = {"channel": "imu", "window": 0.0035, "timeout": 0.0015, **kw}
    with pytest.raises(ValueError, match=match):
        TriggerSettings(**args)


def test_timeout_must_be_shorter_than_the_period():
    with pytest.raises(ValueError, match="shorter than the period"):
        TriggeredClock(WallClock(T), None, TriggerSettings("imu", 0.0035, T))


def test_tick_released_by_its_sample_keeps_the_deadline_time_and_measures_lateness_from_arrival():
    ft = FakeTime()
    mb = ScriptedMailbox(ft, arrive_after_ns=400_000, wake_ns=20_000)
    clk = triggered(ft, mb)
    clk.start()
    a = clk.wait()
    d0 = clk.deadline_ns(0)
    assert a.index == 0 and a.t == d0 / 1e9  # the sample grid's time, not the release
    assert a.wait == pytest.approx(400e-6, abs=1e-12) and a.lateness == pytest.approx(20e-6, abs=1e-12)
    assert a.start == pytest.approx((d0 + 420_000) / 1e9, abs=1e-12)
    name, t_min, until = mb.calls[0]
    assert name == "imu" and t_min == pytest.approx(a.t - 0.0035 + 1e-6) and until == d0 + 1_500_000
    ft.ns += 500_000  # the tick's work
    b = clk.wait()
    assert b.index == 1 and b.overruns == 0 and b.wait == pytest.approx(400e-6, abs=1e-12)
    assert clk.triggered == 2 and clk.timeouts == 0


def test_sample_already_there_releases_at_the_deadline():
    ft = FakeTime()
    mb = ScriptedMailbox(ft, arrive_after_ns=-1_000_000, wake_ns=5_000)  # came 1 ms before the deadline
    clk = triggered(ft, mb)
    a = clk.wait()
    assert a.wait == 0.0 and a.lateness == pytest.approx(5e-6, abs=1e-12)


def test_missing_sample_ticks_at_the_bound_and_is_counted():
    ft = FakeTime()
    mb = ScriptedMailbox(ft, arrive_after_ns=None, wake_ns=30_000)
    clk = triggered(ft, mb)
    a = clk.wait()
    assert a.wait == pytest.approx(0.0015, abs=1e-12) and a.lateness == pytest.approx(30e-6, abs=1e-12)
    assert clk.timeouts == 1 and clk.triggered == 0
    assert clk.report() == {"channel": "imu", "window_s": 0.0035, "timeout_s": 0.0015, "triggered": 0,
                            "timeouts": 1}


def test_a_thread_woken_after_the_bound_counts_the_delay_as_lateness():
    ft = FakeTime()
    mb = ScriptedMailbox(ft, arrive_after_ns=3_400_000, wake_ns=100_000)  # the thread ran only at +3.5 ms
    a = triggered(ft, mb).wait()
    assert a.wait == pytest.approx(0.0015, abs=1e-12) and a.lateness == pytest.approx(0.002, abs=1e-12)


def test_a_late_tick_is_still_an_overrun_of_the_wall_clock():
    ft = FakeTime()
    clk = triggered(ft, ScriptedMailbox(ft, arrive_after_ns=400_000))
    clk.wait()
    ft.ns += 6_000_000  # the tick ran 1.4 ms past the next deadline; that one's sample came at +0.4 ms
    b = clk.wait()
    assert b.overruns == 1 and b.index == 1 and b.skipped == 0
    assert b.wait == pytest.approx(400e-6, abs=1e-12) and b.lateness == pytest.approx(1e-3, abs=1e-12)


def test_loop_stats_count_the_wait_in_the_start_and_report_it():
    stats = LoopStats(T)
    for k in range(100):
        stats.record(Tick(k, k * T, T, lateness=10e-6, wait=(300 + k) * 1e-6), 1e-4)
    s = stats.summary()
    assert s.period_p50 == pytest.approx(T + 1e-6, abs=1e-12)  # the wait grows by 1 µs per tick
    assert s.wait_max == pytest.approx(399e-6) and s.wait_p50 == pytest.approx(349.5e-6)
    assert s.lateness_p99 == pytest.approx(10e-6)


# --- the mailbox's wait, with real threads --------------------------------------------------
def mailbox():
    return Mailbox([Channel("imu", "rov/v/sensor/imu", ImuSample, depth=8)])


def test_wait_due_returns_when_the_due_sample_arrives_from_another_thread():
    mb = mailbox()
    mb.offer("imu", imu(1, 0.990))  # the previous period's sample: not due for t_min = 0.995
    t0 = time.monotonic_ns()
    timer = threading.Timer(0.02, mb.offer, args=("imu", imu(2, 0.9975)))
    timer.start()
    try:
        arrival = mb.wait_due("imu", 0.995, t0 + 2_000_000_000)
    finally:
        timer.cancel()
    woke = time.monotonic_ns()
    assert arrival is not None and t0 + 15_000_000 <= arrival <= woke
    assert [p.seq for p in mb.take_channel("imu")] == [1, 2]  # waiting took nothing


def test_wait_due_times_out_on_samples_that_are_not_due():
    mb = mailbox()
    timer = threading.Timer(0.005, mb.offer, args=("imu", imu(1, 0.5)))
    timer.start()
    t0 = time.monotonic_ns()
    try:
        assert mb.wait_due("imu", 0.995, t0 + 40_000_000) is None
    finally:
        timer.cancel()
    assert time.monotonic_ns() - t0 >= 40_000_000 and mb.pending("imu") == 1


def test_wait_due_counts_a_sample_taken_before_the_call():
    mb = mailbox()
    mb.offer("imu", imu(1, 1.0))
    mb.take_channel("imu")
    t0 = time.monotonic_ns()
    assert mb.wait_due("imu", 0.999, t0 + 1_000_000_000) is not None
    assert time.monotonic_ns() - t0 < 500_000_000


def test_rejected_samples_do_not_release_the_tick():
    mb = mailbox()
    t0 = time.monotonic_ns()
    mb.offer("imu", b"\x00" * 5)  # malformed
    nan = ImuSample(seq=3, t_sample=1.0, t_publish=1.0, gyro=[float("nan"), 0.0, 0.0]).encode()
    mb.offer("imu", nan)
    assert mb.wait_due("imu", 0.999, t0 + 20_000_000) is None
    assert mb.dropped()["imu"] == {"malformed": 1, "non_finite": 1}
