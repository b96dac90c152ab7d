"""The simulator's fault API: faults as data, applied where they act, nothing else changed."""

import math
import os
from types import SimpleNamespace

import numpy as np
import pytest

from firmware_sim.faults import KINDS, Fault, FaultSchedule, faults_from_tables, parse_fault
from rov_hil.errors import ConfigError


def test_there_are_at_least_twenty_kinds_each_with_its_reaction():
    assert len(KINDS) >= 20
    for k in KINDS.values():
        assert k.reaction and k.effect and k.acts_on in ("thrusters", "arm", "imu", "depth", "transport", "vehicle",
                                                         "can", "operator", "node", "computer")


@pytest.mark.parametrize("text,fault", [
    ("thruster_dead:3@8", Fault("thruster_dead", 8.0, target=3)),
    ("imu_bias@8+5*0.02", Fault("imu_bias", 8.0, 5.0, 0.02)),
    ("arm_glitch:2@1.5*0.3", Fault("arm_glitch", 1.5, magnitude=0.3, target=2)),
    ("zenoh_loss@0+10*0.5", Fault("zenoh_loss", 0.0, 10.0, 0.5)),
    ("can_frame_loss@8+4*0.05", Fault("can_frame_loss", 8.0, 4.0, 0.05)),
    ("can_bus_off@8+2", Fault("can_bus_off", 8.0, 2.0)),
    ("cpu_overload@8+4*0.5", Fault("cpu_overload", 8.0, 4.0, 0.5)),
])
def test_the_command_line_form_parses_and_prints_back(text, fault):
    assert parse_fault(text) == fault
    assert parse_fault(fault.label()).label() == fault.label()


@pytest.mark.parametrize("text,message", [
    ("thruster_gone@1", "not one of"), ("imu_bias", "write KIND"), ("imu_bias@x", "not a number"),
    ("imu_bias@-1", "onset"), ("imu_bias@1+0", "duration"), ("imu_bias@1*nan", "finite"),
    ("thruster_dead:8@1", "target 8 outside 0..7"), ("zenoh_loss@1*1.5", "probability"),
    ("thruster_weak:1@1*2", "fraction"), ("depth_bias:1@1", "target 1 outside 0..0"),
    ("can_frame_loss@1*1.2", "probability"), ("can_bus_off:3@1", "target 3 outside 0..0"),
    ("cpu_overload@1*0", "per CPU"), ("cpu_overload@1*50", "at most 4"),
])
def test_a_bad_fault_is_a_config_error(text, message):
    with pytest.raises(ConfigError, match=message):
        parse_fault(text)


def test_fault_tables_are_checked_like_every_config():
    f = faults_from_tables([{"kind": "arm_freeze", "onset_s": 2, "duration_s": 1}], "x.toml")
    assert f == (Fault("arm_freeze", 2.0, 1.0),)
    with pytest.raises(ConfigError, match="did you mean 'onset_s'"):
        faults_from_tables([{"kind": "arm_freeze", "onset_s": 2, "onsett_s": 3}], "x.toml")
    with pytest.raises(ConfigError, match="array of tables"):
        faults_from_tables({"kind": "arm_freeze"}, "x.toml")


