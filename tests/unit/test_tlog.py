"""The operator link's .tlog: both directions, in the format pymavlink reads, never a crash."""

from __future__ import annotations

import math
import struct

import pytest

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drivers.mavlink.operator_link import LinkSettings, OperatorLink
from drivers.mavlink.tlog import Tlog
from mavlink_gcs import read_tlog
from rov_hil.supervisor import ModeMachine, ModeSettings, mode_parameters
from test_operator_link import HOST, Gcs, arm_cmd, cycle, hello, settle

WALL = 1_800_000_000.25  # [s] Unix time the link stamps with


def test_tlog_holds_both_directions_as_pymavlink_reads_it(tmp_path, mavutil):
    machine = ModeMachine(ModeSettings(stick_deadband=0.0))
    path = tmp_path / "logs" / "link.tlog"
    with OperatorLink(LinkSettings(url=f"udpin:{HOST}:0"), parameters=mode_parameters(machine),
                      wall_clock=lambda: WALL, tlog_path=path) as link:
        gcs = Gcs(link.local_address)
        hello(gcs, link, machine)
        gcs.raw(b"\xfd\x09garbage")  # not a packet: counted by the link, not logged
        arm_cmd(gcs)
        settle()
        _, d = cycle(link, machine, 0.1)
        assert d.armed
        gcs.receive(0.1)
        gcs.close()
        counts = (link.tlog.received, link.tlog.sent)
    assert link.tlog.closed
    raw = path.read_bytes()
    assert struct.unpack(">Q", raw[:8])[0] == int(WALL * 1e6)  # 8-byte big-endian µs before each packet
    msgs = read_tlog(mavutil, path)
    assert len(msgs) == sum(counts)
    kinds = [(m.get_type(), m.get_srcSystem()) for m in msgs]
    assert ("HEARTBEAT", 255) in kinds and ("HEARTBEAT", 1) in kinds
    arm = [m for m in msgs if m.get_type() == "COMMAND_LONG"]
    assert len(arm) == 1 and arm[0].command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and arm[0].param1 == 1
    ack = [m for m in msgs if m.get_type() == "COMMAND_ACK"]
    assert [(a.command, a.result) for a in ack] == [(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_RESULT_ACCEPTED)]
    assert all(abs(m._timestamp - WALL) < 1e-6 for m in msgs)
    assert counts[0] == 2 and counts[1] >= 4  # in: heartbeat, arm; out: at least heartbeats, ack, telemetry


class _Broken:
    def write(self, data):
        raise OSError(28, "No space left on device")

    def flush(self):
        raise OSError(28, "No space left on device")

    def close(self):
        pass


def test_a_failing_tlog_is_counted_and_the_link_goes_on(tmp_path):
    machine = ModeMachine(ModeSettings(stick_deadband=0.0))
    with OperatorLink(LinkSettings(url=f"udpin:{HOST}:0"), parameters=mode_parameters(machine),
                      tlog_path=tmp_path / "link.tlog") as link:
        link.tlog._f = _Broken()  # the disk fills up
        gcs = Gcs(link.local_address)
        hello(gcs, link, machine)
        arm_cmd(gcs)
        settle()
        _, d = cycle(link, machine, 0.1)
        assert d.armed and link.tlog.errors == 1 and link.tlog.closed
        assert link.tlog.error == f"{tmp_path / 'link.tlog'}: [Errno 28] No space left on device"
        assert [m.get_type() for m in gcs.receive(0.2) if m.get_type() == "COMMAND_ACK"] == ["COMMAND_ACK"]
        gcs.close()


def test_a_tlog_that_cannot_be_created_is_one_clear_error_and_no_link(tmp_path):
    (tmp_path / "logs").write_text("a file where the folder should be")
    path = tmp_path / "logs" / "link.tlog"
    link = OperatorLink(LinkSettings(url=f"udpin:{HOST}:0"), tlog_path=path)
    with pytest.raises(OSError, match=f"cannot write the tlog {path}: "):
        link.open()
    assert link.transport is None and link.tlog is None


def test_tlog_replaces_an_old_file(tmp_path):
    path = tmp_path / "x.tlog"
    path.write_bytes(b"old run")
    log = Tlog(path, lambda: 1.0)
    log.write(b"\xfe\x00", sent=True)
    log.close()
    assert path.read_bytes() == struct.pack(">Q", 1_000_000) + b"\xfe\x00"


