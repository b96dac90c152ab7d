"""The simulator's fault API: faults as data, applied where they act, nothing else changed."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from firmware_sim.faults import KINDS, Fault, FaultSchedule, faults_from_tables, parse_fault
from rov_hil.errors import ConfigError


def test_there_are_at_least_twenty_kinds_each_with_its_reaction():
    assert len(KINDS) >= 20
    for k in KINDS.values():
        assert k.reaction and k.effect and k.acts_on in ("thrusters", "arm", "imu", "depth", "transport", "vehicle", "can",
                                                              "operator", "node")


@pytest.mark.parametrize("text,fault", [
    ("thruster_dead:3@8", Fault("thruster_dead", 8.0, target=3)),
    ("imu_bias@8+5*0.02", Fault("imu_bias", 8.0, 5.0, 0.02)),
    ("arm_glitch:2@1.5*0.3", Fault("arm_glitch", 1.5, magnitude=0.3, target=2)),
    ("zenoh_loss@0+10*0.5", Fault("zenoh_loss", 0.0, 10.0, 0.5)),
])
def test_the_command_line_form_parses_and_prints_back(text, fault):
    assert parse_fault(text) == fault
    assert parse_fault(fault.label()).label() == fault.label()


@pytest.mark.parametrize("text,message", [
    ("thruster_gone@1", "not one of"), ("imu_bias", "write KIND"), ("imu_bias@x", "not a number"),
    ("imu_bias@-1", "onset"), ("imu_bias@1+0", "duration"), ("imu_bias@1*nan", "finite"),
    ("thruster_dead:8@1", "target 8 outside 0..7"), ("zenoh_loss@1*1.5", "probability"),
    ("thruster_weak:1@1*2", "fraction"), ("depth_bias:1@1", "target 1 outside 0..0"),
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
