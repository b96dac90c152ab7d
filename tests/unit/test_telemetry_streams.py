"""The operator link's telemetry as ArduSub sends it and ground stations wait for it.

The messages MAVSDK and QGroundControl look for (position from a configured origin, home, pressure
from depth, battery as "unknown", version), the stream rates a ground station sets, messages it
requests once, and the heartbeat that follows an accepted arming at once.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drivers.mavlink.operator_link import LinkSettings, OperatorLink
from drivers.mavlink.telemetry_streams import EARTH_RADIUS_M, Origin, StreamSchedule, flight_sw_version, pressure_hpa
from rov_hil import __version__
from rov_hil.contract.messages import ControlStatus, Estimate, ThrusterCommand
from rov_hil.errors import ConfigError
from rov_hil.kinematics import quaternion_zyx
from rov_hil.supervisor import ModeMachine, ModeSettings, mode_parameters
from test_operator_link import HOST, Gcs, acks, arm_cmd, cycle, hello, of, settle

ORIGIN = Origin(lat_deg=48.38, lon_deg=-4.49, alt_m=0.0)
WALL = 1_800_000_000.0  # [s] a fixed Unix time for SYSTEM_TIME


@pytest.fixture
def machine():
    return ModeMachine(ModeSettings(stick_deadband=0.0))


@pytest.fixture
def link(machine):
    settings = LinkSettings(url=f"udpin:{HOST}:0", origin=ORIGIN, water_density_kg_m3=1025.0)
    with OperatorLink(settings, parameters=mode_parameters(machine), wall_clock=lambda: WALL,
                      software_version=__version__) as lk:
        yield lk


@pytest.fixture
def gcs(link):
    g = Gcs(link.local_address)
    yield g
    g.close()


def command(gcs, cmd, *params):
    p = list(params) + [0.0] * (7 - len(params))
    gcs.tx.command_long_send(1, 1, cmd, 0, *p)


def ticks(link, t0, seconds, estimate=None, rate=200.0):
    """Telemetry at ``rate`` ticks per second for ``seconds`` from ``t0``; returns the next t."""
    n = int(round(seconds * rate))
    for k in range(n):
        link.send_telemetry(t0 + k / rate, estimate, ControlStatus(), ThrusterCommand())
    return t0 + n / rate


# --- pure pieces -----------------------------------------------------------------------------
def test_origin_offsets_and_pressure_are_the_closed_forms():
    lat, lon, alt = ORIGIN.geodetic(1000.0, -500.0, 12.0)
    assert lat == round((48.38 + math.degrees(1000.0 / EARTH_RADIUS_M)) * 1e7)
    assert lon == round((-4.49 - math.degrees(500.0 / (EARTH_RADIUS_M * math.cos(math.radians(48.38))))) * 1e7)
    assert alt == -12000  # [mm] 12 m below the surface
    assert pressure_hpa(10.0, 1025.0) == pytest.approx(1013.25 + 1025.0 * 9.80665 * 10.0 / 100.0, rel=1e-12)
    assert pressure_hpa(-1.0, 1025.0) == 1013.25  # above the surface: the atmosphere
    with pytest.raises(ConfigError, match="origin_lat_deg"):
        Origin(lat_deg=math.nan)


def test_version_word():
    assert flight_sw_version("0.1.0") == (0 << 24) | (1 << 16) | (0 << 8) | mavlink.FIRMWARE_VERSION_TYPE_OFFICIAL
    assert flight_sw_version("1.2.3.dev4") == (1 << 24) | (2 << 16) | (3 << 8) | mavlink.FIRMWARE_VERSION_TYPE_DEV
    assert flight_sw_version("") == 0
    kinds = {v: flight_sw_version(v) & 0xFF for v in ("1.2.3a1", "1.2.3b2", "1.2.3rc1", "1.2.3rc1.dev2", "1.2.3+local")}
    assert kinds == {"1.2.3a1": mavlink.FIRMWARE_VERSION_TYPE_ALPHA, "1.2.3b2": mavlink.FIRMWARE_VERSION_TYPE_BETA,
                     "1.2.3rc1": mavlink.FIRMWARE_VERSION_TYPE_RC, "1.2.3rc1.dev2": mavlink.FIRMWARE_VERSION_TYPE_DEV,
                     "1.2.3+local": mavlink.FIRMWARE_VERSION_TYPE_DEV}


def test_schedule_intervals():
    s = StreamSchedule({"ATTITUDE": 0.1})
    att = mavlink.MAVLINK_MSG_ID_ATTITUDE
    assert s.interval_us(att) == 100_000 and s.interval_us(mavlink.MAVLINK_MSG_ID_HEARTBEAT) == 0
    assert s.set_interval(att, 500.0) is not None and s.interval_us(att) == 100_000  # faster than 100 Hz
    assert s.set_interval(att, math.nan) is not None and s.set_interval(9999, 0) is not None
    assert s.set_interval(att, -1) is None and s.interval_us(att) == -1 and not s.due("ATTITUDE", 0.0)
    assert s.set_interval(att, 0) is None and s.interval_us(att) == 100_000 and s.due("ATTITUDE", 0.0)


# --- on the wire -----------------------------------------------------------------------------
def test_the_messages_ground_stations_wait_for(link, gcs, machine):
    hello(gcs, link, machine)
    gcs.receive(0.1)
    e = Estimate(eta=np.array([3.0, -2.0, 10.0, 0.1, -0.2, 2.5]), nu=np.array([0.5, 0.1, 0.0, 0.01, 0.02, 0.03]))
    link.send_telemetry(10.0, e, ControlStatus(mode=19), ThrusterCommand())
    msgs = gcs.receive(0.3)
    names = {m.get_type() for m in msgs}
    assert "SCALED_PRESSURE" not in names  # the enclosure's barometer: this vehicle has none
    assert {"ATTITUDE_QUATERNION", "GLOBAL_POSITION_INT", "HOME_POSITION", "GPS_GLOBAL_ORIGIN", "SCALED_PRESSURE2",
            "SYSTEM_TIME", "BATTERY_STATUS", "EXTENDED_SYS_STATE", "SYS_STATUS"} <= names, names
    q = of(msgs, "ATTITUDE_QUATERNION")[0]
    np.testing.assert_allclose([q.q1, q.q2, q.q3, q.q4], quaternion_zyx(0.1, -0.2, 2.5), atol=1e-6)
    g = of(msgs, "GLOBAL_POSITION_INT")[0]
    assert (g.lat, g.lon, g.alt) == ORIGIN.geodetic(3.0, -2.0, 10.0) and g.relative_alt == -10000
    assert g.hdg == round(math.degrees(2.5) * 100)
    home, origin = of(msgs, "HOME_POSITION")[0], of(msgs, "GPS_GLOBAL_ORIGIN")[0]
    assert (home.latitude, home.longitude, home.altitude) == (483800000, -44900000, 0)
    assert (origin.latitude, origin.longitude, origin.altitude) == (483800000, -44900000, 0)
    assert of(msgs, "SCALED_PRESSURE2")[0].press_abs == pytest.approx(pressure_hpa(10.0, 1025.0), rel=1e-6)
    assert of(msgs, "SYSTEM_TIME")[0].time_unix_usec == int(WALL * 1e6)
    bat = of(msgs, "BATTERY_STATUS")[0]
    assert list(bat.voltages) == [65535] * 10 and bat.current_battery == -1 and bat.battery_remaining == -1
    sys_status = of(msgs, "SYS_STATUS")[0]
    assert (sys_status.voltage_battery, sys_status.current_battery, sys_status.battery_remaining) == (65535, -1, -1)
    prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
    assert sys_status.onboard_control_sensors_present & prearm and sys_status.onboard_control_sensors_health & prearm
    assert of(msgs, "EXTENDED_SYS_STATE")[0].landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
    # a bad estimate: arming would be refused, so the pre-arm check is not healthy
    link.send_telemetry(11.0, Estimate(health=2), ControlStatus(mode=19), ThrusterCommand())
    sys_status = of(gcs.receive(0.3), "SYS_STATUS")[0]
    assert not sys_status.onboard_control_sensors_health & prearm


def test_set_message_interval_changes_the_rate(link, gcs, machine):
    hello(gcs, link, machine)
    att = mavlink.MAVLINK_MSG_ID_ATTITUDE
    command(gcs, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, 200_000)  # 5 Hz
    command(gcs, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_HOME_POSITION, -1)
    settle()
    cycle(link, machine, 0.01)
    gcs.receive(0.1)
    t = ticks(link, 1.0, 1.0, Estimate())
    msgs = gcs.receive(0.3)
    assert len(of(msgs, "ATTITUDE")) == 5 and not of(msgs, "HOME_POSITION")
    assert len(of(msgs, "ATTITUDE_QUATERNION")) == 10  # the others keep their default
    command(gcs, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, 0)  # default again
    command(gcs, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, 10)  # 100 kHz: refused
    command(gcs, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, att)
    settle()
    link.poll(t)
    got = gcs.receive(0.2)
    assert acks(got, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL) == [mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED]
    assert [m.interval_us for m in of(got, "MESSAGE_INTERVAL")] == [100_000]
    for bad in (math.nan, 30.5, -1.0, 70_000.0):  # no such message id: refused, nothing else answered
        command(gcs, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, bad)
    settle()
    link.poll(t)
    got = gcs.receive(0.2, until=lambda m: len(of(m, "COMMAND_ACK")) >= 4)
    assert acks(got, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL) == [mavlink.MAV_RESULT_DENIED] * 4
    assert not of(got, "MESSAGE_INTERVAL")
    ticks(link, t, 1.0, Estimate())
    assert len(of(gcs.receive(0.3), "ATTITUDE")) == 10


def test_request_message_sends_it_once(link, gcs, machine):
    hello(gcs, link, machine)
    gcs.receive(0.1)
    command(gcs, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    command(gcs, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    command(gcs, mavlink.MAV_CMD_REQUEST_MESSAGE, 12345)  # no such message here
    command(gcs, mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
    settle()
    link.poll(0.5)
    got = gcs.receive(0.2)
    assert acks(got, mavlink.MAV_CMD_REQUEST_MESSAGE) == [mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_ACCEPTED,
                                                          mavlink.MAV_RESULT_UNSUPPORTED]
    versions = of(got, "AUTOPILOT_VERSION")
    assert len(versions) == 2 and len(of(got, "HOME_POSITION")) == 1
    assert versions[0].flight_sw_version == flight_sw_version(__version__) != 0
    assert versions[0].uid == link.settings.vehicle_uid != 0
    assert versions[0].capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2


def test_heartbeat_follows_an_accepted_arming_at_once(link, gcs, machine):
    hello(gcs, link, machine)  # heartbeat at t = 0; the next is due at 1 s
    gcs.receive(0.1)
    arm_cmd(gcs)
    settle()
    _, d = cycle(link, machine, 0.3, health=0)
    assert d.armed
    got = gcs.receive(0.2)
    assert acks(got, mavlink.MAV_CMD_COMPONENT_ARM_DISARM) == [mavlink.MAV_RESULT_ACCEPTED]
    hb = of(got, "HEARTBEAT")
    assert len(hb) == 1 and hb[0].base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED  # at 0.3 s, not at 1 s


def test_any_loop_time_and_a_diverged_estimate_never_raise(link, gcs, machine):
    """A time base below zero (a run clock that starts before its epoch) and a finite estimate beyond
    every field's range: what fits is sent, what does not is counted."""
    hello(gcs, link, machine, t=-5.0)
    gcs.receive(0.1)
    far = Estimate(eta=np.array([1e12, -1e12, 1e40, 0.0, 0.0, 0.0]))
    link.send_telemetry(-4.0, far, ControlStatus(), ThrusterCommand())
    msgs = gcs.receive(0.3)
    assert of(msgs, "HOME_POSITION") and of(msgs, "SYS_STATUS")
    assert link.drops["unsendable"] >= 1


