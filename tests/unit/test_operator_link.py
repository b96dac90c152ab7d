"""MAVLink operator link against real clients over loopback UDP (drivers.mavlink.operator_link).

A plain pymavlink client plays the ground station in most tests; MAVProxy itself drives the link in
the tests at the end. No control loop is needed: the mode machine of rov_hil.supervisor stands
in for the control core, fed with a fixed healthy estimate.
"""

from __future__ import annotations

import hashlib
import math
import os
import select
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drivers.mavlink.operator_link import LinkSettings, OperatorLink, key_from_passphrase, load_link_settings
from drivers.mavlink.operator_policy import ParameterPolicy, RefusalLimiter
from mavlink_gcs import Gcs as GroundStation
from rov_hil.contract.messages import ControlStatus, Estimate, OperatorRequest, ThrusterCommand
from rov_hil.contract.parameters import ParameterTable
from rov_hil.control.parameters import TunableParameter
from rov_hil.supervisor import Action, Failsafe, Mode, ModeMachine, ModeSettings, TickInputs, mode_parameters
from rov_hil.errors import ConfigError

KEY = key_from_passphrase("correct horse battery staple")
HOST = "127.0.0.1"


class Gcs:
    """A minimal ground station: a UDP socket and a pymavlink MAVLink 2 codec (optionally signing)."""

    def __init__(self, link_addr, sysid=255, compid=190, key=None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((HOST, 0))
        self.sock.setblocking(False)
        self.addr = tuple(link_addr)
        self.tx = mavlink.MAVLink(self, srcSystem=sysid, srcComponent=compid)
        self.rx = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.rx.robust_parsing = True
        self.sent: list[bytes] = []
        if key is not None:
            for m in (self.tx, self.rx):
                m.signing.secret_key = key
                m.signing.sign_outgoing = True
                m.signing.link_id = 1
                m.signing.timestamp = int((time.time() - 1420070400) * 1e5)

    def write(self, buf):
        self.sent.append(bytes(buf))
        self.sock.sendto(bytes(buf), self.addr)

    def raw(self, data: bytes):
        self.sock.sendto(data, self.addr)

    def receive(self, timeout=0.3, until=None):
        """Messages that arrive within ``timeout`` s (stops early once ``until(msgs)`` is true)."""
        out, deadline = [], time.monotonic() + timeout
        while time.monotonic() < deadline:
            r, _, _ = select.select([self.sock], [], [], max(deadline - time.monotonic(), 0.0))
            if not r:
                break
            data = self.sock.recv(65535)
            out += [m for m in (self.rx.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
            if until is not None and until(out):
                break
        return out

    def close(self):
        self.sock.close()


def of(msgs, kind):
    return [m for m in msgs if m.get_type() == kind]


def settle():
    time.sleep(0.03)  # loopback delivery


@pytest.fixture
def machine():
    return ModeMachine(ModeSettings(stick_deadband=0.0))


@pytest.fixture
def link(machine):
    with OperatorLink(LinkSettings(url=f"udpin:{HOST}:0"), parameters=mode_parameters(machine)) as lk:
        yield lk


@pytest.fixture
def gcs(link):
    g = Gcs(link.local_address)
    yield g
    g.close()


def cycle(link, machine, t, health=0, eta=None, send=True):
    """One control tick: poll → mode logic → acknowledge → telemetry. Returns (poll, decision)."""
    res = link.poll(t)
    d = machine.update(TickInputs(t=t, eta=np.zeros(6) if eta is None else eta, estimate_health=health,
                                  operator_inputs=res.inputs, requests=res.requests, setpoint=res.setpoint,
                                  gcs_heartbeat_t=res.gcs_heartbeat_t))
    link.acknowledge(t, d.request_results)
    if send:
        link.send_telemetry(t, Estimate(health=health), ControlStatus(mode=int(d.mode), armed=int(d.armed),
                                                                      failsafe=d.failsafe_bits),
                            ThrusterCommand(armed=int(d.armed)), d.events)
    return res, d


def hello(gcs, link, machine, t=0.0):
    gcs.tx.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    settle()
    return cycle(link, machine, t)


def arm_cmd(gcs, value=1, target=1):
    gcs.tx.command_long_send(target, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, value, 0, 0, 0, 0, 0, 0)


def statustexts(msgs):
    """STATUSTEXT lines with MAVLink 2 chunks (same nonzero id) joined."""
    out, chunks = [], {}
    for m in of(msgs, "STATUSTEXT"):
        if m.id == 0:
            out.append(m.text)
        else:
            chunks.setdefault(m.id, []).append(m.text)
    return out + ["".join(c) for c in chunks.values()]


def acks(msgs, command):
    return [m.result for m in of(msgs, "COMMAND_ACK") if m.command == command]


def test_a_chunked_statustext_ends_with_a_chunk_a_receiver_sees_end(link, gcs, machine):
    """A chunk without a NUL says more follows: a text of exactly two chunks gets an empty third."""
    hello(gcs, link, machine)
    gcs.receive(0.1)
    text = "".join(chr(ord("a") + k % 26) for k in range(100))
    link.send_statustext(text)
    link.send_telemetry(0.05)
    chunks = of(gcs.receive(0.2, until=lambda m: len(of(m, "STATUSTEXT")) >= 3), "STATUSTEXT")
    assert [c.chunk_seq for c in chunks] == [0, 1, 2] and len({c.id for c in chunks}) == 1 and chunks[0].id != 0
    assert [len(c.text) for c in chunks] == [50, 50, 0] and "".join(c.text for c in chunks) == text


def test_events_during_a_failsafe_are_warnings_else_notices(link, gcs, machine):
    hello(gcs, link, machine)
    gcs.receive(0.1)
    link.send_telemetry(0.05, status=ControlStatus(), events=["mode MANUAL -> STABILIZE (request)"])
    link.send_telemetry(0.1, status=ControlStatus(armed=1, failsafe=1), events=["failsafe gcs: surface"])
    link.send_telemetry(0.15, status=ControlStatus(armed=1), command=ThrusterCommand(armed=0),
                        events=["failsafe thruster: disarm"])
    texts = of(gcs.receive(0.2, until=lambda m: len(of(m, "STATUSTEXT")) >= 3), "STATUSTEXT")
    assert [(m.text, m.severity) for m in texts] == [
        ("mode MANUAL -> STABILIZE (request)", mavlink.MAV_SEVERITY_NOTICE),
        ("failsafe gcs: surface", mavlink.MAV_SEVERITY_WARNING),
        ("failsafe thruster: disarm", mavlink.MAV_SEVERITY_WARNING)]


# --- heartbeat, inputs, requests ------------------------------------------------------------
def test_heartbeat_looks_like_ardusub(link, gcs, machine):
    hello(gcs, link, machine)
    hb = of(gcs.receive(), "HEARTBEAT")
    assert hb and hb[0].type == mavlink.MAV_TYPE_SUBMARINE and hb[0].autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb[0].base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb[0].base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED and hb[0].custom_mode == 19
    link.send_telemetry(2.0, status=ControlStatus(mode=16, armed=1))
    hb = of(gcs.receive(), "HEARTBEAT")
    assert hb[0].base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED and hb[0].custom_mode == 16
    assert hb[0].system_status == mavlink.MAV_STATE_ACTIVE


def test_manual_control_maps_to_contract_axes(link, gcs):
    gcs.tx.manual_control_send(1, 500, -1000, 1000, 250, 0b101)  # z 1000 = full up
    gcs.tx.manual_control_send(1, 0, 0, 0, 0, 0)  # z 0 = full down
    gcs.tx.manual_control_send(1, 32767, 0, 500, 32767, 0)  # INT16_MAX = axis unused
    gcs.tx.manual_control_send(7, 1000, 0, 500, 0, 0)  # for another vehicle
    settle()
    res = link.poll(1.0)
    assert [i.source for i in res.inputs] == [255, 255, 255]
    np.testing.assert_allclose(res.inputs[0].axes, [0.5, -1.0, -1.0, 0.25])
    assert res.inputs[0].buttons == 0b101 and res.inputs[0].t_sample == 1.0
    np.testing.assert_allclose(res.inputs[1].axes, [0.0, 0.0, 1.0, 0.0])
    np.testing.assert_allclose(res.inputs[2].axes, [0.0, 0.0, 0.0, 0.0])
    assert link.drops["not_for_us"] == 1


def test_rc_override_uses_ardusub_channel_map(link, gcs):
    # channels 1 pitch, 2 roll, 3 throttle, 4 yaw, 5 forward, 6 lateral
    gcs.tx.rc_channels_override_send(1, 1, 1900, 1100, 1900, 1600, 1700, 1300, 0, 0)
    gcs.tx.rc_channels_override_send(1, 1, 65535, 65535, 65535, 65535, 65535, 0, 0, 0)
    settle()
    a, b = link.poll(1.0).inputs
    np.testing.assert_allclose(a.axes, [0.5, -0.5, -1.0, 0.25])  # throttle up is z < 0
    np.testing.assert_allclose(b.axes, [0.5, 0.0, -1.0, 0.25])  # 65535 keeps, 0 releases to neutral


def test_arm_mode_and_disarm_are_acknowledged_after_the_tick(link, gcs, machine):
    hello(gcs, link, machine)
    gcs.receive(0.1)
    arm_cmd(gcs)
    gcs.tx.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                             16, 0, 0, 0, 0, 0)
    settle()
    res, d = cycle(link, machine, 0.1)
    assert [r.kind for r in res.requests] == [OperatorRequest.ARM, OperatorRequest.SET_MODE]
    assert d.armed and d.mode == Mode.POSHOLD
    msgs = gcs.receive(until=lambda m: len(of(m, "COMMAND_ACK")) >= 2)
    assert acks(msgs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == [mavlink.MAV_RESULT_ACCEPTED]
    assert acks(msgs, mavlink.MAV_CMD_DO_SET_MODE) == [mavlink.MAV_RESULT_ACCEPTED]
    gcs.tx.set_mode_send(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 19)  # SET_MODE message, as QGC sends
    arm_cmd(gcs, 0)
    settle()
    _, d = cycle(link, machine, 0.2)
    assert not d.armed and d.mode == Mode.MANUAL and d.control == "off"
    msgs = gcs.receive(until=lambda m: len(of(m, "COMMAND_ACK")) >= 2)
    assert acks(msgs, mavlink.MAVLINK_MSG_ID_SET_MODE) == [mavlink.MAV_RESULT_ACCEPTED]
    assert acks(msgs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == [mavlink.MAV_RESULT_ACCEPTED]


def test_refused_requests_are_denied_with_a_reason(link, gcs, machine):
    hello(gcs, link, machine)
    gcs.receive(0.1)
    arm_cmd(gcs)
    settle()
    _, d = cycle(link, machine, 0.1, health=2)
    assert not d.armed
    msgs = gcs.receive(until=lambda m: of(m, "COMMAND_ACK") and of(m, "STATUSTEXT"))
    assert acks(msgs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == [mavlink.MAV_RESULT_DENIED]
    assert any("estimate unhealthy" in m.text for m in of(msgs, "STATUSTEXT"))
    gcs.tx.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 7, 0, 0, 0, 0, 0)  # no mode 7
    gcs.tx.command_long_send(1, 1, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 0)
    arm_cmd(gcs, 0.5)
    settle()
    res, _ = cycle(link, machine, 0.2)
    assert res.requests == []
    msgs = gcs.receive(until=lambda m: len(of(m, "COMMAND_ACK")) >= 3)
    assert acks(msgs, mavlink.MAV_CMD_DO_SET_MODE) == [mavlink.MAV_RESULT_DENIED]
    assert acks(msgs, mavlink.MAV_CMD_NAV_TAKEOFF) == [mavlink.MAV_RESULT_UNSUPPORTED]
    assert acks(msgs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == [mavlink.MAV_RESULT_DENIED]


def test_request_nobody_answers_is_acked_failed(link, gcs, machine):
    hello(gcs, link, machine)
    arm_cmd(gcs)
    settle()
    assert len(link.poll(1.0).requests) == 1  # the loop never acknowledges
    link.poll(1.5)
    assert not acks(gcs.receive(0.1), mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
    link.poll(2.01)
    assert acks(gcs.receive(), mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == [mavlink.MAV_RESULT_FAILED]


def test_setpoint_local_ned(link, gcs):
    gcs.tx.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0b0000_1100_0000,
                                              3.0, 2.5, 2.0, 0.1, 0.2, 0.3, 0, 0, 0, 1.0, 0.05)
    settle()
    sp = link.poll(1.0).setpoint
    np.testing.assert_allclose(sp.eta, [3.0, 2.5, 2.0, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(sp.eta_dot, [0.1, 0.2, 0.3, 0.0, 0.0, 0.05])
    gcs.tx.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_BODY_NED, 0, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0)
    gcs.tx.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0, math.nan, 1, 1,
                                              0, 0, 0, 0, 0, 0, 0, 0)
    settle()
    assert link.poll(1.1).setpoint is None and link.drops["setpoint_rejected"] == 2


# --- parameters -----------------------------------------------------------------------------
def test_parameter_protocol_list_read_set_and_refuse(machine):
    applied = []
    gain = TunableParameter("ASMC_KPD_X", 40.0, 0.0, 200.0, applied.append)
    table = mode_parameters(machine) + [gain]
    settings = LinkSettings(url=f"udpin:{HOST}:0", param_burst=5, failsafe_parameters_read_only=False)
    with OperatorLink(settings, parameters=table) as link:
        g = Gcs(link.local_address)
        g.tx.param_request_list_send(1, 1)
        settle()
        for k in range(10):  # streamed param_burst at a time
            link.poll(0.01 * k)
        served = len(table) + 2  # and the link's own SYSID_THISMAV, SYSID_MYGCS
        values = of(g.receive(until=lambda m: len(of(m, "PARAM_VALUE")) >= served), "PARAM_VALUE")
        assert sorted(v.param_index for v in values) == list(range(served))
        assert all(v.param_count == served for v in values)
        assert {v.param_id: v.param_value for v in values}["FS_GCS_TIMEOUT"] == 5.0
        g.tx.param_request_read_send(1, 1, b"ASMC_KPD_X", -1)
        g.tx.param_set_send(1, 1, b"ASMC_KPD_X", 55.5, mavlink.MAV_PARAM_TYPE_REAL32)
        g.tx.param_set_send(1, 1, b"ASMC_KPD_X", 1e6, mavlink.MAV_PARAM_TYPE_REAL32)  # out of range
        g.tx.param_set_send(1, 1, b"FS_EKF_ACTION", 5.0, mavlink.MAV_PARAM_TYPE_REAL32)  # poshold cannot cure it
        g.tx.param_set_send(1, 1, b"FS_GCS_TIMEOUT", 2.0, mavlink.MAV_PARAM_TYPE_REAL32)
        settle()
        link.poll(1.0)
        link.send_telemetry(1.0)
        msgs = g.receive(until=lambda m: len(of(m, "PARAM_VALUE")) >= 5 and
                         sum("refused" in t for t in statustexts(m)) >= 2)
        pv = [(m.param_id, m.param_value) for m in of(msgs, "PARAM_VALUE")]
        assert pv == [("ASMC_KPD_X", 40.0), ("ASMC_KPD_X", 55.5), ("ASMC_KPD_X", 55.5),
                      ("FS_EKF_ACTION", 7.0), ("FS_GCS_TIMEOUT", 2.0)]
        assert applied == [55.5] and machine.failsafe.gcs.timeout_s == 2.0
        texts = statustexts(msgs)
        assert any("ASMC_KPD_X" in t and "refused" in t for t in texts)
        assert any("FS_EKF_ACTION" in t and "refused" in t for t in texts)
        assert link.parameters["ASMC_KPD_X"] == 55.5 and link.stats["param_refused"] == 2
        g.close()


def test_codes_are_integer_parameters_with_ardusub_names(machine):
    """Failsafe codes and counts go out as MAV_PARAM_TYPE_INT32 (their value cast, as ArduPilot), the
    rest as REAL32; an integer-typed PARAM_SET is taken, a fraction for a code refused; the link's own
    SYSID_THISMAV and SYSID_MYGCS are read-only. The same types reach a remote table's link."""
    from rov_hil.contract.parameters import ParameterTable

    int32, real32 = mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_REAL32
    settings = LinkSettings(url=f"udpin:{HOST}:0", failsafe_parameters_read_only=False, param_burst=50)
    for remote in (False, True):
        m = ModeMachine(ModeSettings())
        if remote:
            owner = ParameterTable(mode_parameters(m))
            link = OperatorLink(settings, remote_parameters=True).open()
            link.set_parameters(owner.describe())
        else:
            link = OperatorLink(settings, parameters=mode_parameters(m)).open()
        try:
            g = Gcs(link.local_address)
            g.tx.param_request_list_send(1, 1)
            settle()
            link.poll(0.1)
            values = {v.param_id: v for v in of(g.receive(until=lambda x: len(of(x, "PARAM_VALUE")) >= 20),
                                                "PARAM_VALUE")}
            for name in ("FS_GCS_ENABLE", "FS_PILOT_INPUT", "FS_EKF_ACTION", "FS_LEAK_ENABLE", "FS_OVR_STREAK",
                         "SYSID_THISMAV", "SYSID_MYGCS"):
                assert values[name].param_type == int32, name
            for name in ("FS_GCS_TIMEOUT", "FS_PILOT_TIMEOUT", "PILOT_GAIN"):
                assert values[name].param_type == real32, name
            assert (values["SYSID_THISMAV"].param_value, values["SYSID_MYGCS"].param_value) == (1.0, 255.0)
            assert values["FS_GCS_ENABLE"].param_value == float(Action.POSHOLD)
            g.tx.param_set_send(1, 1, b"FS_GCS_ENABLE", 4.0, int32)  # surface
            g.tx.param_set_send(1, 1, b"FS_PILOT_INPUT", 2.5, real32)  # not a code
            g.tx.param_set_send(1, 1, b"SYSID_THISMAV", 7.0, int32)
            settle()
            res = link.poll(0.2)
            if remote:
                assert [p.name for p in res.param_sets] == ["FS_GCS_ENABLE", "FS_PILOT_INPUT"]
                link.parameter_answers(0.2, [owner.set(p, 0.2) for p in res.param_sets])
            link.send_telemetry(0.2)
            msgs = g.receive(until=lambda x: len(of(x, "PARAM_VALUE")) >= 3 and len(
                [t for t in statustexts(x) if "whole number, got 2.5" in t or "read-only" in t]) >= 2)
            pv = sorted((v.param_id, v.param_value, v.param_type) for v in of(msgs, "PARAM_VALUE"))
            # (a remote table's refusal comes back after the link's own, so the order is not compared)
            assert pv == [("FS_GCS_ENABLE", 4.0, int32), ("FS_PILOT_INPUT", float(Action.NEUTRAL), int32),
                          ("SYSID_THISMAV", 1.0, int32)], pv
            assert m.failsafe.gcs.action == Action.SURFACE and m.failsafe.pilot_input.action == Action.NEUTRAL
            texts = statustexts(msgs)
            assert any("FS_PILOT_INPUT" in t and "whole number, got 2.5" in t for t in texts), texts
            assert any("SYSID_THISMAV" in t and "read-only" in t for t in texts), texts
            g.close()
        finally:
            link.close()


def test_remote_parameters_go_to_the_owner_and_come_back_as_its_answers(machine):
    """The link node's table is the control node's: PARAM_SET leaves as ParamSet, PARAM_VALUE follows the answer."""
    from rov_hil.contract.parameters import ParameterTable

    owner = ParameterTable(mode_parameters(machine))  # what the control node holds
    settings = LinkSettings(url=f"udpin:{HOST}:0", ack_timeout_s=0.5, failsafe_parameters_read_only=False)
    link = OperatorLink(settings, remote_parameters=True).open()
    try:
        link.set_parameters(owner.describe())
        g = Gcs(link.local_address)
        g.tx.param_set_send(1, 1, b"FS_GCS_TIMEOUT", 2.0, mavlink.MAV_PARAM_TYPE_REAL32)
        g.tx.param_set_send(1, 1, b"FS_GCS_ENABLE", 99.0, mavlink.MAV_PARAM_TYPE_REAL32)  # out of range
        g.tx.param_set_send(1, 1, b"PILOT_GAIN", 0.5, mavlink.MAV_PARAM_TYPE_REAL32)  # never answered
        settle()
        sets = link.poll(1.0).param_sets
        assert [(p.name, p.value) for p in sets] == [("FS_GCS_TIMEOUT", 2.0), ("FS_GCS_ENABLE", 99.0),
                                                     ("PILOT_GAIN", 0.5)]
        assert of(g.receive(0.1), "PARAM_VALUE") == []  # nothing until the owner answered
        answers = [owner.set(p, 1.0) for p in sets[:2]]
        assert machine.failsafe.gcs.timeout_s == 2.0 and answers[1].accepted == 0 and owner.refused == 1
        link.parameter_answers(1.1, answers)
        link.send_telemetry(1.1)
        msgs = g.receive(until=lambda m: len(of(m, "PARAM_VALUE")) >= 2 and statustexts(m))
        assert [(m.param_id, m.param_value) for m in of(msgs, "PARAM_VALUE")] == [
            ("FS_GCS_TIMEOUT", 2.0), ("FS_GCS_ENABLE", float(machine.failsafe.gcs.action))]
        assert any("FS_GCS_ENABLE" in t and "refused" in t for t in statustexts(msgs))
        link.parameter_answers(1.7, [])  # PILOT_GAIN: no answer within ack_timeout_s
        link.send_telemetry(1.7)
        msgs = g.receive(until=lambda m: of(m, "PARAM_VALUE") and statustexts(m))
        assert [(m.param_id, m.param_value) for m in of(msgs, "PARAM_VALUE")] == [
            ("PILOT_GAIN", pytest.approx(machine.settings.pilot_gain))]
        assert any("no answer" in t for t in statustexts(msgs)) and link.stats["param_timeout"] == 1
        assert link.parameters["FS_GCS_TIMEOUT"] == 2.0
        g.close()
    finally:
        link.close()


def test_a_pending_set_whose_parameter_left_the_owners_new_table_times_out_quietly(machine):
    from rov_hil.contract.parameters import ParameterTable

    link = OperatorLink(LinkSettings(url=f"udpin:{HOST}:0", ack_timeout_s=0.5), remote_parameters=True).open()
    try:
        link.set_parameters(ParameterTable(mode_parameters(machine)).describe())
        g = Gcs(link.local_address)
        g.tx.param_set_send(1, 1, b"PILOT_GAIN", 0.5, mavlink.MAV_PARAM_TYPE_REAL32)
        settle()
        assert [p.name for p in link.poll(1.0).param_sets] == ["PILOT_GAIN"]
        link.set_parameters([p for p in ParameterTable(mode_parameters(machine)).describe() if p.name != "PILOT_GAIN"])
        link.parameter_answers(2.0, [])  # the owner restarted without it: no answer, no crash
        link.send_telemetry(2.0)
        msgs = g.receive(until=lambda m: statustexts(m))
        assert any("no answer" in t for t in statustexts(msgs)) and of(msgs, "PARAM_VALUE") == []
        g.close()
    finally:
        link.close()


def test_a_list_request_before_the_remote_table_is_served_when_the_table_arrives(machine):
    from rov_hil.contract.parameters import ParameterTable

    link = OperatorLink(LinkSettings(url=f"udpin:{HOST}:0"), remote_parameters=True).open()
    try:
        g = Gcs(link.local_address)
        g.tx.param_request_list_send(1, 1)  # the control node's table has not come yet
        settle()
        link.poll(0.1)
        link.send_telemetry(0.1)
        assert of(g.receive(0.1), "PARAM_VALUE") == []
        table = ParameterTable(mode_parameters(machine)).describe()
        link.set_parameters(table)
        for k in range(3):
            link.poll(0.2 + 0.01 * k)
        values = of(g.receive(until=lambda m: len(of(m, "PARAM_VALUE")) >= len(table)), "PARAM_VALUE")
        assert sorted(v.param_index for v in values) == list(range(len(table)))
        g.close()
    finally:
        link.close()


# --- telemetry ------------------------------------------------------------------------------
def test_telemetry_from_contract_payloads(link, gcs, machine):
    hello(gcs, link, machine)
    gcs.receive(0.1)
    est = Estimate(eta=np.array([1.0, 2.0, 3.0, 0.1, -0.2, math.pi / 2]), nu=np.array([1.0, 0, 0, 0.01, 0.02, 0.03]),
                   sensor_flags=0b100)
    st = ControlStatus(mode=16, armed=1, rho=np.array([0.5, 0.25, 0.125]), s_norm=0.75, period=0.005, compute=0.001)
    cmd = ThrusterCommand(armed=1, normalized=np.array([0.5, -0.5, 0, 0, 1, -1, 0.25, 0]))
    link.send_telemetry(5.0, est, st, cmd, events=["mode MANUAL -> POSHOLD (request from sysid 255)",
                                                   "x" * 120])
    msgs = gcs.receive(until=lambda m: len(of(m, "STATUSTEXT")) >= 4 and of(m, "SYS_STATUS"))
    att = of(msgs, "ATTITUDE")[0]
    assert (att.roll, att.pitch, att.yawspeed) == pytest.approx((0.1, -0.2, 0.03), abs=1e-6)
    lp = of(msgs, "LOCAL_POSITION_NED")[0]
    R = np.array([[math.cos(-0.2), 0, math.sin(-0.2)], [0, 1, 0], [-math.sin(-0.2), 0, math.cos(-0.2)]])
    vn = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]]) @ R @ np.array([1.0, 0, 0])  # Rz(90°) Ry(θ), φ irrelevant
    assert (lp.x, lp.y, lp.z) == pytest.approx((1.0, 2.0, 3.0))
    assert (lp.vx, lp.vy, lp.vz) == pytest.approx(tuple(vn), abs=1e-6)
    hud = of(msgs, "VFR_HUD")[0]
    assert hud.heading == 90 and hud.alt == pytest.approx(-3.0) and hud.climb == pytest.approx(-vn[2], abs=1e-6)
    servo = of(msgs, "SERVO_OUTPUT_RAW")[0]
    assert [servo.servo1_raw, servo.servo2_raw, servo.servo5_raw, servo.servo6_raw, servo.servo7_raw] == \
        [1700, 1300, 1900, 1100, 1600]
    nvf = {m.name: m.value for m in of(msgs, "NAMED_VALUE_FLOAT")}
    assert nvf == {"rho0": 0.5, "rho1": 0.25, "rho2": 0.125, "s_norm": 0.75}
    ss = of(msgs, "SYS_STATUS")[0]
    assert ss.load == 200 and not ss.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    assert ss.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_AHRS
    texts = of(msgs, "STATUSTEXT")
    assert texts[0].text.startswith("mode MANUAL -> POSHOLD") and texts[0].id == 0
    chunks = [t for t in texts if t.id != 0]
    assert [c.chunk_seq for c in chunks] == [0, 1, 2] and "".join(c.text for c in chunks) == "x" * 120
    link.send_telemetry(6.0, command=ThrusterCommand(armed=0, normalized=np.ones(8)))
    servo = of(gcs.receive(), "SERVO_OUTPUT_RAW")[0]
    assert servo.servo1_raw == 1500 and servo.servo8_raw == 1500  # disarmed → neutral, whatever the array


def test_telemetry_rates_are_bounded(link, gcs, machine):
    hello(gcs, link, machine)
    gcs.receive(0.1)
    for k in range(200):  # 1 s of ticks at 200 Hz
        link.send_telemetry(1.0 + k * 0.005, Estimate(), ControlStatus(), ThrusterCommand())
    msgs = gcs.receive(0.3)
    assert len(of(msgs, "HEARTBEAT")) == 1 and 10 <= len(of(msgs, "ATTITUDE")) <= 11
    assert 2 <= len(of(msgs, "SYS_STATUS")) <= 3


# --- security -------------------------------------------------------------------------------
def test_other_sysid_neither_commands_nor_counts_as_heartbeat(link, gcs, machine):
    hello(gcs, link, machine)  # the allow-listed GCS at t = 0
    rogue = Gcs(link.local_address, sysid=42)
    arm_cmd(rogue)
    rogue.tx.manual_control_send(1, 1000, 0, 500, 0, 0)
    settle()
    res, d = cycle(link, machine, 0.1)
    assert res.requests == [] and res.inputs == [] and not d.armed and link.drops["not_allowed_sysid"] == 2
    arm_cmd(gcs)  # the real GCS arms
    settle()
    _, d = cycle(link, machine, 0.2)
    assert d.armed
    fired = None
    for k in range(1, 80):  # then only the rogue keeps sending heartbeats, every 0.1 s
        t = 0.2 + 0.1 * k
        rogue.tx.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        time.sleep(0.002)
        res, d = cycle(link, machine, t, send=False)
        assert res.gcs_heartbeat_t == 0.0
        if d.failsafe_bits & Failsafe.GCS:
            fired = t
            break
    # silence counts from the later of the last allow-listed heartbeat (0 s) and arming (0.2 s)
    assert fired is not None and 5.2 < fired <= 5.2 + 0.1 + 1e-9
    assert d.mode == Mode.POSHOLD
    # its arm was refused to its own address (once, with the reason), the rest of what it sent is
    # answered with a heartbeat and the reason at most once a second of link time (its sticks at
    # t = 0.1, then its heartbeats at 1.1, ..., 5.1 before the failsafe at 5.3), and it is sent no
    # other telemetry
    got = rogue.receive(0.1)
    assert [m.get_type() for m in got] == ["COMMAND_ACK", "STATUSTEXT"] + ["HEARTBEAT", "STATUSTEXT"] * 6, [
        m.get_type() for m in got]
    assert (got[0].command, got[0].result) == (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_RESULT_DENIED)
    assert {m.text for m in got if m.get_type() == "STATUSTEXT"} == {"Refused: sysid 42 is not an allowed GCS"}
    rogue.close()


def test_a_foreign_sysid_changes_no_mode_stream_or_parameter(link, gcs, machine):
    hello(gcs, link, machine)
    rogue = Gcs(link.local_address, sysid=42)
    rogue.tx.set_mode_send(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 2)
    for cmd, *params in ((mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 2),
                         (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_HEARTBEAT, -1),
                         (mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)):
        p = list(params) + [0.0] * (7 - len(params))
        rogue.tx.command_long_send(1, 1, cmd, 0, *p)
    rogue.tx.param_set_send(1, 1, b"FS_GCS_ENABLE", 0.0, mavlink.MAV_PARAM_TYPE_INT32)
    rogue.tx.rc_channels_override_send(1, 1, *([1900] * 8))
    settle()
    fs_before = link.parameters["FS_GCS_ENABLE"]
    res, d = cycle(link, machine, 0.1)
    assert res.requests == [] and res.inputs == [] and res.param_sets == [] and d.mode == Mode.MANUAL
    assert link.parameters["FS_GCS_ENABLE"] == fs_before and link.drops["not_allowed_sysid"] == 6
    assert link.streams.interval_us(mavlink.MAVLINK_MSG_ID_HEARTBEAT) > 0
    got = rogue.receive(0.2)
    assert not of(got, "AUTOPILOT_VERSION") and not of(got, "PARAM_VALUE")
    assert {(m.command, m.result) for m in of(got, "COMMAND_ACK")} <= {
        (c, mavlink.MAV_RESULT_DENIED) for c in (mavlink.MAVLINK_MSG_ID_SET_MODE, mavlink.MAV_CMD_DO_SET_MODE,
                                                 mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAV_CMD_REQUEST_MESSAGE)}
    rogue.close()


def test_mavsdk_default_sysid_commands_and_a_foreign_id_is_told_why(link, machine):
    """MAVSDK's default system id 245 is on the default allow-list beside 255; a ground station with
    any other id gets a visible refusal for what it asks (here its parameter list), never silence."""
    mavsdk = Gcs(link.local_address, sysid=245)
    hello(mavsdk, link, machine)
    arm_cmd(mavsdk)
    settle()
    _, d = cycle(link, machine, 0.1)
    assert d.armed
    assert mavlink.MAV_RESULT_ACCEPTED in acks(mavsdk.receive(until=lambda m: of(m, "COMMAND_ACK")),
                                               mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
    other = Gcs(link.local_address, sysid=200)
    other.tx.param_request_list_send(1, 1)
    settle()
    cycle(link, machine, 0.2)
    got = other.receive(0.2)
    assert [m.get_type() for m in got] == ["HEARTBEAT", "STATUSTEXT"]  # the heartbeat: a GCS shows nothing before it
    assert got[1].text == "Refused: sysid 200 is not an allowed GCS"
    assert link.drops["not_allowed_sysid"] == 1
    for g in (mavsdk, other):
        g.close()


@pytest.fixture
def signed_link(machine):
    with OperatorLink(LinkSettings(url=f"udpin:{HOST}:0", signing_key=KEY), parameters=mode_parameters(machine)) as lk:
        yield lk


def test_signing_unsigned_arm_refused_signed_accepted(signed_link, machine):
    link = signed_link
    plain = Gcs(link.local_address)
    hello(plain, link, machine)
    arm_cmd(plain)
    plain.tx.set_mode_send(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 16)
    settle()
    res, d = cycle(link, machine, 0.1)
    assert res.requests == [] and res.gcs_heartbeat_t is None and not d.armed
    assert link.drops["unsigned"] == 3 and not plain.receive(0.1)  # unsigned peers get nothing back
    wrong = Gcs(link.local_address, key=key_from_passphrase("wrong"))
    arm_cmd(wrong)
    settle()
    res, _ = cycle(link, machine, 0.2)
    assert res.requests == [] and link.drops["bad_signature"] == 1
    good = Gcs(link.local_address, key=KEY)
    hello(good, link, machine, 0.3)
    arm_cmd(good)
    good.tx.set_mode_send(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 16)
    settle()
    res, d = cycle(link, machine, 0.4)
    assert len(res.requests) == 2 and d.armed and d.mode == Mode.POSHOLD
    msgs = good.receive(until=lambda m: len(of(m, "COMMAND_ACK")) >= 2)
    assert good.rx.signing.goodsig_count > 0 and good.rx.signing.badsig_count == 0  # the vehicle signs too
    assert acks(msgs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == [mavlink.MAV_RESULT_ACCEPTED]
    for g in (plain, wrong, good):
        g.close()


def test_signing_replay_and_forged_timestamp(signed_link, machine):
    link = signed_link
    good = Gcs(link.local_address, key=KEY)
    arm_cmd(good)
    settle()
    assert len(link.poll(0.1).requests) == 1
    good.raw(good.sent[-1])  # replay the exact packet
    settle()
    assert link.poll(0.2).requests == [] and link.drops["replayed"] == 1
    # a forged packet for the same stream with a far-future timestamp and a garbage signature
    forged = bytearray(good.sent[-1])
    forged[-12:-6] = (2**47).to_bytes(6, "little")
    forged[-6:] = b"\x00" * 6
    good.raw(bytes(forged))
    arm_cmd(good)  # the genuine next packet must still be accepted
    settle()
    res = link.poll(0.3)
    assert link.drops["bad_signature"] == 1 and len(res.requests) == 1
    assert link.drops["timestamp_behind"] == 0 and link.stats["refused"] == 0  # a replay gets no answer
    good.close()


def test_setup_signing_is_refused(signed_link, machine):
    good = Gcs(signed_link.local_address, key=KEY)
    hello(good, signed_link, machine)
    good.tx.setup_signing_send(1, 1, [7] * 32, 0)
    settle()
    signed_link.poll(0.1)
    signed_link.send_telemetry(0.1)
    msgs = good.receive(until=lambda m: of(m, "STATUSTEXT"))
    assert any("SETUP_SIGNING refused" in m.text for m in of(msgs, "STATUSTEXT"))
    assert signed_link.mav.signing.secret_key == KEY
    good.close()


# --- operator policy: read-only parameters, visible and rate-limited refusals ---------------
def param_set(gcs, name, value):
    gcs.tx.param_set_send(1, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32)


def param_values(msgs):
    return [(m.param_id, m.param_value) for m in of(msgs, "PARAM_VALUE")]


def test_failsafes_cannot_be_switched_off_without_signing(link, gcs, machine):
    """Signing off (the default): FS_GCS_ENABLE = 0 comes back unchanged with the reason, not applied."""
    for name, value in (("FS_GCS_ENABLE", 0.0), ("FS_GCS_TIMEOUT", 120.0), ("PILOT_GAIN", 0.5)):
        param_set(gcs, name, value)  # the first packet of this GCS: its answers must reach it
    settle()
    link.poll(1.0)
    link.send_telemetry(1.0)
    msgs = gcs.receive(until=lambda m: len(of(m, "PARAM_VALUE")) >= 3 and len(statustexts(m)) >= 2)
    assert param_values(msgs) == [("FS_GCS_ENABLE", float(Action.POSHOLD)), ("FS_GCS_TIMEOUT", 5.0),
                                  ("PILOT_GAIN", 0.5)]
    assert machine.failsafe.gcs.action == Action.POSHOLD and machine.failsafe.gcs.timeout_s == 5.0
    assert machine.settings.pilot_gain == 0.5  # not a failsafe parameter: set
    assert statustexts(msgs) == ["PARAM_SET FS_GCS_ENABLE: read-only, signing off",
                                 "PARAM_SET FS_GCS_TIMEOUT: read-only, signing off"]
    assert link.stats["param_read_only"] == 2 and link.stats["param_refused"] == 2


def test_a_read_only_set_never_reaches_the_tables_owner(machine):
    owner = ParameterTable(mode_parameters(machine))
    with OperatorLink(LinkSettings(url=f"udpin:{HOST}:0"), remote_parameters=True) as link:
        link.set_parameters(owner.describe())
        g = Gcs(link.local_address)
        param_set(g, "FS_EKF_TIMEOUT", 120.0)
        param_set(g, "PILOT_GAIN", 0.5)
        settle()
        assert [(p.name, p.value) for p in link.poll(1.0).param_sets] == [("PILOT_GAIN", 0.5)]
        link.send_telemetry(1.0)
        msgs = g.receive(until=lambda m: of(m, "PARAM_VALUE") and statustexts(m))
        assert param_values(msgs) == [("FS_EKF_TIMEOUT", 0.5)]  # at once, the value in force
        assert statustexts(msgs) == ["PARAM_SET FS_EKF_TIMEOUT: read-only, signing off"]
        g.close()


def test_with_signing_failsafes_are_writable_unless_configured_read_only():
    machine = ModeMachine(ModeSettings())
    signed = LinkSettings(url=f"udpin:{HOST}:0", signing_key=KEY)
    with OperatorLink(signed, parameters=mode_parameters(machine)) as link:
        g = Gcs(link.local_address, key=KEY)
        param_set(g, "FS_GCS_ENABLE", 0.0)  # "auto": an authenticated operator may
        settle()
        link.poll(1.0)
        assert param_values(g.receive(until=lambda m: of(m, "PARAM_VALUE"))) == [("FS_GCS_ENABLE", 0.0)]
        assert machine.failsafe.gcs.action == Action.NONE
        g.close()
    machine = ModeMachine(ModeSettings())
    settings = LinkSettings(url=f"udpin:{HOST}:0", signing_key=KEY, failsafe_parameters_read_only=True,
                            read_only_parameters=("PILOT_*", "SURFACE_RATE"))
    with OperatorLink(settings, parameters=mode_parameters(machine)) as link:
        g = Gcs(link.local_address, key=KEY)
        for name in ("FS_GCS_ENABLE", "PILOT_SPEED_XY", "SURFACE_RATE"):
            param_set(g, name, 0.5)
        settle()
        link.poll(1.0)
        link.send_telemetry(1.0)
        msgs = g.receive(until=lambda m: len(statustexts(m)) >= 3)
        assert param_values(msgs) == [("FS_GCS_ENABLE", float(Action.POSHOLD)), ("PILOT_SPEED_XY", pytest.approx(0.3)),
                                      ("SURFACE_RATE", pytest.approx(0.2))]
        assert all(t.endswith(": read-only by config") for t in statustexts(msgs))
        g.close()


def test_parameter_policy_names_prefixes_and_the_failsafe_switch():
    p = ParameterPolicy(("ASMC_*", "PILOT_GAIN"), failsafe_read_only=False)
    assert p.refusal("ASMC_KPD_X") == p.refusal("PILOT_GAIN") == "read-only by config"
    assert p.refusal("FS_GCS_ENABLE") is None and p.refusal("PILOT_GAIN2") is None
    assert ParameterPolicy(("*",), False).refusal("ANY") == "read-only by config"
    assert ParameterPolicy().refusal("FS_OVR_STREAK") == "read-only, signing off"
    assert LinkSettings().parameter_policy.failsafe_read_only  # "auto", signing off
    assert not LinkSettings(signing_key=KEY).parameter_policy.failsafe_read_only
    assert LinkSettings(signing_key=KEY, failsafe_parameters_read_only=True).parameter_policy.failsafe_read_only
    assert not LinkSettings(failsafe_parameters_read_only=False).parameter_policy.failsafe_read_only


def test_refusal_limiter_bucket_and_per_sender_spacing():
    lim = RefusalLimiter(rate_hz=10.0, burst=3)
    assert [lim.allow(0.0) for _ in range(4)] == [True, True, True, False]
    assert lim.allow(0.05) is False and lim.allow(0.1) is True  # 10/s: one token per 0.1 s
    assert lim.allow(1.0, sender="a") and not lim.allow(1.5, sender="a") and lim.allow(1.5, sender="b")
    assert lim.allow(2.0, sender="a")  # 1 s later
    assert (lim.granted, lim.suppressed) == (7, 3)


def test_a_signing_clock_behind_gets_a_statustext_not_silence(signed_link, machine):
    """A signed packet behind the window is dropped as before, but its sender hears why (once a second)."""
    link = signed_link
    late = Gcs(link.local_address, key=KEY)
    late.tx.signing.timestamp -= 600 * 100_000  # its clock is 10 min late: a new stream beyond the 60 s window
    late.tx.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    arm_cmd(late)
    settle()
    res = link.poll(0.1)
    assert res.requests == [] and res.gcs_heartbeat_t is None and link.drops["timestamp_behind"] == 2
    msgs = late.receive(until=statustexts)
    assert statustexts(msgs) == ["Signing timestamp behind: check the GCS clock"] and len(msgs) == 1
    assert late.rx.signing.goodsig_count == 1  # signed by the vehicle, with its (newer) timestamp
    assert link.stats["refusal_suppressed"] == 1  # the second packet's, within the same second
    # a MAVLink 2 codec sends with the newest timestamp it has received (mavutil's does: next test)
    late.tx.signing.timestamp = max(late.tx.signing.timestamp, late.rx.signing.timestamp)
    arm_cmd(late)
    settle()
    assert len(link.poll(0.2).requests) == 1
    late.tx.signing.timestamp -= 5 * 100_000  # a known stream going back 5 s is behind too
    arm_cmd(late)
    settle()
    assert link.poll(1.2).requests == [] and link.drops["timestamp_behind"] == 3
    assert statustexts(late.receive(until=statustexts)) == ["Signing timestamp behind: check the GCS clock"]
    late.close()


def test_a_pymavlink_gcs_with_a_late_clock_is_told_and_catches_up(machine, mavutil):
    signed = LinkSettings(url=f"udpin:{HOST}:0", signing_key=KEY)
    with OperatorLink(signed, parameters=mode_parameters(machine)) as link:
        v = Vehicle(link, machine)
        now = int((time.time() - 1420070400) * 100_000)
        g = GroundStation(mavutil, link.local_address[1], key=KEY, signing_timestamp=now - 600 * 100_000)
        try:
            assert v.run_until(lambda d: link.stats["accepted"] > 0, 5.0) is not None
            g.arm()
            assert v.run_until(lambda d: d.armed, 5.0) is not None
            assert "Signing timestamp behind: check the GCS clock" in [m.text for m in g.received("STATUSTEXT")]
            assert link.drops["timestamp_behind"] >= 1
        finally:
            g.close()


def test_requests_beyond_what_the_loop_has_to_answer_are_temporarily_rejected(link, gcs, machine):
    hello(gcs, link, machine)
    for _ in range(20):
        arm_cmd(gcs)
    settle()
    assert len(link.poll(0.1).requests) == 16  # the loop never answers in this test
    msgs = gcs.receive(until=lambda m: len(of(m, "COMMAND_ACK")) >= 4)
    assert acks(msgs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == [mavlink.MAV_RESULT_TEMPORARILY_REJECTED] * 4
    assert link.stats["busy"] == 4


def test_refusals_share_one_bounded_rate_whatever_floods_in(machine):
    """Every kind of refusal draws on one bucket: 300 refused requests in one datagram get 20 answers,
    half a second later 5 more (10/s), however many senders; an accepted request is still answered."""
    settings = LinkSettings(url=f"udpin:{HOST}:0", refusal_burst=20, refusal_rate_hz=10.0)
    with OperatorLink(settings, parameters=mode_parameters(machine)) as link:
        g = Gcs(link.local_address)
        hello(g, link, machine)
        g.receive(0.1)
        tx = g.tx
        packets = []
        for _ in range(100):
            packets += [tx.command_long_encode(1, 1, mavlink.MAV_CMD_NAV_TAKEOFF, 0, *[0] * 7),  # unsupported
                        tx.param_set_encode(1, 1, b"FS_GCS_ENABLE", 0.0, mavlink.MAV_PARAM_TYPE_REAL32),  # read-only
                        tx.set_mode_encode(1, 0, 19)]  # not a custom mode
        g.raw(b"".join(p.pack(tx) for p in packets))
        settle()
        link.poll(1.0)
        link.send_telemetry(1.0)
        msgs = g.receive(0.3)
        # in datagram order: 7 unsupported, 7 read-only, 6 mode refusals, then the bucket is empty
        assert len(of(msgs, "COMMAND_ACK")) == 13 and len(of(msgs, "PARAM_VALUE")) == 7
        assert len(statustexts(msgs)) == 13
        assert link.stats["refused"] == 300 and link.stats["refusal_suppressed"] == 280
        rogues = [Gcs(link.local_address, sysid=42) for _ in range(3)]
        for r in rogues:
            r.raw(b"".join(r.tx.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
                           .pack(r.tx) for _ in range(50)))
        g.raw(b"".join(p.pack(tx) for p in packets))
        settle()
        link.poll(1.5)
        link.send_telemetry(1.5)
        rogue_got = [len(r.receive(0.2)) for r in rogues]
        msgs = g.receive(0.2)
        assert rogue_got == [2, 2, 2]  # ACK DENIED + STATUSTEXT each, once (one per second per sender)
        assert len(of(msgs, "COMMAND_ACK")) + len(of(msgs, "PARAM_VALUE")) == 2  # 5 tokens, 3 went to the rogues
        arm_cmd(g)
        settle()
        _, d = cycle(link, machine, 1.6)
        assert d.armed
        assert acks(g.receive(until=lambda m: of(m, "COMMAND_ACK")), mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == [
            mavlink.MAV_RESULT_ACCEPTED]
        for r in rogues + [g]:
            r.close()


# --- robustness -----------------------------------------------------------------------------
def test_malformed_input_is_counted_and_never_crashes(link, gcs, machine):
    rng = np.random.default_rng(2024)
    hello(gcs, link, machine)
    good = gcs.sent[-1]
    arm_cmd(gcs)
    arm = gcs.sent[-1]
    sent = 0
    for k in range(300):
        kind = k % 4
        if kind == 0:
            data = rng.integers(0, 256, int(rng.integers(1, 400)), dtype=np.uint8).tobytes()
        elif kind == 1:
            data = arm[: int(rng.integers(1, len(arm)))]  # truncated
        elif kind == 2:
            b = bytearray(arm)
            b[int(rng.integers(1, len(b)))] ^= 0xFF  # flipped byte: CRC or header broken
            data = bytes(b)
        else:
            data = b"\xfd" + rng.integers(0, 256, int(rng.integers(5, 60)), dtype=np.uint8).tobytes()
        gcs.raw(data)
        sent += 1
        if k % 50 == 49:
            settle()
            res = link.poll(0.01 * k)
            assert all(r.kind in (OperatorRequest.ARM,) for r in res.requests)
    settle()
    link.poll(5.0)
    assert link.drops["malformed"] + link.drops["truncated"] > 100
    gcs.raw(good)
    gcs.tx.manual_control_send(1, 1000, 0, 500, 0, 0)
    settle()
    res = link.poll(6.0)
    assert res.gcs_heartbeat_t == 6.0 and len(res.inputs) == 1  # still working


# --- configuration and transports -----------------------------------------------------------
def test_link_settings_from_config(tmp_path):
    s = load_link_settings("default")
    assert s.url == "udpin:127.0.0.1:14550" and s.signing_key is None and s.gcs_sysids == frozenset({255, 245})
    kf = tmp_path / "signing.key"
    kf.write_text("correct horse battery staple\n")
    cfg = tmp_path / "op.toml"
    cfg.write_text(f'[operator]\nsigning_passphrase_file = "{kf}"\ngcs_sysids = [200, 255]\n')
    s = load_link_settings(cfg, url="udpout:127.0.0.1:14551")
    assert s.signing_key == hashlib.sha256(b"correct horse battery staple").digest() == KEY
    assert s.url == "udpout:127.0.0.1:14551" and s.gcs_sysids == frozenset({200, 255})
    assert s.failsafe_parameters_read_only == "auto" and not s.parameter_policy.failsafe_read_only  # signed
    cfg.write_text('[operator]\nfailsafe_parameters_read_only = true\nread_only_parameters = ["ASMC_*"]\n'
                   'refusal_rate_hz = 5.0\nrefusal_burst = 8\n')
    s = load_link_settings(cfg)
    assert s.parameter_policy == ParameterPolicy(("ASMC_*",), True, False)
    assert (s.refusal_rate_hz, s.refusal_burst) == (5.0, 8)


@pytest.mark.parametrize("text, match", [
    ('[operator]\nsigning_passphrase_file = "missing.key"\n', "signing_passphrase_file"),
    ('[operator]\nurl = "udpout:255.255.255.255:14550"\n', "broadcast"),
    ('[operator]\nurl = "udpin:224.0.0.1:14550"\n', "multicast"),
    ('[operator]\nurl = "serial"\n', "expected udpin"),
    ('[operator]\ngcs_sysids = [1]\n', "own sysid"),
    ('[operator]\nheartbeat_hz = 1\n', "unknown key"),
    ('[operator]\nfailsafe_parameters_read_only = "yes"\n', "failsafe_parameters_read_only"),
    ('[operator]\nread_only_parameters = "FS_GCS_ENABLE"\n', "list of parameter names"),
    ('[operator]\nread_only_parameters = ["A*B"]\n', "prefix ending in"),
    ('[operator]\nrefusal_burst = 0\n', "refusal_burst"),
])
def test_bad_link_config_refused(tmp_path, text, match):
    p = tmp_path / "op.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_link_settings(p)


def test_udpout_talks_first_and_ignores_other_addresses(machine):
    gcs_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs_sock.bind((HOST, 0))
    port = gcs_sock.getsockname()[1]
    with OperatorLink(LinkSettings(url=f"udpout:{HOST}:{port}")) as link:
        link.send_telemetry(0.0)
        r, _, _ = select.select([gcs_sock], [], [], 1.0)
        data, vehicle_addr = gcs_sock.recvfrom(65535)
        rx = mavlink.MAVLink(None)
        assert of(rx.parse_buffer(data), "HEARTBEAT")
        g = Gcs(vehicle_addr)  # right sysid, but from another address than the configured peer
        arm_cmd(g)
        settle()
        assert link.poll(0.1).requests == [] and link.drops["foreign_address"] == 1
        tx = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        gcs_sock.sendto(tx.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
                        .pack(tx), vehicle_addr)
        settle()
        assert len(link.poll(0.2).requests) == 1
        g.close()
    gcs_sock.close()


def test_tcpin_link(machine):
    with OperatorLink(LinkSettings(url=f"tcpin:{HOST}:0"), parameters=mode_parameters(machine)) as link:
        host, port = link.local_address
        assert port > 0 and link.poll(0.0).requests == []  # no client yet: returns at once
        c = socket.create_connection((host, port), timeout=2.0)
        tx = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        settle()
        link.poll(0.05)  # accepts the connection
        c.sendall(tx.heartbeat_encode(6, 8, 0, 0, 0).pack(tx)
                  + tx.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(tx))
        settle()
        _, d = cycle(link, machine, 0.1)
        assert d.armed
        rx = mavlink.MAVLink(None)
        c.settimeout(1.0)
        msgs = rx.parse_buffer(c.recv(65535)) or []
        assert acks(msgs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == [mavlink.MAV_RESULT_ACCEPTED]
        c.close()


# --- MAVProxy -------------------------------------------------------------------------------
MAVPROXY = Path(sys.executable).parent / "mavproxy.py"
needs_mavproxy = pytest.mark.skipif(not MAVPROXY.exists(), reason="MAVProxy is not installed next to python")


class Vehicle:
    """The link and the mode machine run as a control loop in wall-clock time at ~100 Hz."""

    def __init__(self, link, machine):
        self.link, self.machine, self.t0 = link, machine, time.monotonic()
        self.inputs, self.requests, self.decisions = [], [], []

    def run_until(self, pred, timeout, proc=None):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            t = time.monotonic() - self.t0
            res, d = cycle(self.link, self.machine, t)
            self.inputs += res.inputs
            self.requests += res.requests
            self.decisions.append(d)
            if proc is not None:
                proc.drain()
            if pred(d):
                return d
            time.sleep(0.01)
        return None


class MavProxy:
    """MAVProxy in a child process, with non-blocking reads of its console output."""

    def __init__(self, port, *args, interactive=False, cwd=None):
        cmd = [sys.executable, str(MAVPROXY), f"--master=udpout:{HOST}:{port}", "--no-state",
               "--source-system=255"]
        if not interactive:
            cmd.append("--non-interactive")
        self.p = subprocess.Popen(cmd + list(args), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, cwd=cwd)
        os.set_blocking(self.p.stdout.fileno(), False)
        self.out = b""

    def drain(self):
        try:
            chunk = self.p.stdout.read()
        except (BlockingIOError, ValueError):
            chunk = None
        if chunk:
            self.out += chunk

    def send(self, line):
        self.p.stdin.write((line + "\n").encode())
        self.p.stdin.flush()

    def stop(self):
        if self.p.poll() is None:
            self.p.terminate()
            try:
                self.p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait(timeout=5)
        self.drain()


@needs_mavproxy
def test_mavproxy_cmd_arm_rc_then_disarm(tmp_path):
    """``mavproxy.py --master=... --cmd="arm throttle; mode 19; rc 5 1700" --non-interactive``."""
    machine = ModeMachine(ModeSettings(stick_deadband=0.0, initial_mode=Mode.STABILIZE))  # `mode 19` must switch
    with OperatorLink(LinkSettings(url=f"udpin:{HOST}:0"), parameters=mode_parameters(machine)) as link:
        v = Vehicle(link, machine)
        port = link.local_address[1]
        mp = MavProxy(port, "--cmd=arm throttle; mode 19; rc 5 1700", cwd=tmp_path)
        try:
            d = v.run_until(lambda d: d.armed and d.mode == Mode.MANUAL and d.wrench_body_open_loop[0] > 0, 20.0, mp)
            assert d is not None, mp.out.decode(errors="replace")[-2000:]
            assert d.wrench_body_open_loop[0] == pytest.approx(0.5 * 60.0)  # rc 5 1700 → x = 0.5 → half force
            kinds = [r.kind for r in v.requests]
            assert OperatorRequest.ARM in kinds and OperatorRequest.SET_MODE in kinds
            assert any(np.allclose(i.axes, [0.5, 0, 0, 0]) for i in v.inputs)
        finally:
            mp.stop()
        mp2 = MavProxy(port, "--cmd=disarm", cwd=tmp_path)  # a second ground station session disarms
        try:
            d = v.run_until(lambda d: not d.armed, 20.0, mp2)
            assert d is not None and d.control == "off" and np.all(d.wrench_body_open_loop == 0.0)
        finally:
            mp2.stop()


@needs_mavproxy
def test_mavproxy_interactive_arm_mode_by_name_rc_and_disarm(link, machine, tmp_path):
    """MAVProxy as a pilot types it: commands by name once it has seen the vehicle's heartbeat."""
    v = Vehicle(link, machine)
    mp = MavProxy(link.local_address[1], interactive=True, cwd=tmp_path)
    try:
        # wait until MAVProxy has our heartbeat (it then knows the sub's mode names) and we have its
        assert v.run_until(lambda d: b"Detected vehicle" in mp.out or b"MANUAL>" in mp.out, 20.0, mp) is not None, \
            mp.out.decode(errors="replace")[-2000:]
        mp.send("arm throttle")
        assert v.run_until(lambda d: d.armed, 10.0, mp) is not None
        mp.send("mode POSHOLD")
        assert v.run_until(lambda d: d.mode == Mode.POSHOLD, 10.0, mp) is not None
        mp.send("mode MANUAL")
        assert v.run_until(lambda d: d.mode == Mode.MANUAL, 10.0, mp) is not None
        mp.send("rc 5 1700")
        d = v.run_until(lambda d: d.wrench_body_open_loop[0] > 0, 10.0, mp)
        assert d is not None and d.wrench_body_open_loop[0] == pytest.approx(30.0) and d.armed
        mp.send("disarm")
        d = v.run_until(lambda d: not d.armed, 10.0, mp)
        assert d is not None and d.control == "off" and np.all(d.wrench_body_open_loop == 0.0)
        # MAVProxy itself saw our COMMAND_ACKs for arm and disarm, and our STATUSTEXT events
        v.run_until(lambda d: mp.out.count(b"COMPONENT_ARM_DISARM: ACCEPTED") >= 2, 10.0, mp)
        out = mp.out.decode(errors="replace")
        assert out.count("COMPONENT_ARM_DISARM: ACCEPTED") == 2 and out.count("DO_SET_MODE: ACCEPTED") == 2, out
        assert "mode MANUAL -> POSHOLD" in out and "fence breach" not in out
        # no signing on this link: switching the GCS failsafe off is refused, and MAVProxy shows why
        mp.send("param fetch FS_GCS_ENABLE")  # MAVProxy sets only parameters it has seen
        # its value line, not the echo of the request ("Requested parameter FS_GCS_ENABLE"): a set sent
        # before the value arrived is refused by MAVProxy itself ("Unable to find parameter")
        assert v.run_until(lambda d: b"FS_GCS_ENABLE = " in mp.out, 10.0, mp) is not None, \
            mp.out.decode(errors="replace")[-2000:]
        mp.send("param set FS_GCS_ENABLE 0")
        v.run_until(lambda d: b"read-only, signing off" in mp.out, 10.0, mp)
        assert b"PARAM_SET FS_GCS_ENABLE: read-only, signing off" in mp.out, mp.out.decode(errors="replace")[-2000:]
        assert machine.failsafe.gcs.action == Action.POSHOLD
    finally:
        mp.stop()
