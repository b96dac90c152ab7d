"""The one-process vehicle: ``[driver] in_process = true``, the control node drives the bus itself.

``rov-hil sil --realtime --bus can|mavlink --one-process`` runs the control node with the bus driver
inside it (no driver node) against the simulated vehicle's device firmware. It flies, and when the
control node is killed with ``kill -9`` the bus goes silent with it and the simulated ESCs stop on
their own command timeout. Verdicts by tick time; every process reaped by pid.
"""

import json
import signal

import numpy as np
import pytest

from flight_checks import steady
from rov_hil.config import load_vehicle
from rov_hil.estimation.tuning import EstimatorTuning
from rov_hil.runtime.recorder import read_log
from rov_hil.runtime.timeseries import read_csv
from rov_hil_app.jobs.sil import SilOptions

DT = 1 / 200.0


@pytest.mark.parametrize("bus", ["can", "mavlink"])
def test_the_control_node_drives_the_bus_itself(sil_run, bus):
    opts = SilOptions(scenario="station-keeping", duration=4.0, realtime=True, bus=bus, one_process=True)
    run = sil_run(opts)
    codes = run.wait()
    run.reap()
    assert codes == {"control": 0, "firmware_sim": 0}  # no driver node
    assert not run.paths.driver_summary.exists()
    ctl = json.loads(run.paths.control_summary.read_text())["report"]
    assert ctl["thrusters_lost_reads"] == 0
    log = read_log(run.paths.flight_log)
    armed = log.column("/actuator/thrusters/cmd", "armed")
    # thrust stops only for a bad estimate, and the estimate goes bad only for data older than its bad
    # timeout: a host that stalls the simulator that long makes it so (counted, never unexplained)
    health = log.column("/state/estimate", "health")
    age = log.column("/state/estimate", "sensor_age")
    t = log.column("/state/estimate", "t_sample")
    running = t > 0.1  # after the first samples
    bad = (health == 2) & running
    tuning = EstimatorTuning.from_config(load_vehicle(opts.vehicle))
    assert (age[bad].max(axis=1) > tuning.imu_bad_s).all()
    # or for every thruster reported failed: the simulated ESCs' status older than the bus driver's
    # timeout, which a stalled simulator makes so together with its sensor samples (late too)
    no_thrusters = np.array(["every thruster reported failed: thrusters neutral" in r["events"]
                             for r in log.topic("/control/health")]) & running
    assert (age[no_thrusters].max(axis=1, initial=0.0) > tuning.imu_stale_s).all()
    assert (armed[(health != 2) & ~no_thrusters & running] == 1).all()
    tr = read_csv(run.paths.sim_trace)
    outs = np.column_stack([tr[f"out{i}"] for i in range(1, 9)])
    assert np.abs(outs[tr["t"] > 1.0]).max() > 0.0  # the simulated ESCs drove what the control node sent
    ts = read_csv(run.paths.timeseries)
    p = np.column_stack([ts["x"], ts["y"], ts["z"]])[ts["t"] > 1.0]
    drift = float(np.max(np.linalg.norm(p, axis=1)))
    # 5 cm where the loop ran on time and the simulator kept up; a host that stalls the control loop
    # (late ticks, overruns) or the simulator (its samples older than the IMU's stale timeout: the
    # estimate coasts) while the simulated vehicle drifts on costs position, counted and bounded
    # three times wider (still holding), as for the vehicle set of several processes
    loop_t = log.column("/control/loop", "t_tick")
    late_loop = int((~steady(log))[loop_t > 1.0].sum())
    coasting = int(((health != 0) & (t > 1.0)).sum())
    stalled = late_loop + coasting
    assert drift < (0.05 if stalled == 0 else 0.15), (
        f"station keeping drift {drift:.3f} m; after 1 s: {late_loop} control ticks after a stall, "
        f"{coasting} with late sensor data")
    print(f"{bus}: drift {100 * drift:.1f} cm ({late_loop} control ticks after a stall, {coasting} coasting)")


def test_kill_the_one_process_vehicle_the_escs_stop_on_their_timeout(sil_run):
    opts = SilOptions(scenario="station-keeping", duration=5.0, realtime=True, bus="can", one_process=True)
    run = sil_run(opts)
    run.sleep_until(2.5)
    t_kill = run.kill("control")
    codes = run.wait()
    run.reap()
    assert codes == {"control": -signal.SIGKILL, "firmware_sim": 0}
    tr = read_csv(run.paths.sim_trace)
    ts, on = tr["t"], tr["esc_on"] == 1.0
    t_last = np.nanmax(ts - tr["cmd_age"])  # when the devices took their newest command
    # commands written before the kill can still be taken a little later by a simulator the host
    # delays; none can come once the writer is dead and the bus drained (far less than the timeout)
    assert t_kill - 0.5 < t_last < t_kill + opts.esc_timeout
    gap = ts - t_last
    assert on[(gap > 0) & (gap < opts.esc_timeout - DT)].all()  # held the newest command until the timeout
    assert not on[gap > opts.esc_timeout + 2 * DT].any()  # then stopped
    outs = np.column_stack([tr[f"out{i}"] for i in range(1, 9)])
    held = outs[np.flatnonzero(gap >= 0)[0]]
    for row in outs[gap >= 0]:
        assert np.array_equal(row, held) or not row.any()  # no spike: the newest command, then nothing