def test_qgroundcontrol_connect_sequence_is_answered(link, gcs, machine):
    """What QGroundControl's initial connection asks an ArduPilot vehicle, in its order: AUTOPILOT_VERSION
    by MAV_CMD_REQUEST_MESSAGE, the standard modes and component information (not here: answered
    UNSUPPORTED, which ends those steps), the whole parameter list (every entry typed, one count), then
    the mission, fence and rally lists (empty). An upload is refused visibly."""
    hello(gcs, link, machine)
    gcs.receive(0.1)
    available_modes, component_metadata = 435, 397  # not in this dialect
    for msg_id in (mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, available_modes, component_metadata):
        command(gcs, mavlink.MAV_CMD_REQUEST_MESSAGE, msg_id)
    gcs.tx.param_request_list_send(1, 1)
    for mtype in (mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY):
        gcs.tx.mission_request_list_send(1, 1, mtype)
    gcs.tx.mission_count_send(1, 1, 3, mavlink.MAV_MISSION_TYPE_MISSION)  # an upload
    settle()
    for k in range(5):  # the list streams param_burst at a time
        link.poll(0.1 + 0.01 * k)
    link.send_telemetry(0.2)
    got = gcs.receive(0.3, until=lambda m: len(of(m, "PARAM_VALUE")) >= len(link.parameters) and of(m, "MISSION_ACK"))
    assert acks(got, mavlink.MAV_CMD_REQUEST_MESSAGE) == [mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_UNSUPPORTED,
                                                          mavlink.MAV_RESULT_UNSUPPORTED]
    assert len(of(got, "AUTOPILOT_VERSION")) == 1
    values = of(got, "PARAM_VALUE")
    assert sorted(v.param_index for v in values) == list(range(len(link.parameters)))
    assert {v.param_count for v in values} == {len(link.parameters)}
    assert {v.param_type for v in values} == {mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_REAL32}
    counts = of(got, "MISSION_COUNT")
    assert [(c.count, c.mission_type) for c in counts] == [(0, 0), (0, 1), (0, 2)]
    assert [a.type for a in of(got, "MISSION_ACK")] == [mavlink.MAV_MISSION_UNSUPPORTED]
