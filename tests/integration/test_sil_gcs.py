"""`rov-hil sil --realtime --gcs URL`: a ground station flies the two-process loop test while it runs.

The launcher starts the control node (with the MAVLink operator link) and the simulated vehicle as
separate processes on loopback Zenoh; a plain pymavlink client arms it, drives it forward with
MANUAL_CONTROL and disarms it. What the vehicle did is read back from the run's timeseries.csv.
"""

import json
import time

import numpy as np
import pytest

from mavlink_gcs import HOST, free_udp_port
from rov_hil.runtime.timeseries import read_csv
from rov_hil_app.jobs.simulate import acceptance_exit_code


def wait_for(conn, kind, pred, timeout):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = conn.recv_match(type=kind, blocking=True, timeout=0.1)
        if m is not None and pred(m):
            return m
    return None


def test_ground_station_arms_drives_and_disarms_the_loop_test(tmp_path, rov_hil_cli):
    from pymavlink import mavutil

    port = free_udp_port()
    out = tmp_path / "run"
    proc = rov_hil_cli("sil", "--realtime", "--scenario", "station-keeping", "--duration", 16, "--estimator", "truth",
                       "--no-plots", "--gcs", f"udpin:{HOST}:{port}", "--out", out)
    conn = None
    try:
        conn = mavutil.mavlink_connection(f"udpout:{HOST}:{port}", source_system=255, source_component=190,
                                          dialect="ardupilotmega")
        mav = conn.mav
        armed_flag = mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        hb = None
        deadline = time.monotonic() + 40.0
        while hb is None and time.monotonic() < deadline and proc.poll() is None:
            mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            mav.manual_control_send(1, 0, 0, 500, 0, 0)
            hb = wait_for(conn, "HEARTBEAT", lambda m: m.type == mavutil.mavlink.MAV_TYPE_SUBMARINE, 0.5)
        assert hb is not None, "the vehicle never sent a heartbeat"
        assert not hb.base_mode & armed_flag  # nothing arms by itself

        def pump(seconds, x=0):
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                mav.manual_control_send(1, x, 0, 500, 0, 0)
                conn.recv_match(blocking=True, timeout=0.05)

        mav.set_mode_send(1, mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 19)  # MANUAL
        pump(0.3)
        mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        ack = wait_for(conn, "COMMAND_ACK", lambda m: m.command == 400, 3.0)
        assert ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
        pump(2.5, x=600)  # forward stick
        pump(0.5)
        mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0)
        ack = wait_for(conn, "COMMAND_ACK", lambda m: m.command == 400, 3.0)
        assert ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
        pump(0.5)
        stdout, _ = proc.communicate(timeout=90)
    finally:
        if conn is not None:
            conn.close()
    s = json.loads((out / "summary.json").read_text())
    # 0, or 1 when a check failed (on a loaded host: the real-time timing checks); never a crash
    assert proc.returncode == acceptance_exit_code(s["acceptance"]), stdout
    ts = read_csv(out / "timeseries.csv")
    armed = ts["armed"] == 1
    assert armed.any()
    first, last = np.flatnonzero(armed)[[0, -1]]
    assert ts["x"][last] - ts["x"][first] > 0.2, "the forward stick moved the vehicle forward"
    after = np.arange(len(ts["t"])) > last
    assert after.any()
    u_cmd = np.column_stack([ts[f"u_cmd{i}"] for i in range(1, 9)])
    assert np.all(u_cmd[after] == 0.0)  # disarmed: zero thrust from the next tick on
    assert np.all(u_cmd[:first] == 0.0)  # and nothing before the operator armed it
