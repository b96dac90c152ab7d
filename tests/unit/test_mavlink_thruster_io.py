"""MavlinkThrusterIO against the simulated MAVLink I/O board (loopback UDP and a serial pty)."""

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drivers.factory import load_bus_config, make_thruster_bus
from drivers.mavlink.thruster_io import MavlinkIoConfig, MavlinkThrusterIO, parse_url
from firmware_sim.bus.mavlink_endpoints import PtySerialEndpoint, UdpEndpoint
from firmware_sim.devices.mavlink_io_board import MavlinkIoBoard
from rov_hil.allocation.thruster_map import normalized_to_pwm, pwm_to_normalized
from rov_hil.contract.messages import ThrusterCommand, ThrusterStatus
from rov_hil.errors import ConfigError
from polling import wait_until

DT = 0.005
CHANNELS = (3, 1, 2, 4, 8, 7, 6, 5)  # a permuted output map


@pytest.fixture(params=["udp", "serial"])
def endpoint(request):
    ep = UdpEndpoint() if request.param == "udp" else PtySerialEndpoint()
    yield ep
    ep.close()


def make(endpoint, mode, **kw):
    board = MavlinkIoBoard(endpoint, channels=CHANNELS)
    drv = MavlinkThrusterIO(MavlinkIoConfig(url=endpoint.url, mode=mode, channels=CHANNELS, **kw))
    drv.configure()
    drv.activate()
    return drv, board


def run(drv, board, ticks, cmd=None, t0=0.0, write=True):
    status = []
    for k in range(ticks):
        t = t0 + k * DT
        status += [p for p in drv.read(t) if isinstance(p, ThrusterStatus)]
        if write and cmd is not None:
            drv.write(t, cmd)
        board.step(t)
    return status


X = np.array([-1.0, -0.5, -0.0123, 0.0, 0.004, 0.25, 0.75, 1.0])


def test_actuator_control_reaches_the_outputs(endpoint):
    drv, board = make(endpoint, "actuator_control")
    run(drv, board, 10, ThrusterCommand(armed=1, normalized=X))
    np.testing.assert_allclose(board.outputs(), X, atol=1e-7)  # float32 controls
    assert board.commands_received == 10 and drv.drops.total == 0
    drv.shutdown()


def test_rc_override_sends_pwm(endpoint):
    drv, board = make(endpoint, "rc_override")
    run(drv, board, 10, ThrusterCommand(armed=1, normalized=X))
    np.testing.assert_array_equal(board.pwm(), np.round(normalized_to_pwm(X)))
    assert np.all(np.abs(board.outputs() - X) <= 0.5 / 400 + 1e-12)  # whole microseconds
    drv.shutdown()


@pytest.mark.parametrize("mode", ["actuator_control", "rc_override"])
def test_disarmed_and_invalid_commands_are_neutral(endpoint, mode):
    drv, board = make(endpoint, mode)
    run(drv, board, 5, ThrusterCommand(armed=1, normalized=X))
    run(drv, board, 5, ThrusterCommand(armed=0, normalized=X), t0=0.05)
    np.testing.assert_array_equal(board.outputs(), np.zeros(8))
    run(drv, board, 5, ThrusterCommand(armed=1, normalized=X), t0=0.1)
    run(drv, board, 5, ThrusterCommand(armed=1, normalized=np.r_[X[:7], math.inf]), t0=0.15)
    np.testing.assert_array_equal(board.outputs(), np.zeros(8))
    assert drv.drops == {"bad_command": 5}
    drv.shutdown()


def test_servo_output_raw_feeds_back(endpoint):
    drv, board = make(endpoint, "rc_override")
    status = run(drv, board, 40, ThrusterCommand(armed=1, normalized=X))
    assert status[0].healthy_mask == 0 and status[-1].healthy_mask == 0xFF
    np.testing.assert_array_equal(drv.feedback.pwm, np.round(normalized_to_pwm(X)))
    np.testing.assert_allclose(drv.feedback.normalized, pwm_to_normalized(np.round(normalized_to_pwm(X))))
    # sent at t = 0 and stamped with the tick that read it: the next one over UDP; over the pty the
    # kernel hands the bytes on from a worker thread, so a later tick may read them
    k = drv.board_heartbeat_t / DT
    assert k == pytest.approx(round(k)) and 1 <= round(k) <= 40
    if endpoint.url.startswith("udp"):
        assert drv.board_heartbeat_t == pytest.approx(DT)
    drv.shutdown()