def test_thruster_faults_scale_or_hold_the_thrust():
    s = FaultSchedule((Fault("thruster_dead", 1.0, target=0), Fault("thruster_weak", 1.0, 1.0, 0.5, 1),
                       Fault("thruster_reversed", 1.0, target=2), Fault("thruster_stuck", 1.0, target=3)))
    out, k = s.thruster_outputs(0.5, np.full(8, 0.4))
    assert np.all(out == 0.4) and np.all(k == 1.0)  # before the onset
    out, k = s.thruster_outputs(1.0, np.full(8, 0.3))
    assert k.tolist() == [0.0, 0.5, -1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
    out, k = s.thruster_outputs(1.5, np.full(8, -0.6))
    assert out[3] == 0.3 and np.all(np.delete(out, 3) == -0.6)  # stuck at its output of the onset
    assert s.thruster_outputs(2.5, np.full(8, 0.1))[1][1] == 1.0  # weak for 1 s only
    assert s.reported_failed(1.2) == 0b1 and s.reported_failed(0.9) == 0


def test_sensor_faults_change_only_their_sensor_and_their_window():
    s = FaultSchedule((Fault("imu_dropout", 1.0, 1.0), Fault("depth_bias", 1.0, 1.0, 0.1),
                       Fault("arm_freeze", 1.0, 1.0), Fault("arm_glitch", 3.0, magnitude=0.3, target=4)))
    q = np.arange(6.0)
    assert s.sensor_sample("imu", 0.99, np.ones(3)) is not None
    assert s.sensor_sample("imu", 1.0, np.ones(3)) is None
    assert s.sensor_sample("imu", 2.0, np.ones(3)) is not None  # the window is [onset, onset + duration)
    assert s.sensor_sample("depth", 1.5, np.array([2.0]))[0] == pytest.approx(2.1)
    assert s.sensor_sample("depth", 2.5, np.array([2.0]))[0] == 2.0
    assert np.all(s.sensor_sample("arm", 0.9, q) == q)
    frozen = s.sensor_sample("arm", 1.1, q + 1.0)
    assert np.all(frozen == q)  # the last value before the onset
    assert np.all(s.sensor_sample("arm", 2.5, q + 2.0) == q + 2.0)  # thawed
    g = s.sensor_sample("arm", 3.2, q)
    assert g[4] == pytest.approx(4.3) and np.all(np.delete(g, 4) == np.delete(q, 4))
    assert np.all(s.sensor_sample("arm", 3.3, q) == q)  # a glitch is one sample
    assert s.applied == {"imu_dropout": 1, "depth_bias": 1, "arm_freeze": 1, "arm_glitch": 1}


def test_a_noise_burst_is_seeded_and_bounded_in_time():
    a = FaultSchedule((Fault("imu_noise", 1.0, 1.0, 0.05),), seed=3)
    b = FaultSchedule((Fault("imu_noise", 1.0, 1.0, 0.05),), seed=3)
    xs = np.array([a.sensor_sample("imu", 1.0 + i * 0.0025, np.zeros(6)) for i in range(400)])
    ys = np.array([b.sensor_sample("imu", 1.0 + i * 0.0025, np.zeros(6)) for i in range(400)])
    assert np.array_equal(xs, ys)
    assert 0.04 < xs[:, :3].std() < 0.06 and np.all(xs[:, 3:] == 0.0)  # on the gyro only
    assert np.all(a.sensor_sample("imu", 2.0, np.zeros(6)) == 0.0)


def _sample(seq, t):
    return SimpleNamespace(seq=seq, t_sample=t, t_publish=t + 0.001)


def test_transport_loses_and_delays_samples():
    lossy = FaultSchedule((Fault("zenoh_loss", 0.0, 10.0, 0.3),), seed=1)
    got = [p for i in range(2000) for p in lossy.transport(i * 0.005, [_sample(i, i * 0.005)])]
    assert 0.25 < 1 - len(got) / 2000 < 0.35 and lossy.applied["zenoh_loss"] == 2000 - len(got)
    assert [p.seq for p in got] == sorted(p.seq for p in got)  # what arrives stays in order
    slow = FaultSchedule((Fault("zenoh_delay", 1.0, 1.0, 0.05),))
    assert [p.seq for p in slow.transport(0.5, [_sample(1, 0.5)])] == [1]
    assert slow.transport(1.0, [_sample(2, 1.0)]) == []
    assert [p.seq for p in slow.transport(1.05, [_sample(3, 1.05)])] == []
    assert [p.seq for p in slow.transport(1.052, [])] == [2]  # its t_publish + 50 ms
    assert [p.seq for p in slow.transport(2.5, [_sample(4, 2.5)])] == [3, 4]


def test_no_fault_changes_nothing():
    s = FaultSchedule()
    u = np.full(8, 0.2)
    out, k = s.thruster_outputs(1.0, u)
    assert out is u and np.all(k == 1.0)
    v = np.ones(3)
    assert s.sensor_sample("imu", 1.0, v) is v
    samples = [_sample(1, 1.0)]
    assert s.transport(1.0, samples) is samples
    assert not s.on("imu") and not s


def test_a_permanent_fault_lasts_to_the_end():
    f = parse_fault("thruster_dead:1@5")
    assert math.isinf(f.duration_s) and f.active(1e9) and not f.active(4.99)
    assert f.as_table() == {"kind": "thruster_dead", "onset_s": 5.0, "target": 1}


def test_a_leak_fault_wets_the_detector_of_the_simulated_vehicle(vehicle):
    from firmware_sim.inprocess import create
    from rov_hil.contract.messages import ThrusterCommand

    sim = create(vehicle, faults=(parse_fault("leak:2@0.5"),))
    sim.activate()
    wet = []
    for k in range(200):
        t = k * 0.005
        sim.write(t, 0.005, ThrusterCommand(t_sample=t))
        wet += [(p.t_sample, p.wet_mask) for p in sim.read(t + 0.005, 0.005).leak]
    assert wet and all(m == (0b100 if ts >= 0.5 else 0) for ts, m in wet)
    assert any(ts >= 0.5 for ts, _ in wet) and any(ts < 0.5 for ts, _ in wet)


def test_a_device_fault_needs_its_bus():
    from firmware_sim.faults import check_faults_for

    f = parse_fault("esc_silent:2@3")
    assert check_faults_for((f,), "can") == (f,)
    for bus in (None, "", "mavlink"):
        with pytest.raises(ConfigError, match="needs the simulated CAN bus"):
            check_faults_for((f,), bus)
    assert check_faults_for(({"kind": "imu_bias", "onset_s": 1.0},), None) == (Fault("imu_bias", 1.0),)


@pytest.mark.parametrize("text,fault,label", [
    ("gcs_loss@8+7", Fault("gcs_loss", 8.0, 7.0), "gcs_loss@8+7*0"),
    ("pilot_input_loss@2", Fault("pilot_input_loss", 2.0), "pilot_input_loss@2*0"),
    ("node_kill:driver@8", Fault("node_kill", 8.0, target=0), "node_kill:driver@8*0"),
    ("node_kill:1@3", Fault("node_kill", 3.0, target=1), "node_kill:link@3*0"),
])
def test_the_operator_and_node_kinds_parse_and_print_back(text, fault, label):
    assert parse_fault(text) == fault and fault.label() == label
    assert parse_fault(label).label() == label
    assert faults_from_tables([fault.as_table()], "x.toml") == (fault,)
    assert KINDS[fault.kind].acts_on in ("operator", "node")


@pytest.mark.parametrize("text,message", [
    ("node_kill:control@8", "target 'control' is not one of driver, link"),
    ("node_kill:2@8", "target 2 outside 0..1"), ("gcs_loss:driver@1", "not one of its numbered targets"),
    ("gremlin:driver@1", "not one of"),
])
def test_a_bad_node_or_operator_fault_is_a_config_error(text, message):
    with pytest.raises(ConfigError, match=message):
        parse_fault(text)


def test_a_lost_gcs_cuts_heartbeats_and_sticks_a_lost_pilot_only_the_sticks():
    s = FaultSchedule((Fault("gcs_loss", 1.0, 1.0), Fault("pilot_input_loss", 3.0, 1.0)))
    assert s.on("operator") and not s.on("vehicle")
    assert [s.operator_silent(t) for t in (0.99, 1.0, 1.99, 2.0, 3.5, 4.0)] == [
        (False, False), (True, True), (True, True), (False, False), (False, True), (False, False)]


def test_a_node_kill_needs_real_time_and_its_node():
    from firmware_sim.faults import check_node_kill

    drv, link = parse_fault("node_kill:driver@8"), parse_fault("node_kill:link@8")
    check_node_kill(drv, realtime=True, bus="can", one_process=False, gcs=False)
    check_node_kill(link, realtime=True, bus=None, one_process=False, gcs=True)
    for f, kw, message in ((drv, {"realtime": False, "bus": "can"}, "needs --realtime"),
                           (drv, {"realtime": True, "bus": None}, "only with --bus"),
                           (drv, {"realtime": True, "bus": "can", "one_process": True}, "only with --bus"),
                           (link, {"realtime": True, "bus": None}, "only with --gcs")):
        with pytest.raises(ConfigError, match=message):
            check_node_kill(f, **{"one_process": False, "gcs": False, **kw})
def test_the_new_kinds_default_to_their_documented_magnitudes():
    assert parse_fault("can_frame_loss@1").size == 0.2
    assert parse_fault("cpu_overload@1").size == 1.0
    assert KINDS["can_bus_off"].acts_on == KINDS["can_frame_loss"].acts_on == "can"


def test_a_bus_fault_needs_the_can_bus_and_a_load_needs_wall_clocks():
    from firmware_sim.faults import check_faults_for

    off, load = parse_fault("can_bus_off@3+1"), parse_fault("cpu_overload@3+1")
    assert check_faults_for((off,), "can") == (off,)
    with pytest.raises(ConfigError, match="needs the simulated CAN bus"):
        check_faults_for((off,), "mavlink")
    with pytest.raises(ConfigError, match="needs rov-hil sil --realtime"):
        check_faults_for((load,), None, realtime=False)
    assert check_faults_for((load,), None, realtime=True) == (load,)
    assert check_faults_for((load,), None) == (load,)  # the simulator's own check: not its to apply


def test_can_frame_loss_loses_its_fraction_seeded_in_its_window_only():
    def losses(seed):
        s = FaultSchedule((Fault("can_frame_loss", 1.0, 1.0, 0.2),), seed=seed)
        before, after = s.can_frames_lost(0.999, 10, True), s.can_frames_lost(2.0, 10, False)
        lost = np.concatenate([s.can_frames_lost(1.0 + i * 0.005, 20, i % 2 == 0) for i in range(200)])  # 4000
        return before, after, lost, s.applied

    before, after, lost, applied = losses(7)
    assert before is None and after is None
    assert lost.size == 4000 and 0.18 <= lost.mean() <= 0.22, lost.mean()
    assert applied == {"can_frame_loss": int(lost.sum())}
    assert np.array_equal(lost, losses(7)[2]) and not np.array_equal(lost, losses(8)[2])


def test_can_frame_losses_of_one_direction_do_not_depend_on_the_other_or_on_how_frames_split():
    """The host's frames reach the simulator in reads a wall clock splits; lockstep fixes the order
    of each direction's frames, not how the two interleave: each direction has its own stream."""
    def losses(to_host, split, other_between):
        s = FaultSchedule((Fault("can_frame_loss", 1.0, 1.0, 0.3),), seed=3)
        out = []
        for n in split:
            out.append(s.can_frames_lost(1.5, n, to_host))
            if other_between:
                s.can_frames_lost(1.5, 7, not to_host)  # the other direction's frames between two reads
        return np.concatenate(out)

    for to_host in (False, True):
        whole = losses(to_host, [12], False)
        assert np.array_equal(whole, losses(to_host, [3, 1, 8], True))
        assert np.array_equal(whole, losses(to_host, [5, 7], False))
    assert not np.array_equal(losses(False, [12], False), losses(True, [12], False))  # two streams, not one


def test_a_device_fault_alone_leaves_the_bus_alone():
    s = FaultSchedule((Fault("esc_silent", 1.0, target=3), Fault("can_bus_off", 1.0, 1.0)))
    assert s.silent_escs(1.5) == {3: True}  # the bus-off is no ESC's silence
    assert not FaultSchedule((Fault("esc_silent", 1.0, target=3),)).on_bus() and s.on_bus()


class _Adapter:
    """A host adapter that hands the devices the given frames and keeps what they send."""

    channel = "test"

    def __init__(self):
        self.inbox, self.sent = [], []

    def receive(self):
        out, self.inbox = self.inbox, []
        return out

    def send(self, frames):
        self.sent += list(frames)

    def close(self):
        pass


def test_bus_off_drops_every_frame_in_its_window_and_none_outside():
    """Both directions: the ESCs get no command (they stop at their command timeout) and the host
    no status or sensor frame; the time master's sync (the simulator's clock) always passes, and a
    command the bus ate still counts as sent, so a lockstep simulator never waits for it."""
    from drivers.can.codec import RawCommand
    from firmware_sim.bus.can_vehicle import SimulatedCanVehicle
    from firmware_sim.devices.dronecan_node import make_codec
    from firmware_sim.bus.slcan_adapter import HostFrame

    schedule = FaultSchedule((Fault("can_bus_off", 1.0, 1.0),))
    adapter = _Adapter()
    dev = SimulatedCanVehicle(adapter, esc_command_timeout_s=0.2)
    dev.frames_lost = schedule.can_frames_lost
    host = make_codec("fast")
    per_window = {"before": [0, 0, 0], "off": [0, 0, 0], "after": [0, 0, 0]}  # sent, answered, sync frames
    outputs = {}
    frames_per_command = 0
    for k in range(600):  # 3 s at 200 Hz
        t = k * 0.005
        window = "before" if t < 1.0 else "off" if t < 2.0 else "after"
        adapter.inbox = [HostFrame(i, d) for i, d in host.frames(RawCommand(cmd=(4000,) * 8), k & 31, 10, 16)]
        frames_per_command = len(adapter.inbox)
        n_before = len(adapter.sent)
        answered = dev.step(t)
        dev.publish_time_sync(t)
        got = adapter.sent[n_before:]
        sync = [f for f in got if f[0] & 0x7F == 125]
        per_window[window][0] += len(got) - len(sync)
        per_window[window][1] += answered
        per_window[window][2] += len(sync)
        outputs[round(t, 3)] = dev.outputs(t)[0]
    assert per_window["off"][0] == 0 and per_window["before"][0] > 0 and per_window["after"][0] > 0
    assert [w[1] for w in per_window.values()] == [200, 200, 200]  # every command answers its tick
    assert [w[2] for w in per_window.values()] == [200, 200, 200]  # the clock is never lost
    assert dev.commands_received == 400 and dev.commands_lost == 200
    assert outputs[1.15] > 0.4 and outputs[1.25] == 0.0 and outputs[1.995] == 0.0  # the ESC timeout, 0.2 s
    assert outputs[2.0] > 0.4  # the first command after the bus returned
    assert frames_per_command > 1 and dev.drops["bus_fault.from_host"] == 200 * frames_per_command
    assert schedule.applied["can_bus_off"] == dev.drops["bus_fault.from_host"] + dev.drops["bus_fault.to_host"]


def test_a_cpu_overload_starts_bounded_workers_that_end_by_themselves():
    import time

    from rov_hil_app.jobs.cpu_load import CpuLoad, worker_count

    assert worker_count(1.0, 2) == 2 and worker_count(0.5, 2) == 1 and worker_count(0.1, 2) == 1
    load = CpuLoad()
    epoch = time.monotonic_ns()
    try:
        load.start((Fault("cpu_overload", 0.2, 0.3, 0.5), Fault("imu_bias", 0.0)), epoch, duration_s=10.0)
        assert len(load.pids) == worker_count(0.5, len(os.sched_getaffinity(0)))
        deadline = time.monotonic() + 10.0
        while any(p.poll() is None for p in load.procs) and time.monotonic() < deadline:
            time.sleep(0.05)
        ended = time.monotonic_ns()
        assert [p.returncode for p in load.procs] == [0] * len(load.procs)  # each exited by itself
        assert ended - epoch >= 0.5e9  # not before the end of its window
    finally:
        load.reap()
    assert load.report()["windows"] == [[0.2, 0.5, len(load.procs)]]


def test_a_load_without_wall_clocks_is_one_line_and_exit_2(tmp_path, capsys):
    from rov_hil_app.cli import main

    for fault, out in (("cpu_overload@1+1", "a"), ("can_bus_off@1+1", "c")):
        assert main(["sil", "--scenario", "station-keeping", "--fault", fault, "--out", str(tmp_path / out)]) == 2
    err = capsys.readouterr().err
    assert "needs rov-hil sil --realtime" in err and "needs the simulated CAN bus" in err
    assert not any((tmp_path / d).exists() for d in "ac")  # refused before anything started


def test_one_check_holds_both_rules_of_where_a_fault_can_act():
    """``rov-hil sim`` (no loop test, no wall clocks) refuses the operator's, a node's and the
    computer's faults; a real-time loop test on the CAN bus takes all of them and the bus's."""
    from firmware_sim.faults import check_faults_for

    every = tuple(parse_fault(s) for s in ("gcs_loss@8+7", "node_kill:driver@8", "cpu_overload@8+4",
                                           "can_bus_off@8+4", "imu_bias@8"))
    assert check_faults_for(every, "can", loop_test=True, realtime=True) == every
    for text, message in (("gcs_loss@8+7", "acts on the loop test's operator"),
                          ("node_kill:driver@8", "acts on the loop test's node"),
                          ("cpu_overload@8+4", "needs rov-hil sil --realtime")):
        with pytest.raises(ConfigError, match=message):
            check_faults_for((parse_fault(text),), "can", loop_test=False, realtime=False)
    with pytest.raises(ConfigError, match="needs rov-hil sil --realtime"):  # a lockstep loop test
        check_faults_for((parse_fault("cpu_overload@8+4"),), "can", loop_test=True, realtime=False)
