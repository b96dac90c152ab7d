"""The loop test on the vehicle's own processes against the simulated bus firmware, in lockstep.

``--bus can``: the driver node runs DroneCanDriver on python-can's slcan (``slcan_bulk``) through the
simulator's pty (eight simulated ESC nodes, arm-encoder, IMU and pressure nodes); ``--bus mavlink``:
MavlinkThrusterIO to the simulated I/O board on loopback UDP. The control node, the driver node and
the simulator are three processes; the bus's time syncs and ``sim/clock`` pace them, so the results
do not depend on how busy the machine is. The default suite runs 25 s circles (the Core bounds
apply from t = 10 s and 15 s), the ``slow`` variants the full 60 s and the 100 000-frame fuzz.
"""

import math
import time

import numpy as np
import pytest

from firmware_sim.faults import parse_fault
from flight_checks import foxglove_view
from rov_hil.allocation.thruster_map import int14_to_normalized
from rov_hil.config import load_vehicle
from rov_hil.runtime.timeseries import read_csv
from rov_hil_app.jobs.sil import SilOptions, run_sil
from rov_hil_app.jobs.sil_bus import add_bus_arguments, command_log_matches
from rov_hil_app.report.metrics import position_error

CIRCLE_S = 25.0
FUZZ_RUN_S = 5.0
FUZZ_BURST = 20_000  # frames in the default suite: 25 per tick from t = 1 s
DT = 0.005  # [s] the vehicle's 200 Hz loop
FULL = 0xFF


def circle(duration: float, bus: str, **kw) -> SilOptions:
    return SilOptions(scenario="circle", duration=duration, seed=0, bus=bus, **kw)


def check_core_bounds(ts: dict) -> tuple[float, float]:
    """Position error ≤ 5 cm at every t ≥ 10 s and RMS ≤ 2 cm over t ≥ 15 s; returns both."""
    e = position_error(ts)
    t = ts["t"]
    peak = float(np.max(e[t >= 10.0]))
    rms = float(np.sqrt(np.mean(e[t >= 15.0] ** 2)))
    assert peak <= 0.05, f"peak position error after 10 s {peak:.4f} m"
    assert rms <= 0.02, f"RMS position error after 15 s {rms:.4f} m"
    return peak, rms


def gaps_while_the_control_node_ran(s: dict) -> list:
    """The driver's lockstep gaps at ticks the control node ran (0 .. ticks − 1). After its last tick
    the simulator may run on without an answer until the driver sees it gone (a busy host's doing)."""
    drv = s["driver"]
    assert len(drv["gaps"]) == drv["tick_gaps"]  # all of them listed (a run has few)
    return [g for g in drv["gaps"] if g[0] < s["ticks"]]


def check_lockstep(s: dict) -> None:
    """Every tick of the control node came from the bus's syncs, in order, and was answered; the
    simulator ran on until the control node was gone (at most two ticks), then the driver stopped."""
    drv = s["driver"]
    assert s["ticks"] <= drv["ticks"] <= s["ticks"] + 2 and gaps_while_the_control_node_ran(s) == [], drv
    assert drv["stop_reason"] == "control_gone", drv["stop_reason"]
    assert drv["commands_written"] >= s["ticks"]
    assert sum(drv["bus_drops"].values()) == 0, drv["bus_drops"]
    assert s["simulator"]["ticks"] >= s["ticks"]
    assert bus_losses(s) == {}  # nothing lost on the pty / UDP
    assert s["simulator"]["devices"]["commands_received"] >= s["ticks"]
    assert s["simulator"]["devices"]["final_outputs"] == [0.0] * 8  # neutral last
    assert s["processes"]["driver"]["returncode"] == 0


def bus_losses(s: dict) -> dict:
    """The devices' drops, less the frames of the simulator's last tick or two sent after the driver
    node closed the bus at the end (the adapter opens before tick 0 and closes only then)."""
    drops = dict(s["simulator"]["devices"]["drops"])
    assert drops.pop("adapter.closed", 0) <= 64, drops
    return drops


def run(opts: SilOptions, out) -> tuple[dict, dict]:
    s = run_sil(opts, out)
    return s, read_csv(out / "timeseries.csv")


