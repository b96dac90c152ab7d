"""The vehicle's own processes in the real-time loop test: control node + bus driver node + simulated devices.

``rov-hil sil --realtime --bus can|mavlink`` starts the control node (``rov-hil run``), the driver
node (``rov-hil driver``, the same runtime file) and the simulated vehicle with its device firmware
on the simulated bus (DroneCAN ESCs and sensor nodes behind an slcan pty; or the MAVLink I/O board
on loopback UDP, the sensors then on their keys). Here a ground station flies that set, and each
node is killed with ``kill -9`` mid-run. Verdicts are by tick time and tick count, so a host that
stalls a process for 100 ms cannot move them; every process is reaped by pid.
"""

import json
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from flight_checks import steady
from mavlink_gcs import HOST, free_udp_port
from rov_hil.runtime.recorder import read_log
from rov_hil.runtime.timeseries import read_csv
from rov_hil_app.jobs.sil import SilOptions
from test_gcs_closed_loop import MANUAL, POSHOLD, MavProxy, needs_mavproxy

DT = 1 / 200.0
BUSES = ("can", "mavlink")


def thrust_of(trace) -> np.ndarray:
    return np.column_stack([trace[f"thrust{i}"] for i in range(1, 9)])


@pytest.mark.parametrize("bus", BUSES)
def test_kill_driver_node_control_goes_neutral_and_the_escs_stop(sil_run, bus):
    opts = SilOptions(scenario="station-keeping", duration=5.0, realtime=True, bus=bus)
    run = sil_run(opts)
    run.sleep_until(2.5)
    t_kill = run.kill("driver")
    codes = run.wait()
    run.reap()
    assert codes == {"control": 0, "firmware_sim": 0, "driver": -signal.SIGKILL}

    ctl = json.loads(run.paths.control_summary.read_text())["report"]
    log = read_log(run.paths.flight_log)
    t = log.column("/actuator/thrusters/cmd", "t_sample")
    armed = log.column("/actuator/thrusters/cmd", "armed")
    normalized = log.column("/actuator/thrusters/cmd", "normalized")
    # it flew while the driver lived (a host stall of a sensor path past its bad timeout may cost a few ticks)
    assert np.mean(armed[(t > 0.5) & (t < t_kill)] == 1) > 0.9
    after = np.flatnonzero(t > t_kill)
    assert after.size > 100
    # every thruster reported failed and neutral within 3 periods (ticks run), and from then on
    assert (armed[after[3:]] == 0).all() and not normalized[after[3:]].any()
    assert ctl["thrusters_lost_reads"] >= after.size - 3
    c = ctl["counters"]  # the sensors came through the driver too: the estimate goes bad after its timeout
    assert c["no_thruster_ticks"] >= 1 and c["no_thruster_ticks"] + c["unhealthy_ticks"] >= after.size - 3

    # the simulated ESCs: on while commands came, off once the newest is older than their timeout
    tr = read_csv(run.paths.sim_trace)
    ts, on = tr["t"], tr["esc_on"] == 1.0
    t_last = np.nanmax(ts - tr["cmd_age"])  # when the devices took their newest command
    # commands written before the kill can still be taken a little later by a simulator the host
    # delays; none can come once the writer is dead and the bus drained (far less than the timeout)
    assert t_kill - 0.5 < t_last < t_kill + opts.esc_timeout
    gap = ts - t_last
    assert on[(gap > 0) & (gap < opts.esc_timeout - DT)].all()
    assert not on[gap > opts.esc_timeout + 2 * DT].any()
    # no spike: after the newest command the ESCs hold exactly it, then drive zero
    outs = np.column_stack([tr[f"out{i}"] for i in range(1, 9)])
    held = outs[np.flatnonzero(gap >= 0)[0]]
    for row in outs[gap >= 0]:
        assert np.array_equal(row, held) or not row.any()
    thrust = np.abs(thrust_of(tr))
    assert thrust[gap > opts.esc_timeout + 0.4].max() < 0.05  # decayed with the thrusters' lag


