"""The operator link as its own process: ``rov-hil sil --realtime --gcs URL`` starts ``rov-hil link``.

A plain pymavlink ground station talks to the link node; the link relays over Zenoh to the control
node, whose mode machine decides and whose parameter table answers. The link signs, so the
failsafe parameters are the authenticated operator's to set. The parameter protocol is checked end
to end (list, set, refusal), then the link node is killed with ``kill -9`` and the control node's
GCS failsafe must act as the ground station configured it. Verdicts are by tick time from the
flight log; every process is reaped by pid.
"""

import json
import signal

import numpy as np
import pytest

from drivers.mavlink.operator_link import key_from_passphrase
from flight_checks import steady
from mavlink_gcs import HOST, Gcs, free_udp_port, read_tlog
from rov_hil.config import load_vehicle
from rov_hil.runtime.recorder import read_log
from rov_hil_app.jobs.sil import SilOptions
from test_gcs_closed_loop import PASSPHRASE, POSHOLD, signing_config

SURFACE = 9  # ArduSub custom_mode
FS_SURFACE = 4  # FS_GCS_ENABLE code: enter SURFACE
FS_TIMEOUT = 2.0  # [s] set over the link


def _param_values(gcs, name):
    return [m for m in gcs.received("PARAM_VALUE") if m.param_id == name]


