"""Process-level safety of the loop test: one node of ``rov-hil sil`` is killed mid-run.

* ``kill -9`` of the control node: its MCAP flight log opens and holds every tick up to at most 1 s
  before the kill; the simulated ESCs stop within their command timeout (plus one simulator period of
  tick resolution) and the thrust then decays with the thrusters' lag.
* ``kill -9`` of the simulated vehicle: the control node reports the estimate degraded at most 3
  periods (plus its phase) after the last ``sim/truth`` it received and keeps control while it
  coasts; once the data is older than the bad timeout (the vehicle's IMU bad timeout) the estimate
  is bad and no thrust is commanded from then on — with the truth estimator and with the EKF. In
  lockstep it stops at once when the simulator's liveliness token disappears.

The children are real processes on 127.0.0.1 (multicast scouting off), started and reaped by the
``sil_run`` fixture (:class:`~rov_hil_app.jobs.sil.SilLauncher`); kills go by pid.
"""

import json
import math
import os
import signal
import time

import numpy as np
import pytest

from rov_hil.config import load_vehicle
from rov_hil.estimation.tuning import EstimatorTuning
from rov_hil_app.jobs.sil import SilOptions
from rov_hil.runtime.recorder import read_log
from rov_hil.runtime.timeseries import read_csv

RATE = 200.0
DT = 1.0 / RATE


def test_kill_control_node_log_survives_and_escs_stop(sil_run):
    opts = SilOptions(scenario="circle", duration=4.0, seed=1, realtime=True)  # ESC timeout 0.25 s
    run = sil_run(opts)
    run.sleep_until(2.3)
    t_kill = run.kill("control")
    codes = run.wait()
    run.reap()
    assert codes["control"] == -signal.SIGKILL and codes["firmware_sim"] == 0
    assert not run.paths.timeseries.exists()  # the control node never got to write it

    # the flight log of the killed process: no summary, every tick up to ≤ 1 s before the kill
    log = read_log(run.paths.flight_log)
    assert not log.complete
    from mcap.reader import make_reader  # and the mcap package's default reader opens it as it is

    with open(run.paths.flight_log, "rb") as f:
        assert sum(1 for _ in make_reader(f).iter_messages()) == sum(len(rows) for rows in log.rows.values())
    loop = log.topic("/control/loop")
    n = len(loop)
    assert [r["ticks"] for r in loop] == list(range(1, n + 1))
    for topic in ("/state/estimate", "/control/status", "/actuator/thrusters/cmd", "/control/health"):
        assert len(log.topic(topic)) == n, topic
    assert 0 < len(log.topic("/sim/truth")) <= n  # recorded on the ticks a new one had arrived
    t_last = loop[-1]["t"]
    assert t_kill - 1.0 <= t_last <= t_kill, (t_kill, t_last)

    # the simulated ESCs: the newest command is applied until the timeout, then zero
    sim = json.loads(run.paths.sim_summary.read_text())["report"]
    tr = read_csv(run.paths.sim_trace)
    t = tr["t"]
    t_last_cmd = np.nanmax(tr["cmd_t_publish"])
    assert t_last_cmd <= t_kill
    outs = np.column_stack([tr[f"out{i}"] for i in range(1, 9)])
    thrust = np.column_stack([tr[f"thrust{i}"] for i in range(1, 9)])
    on = tr["esc_on"] == 1.0
    assert on[(t > 0.5) & (t < t_last_cmd)].all()  # commands kept the ESCs on while the node lived
    assert np.abs(outs[(t > 0.5) & (t < t_last_cmd)]).max() > 0.0
    stopped = np.flatnonzero((t > t_last_cmd) & ~on)
    assert stopped.size, "the ESCs never stopped"
    t_stop = t[stopped[0]]
    assert len(sim["esc_stops"]) == 1 and math.isclose(sim["esc_stops"][0][1], t_stop)
    # on while the newest command is younger than the timeout, off once it is older (by tick time,
    # so a host stall that skips simulator ticks cannot move the verdict)
    gap = t - t_last_cmd
    assert on[(gap > 0) & (gap < opts.esc_timeout - DT)].all()
    assert not on[gap > opts.esc_timeout + DT + 1e-3].any()
    assert not on[stopped[0]:].any() and not outs[stopped[0]:].any()  # and stay stopped
    # the produced thrust follows the first-order lag (τ = 50 ms) down to zero
    f0 = np.abs(thrust[stopped[0]]).max()
    late = t >= t_stop + 0.35  # seven time constants
    assert late.any() and np.abs(thrust[late]).max() <= 0.01 * f0 + 1e-9


