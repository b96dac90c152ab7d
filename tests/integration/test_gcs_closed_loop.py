"""Ground stations fly the simulated vehicle in real time.

The control loop is the real one of ``rov-hil sil --realtime --gcs URL``
(:class:`rov_hil_app.jobs.operator.RealtimeGcsRun`: OperatorSession = operator link + ControlCore with
the mode machine, the in-process simulated vehicle, a wall clock) running in a background thread;
the ground station is MAVProxy (a child process, non-interactive, ``--cmd``) or a plain pymavlink
client, over loopback UDP. Every check reads the *true* pose of the simulated plant.

Each run is a few seconds of wall time; timeouts are shortened through an operator config copy
where the default (5 s GCS, 3 s pilot) would only make the test slower.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from mavlink_gcs import Gcs
from rov_hil.config import find_config
from rov_hil.supervisor.types import FAILSAFE_BIT
from rov_hil_app.jobs.operator import RealtimeGcsRun, run_realtime_with_gcs

HOST = "127.0.0.1"
URL = f"udpin:{HOST}:0"  # the link binds a free port; clients send to it
PASSPHRASE = "closed loop test passphrase"
MANUAL, POSHOLD = 19, 16
MAVPROXY = Path(sys.executable).parent / "mavproxy.py"
needs_mavproxy = pytest.mark.skipif(not MAVPROXY.exists(), reason="MAVProxy is not installed next to python")

T, ETA, NORM, FORCE, TAU, ARMED, MODE, FAILSAFE, REQUESTS, LATE, GCS_HB, STICKS = range(12)


# --- helpers --------------------------------------------------------------------------------
def operator_config(tmp_path, *replacements) -> str:
    """A copy of config/operator/default.toml with ``(old, new)`` text replacements applied."""
    _, text = find_config("default", "operator")
    for old, new in replacements:
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    path = tmp_path / "operator.toml"
    path.write_text(text)
    return str(path)


def signing_config(tmp_path, *more) -> str:
    key = tmp_path / "signing.key"
    key.write_text(PASSPHRASE + "\n")
    return operator_config(tmp_path, ('signing_passphrase_file = ""', f'signing_passphrase_file = "{key}"'), *more)


class MavProxy:
    """``mavproxy.py --master=udpout:... --non-interactive --cmd=...`` as a child process."""

    def __init__(self, port, cmd, cwd):
        argv = [sys.executable, str(MAVPROXY), f"--master=udpout:{HOST}:{port}", "--no-state",
                "--source-system=255", "--non-interactive", f"--cmd={cmd}"]
        self.p = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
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
        return self.out.decode(errors="replace")

    def stop(self):
        """Terminate this process by its pid (bounded), kill if it does not go."""
        if self.p.poll() is None:
            self.p.terminate()
            try:
                self.p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait(timeout=5)
        self.drain()
        self.p.stdout.close()


def surge_force(stick):
    """[N] MANUAL body X force of a forward stick: default dead band 0.05 rescaled, 60 N at full."""
    return 60.0 * (stick - 0.05) / (1.0 - 0.05)


def latest(run, col):
    row = run.latest
    return None if row is None else row[col]


def pose_spread(res, t0, t1):
    """Largest distance [m] of the true position from its value at t0, over [t0, t1]."""
    sel = (res.t >= t0) & (res.t <= t1)
    p = res.eta[sel, :3]
    return float(np.max(np.linalg.norm(p - p[0], axis=1)))


def check_disarm_on_next_tick(res):
    """The tick that received the DISARM (the last request) already commands zero thrust."""
    k = int(np.flatnonzero(res.armed == 1)[-1]) + 1  # first disarmed tick after flying
    assert k < res.ticks
    assert res.requests[k] >= 1  # the request reached the core in that very tick
    assert np.all(res.normalized[k] == 0) and np.all(res.force[k] == 0)
    assert np.any(res.normalized[k - 1] != 0)  # it was producing thrust the tick before
    return k


# --- MAVProxy -------------------------------------------------------------------------------
@needs_mavproxy
def test_mavproxy_arms_drives_forward_holds_and_disarms(vehicle, tmp_path):
    """arm, mode 19 (MANUAL), rc 5 1700 → forward; mode 16 (POSHOLD) holds; disarm → zero thrust."""
    with RealtimeGcsRun(vehicle, URL, seed=1) as run:
        run.start(duration=90.0)
        port = run.link.local_address[1]
        mp = MavProxy(port, "arm throttle; mode 19; rc 5 1700", tmp_path)
        try:
            ok = run.wait_for(lambda r: latest(r, ARMED) == 1 and latest(r, MODE) == MANUAL
                              and latest(r, TAU)[0] > 0, 30.0)
            assert ok, mp.drain()[-2000:]
            assert latest(run, TAU)[0] == pytest.approx(surge_force(0.5))  # rc 5 1700 → x = 0.5
            x0 = latest(run, ETA)[0]
            run.sleep(2.0)
            dx = latest(run, ETA)[0] - x0
            assert dx > 0.2, f"moved {dx:.3f} m forward in 2 s"
        finally:
            mp.stop()
        mp = MavProxy(port, "mode 16; rc 5 1500", tmp_path)
        try:
            assert run.wait_for(lambda r: latest(r, MODE) == POSHOLD, 30.0), mp.drain()[-2000:]
            t_switch = latest(run, T)
            run.sleep(5.0)  # brake, settle, hold
            res = run.result()
            drift = pose_spread(res, t_switch + 2.0, res.t[-1])
            assert latest(run, ARMED) == 1 and latest(run, MODE) == POSHOLD
            assert drift <= 0.05, f"POSHOLD drift {drift:.3f} m"
        finally:
            mp.stop()
        mp = MavProxy(port, "disarm", tmp_path)
        try:
            assert run.wait_for(lambda r: latest(r, ARMED) == 0, 30.0), mp.drain()[-2000:]
            run.sleep(0.05)
        finally:
            mp.stop()
        res = run.result()
        run.stop()
    check_disarm_on_next_tick(res)
    assert res.link_stats.get("accepted", 0) > 0
    print(f"MAVProxy: forward {dx:.3f} m in 2 s, POSHOLD drift {100 * drift:.1f} cm over "
          f"{res.t[-1] - t_switch - 2.0:.1f} s, overruns {res.overruns}/{res.ticks}")


# --- pymavlink --------------------------------------------------------------------------------
def test_pymavlink_manual_control_drives_forward_holds_and_disarms(vehicle, mavutil):
    with RealtimeGcsRun(vehicle, URL, seed=2) as run:
        run.start(duration=60.0)
        gcs = Gcs(mavutil, run.link.local_address[1])
        try:
            gcs.set_mode(MANUAL)
            gcs.arm()
            assert run.wait_for(lambda r: latest(r, ARMED) == 1 and latest(r, MODE) == MANUAL, 5.0)
            assert gcs.wait(lambda g: any(a.command == 400 and a.result == 0 for a in g.received("COMMAND_ACK")), 2.0)
            x0 = latest(run, ETA)[0]
            gcs.sticks = (500, 0, 500, 0)  # half forward
            assert run.wait_for(lambda r: latest(r, TAU)[0] > 0, 2.0)
            assert latest(run, TAU)[0] == pytest.approx(surge_force(0.5))
            run.sleep(2.0)
            dx = latest(run, ETA)[0] - x0
            assert dx > 0.2, f"moved {dx:.3f} m forward in 2 s"
            gcs.sticks = (0, 0, 500, 0)
            gcs.set_mode(POSHOLD)
            assert run.wait_for(lambda r: latest(r, MODE) == POSHOLD, 2.0)
            t_switch = latest(run, T)
            run.sleep(4.5)
            res = run.result()
            drift = pose_spread(res, t_switch + 1.5, res.t[-1])
            assert drift <= 0.05, f"POSHOLD drift {drift:.3f} m"
            # the GCS sees the vehicle: a sub, armed, in POSHOLD, with its position
            hb = gcs.received("HEARTBEAT")[-1]
            assert hb.type == gcs.mavlink.MAV_TYPE_SUBMARINE and hb.custom_mode == POSHOLD
            assert hb.base_mode & gcs.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            lp = gcs.received("LOCAL_POSITION_NED")[-1]
            assert lp.x == pytest.approx(res.eta[-1, 0], abs=0.05)
            ss = gcs.received("SYS_STATUS")[-1]
            assert 0 < ss.load < 1000  # per mille of the period the loop spent, poll to allocation
            gcs.arm(0)
            assert run.wait_for(lambda r: latest(r, ARMED) == 0, 2.0)
            run.sleep(0.05)
            res = run.result()
        finally:
            gcs.close()
        run.stop()
    check_disarm_on_next_tick(res)
    print(f"pymavlink: forward {dx:.3f} m in 2 s, POSHOLD drift {100 * drift:.1f} cm, "
          f"overruns {res.overruns}/{res.ticks}, lateness p99 {1e3 * np.quantile(res.lateness, 0.99):.2f} ms")


# --- security ---------------------------------------------------------------------------------
def test_signing_unsigned_refused_signed_flies(vehicle, mavutil, tmp_path):
    from drivers.mavlink.operator_link import key_from_passphrase

    cfg = signing_config(tmp_path)
    with RealtimeGcsRun(vehicle, URL, seed=3, operator_config=cfg) as run:
        run.start(duration=30.0)
        port = run.link.local_address[1]
        plain = Gcs(mavutil, port)
        try:
            plain.set_mode(POSHOLD)
            plain.arm()
            run.sleep(0.5)
            assert latest(run, ARMED) == 0 and latest(run, MODE) == MANUAL
            assert run.link.drops["unsigned"] >= 3  # heartbeat, sticks, mode, arm: all dropped
            assert not plain.received("HEARTBEAT")  # and nothing is sent back to it
        finally:
            plain.close()
        good = Gcs(mavutil, port, key=key_from_passphrase(PASSPHRASE))
        try:
            good.set_mode(POSHOLD)
            good.arm()
            assert run.wait_for(lambda r: latest(r, ARMED) == 1 and latest(r, MODE) == POSHOLD, 3.0)
            assert good.wait(lambda g: len(g.received("HEARTBEAT")) > 0, 2.0)  # signed telemetry verified
        finally:
            good.close()
        run.stop()


def test_gcs_silence_fires_failsafe_despite_a_stray_heartbeat(vehicle, mavutil, tmp_path):
    """GCS heartbeats stop; sysid 42 keeps sending them: POSHOLD within timeout + one tick."""
    timeout = 1.0
    cfg = operator_config(tmp_path, ("timeout_s = 5.0", f"timeout_s = {timeout}"))
    with RealtimeGcsRun(vehicle, URL, seed=4, operator_config=cfg) as run:
        run.start(duration=30.0)
        port = run.link.local_address[1]
        gcs = Gcs(mavutil, port)
        rogue = Gcs(mavutil, port, sysid=42, sticks=None)
        try:
            gcs.set_mode(MANUAL)
            gcs.arm()
            assert run.wait_for(lambda r: latest(r, ARMED) == 1 and latest(r, MODE) == MANUAL, 3.0)
            t_armed = latest(run, T)
            # the timeout counts from arming at the earliest: stop after a heartbeat that came later
            assert run.wait_for(lambda r: latest(r, GCS_HB) > t_armed, 2.0)
            gcs.heartbeat = False  # sticks continue, heartbeats stop; the rogue's go on
            assert latest(run, FAILSAFE) == 0
            assert run.wait_for(lambda r: latest(r, FAILSAFE) & 1, timeout + 3.0)
            run.sleep(0.05)
            res = run.result()
        finally:
            gcs.close()
            rogue.close()
        run.stop()
    k = int(np.flatnonzero(res.failsafe & 1)[0])
    hb_last = res.gcs_heartbeat_t[k]  # poll time of the last GCS heartbeat (the rogue's do not count)
    assert hb_last > t_armed
    delay = res.t[k] - hb_last
    # it fires on the first tick past the timeout (by tick time: a host stall that skips ticks
    # moves the tick, not the rule)
    assert timeout < delay and res.t[k - 1] - hb_last <= timeout, f"failsafe {delay:.4f} s after the last heartbeat"
    assert res.mode[k] == POSHOLD and res.armed[k] == 1  # the configured action (poshold), at once
    assert run.link.drops["not_allowed_sysid"] > 0
    print(f"GCS failsafe {delay:.4f} s after the last GCS heartbeat (timeout {timeout} s, tick {run.dt} s)")


# --- failsafes and POSHOLD ----------------------------------------------------------------
def test_pilot_silence_in_manual_goes_neutral(vehicle, mavutil, tmp_path):
    timeout = 1.0
    cfg = operator_config(tmp_path, ("timeout_s = 3.0", f"timeout_s = {timeout}"))
    with RealtimeGcsRun(vehicle, URL, seed=5, operator_config=cfg) as run:
        run.start(duration=30.0)
        gcs = Gcs(mavutil, run.link.local_address[1])
        try:
            gcs.set_mode(MANUAL)
            gcs.arm()
            assert run.wait_for(lambda r: latest(r, ARMED) == 1, 3.0)
            gcs.sticks = (600, 0, 500, 0)
            assert run.wait_for(lambda r: latest(r, TAU)[0] > 0, 2.0)
            t_last = time.monotonic()
            gcs.sticks = None  # the pilot's input stops (the GCS heartbeat goes on)
            assert run.wait_for(lambda r: latest(r, FAILSAFE) & 2, timeout + 2.0)
            waited = time.monotonic() - t_last
            run.sleep(0.3)
            res = run.result()
        finally:
            gcs.close()
        run.stop()
    k = int(np.flatnonzero(res.failsafe & 2)[0])
    assert np.all(res.tau[k:] == 0) and np.all(res.normalized[k:] == 0)  # neutral from the first tick on
    assert np.all(res.armed[k:] == 1) and np.all(res.mode[k:] == MANUAL)  # still armed, the pilot can resume
    assert res.tau[k - 1, 0] == pytest.approx(surge_force(0.6))  # the last stick held until then
    # it fires on the first tick past the timeout after the last stick input that arrived (by tick
    # time: a host stall that skips ticks moves the tick, not the rule)
    heard = np.flatnonzero(~np.isnan(res.sticks[:k, 0]))
    t_input = res.t[heard[-1]]
    assert res.t[k] - t_input > timeout and res.t[k - 1] - t_input <= timeout
    print(f"pilot-input failsafe after {waited:.3f} s of silence (timeout {timeout} s)")


def test_poshold_release_stays_where_released(vehicle, mavutil):
    with RealtimeGcsRun(vehicle, URL, seed=6) as run:
        run.start(duration=30.0)
        gcs = Gcs(mavutil, run.link.local_address[1])
        try:
            gcs.set_mode(POSHOLD)
            gcs.arm()
            assert run.wait_for(lambda r: latest(r, ARMED) == 1 and latest(r, MODE) == POSHOLD, 3.0)
            run.sleep(0.5)
            gcs.sticks = (0, 1000, 500, 0)  # full right: the setpoint moves right
            assert run.wait_for(lambda r: latest(r, STICKS)[1] == 1.0, 1.0)
            run.sleep(2.5)
            gcs.sticks = (0, 0, 500, 0)  # release
            assert run.wait_for(lambda r: latest(r, STICKS)[1] == 0.0, 1.0)
            run.sleep(5.2)
            res = run.result()
        finally:
            gcs.close()
        run.stop()
    right = np.flatnonzero(res.sticks[:, 1] == 1.0)
    k0 = right[0]  # first full-right tick
    k_rel = right[-1] + int(np.flatnonzero(res.sticks[right[-1]:, 1] == 0.0)[0])  # first centred one after
    start, released = res.eta[k0, :2], res.eta[k_rel, :2]
    k5 = int(np.searchsorted(res.t, res.t[k_rel] + 5.0))
    assert k5 < res.ticks
    moved = released[1] - start[1]
    err = float(np.linalg.norm(res.eta[k5, :2] - released))
    timing = (f"loop: {res.overruns} overruns, {res.skipped} ticks skipped, latest start "
              f"{1e3 * res.lateness.max():.1f} ms late")
    # a host too busy for the loop makes the OVERRUN failsafe disarm the vehicle (100 late ticks in
    # a row by default), which then drifts with the current: its reaction is what must hold then
    k_hold = int(np.flatnonzero((res.armed == 1) & (res.mode == POSHOLD))[0])  # armed in POSHOLD
    out = np.flatnonzero((res.armed[k_hold:k5 + 1] != 1) | (res.mode[k_hold:k5 + 1] != POSHOLD))
    if out.size:
        k = k_hold + int(out[0])
        what = (f"left POSHOLD at {res.t[k]:.3f} s (release at {res.t[k_rel]:.3f} s): armed {res.armed[k]}, "
                f"mode {res.mode[k]}, failsafe bits {res.failsafe[k]}, {err:.3f} m from the release point "
                f"5 s later; {timing}; events {res.events}")
        assert res.failsafe[k] & FAILSAFE_BIT["overrun"], what  # nothing else may take it out of POSHOLD here
        assert np.all(res.armed[k:] == 0) and np.all(res.normalized[k:] == 0), what  # disarmed, no thrust
        assert any(e == "disarmed (failsafe overrun)" for _, e in res.events), what
        print(f"POSHOLD release: {what}")
        return
    assert moved > 0.3, f"moved {moved:.3f} m right; {timing}"
    assert err <= 0.05, f"{err:.3f} m from the release point 5 s later, armed in POSHOLD throughout; {timing}"
    print(f"POSHOLD release: moved {moved:.3f} m, {100 * err:.1f} cm from the release point 5 s later ({timing})")


# --- parameters ---------------------------------------------------------------------------
def test_param_set_changes_the_live_controller(vehicle, mavutil):
    with RealtimeGcsRun(vehicle, URL, seed=7) as run:
        controller = run.core.controller
        old = float(controller.gains.k_pd[0])
        new = old * 1.5 + 1.0
        run.start(duration=20.0)
        gcs = Gcs(mavutil, run.link.local_address[1])
        try:
            gcs.do(lambda mav: mav.param_request_read_send(1, 1, b"ASMC_KPD_X", -1))
            assert gcs.wait(lambda g: g.received("PARAM_VALUE"), 2.0)
            assert gcs.received("PARAM_VALUE")[0].param_value == pytest.approx(old, rel=1e-6)
            ticks = run.ticks
            gcs.do(lambda mav: mav.param_set_send(1, 1, b"ASMC_KPD_X", new, mavutil.mavlink.MAV_PARAM_TYPE_REAL32))
            assert gcs.wait(lambda g: len(g.received("PARAM_VALUE")) >= 2, 2.0)
            assert run.ticks > ticks  # applied by the running loop
            assert gcs.received("PARAM_VALUE")[1].param_value == pytest.approx(new, rel=1e-6)
            assert float(controller.gains.k_pd[0]) == pytest.approx(new, rel=1e-6)
            assert run.core.controller is controller  # the live controller, not a copy
            gcs.do(lambda mav: mav.param_set_send(1, 1, b"ASMC_KPD_X", 1e6, mavutil.mavlink.MAV_PARAM_TYPE_REAL32))
            assert gcs.wait(lambda g: len(g.received("PARAM_VALUE")) >= 3, 2.0)
            assert gcs.received("PARAM_VALUE")[2].param_value == pytest.approx(new, rel=1e-6)  # old value kept
            assert float(controller.gains.k_pd[0]) == pytest.approx(new, rel=1e-6)
            assert gcs.wait(lambda g: any("ASMC_KPD_X" in m.text and "refused" in m.text
                                          for m in g.received("STATUSTEXT")), 2.0)
        finally:
            gcs.close()
        run.stop()
    assert run.link.stats["param_refused"] == 1


# --- the blocking entry point -------------------------------------------------------------
def test_run_realtime_with_gcs_is_bounded_and_stoppable(vehicle):
    stop = threading.Event()
    w0 = time.monotonic()
    res = run_realtime_with_gcs(vehicle, URL, 0.3, seed=8)
    # bounded by its duration; every deadline run or counted as skipped (a host stall skips some,
    # the stall over the end included)
    n = int(np.ceil(0.3 * vehicle.control_rate_hz))
    assert res.stop_reason == "duration" and res.ticks <= n and res.ticks + res.skipped >= n - 1
    assert np.all(res.armed == 0) and np.all(res.normalized == 0)  # nothing arms by itself
    assert res.eta.shape == (res.ticks, 6) and np.all(np.diff(res.t) > 0)
    stop.set()
    res = run_realtime_with_gcs(vehicle, URL, 30.0, seed=8, stop=stop)
    assert res.stop_reason == "stopped" and res.ticks == 0
    assert time.monotonic() - w0 < 5.0


# --- the control node takes the session in the core's place --------------------------------
def test_session_runs_inside_the_control_node(vehicle, mavutil):
    """``ControlNode(session, hardware, ...)``: the node's loop calls the session like a core."""
    from rov_hil.runtime.assembly import CoreSpec, build_core
    from rov_hil_app.jobs.operator import make_operator_session
    from rov_hil_app.hardware import load_backend
    from rov_hil.runtime.clock import WallClock
    from rov_hil.runtime.node import ControlNode

    dt = 1.0 / vehicle.control_rate_hz
    core = build_core(CoreSpec(scenario="station-keeping", estimator="truth", operator="default",
                               truth_stale_s=10 * dt), vehicle)
    hw = load_backend("inprocess")(vehicle, conditions="paper", seed=9)
    session = make_operator_session(core, URL)
    gcs = Gcs(mavutil, session.link.local_address[1])
    node = ControlNode(session, hw, period=dt, vehicle_id="rov1", max_ticks=int(1.0 / dt))
    try:
        gcs.set_mode(POSHOLD)
        gcs.arm()
        node.configure()
        node.activate()
        report = node.run(WallClock(dt))
        assert report.ticks + report.loop["skipped"] == int(1.0 / dt)  # every deadline run or counted
        assert core.armed and core.mode == POSHOLD and session.armed  # attribute passthrough
        assert report.counters["controller_faults"] == 0 and report.neutral_while_armed == 0
        session.disarm()  # a local disarm reaches the mode machine on the next tick
        out = session.update(1.0, dt, hw.read(1.0, dt))
        assert not out.decision.armed and out.command.armed == 0 and np.all(out.command.normalized == 0)
    finally:
        node.shutdown()
        session.close()
        gcs.close()
    acks = [(a.command, a.result) for a in gcs.received("COMMAND_ACK")]
    assert (400, 0) in acks and (11, 0) in acks  # ARM_DISARM and SET_MODE accepted
    assert len(gcs.received("LOCAL_POSITION_NED")) >= 5  # 10 Hz telemetry from the node's ticks
