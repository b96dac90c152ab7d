"""The drivers in the loop against the simulated bus firmware in another process.

``--bus can``: DroneCanDriver on python-can's slcan (``slcan_bulk``) through the simulator's pty,
eight simulated ESC nodes, arm-encoder, IMU and pressure nodes. ``--bus mavlink``: MavlinkThrusterIO
to the simulated I/O board on loopback UDP. Both lockstep, so the results do not depend on how busy
the machine is; every wait is bounded. The default suite runs 25 s circles (the Core bounds apply
from t = 10 s and 15 s), the ``slow`` variants the full 60 s and the 100 000-frame fuzz.
"""

import math

import numpy as np
import pytest

from rov_hil.allocation.thruster_map import int14_to_normalized
from rov_hil_app.jobs.sil_bus import add_bus_arguments, command_log_matches, run_bus_loop
from rov_hil_app.jobs.simulate import SimOptions
from rov_hil_app.report.metrics import position_error
from rov_hil.runtime.timeseries import read_csv

CIRCLE_S = 25.0
FUZZ_RUN_S = 5.0
FUZZ_BURST = 20_000  # frames in the default suite: 25 per tick from t = 1 s
DT = 0.005  # [s] the vehicle's 200 Hz loop


def circle(duration: float, **kw) -> SimOptions:
    return SimOptions(scenario="circle", duration=duration, seed=0, **kw)


def check_core_bounds(ts: dict) -> tuple[float, float]:
    """Position error ≤ 5 cm at every t ≥ 10 s and RMS ≤ 2 cm over t ≥ 15 s; returns both."""
    e = position_error(ts)
    t = ts["t"]
    peak = float(np.max(e[t >= 10.0]))
    rms = float(np.sqrt(np.mean(e[t >= 15.0] ** 2)))
    assert peak <= 0.05, f"peak position error after 10 s {peak:.4f} m"
    assert rms <= 0.02, f"RMS position error after 15 s {rms:.4f} m"
    return peak, rms


@pytest.fixture(scope="module")
def can_circle(tmp_path_factory):
    out = tmp_path_factory.mktemp("sil-bus-can")
    log = out / "bus.log"
    result = run_bus_loop(circle(CIRCLE_S), "can", can_log=log, out_dir=out, plots=False)
    return result, out, log


def test_bus_arguments():
    import argparse

    p = argparse.ArgumentParser()
    add_bus_arguments(p)
    a = p.parse_args(["--bus", "can", "--bus-config", "sim_slcan_pty", "--can-log", "x.log"])
    assert (a.bus, a.bus_config, a.can_log) == ("can", "sim_slcan_pty", "x.log")
    with pytest.raises(SystemExit):
        p.parse_args(["--bus", "zenoh-or-anything"])


def test_can_circle_meets_the_core_bounds(can_circle):
    result, out, _ = can_circle
    s = result.summary
    assert s["completed"] and s["ticks"] == round(CIRCLE_S / DT) + 1
    check_core_bounds(result.timeseries.frame())
    assert all(c["pass"] for c in s["acceptance"].values()), s["acceptance"]
    bus = s["bus"]
    assert bus["late_ticks"] == 0 and bus["driver_drops_total"] == 0
    assert bus["simulator"]["commands_missed"] == 0 and bus["simulator"]["drops"] == {}
    assert bus["simulator"]["commands_received"] == s["ticks"] + 1  # + the deactivation's zeros
    assert bus["healthy_mask_changes"][-1][1] == 0xFF
    assert (out / "timeseries.csv").exists() and (out / "summary.json").exists()


def test_can_log_matches_the_commanded_thrust_tick_by_tick(can_circle):
    result, out, log = can_circle
    ts = read_csv(out / "timeseries.csv")
    m = command_log_matches(log, ts, result.summary["rate_hz"], result.core.thrust_map)
    assert m["ticks"] == result.summary["ticks"]
    assert m["n_missing"] == 0 and m["mismatched"] == 0, m
    assert m["matched"] == m["ticks"]
    # and the commands are not trivially zero: the int14 values give back the commanded thrust
    force = np.column_stack([ts[f"u_cmd{i + 1}"] for i in range(8)])
    assert np.max(np.abs(force)) > 5.0


def test_mavlink_circle_meets_the_core_bounds():
    result = run_bus_loop(circle(CIRCLE_S), "mavlink", plots=False)
    s = result.summary
    assert s["completed"] and s["ticks"] == round(CIRCLE_S / DT) + 1
    check_core_bounds(result.timeseries.frame())
    assert s["bus"]["driver_drops_total"] == 0 and s["bus"]["simulator"]["commands_missed"] == 0
    assert s["bus"]["simulator"]["commands_received"] == s["ticks"] + 1