def test_kill_control_node_the_driver_sends_neutral_within_its_timeout(sil_run):
    opts = SilOptions(scenario="station-keeping", duration=5.0, realtime=True, bus="can")
    run = sil_run(opts)
    run.sleep_until(2.5)
    t_kill = run.kill("control")
    codes = run.wait()
    run.reap()
    assert codes == {"control": -signal.SIGKILL, "firmware_sim": 0, "driver": 0}
    drv = json.loads(run.paths.driver_summary.read_text())["report"]
    took_over = [(t, why) for t, why in drv["neutral_events"] if t > t_kill - 0.5]
    assert took_over and took_over[0][1] in ("control_gone", "command_timeout")
    assert took_over[0][0] - t_kill <= opts.driver_command_timeout + 0.01
    # on the bus: the ESCs drive nothing from the driver's neutral on, long before their own timeout
    tr = read_csv(run.paths.sim_trace)
    ts = tr["t"]
    outs = np.column_stack([tr[f"out{i}"] for i in range(1, 9)])
    assert np.abs(outs[(ts > 1.0) & (ts < t_kill - 0.05)]).max() > 0.0
    assert not outs[ts > took_over[0][0] + 2 * DT].any()
    before = np.abs(outs[(ts > 1.0) & (ts < t_kill)]).max(axis=0)
    assert (np.abs(outs[ts >= t_kill]) <= before + 1e-12).all()  # no spike in between


def _processes_mentioning(text: str) -> list[int]:
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit() and int(d.name) != os.getpid():
            try:
                if text in (d / "cmdline").read_bytes().decode(errors="replace"):
                    pids.append(int(d.name))
            except OSError:
                pass
    return pids


def test_sigterm_of_the_launcher_stops_every_node(tmp_path, rov_hil_cli):
    out = tmp_path / "run"
    proc = rov_hil_cli("sil", "--realtime", "--bus", "can", "--scenario", "station-keeping", "--duration", 60,
                       "--no-plots", "--out", out)
    deadline = time.monotonic() + 60
    log = out / "flight.mcap"
    while len(_processes_mentioning(str(out))) < 3 or not log.exists() or log.stat().st_size < 20_000:
        assert time.monotonic() < deadline and proc.poll() is None  # control, firmware_sim, driver running
        time.sleep(0.1)
    os.kill(proc.pid, signal.SIGTERM)
    proc.communicate(timeout=30)
    assert proc.returncode == 130
    assert _processes_mentioning(str(out)) == []
    drv = json.loads((out / "driver_summary.json").read_text())["report"]
    assert drv["stop_reason"] == "stop_requested" and drv["neutral_written"] >= 1  # neutral last on the bus


def _until(mp, text, timeout=40.0):
    """Wait until MAVProxy printed ``text`` (it needs seconds to start on a busy host)."""
    deadline = time.monotonic() + timeout
    while text not in mp.drain():
        assert time.monotonic() < deadline and mp.p.poll() is None, mp.drain()[-2000:]
        time.sleep(0.05)