def test_foreign_packets_are_logged_within_their_budget_and_counted_beyond(tmp_path):
    """A token bucket on the wall clock: one second's worth at once, then foreign_per_s a second;
    the vehicle's own and an allowed ground station's packets are never held back."""
    now = [100.0]
    log = Tlog(tmp_path / "x.tlog", lambda: now[0], foreign_per_s=10.0)
    for _ in range(25):
        log.write(b"\xfe\x01", sent=False, foreign=True)
    assert (log.received, log.foreign_not_logged) == (10, 15)  # the burst, the rest counted
    for _ in range(5):
        log.write(b"\xfe\x02", sent=False)  # an allowed ground station's
        log.write(b"\xfe\x03", sent=True)
    assert (log.received, log.sent, log.foreign_not_logged) == (15, 5, 15)
    now[0] += 0.5  # half a second refills five
    for _ in range(8):
        log.write(b"\xfe\x01", sent=False, foreign=True)
    assert (log.received, log.foreign_not_logged) == (20, 18)
    now[0] += 60.0  # a long quiet spell refills one second's worth, not sixty
    for _ in range(30):
        log.write(b"\xfe\x01", sent=False, foreign=True)
    assert (log.received, log.foreign_not_logged) == (30, 38)
    log.close()
    assert len((tmp_path / "x.tlog").read_bytes()) == (30 + 5) * 10  # 8-byte stamp + 2-byte packet each


def test_a_flood_from_a_foreign_system_cannot_grow_the_tlog_beyond_its_budget(tmp_path, mavutil):
    """500 HEARTBEATs from system 77 (not on the allow-list) at one wall-clock instant: 50 logged
    (the default budget's burst), 450 counted; the ground station's packets all logged."""
    machine = ModeMachine(ModeSettings(stick_deadband=0.0))
    path = tmp_path / "link.tlog"
    with OperatorLink(LinkSettings(url=f"udpin:{HOST}:0"), parameters=mode_parameters(machine),
                      wall_clock=lambda: WALL, tlog_path=path) as link:
        gcs, intruder = Gcs(link.local_address), Gcs(link.local_address, sysid=77)
        hello(gcs, link, machine)
        for i in range(500):
            intruder.tx.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            if i % 50 == 49:
                settle()
                cycle(link, machine, 0.01 * i, send=False)  # read them before the socket's buffer fills
        arm_cmd(gcs)
        settle()
        _, d = cycle(link, machine, 6.0)
        assert d.armed
        seen = link.stats["packets"]
        counts = (link.tlog.received, link.tlog.foreign_not_logged)
        gcs.close()
        intruder.close()
    msgs = read_tlog(mavutil, path)
    received = [m for m in msgs if m.get_srcSystem() != 1]
    assert sum(m.get_srcSystem() == 77 for m in received) == 50 == counts[0] - 2
    assert [m.get_type() for m in received if m.get_srcSystem() == 255] == ["HEARTBEAT", "COMMAND_LONG"]
    assert counts == (52, 450) and seen == 502  # every packet that decoded is logged or counted


def test_the_foreign_budget_survives_odd_clocks_and_refuses_a_bad_rate(tmp_path):
    now = [50.0]
    log = Tlog(tmp_path / "y.tlog", lambda: now[0], foreign_per_s=0.5)  # below one a second: one at a time
    log.write(b"\xfe\x01", sent=False, foreign=True)
    log.write(b"\xfe\x01", sent=False, foreign=True)
    assert (log.received, log.foreign_not_logged) == (1, 1)
    now[0] = 40.0  # the wall clock steps back: no refill, and none lost when it returns
    log.write(b"\xfe\x01", sent=False, foreign=True)
    now[0] = 52.0  # two seconds after the first reading: one token
    log.write(b"\xfe\x01", sent=False, foreign=True)
    assert (log.received, log.foreign_not_logged) == (2, 2)
    now[0] = math.nan  # a NaN reading refills nothing (and no token is left to log it with)
    log.write(b"\xfe\x01", sent=False, foreign=True)
    now[0] = 54.0  # two seconds after 52: one token, as if the NaN had not been
    log.write(b"\xfe\x01", sent=False, foreign=True)
    assert (log.received, log.foreign_not_logged) == (3, 3)
    log.close()
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="foreign_per_s must be a positive number"):
            Tlog(tmp_path / "z.tlog", lambda: 1.0, foreign_per_s=bad)
    assert not (tmp_path / "z.tlog").exists()  # refused before the file opens