@pytest.fixture(scope="module")
def can_circle(tmp_path_factory):
    out = tmp_path_factory.mktemp("sil-bus-can")
    log = out / "bus.log"
    s, ts = run(circle(CIRCLE_S, "can", can_log=str(log)), out)
    return s, ts, log


def test_bus_arguments():
    import argparse

    p = argparse.ArgumentParser()
    add_bus_arguments(p)
    a = p.parse_args(["--bus", "can", "--bus-config", "sim_slcan_pty", "--can-log", "x.log"])
    assert (a.bus, a.bus_config, a.can_log) == ("can", "sim_slcan_pty", "x.log")
    with pytest.raises(SystemExit):
        p.parse_args(["--bus", "zenoh-or-anything"])


def test_can_circle_meets_the_core_bounds(can_circle):
    s, ts, _ = can_circle
    assert s["mode"] == "lockstep" and s["ticks"] == round(CIRCLE_S / DT) + 1
    check_core_bounds(ts)
    assert all(c["pass"] for c in s["acceptance"].values()), s["acceptance"]
    check_lockstep(s)
    assert s["thruster_health"][-1][1] == FULL
    assert s["counters"]["reallocations"] == 0


def test_can_log_matches_the_commanded_thrust_tick_by_tick(can_circle):
    s, ts, log = can_circle
    m = command_log_matches(log, ts, s["rate_hz"], load_vehicle().thrusters.thrust_map)
    assert m["ticks"] == len(ts["t"]) >= s["ticks"] - 1
    assert m["n_missing"] == 0 and m["mismatched"] == 0, m
    assert m["matched"] == m["ticks"]
    # and the commands are not trivially zero: the int14 values give back the commanded thrust
    force = np.column_stack([ts[f"u_cmd{i + 1}"] for i in range(8)])
    assert np.max(np.abs(force)) > 5.0


def test_mavlink_circle_meets_the_core_bounds(tmp_path):
    started_ns = time.time_ns()
    s, ts = run(circle(CIRCLE_S, "mavlink"), tmp_path)
    assert s["ticks"] == round(CIRCLE_S / DT) + 1
    check_core_bounds(ts)
    check_lockstep(s)
    # the flight log of a bus loop test: every tick, Foxglove's channels, wall-clock log times
    view = foxglove_view(tmp_path / "flight.mcap", started_ns)
    assert len(view["log_times"]["/tf/estimate"]) == s["ticks"] == s["flight_log_ticks"]["written"]


def test_failed_esc_is_detected_and_the_vehicle_keeps_station_on_seven(tmp_path):
    t_fail, index = 4.0, 2
    opts = SilOptions(scenario="station-keeping", duration=12.0, seed=0, bus="can",
                      bus_faults={"power_off": [[index, t_fail]]})
    s, ts = run(opts, tmp_path)
    changes = s["thruster_health"]
    lost = [t for t, mask in changes if t >= t_fail and not mask >> index & 1]
    assert lost, changes
    status_timeout, status_period = 0.2, 1 / 25
    assert lost[0] - t_fail <= status_timeout + status_period + DT, lost[0]
    assert changes[-1][1] == FULL & ~(1 << index)
    assert s["simulator"]["devices"]["powered_off"] == [[t_fail, index]]
    assert s["counters"]["reallocations"] >= 1
    after = ts["t"] > lost[0] + 1e-9
    assert np.all(ts[f"u_cmd{index + 1}"][after] == 0.0)  # its column left the allocation
    e = position_error(ts)
    assert float(np.max(e[ts["t"] >= t_fail])) <= 0.02
    assert gaps_while_the_control_node_ran(s) == []


def _fuzz_run(out, duration: float, frames: int, per_tick: int, seed: int):
    faults = {"fuzz_frames": frames, "fuzz_per_tick": per_tick, "fuzz_seed": seed, "fuzz_start_s": 1.0}
    return run(circle(duration, "can", bus_faults=faults), out)