@needs_mavproxy
# CAN in the slow set: the CAN vehicle processes fly from MAVProxy in the 60 s test below, and
# are armed, driven and killed on the bus by the tests of test_vehicle_intruder.py and above
@pytest.mark.parametrize("bus", [pytest.param("can", marks=pytest.mark.slow), "mavlink"])
def test_mavproxy_flies_the_vehicle_processes(sil_run, tmp_path, bus):
    """arm, MANUAL, rc 5 1700 → forward > 0.3 m; POSHOLD holds within 5 cm; disarm → zero thrust.

    Without the harmonic disturbance: in MANUAL (open loop) its phase when the operator happens to
    arm, which a busy host shifts by seconds, would decide how far a fixed stick moves the vehicle.
    The 60 s station-keeping test below keeps it.
    """
    port = free_udp_port()
    opts = SilOptions(scenario="station-keeping", duration=120.0, realtime=True, bus=bus,
                      gcs=f"udpin:{HOST}:{port}", disturbance=False)
    run = sil_run(opts)
    for cmd, done, then in (("arm throttle; mode 19; rc 5 1700", "Mode MANUAL", 4.0),
                            ("mode 16; rc 5 1500", "Mode POSHOLD", 8.0), ("disarm", "COMPONENT_ARM_DISARM: ACCEPTED", 0.5)):
        mp = MavProxy(port, cmd, tmp_path)
        try:
            _until(mp, done)
            time.sleep(then)
        finally:
            mp.stop()
    run.reap()  # SIGTERM, control node first: each ends its run and writes its outputs
    assert run.returncodes == {"link": 0, "control": 0, "firmware_sim": 0, "driver": 0}
    log = read_log(run.paths.flight_log)
    t = log.column("/control/status", "t_sample")
    mode = log.column("/control/status", "mode")
    armed = log.column("/control/status", "armed")
    ts = read_csv(run.paths.timeseries)
    x = np.interp(t, ts["t"], ts["x"])
    y = np.interp(t, ts["t"], ts["y"])
    z = np.interp(t, ts["t"], ts["z"])
    manual = np.flatnonzero((armed == 1) & (mode == MANUAL))
    assert manual.size, "never armed in MANUAL"
    dx = x[manual[-1]] - x[manual[0]]
    assert dx > 0.3, f"moved {dx:.3f} m forward in MANUAL ({t[manual[0]]:.2f} .. {t[manual[-1]]:.2f} s)"
    hold = np.flatnonzero((armed == 1) & (mode == POSHOLD))
    assert hold.size
    settled = hold[t[hold] >= t[hold[0]] + 3.0]  # brake and settle, then hold
    assert settled.size > 200
    p = np.column_stack([x, y, z])[settled]
    drift = float(np.max(np.linalg.norm(p - p[0], axis=1)))
    # 5 cm where the loop ran on time; a host that stalls the control loop while the simulated
    # vehicle moves on costs position, counted and bounded three times wider (still holding)
    stalled = int((~steady(log)[settled]).sum())
    assert drift <= (0.05 if stalled == 0 else 0.15), f"POSHOLD drift {drift:.3f} m, {stalled} ticks after a stall"
    off = np.flatnonzero(t > t[hold[-1]])
    assert off.size and (armed[off] == 0).all()
    tc = log.column("/actuator/thrusters/cmd", "t_sample")
    u = log.column("/actuator/thrusters/cmd", "normalized")
    assert not u[tc > t[hold[-1]]].any()  # disarmed: zero thrust from the next tick on
    assert not u[tc < t[manual[0]]].any()  # and nothing before the operator armed it
    print(f"{bus}: forward {dx:.3f} m, POSHOLD drift {100 * drift:.1f} cm ({stalled} ticks after a stall)")


@pytest.mark.slow
@needs_mavproxy
@pytest.mark.parametrize("bus", BUSES)
def test_the_vehicle_set_keeps_station_for_60_s_armed_from_a_ground_station(sil_run, tmp_path, bus):
    """MAVProxy arms in POSHOLD; the control node + driver node on the simulated bus hold station 60 s."""
    port = free_udp_port()
    opts = SilOptions(scenario="station-keeping", duration=200.0, realtime=True, bus=bus,
                      gcs=f"udpin:{HOST}:{port}")
    run = sil_run(opts)
    mp = MavProxy(port, "mode 16; arm throttle", tmp_path)
    try:
        _until(mp, "ARMED")
        t_armed = run.run_time()
        run.sleep_until(t_armed + 63.0)
    finally:
        mp.stop()
    run.reap()
    assert run.returncodes == {"link": 0, "control": 0, "firmware_sim": 0, "driver": 0}
    log = read_log(run.paths.flight_log)
    t = log.column("/control/status", "t_sample")
    hold = np.flatnonzero((log.column("/control/status", "armed") == 1)
                          & (log.column("/control/status", "mode") == POSHOLD))
    assert hold.size and t[hold[-1]] - t[hold[0]] >= 60.0  # armed in POSHOLD for the whole minute
    assert np.all(np.diff(hold) == 1)  # and never dropped out of it
    ts = read_csv(run.paths.timeseries)
    sel = (ts["t"] >= t[hold[0]] + 3.0) & (ts["t"] <= t[hold[-1]])
    p = np.column_stack([ts["x"], ts["y"], ts["z"]])[sel]
    drift = float(np.max(np.linalg.norm(p - p[0], axis=1)))
    assert drift <= 0.05, f"drift {drift:.3f} m over {t[hold[-1]] - t[hold[0]]:.0f} s"
    print(f"{bus}: held {t[hold[-1]] - t[hold[0]]:.1f} s armed in POSHOLD, drift {100 * drift:.1f} cm")