def test_parameters_through_the_link_then_kill_the_link_fires_the_gcs_failsafe(sil_run, mavutil, tmp_path):
    port = free_udp_port()
    opts = SilOptions(scenario="station-keeping", duration=14.0, realtime=True, estimator="truth",
                      gcs=f"udpin:{HOST}:{port}", operator=signing_config(tmp_path))
    run = sil_run(opts)
    gcs = Gcs(mavutil, port, key=key_from_passphrase(PASSPHRASE))
    try:
        assert gcs.wait(lambda g: g.received("HEARTBEAT"), 20.0), "no heartbeat from the link node"
        # the table is the control node's, fetched by the link from its queryable
        gcs.do(lambda mav: mav.param_request_list_send(1, 1))
        assert gcs.wait(lambda g: len({m.param_id for m in g.received("PARAM_VALUE")}) >= 20, 5.0)
        values = gcs.received("PARAM_VALUE")
        count = values[0].param_count
        assert gcs.wait(lambda g: len({m.param_index for m in g.received("PARAM_VALUE")}) == count, 5.0)
        names = {m.param_id for m in gcs.received("PARAM_VALUE")}
        assert {"ASMC_KPD_X", "FS_GCS_ENABLE", "FS_GCS_TIMEOUT"} <= names
        old_kpd = _param_values(gcs, "ASMC_KPD_X")[-1].param_value

        real32 = mavutil.mavlink.MAV_PARAM_TYPE_REAL32
        n0 = len(_param_values(gcs, "ASMC_KPD_X"))
        gcs.do(lambda mav: mav.param_set_send(1, 1, b"ASMC_KPD_X", 1e6, real32))  # out of range
        assert gcs.wait(lambda g: len(_param_values(g, "ASMC_KPD_X")) > n0, 3.0)
        assert _param_values(gcs, "ASMC_KPD_X")[-1].param_value == pytest.approx(old_kpd)  # old value back
        assert gcs.wait(lambda g: any("refused" in m.text for m in g.received("STATUSTEXT")), 3.0)
        for name, value in ((b"FS_GCS_TIMEOUT", FS_TIMEOUT), (b"FS_GCS_ENABLE", float(FS_SURFACE))):
            n0 = len(_param_values(gcs, name.decode()))
            gcs.do(lambda mav, name=name, value=value: mav.param_set_send(1, 1, name, value, real32))
            assert gcs.wait(lambda g, name=name: len(_param_values(g, name.decode())) > n0, 3.0)
            assert _param_values(gcs, name.decode())[-1].param_value == pytest.approx(value)

        gcs.set_mode(POSHOLD)
        gcs.arm()
        assert gcs.wait(lambda g: any(a.command == 400 and a.result == 0 for a in g.received("COMMAND_ACK")), 5.0)
        run.sleep_until(run.run_time() + 2.0)
        t_kill = run.kill("link")
        codes = run.wait()
    finally:
        gcs.close()
        run.reap()
    assert codes == {"link": -signal.SIGKILL, "control": 0, "firmware_sim": 0}

    # the link node's tlog of its traffic both ways, as pymavlink reads a MAVProxy log (flushed with
    # each 1 Hz heartbeat: the kill -9 loses the last second, the arming 2 s before it is in)
    tlog = read_tlog(mavutil, run.paths.link_tlog)
    vehicle_hb = [m for m in tlog if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1]
    gcs_hb = [m for m in tlog if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 255]
    arms = [m for m in tlog if m.get_type() == "COMMAND_LONG" and m.command == 400 and m.param1 == 1]
    acks = [m for m in tlog if m.get_type() == "COMMAND_ACK" and m.command == 400 and m.result == 0]
    assert len(vehicle_hb) >= 2 and len(gcs_hb) >= 2 and len(arms) == 1 and len(acks) == 1, (
        len(vehicle_hb), len(gcs_hb), len(arms), len(acks))
    stamps = [m._timestamp for m in tlog]
    assert stamps == sorted(stamps) and arms[0]._timestamp <= acks[0]._timestamp
    assert any(m.get_type() == "PARAM_VALUE" and m.param_id == "FS_GCS_TIMEOUT" for m in tlog)

    ctl = json.loads(run.paths.control_summary.read_text())["report"]
    assert ctl["parameter_sets"] == 3 and ctl["parameter_refused"] == 1
    log = read_log(run.paths.flight_log)
    t = log.column("/control/status", "t_sample")
    mode = log.column("/control/status", "mode")
    armed = log.column("/control/status", "armed")
    held = np.flatnonzero((armed == 1) & (mode == POSHOLD) & (t < t_kill))
    assert held.size > 100, "never armed in POSHOLD before the kill"
    surfacing = np.flatnonzero((mode == SURFACE) & (t > t_kill))
    assert surfacing.size, "the GCS failsafe never acted"
    t_fs = t[surfacing[0]]
    # the failsafe times out from the last GCS heartbeat the control node heard, and a busy host
    # delays or starves heartbeats (the ground station's thread, the link node): when the newest
    # one reached the link is in the tlog (wall clock). The flight log puts the tick times on the
    # wall clock: a message's log time is read after its tick started, so the smallest
    # log time − tick time is the run's epoch (upper bound: heard times come out early, never late)
    tick = log.column("/control/status", "t_tick")
    log_time = np.array([r["_log_time"] for r in log.topic("/control/status")], dtype=float)
    epoch_unix = float(np.min(log_time - tick * 1e9)) / 1e9
    t_heard = gcs_hb[-1]._timestamp - epoch_unix  # the newest in the tlog (its last second may be lost)
    assert t_heard <= t_kill, (t_heard, t_kill)
    # the control node heard that one no earlier than the link (a late tick stamps it up to a
    # period early: 0.1 s for that and the epoch's bound), and nothing once the link was dead
    assert t_heard + FS_TIMEOUT - 0.1 <= t_fs <= t_kill + FS_TIMEOUT + 0.3, (
        f"GCS failsafe at {t_fs:.3f} s: newest GCS heartbeat at the link {t_heard:.3f} s, "
        f"link killed at {t_kill:.3f} s, timeout {FS_TIMEOUT} s")
    assert (mode[(t > t_kill) & (t < t_fs)] == POSHOLD).all()  # nothing else happened before it
    assert (armed[t >= t[held[0]]] == 1).all()  # SURFACE keeps the vehicle armed
    # no thrust spike: the commanded forces move smoothly through the mode change (a normalized
    # command jumps across the ESCs' dead band, a force does not) and stay small, from tick to tick
    # where the loop ran on time (a host that stalls the loop or the simulator makes the controller
    # answer the drift of the stall: those ticks are counted and bounded by the thrusters' limits)
    tc = log.column("/actuator/thrusters/cmd", "t_sample")
    force = log.column("/actuator/thrusters/cmd", "force")
    after = tc[1:] > t_kill
    vehicle = load_vehicle()
    f_max = vehicle.thrusters.f_max
    # the thrust slew limit spreads that answer over the ticks after the stall (up to a full swing
    # of a thruster's range): a tick is on time once that many have passed since the last stall
    ramp = int(np.ceil(2.0 * np.max(f_max) / (vehicle.thrust_slew_n_s / vehicle.control_rate_hz)))
    ticks = np.arange(len(tc))
    last_stall = np.maximum.accumulate(np.where(steady(log), -ramp - 1, ticks))
    calm = (ticks - last_stall > ramp)[1:] & after
    step = np.abs(np.diff(force, axis=0)).max(axis=1)
    assert calm.sum() >= 0.5 * after.sum(), (calm.sum(), after.sum())  # the check covers most ticks
    assert step[calm].max() <= 2.0, step[calm].max()  # [N] of a thruster's ~50 N
    assert (np.abs(force[tc > t_kill]) <= f_max + 1e-9).all()
    peak = np.abs(force[1:][calm]).max()
    stalled = int(after.sum() - calm.sum())
    if stalled == 0:
        assert peak <= 10.0, peak
    print(f"GCS failsafe {t_fs - t_heard:.2f} s after the newest GCS heartbeat at the link, "
          f"{t_fs - t_kill:.2f} s after the kill; largest force step {step[calm].max():.2f} N "
          f"on time ({stalled} ticks after a stall, largest step there {step[after & ~calm].max(initial=0):.2f} N), "
          f"peak {peak:.2f} N")