def test_failed_esc_is_detected_and_the_vehicle_keeps_station_on_seven():
    t_fail, index = 4.0, 2
    opts = SimOptions(scenario="station-keeping", duration=12.0, seed=0)
    result = run_bus_loop(opts, "can", esc_failures=[(t_fail, index)], plots=False)
    s = result.summary
    ts = result.timeseries.frame()
    changes = s["bus"]["healthy_mask_changes"]
    lost = [t for t, mask in changes if t >= t_fail and not mask >> index & 1]
    assert lost, changes
    status_timeout, status_period = 0.2, 1 / 25
    assert lost[0] - t_fail <= status_timeout + status_period + DT, lost[0]
    assert changes[-1][1] == 0xFF & ~(1 << index)
    assert s["counters"]["reallocations"] >= 1
    after = ts["t"] > lost[0] + 1e-9
    assert np.all(ts[f"u_cmd{index + 1}"][after] == 0.0)  # its column left the allocation
    e = position_error(ts)
    assert float(np.max(e[ts["t"] >= t_fail])) <= 0.10
    assert s["bus"]["late_ticks"] == 0


def test_esc_command_timeout_stops_the_thrusters_when_the_control_side_stops():
    result = run_bus_loop(circle(3.0), "can", stop_commands_at=1.0, command_wait_s=0.3, plots=False)
    sim = result.summary["bus"]["simulator"]
    assert not result.summary["completed"]
    assert sim["t_last_command_s"] == pytest.approx(1.0 - DT)
    assert sim["t_outputs_zero_s"] is not None
    assert sim["t_outputs_zero_s"] - sim["t_last_command_s"] <= 0.2 + DT + 1e-9
    assert sim["t_outputs_zero_s"] - sim["t_last_command_s"] >= 0.2 - 1e-9  # not before the timeout


def _fuzz_run(duration: float, frames: int, per_tick: int, seed: int):
    return run_bus_loop(circle(duration), "can", fuzz_frames=frames, fuzz_per_tick=per_tick, fuzz_seed=seed,
                        fuzz_start_s=1.0, plots=False)


def _check_fuzzed_run(fuzzed, clean, frames: int):
    s = fuzzed.summary
    bus = s["bus"]
    assert s["completed"] and bus["simulator"]["fuzz_injected"] == frames
    assert bus["simulator"]["drops"] == {}  # nothing lost on the pty
    assert bus["late_ticks"] == 0
    # the driver survived, saw every frame and counted the garbage
    assert bus["frames_rx"] >= bus["frames_announced"] >= FUZZ_BURST  # every frame up to the last tick read
    assert bus["driver_drops_total"] >= 0.9 * frames
    for reason in ("unknown_dtid", "missing_start"):
        assert bus["driver_drops"].get(reason, 0) > 0, bus["driver_drops"]
    assert s["counters"]["dropped_inputs"] == bus["driver_drops"]  # handed to the core as health
    # thrust unaffected: bit-identical commands to the clean run, tick by tick
    n = s["ticks"]
    for i in range(8):
        np.testing.assert_array_equal(fuzzed.timeseries.column(f"u_cmd{i + 1}"),
                                      clean.timeseries.column(f"u_cmd{i + 1}")[:n])
    assert bus["healthy_mask_changes"][-1][1] == 0xFF


def test_fuzz_burst_on_the_bus_leaves_the_thrust_unaffected(can_circle):
    clean, _, _ = can_circle
    fuzzed = _fuzz_run(FUZZ_RUN_S, FUZZ_BURST, 25, seed=11)
    _check_fuzzed_run(fuzzed, clean, FUZZ_BURST)


@pytest.mark.slow
def test_fuzz_100k_frames_during_a_circle(can_circle):
    clean, _, _ = can_circle
    frames = 100_000
    fuzzed = _fuzz_run(CIRCLE_S, frames, 21, seed=5)
    _check_fuzzed_run(fuzzed, clean, frames)
    check_core_bounds(fuzzed.timeseries.frame())


@pytest.mark.slow
@pytest.mark.parametrize("bus", ["can", "mavlink"])
def test_full_circle_meets_the_core_bounds(bus, tmp_path):
    log = tmp_path / "bus.log" if bus == "can" else None
    result = run_bus_loop(circle(60.0), bus, can_log=log, out_dir=tmp_path, plots=False)
    assert result.summary["completed"]
    check_core_bounds(result.timeseries.frame())
    assert all(c["pass"] for c in result.summary["acceptance"].values()), result.summary["acceptance"]
    if bus == "can":
        m = command_log_matches(log, read_csv(tmp_path / "timeseries.csv"), result.summary["rate_hz"],
                                result.core.thrust_map)
        assert m["matched"] == m["ticks"] == result.summary["ticks"], m


def test_int14_map_is_the_one_the_escs_drive():
    # the log check relies on the documented map; its inverse is what a simulated ESC outputs
    assert int14_to_normalized(np.array([8191, -8191, 0]))[0] == 1.0
    assert math.isclose(int14_to_normalized(np.array([4096]))[0], 4096 / 8191)