def test_board_neutral_on_command_timeout_and_feedback_loss_fails_outputs(endpoint):
    drv, board = make(endpoint, "actuator_control")
    run(drv, board, 20, ThrusterCommand(armed=1, normalized=X))
    run(drv, board, 120, t0=20 * DT, write=False)
    # the timeout runs from the newest command the board read: the last one sent at 19 DT, or, when
    # the pty delivered it late (a loaded host), the tick the board read it on
    t_cmd = board.t_command
    assert 0.0 <= t_cmd < 140 * DT and board.commands_received >= 1
    assert np.allclose(board.outputs(t_cmd + board.command_timeout_s - 1e-3), X, atol=1e-7)
    np.testing.assert_array_equal(board.outputs(t_cmd + board.command_timeout_s + 1e-3), np.zeros(8))
    board.powered = False
    t_off = 140 * DT
    status = run(drv, board, 200, t0=t_off, write=False)
    t_failed = next(s.t_sample for s in status if s.healthy_mask == 0)
    # failed one feedback timeout after the last report the driver read: on the tick the timeout
    # passes (time is simulated here, so a report the pty delivered late is read on a later tick,
    # as a loaded host delays it, and the failure moves with it)
    t_heard = drv.feedback.t
    assert t_off - 1.0 / board.servo_output_rate_hz - DT <= t_heard
    assert drv.config.feedback_timeout_s < t_failed - t_heard <= drv.config.feedback_timeout_s + DT + 1e-9
    drv.shutdown()


def test_foreign_v1_and_garbage_packets_are_counted():
    drv = MavlinkThrusterIO(MavlinkIoConfig())

    class Buf:
        def __init__(self):
            self.data = b""

        def write(self, b):
            self.data += b

    def packet(src_sys, src_comp, v1=False):
        b = Buf()
        m = mavlink.MAVLink(b, srcSystem=src_sys, srcComponent=src_comp)
        m.servo_output_raw_send(0, 0, *([1500] * 8), force_mavlink1=v1)
        return b.data

    drv.ingest_bytes(0.0, packet(1, 1))
    drv.ingest_bytes(0.0, packet(7, 1))
    drv.ingest_bytes(0.0, packet(1, 1, v1=True))
    good = packet(1, 1)
    drv.ingest_bytes(0.0, good[:-1] + bytes([good[-1] ^ 0xFF]))
    drv.ingest_bytes(0.0, good[:20])
    drv.ingest_bytes(0.0, b"hello")
    assert drv.packets_rx == 1
    # the corrupted packet: "crc", then the framer rescans its remaining bytes ("bad_prefix")
    assert drv.drops == {"foreign_source": 1, "mavlink1": 1, "crc": 1, "partial": 1, "bad_prefix": 2}


def test_config_and_url_errors():
    assert isinstance(make_thruster_bus(load_bus_config("sim_mavlink_udp")), MavlinkThrusterIO)
    assert parse_url("serial:/dev/ttyACM0:921600") == ("serial", "/dev/ttyACM0", 921600)
    assert parse_url("udpin:127.0.0.1:14550") == ("udpin", "127.0.0.1", 14550)
    for host in ("255.255.255.255", "192.168.2.255", "224.0.0.1", "239.255.0.1", "ff02::1", "::ffff:224.0.0.1"):
        with pytest.raises(ConfigError, match="broadcast and multicast addresses are not allowed"):
            parse_url(f"udpout:{host}:14550")  # the thruster bus talks to one board, as the operator link to one peer
    table = load_bus_config("sim_mavlink_udp")
    with pytest.raises(ConfigError, match="url"):
        make_thruster_bus({**table, "mavlink": {**table["mavlink"], "url": "tcp:nowhere"}})
    with pytest.raises(ConfigError, match="mode"):
        make_thruster_bus({**table, "mavlink": {**table["mavlink"], "mode": "telepathy"}})
    with pytest.raises(ConfigError, match="channels"):
        make_thruster_bus({**table, "mavlink": {**table["mavlink"], "channels": [1, 1, 2, 3, 4, 5, 6, 7]}})
    with pytest.raises(ConfigError, match="channels"):
        make_thruster_bus({**table, "mavlink": {**table["mavlink"], "channels": [1, 2, 3, 4, 5, 6, 7, 9]}})


def test_system_time_becomes_a_sim_clock_at_the_board_time(endpoint):
    from rov_hil.contract.messages import SimClock

    drv, board = make(endpoint, "actuator_control")
    run(drv, board, 2, ThrusterCommand(armed=1, normalized=X))  # the board learns the driver's address
    board.publish_time_sync(1.235)
    syncs: list = []
    reads = iter(range(10**6))

    def synced() -> bool:  # reads are non-blocking: on a loaded host the pty's bytes take wall time
        syncs.extend(p for p in drv.read(0.01 + next(reads) * DT) if isinstance(p, SimClock))
        return bool(syncs)

    assert wait_until(synced, timeout=10.0, poll=0.002)
    assert len(syncs) == 1 and syncs[0].t_sample == pytest.approx(1.235, abs=1e-9) and syncs[0].tick == 0
    drv.shutdown()