def _check_fuzzed_run(fuzzed, clean_ts, frames: int):
    s, ts = fuzzed
    drv = s["driver"]
    assert s["simulator"]["devices"]["fuzz_injected"] == frames
    assert bus_losses(s) == {}  # nothing lost on the pty
    assert gaps_while_the_control_node_ran(s) == [] and drv["ticks"] >= s["ticks"]
    # the driver survived and counted the garbage
    assert sum(drv["bus_drops"].values()) >= 0.9 * frames
    for reason in ("unknown_dtid", "missing_start"):
        assert drv["bus_drops"].get(reason, 0) > 0, drv["bus_drops"]
    # thrust unaffected: bit-identical commands to the clean run, tick by tick
    n = len(ts["t"])
    for i in range(8):
        np.testing.assert_array_equal(ts[f"u_cmd{i + 1}"], clean_ts[f"u_cmd{i + 1}"][:n])
    assert s["thruster_health"][-1][1] == FULL


def test_fuzz_burst_on_the_bus_leaves_the_thrust_unaffected(can_circle, tmp_path):
    _, clean_ts, _ = can_circle
    _check_fuzzed_run(_fuzz_run(tmp_path, FUZZ_RUN_S, FUZZ_BURST, 25, seed=11), clean_ts, FUZZ_BURST)


@pytest.mark.slow
def test_fuzz_100k_frames_during_a_circle(can_circle, tmp_path):
    _, clean_ts, _ = can_circle
    fuzzed = _fuzz_run(tmp_path, CIRCLE_S, 100_000, 21, seed=5)
    _check_fuzzed_run(fuzzed, clean_ts, 100_000)
    check_core_bounds(fuzzed[1])


@pytest.mark.slow
@pytest.mark.parametrize("bus", ["can", "mavlink"])
def test_full_circle_meets_the_core_bounds(bus, tmp_path):
    log = tmp_path / "bus.log" if bus == "can" else None
    s, ts = run(circle(60.0, bus, can_log=str(log) if log else None), tmp_path)
    check_core_bounds(ts)
    check_lockstep(s)
    assert all(c["pass"] for c in s["acceptance"].values()), s["acceptance"]
    if bus == "can":
        m = command_log_matches(log, ts, s["rate_hz"], load_vehicle().thrusters.thrust_map)
        assert m["matched"] == m["ticks"] == len(ts["t"]), m


def test_int14_map_is_the_one_the_escs_drive():
    # the log check relies on the documented map; its inverse is what a simulated ESC outputs
    assert int14_to_normalized(np.array([8191, -8191, 0]))[0] == 1.0
    assert math.isclose(int14_to_normalized(np.array([4096]))[0], 4096 / 8191)


def test_bus_off_in_lockstep_ends_armed_back_on_station_without_a_spike(tmp_path):
    """The bus carries nothing for 0.5 s: the lockstep never waits for a frame the bus ate (every tick
    runs), the ESCs stop at their command timeout, every ESC is reported failed and the estimate goes
    bad (neutral); when the bus returns the thrust blends back in and the vehicle returns to station."""
    onset, off, esc_timeout = 0.5, 0.5, SilOptions.esc_timeout
    s, ts = run(SilOptions(scenario="station-keeping", duration=2.5, seed=0, bus="can",
                           faults=(parse_fault(f"can_bus_off@{onset}+{off}"),)),
                tmp_path)
    assert s["ticks"] == 501 and gaps_while_the_control_node_ran(s) == []  # no tick lost, none waited for
    assert s["simulator"]["devices"]["commands_lost"] == round(off / DT)  # every command of the window
    masks = s["thruster_health"]
    assert [m for _, m in masks] == [FULL, 0, FULL], masks
    assert onset < masks[1][0] <= onset + 0.2 + 1 / 25 + DT and onset + off <= masks[2][0] <= onset + off + 2 / 25
    assert s["counters"]["unhealthy_ticks"] > 0  # the estimate went bad: neutral
    t, u_true = ts["t"], np.column_stack([ts[f"u{i + 1}"] for i in range(8)])
    stopped = (t >= onset + esc_timeout + 0.15) & (t < onset + off)
    assert np.abs(u_true[stopped]).max() <= 0.2  # the ESCs' command timeout, then the thrusters' lag
    u = np.column_stack([ts[f"u_cmd{i + 1}"] for i in range(8)])
    rise = np.max(np.abs(u[1:]) - np.abs(u[:-1]), axis=1)[t[1:] >= onset]
    assert rise.max() <= 10.0, rise.max()  # the campaign's spike: blended back in
    e = position_error(ts)
    assert ts["armed"][-1] == 1 and e[-1] <= 0.05 and e[-1] < e[t >= onset].max(), (e[-1], e[t >= onset].max())