@pytest.mark.parametrize("estimator", ["truth", "ekf"])
def test_kill_firmware_sim_control_degrades_then_stops_thrust(sil_run, estimator):
    opts = SilOptions(scenario="circle", duration=4.0, seed=2, realtime=True, estimator=estimator)
    bad_after = EstimatorTuning.from_config(load_vehicle(opts.vehicle)).imu_bad_s
    run = sil_run(opts)
    run.sleep_until(2.0)
    run.kill("firmware_sim")
    codes = run.wait()
    run.reap()
    assert codes["firmware_sim"] == -signal.SIGKILL and codes["control"] == 0
    ctl = json.loads(run.paths.control_summary.read_text())["report"]
    assert ctl["stop_reason"] == "ticks"  # real time: it runs on, safe, to its duration

    log = read_log(run.paths.flight_log)
    assert log.complete
    t = log.column("/state/estimate", "t_sample")
    health = log.column("/state/estimate", "health")
    sensor_age = log.column("/state/estimate", "sensor_age")
    armed = log.column("/actuator/thrusters/cmd", "armed")
    normalized = log.column("/actuator/thrusters/cmd", "normalized")
    t_truth = log.column("/sim/truth", "t_sample").max()  # newest sim/truth the node received
    assert 1.5 < t_truth < 2.5
    # while the simulator lived, thrust stops only for a bad estimate, and the estimate goes bad only
    # for data older than its bad timeout (a host that stalls a process that long makes it so; a
    # merely late sample degrades the estimate and keeps the thrust)
    alive = (t > 0.1) & (t < t_truth)
    assert (health[alive & (armed == 0)] == 2).all()
    bad_alive = alive & (health == 2)
    assert (sensor_age[bad_alive].max(axis=1) > bad_after).all()
    assert (armed[alive & (health != 2)] == 1).all()
    # after the kill, by the age of the newest data (tick times, so a host stall that skips ticks
    # cannot move the verdict): ok at most 3 periods, then degraded and still pushing, then bad and
    # neutral once older than the bad timeout (the IMU's last sample may precede the truth's by a period)
    age = t - t_truth
    late = opts.resolved_phase() + 1e-6
    after = t > t_truth
    assert (health[after & (age > 3 * DT + late)] != 0).all()
    coasting = after & (age > 3 * DT + late) & (age < bad_after - DT)
    assert coasting.any() and (health[coasting] == 1).all() and (armed[coasting] == 1).all()  # degraded, not dead
    dead = after & (age > bad_after + 3 * DT + late)
    assert dead.any() and (health[dead] == 2).all() and (armed[dead] == 0).all() and not normalized[dead].any()
    bad = np.flatnonzero(after & (health == 2))
    t_bad = t[bad[0]]
    assert (health[bad[0]:] == 2).all() and (armed[bad[0]:] == 0).all()  # and it stays so
    assert sensor_age[bad[0]].max() > bad_after  # the age that made it bad is published
    assert ctl["neutral_while_armed"] >= int(np.sum(t >= t_bad))
    assert [h for _, h in ctl["health_transitions"]][-1] == 2


def test_lockstep_control_stops_when_the_simulator_vanishes(sil_run):
    opts = SilOptions(scenario="circle", duration=120.0, seed=0, estimator="truth")
    run = sil_run(opts)
    deadline = time.monotonic() + 60.0
    while not run.paths.flight_log.exists() or run.paths.flight_log.stat().st_size < 50_000:
        assert time.monotonic() < deadline and run.children["control"].proc.poll() is None
        time.sleep(0.05)
    t_kill = time.monotonic()
    os.kill(run.children["firmware_sim"].pid, signal.SIGKILL)
    codes = run.wait()
    stopped_after = time.monotonic() - t_kill
    assert codes["control"] == 0 and stopped_after < 3.0  # the lockstep timeout is 10 s
    ctl = json.loads(run.paths.control_summary.read_text())
    assert ctl["report"]["stop_reason"] == "peer_gone"
    assert 0 < ctl["report"]["ticks"] < 120 * RATE
    assert read_log(run.paths.flight_log).complete
