"""Real time on a busy host: ``rov-hil sil --realtime`` with a busy process on every CPU.

On a vehicle computer that also runs video and a ground-station bridge a late sample is normal and a
thrust dropout is not. With the loop test's real-time settings (SCHED_FIFO for every thread of both
processes: Zenoh's I/O, then the loop, then the flight recorder; locked memory) and the
degraded-estimate policy, what must hold
on such a host is asserted: while the sensors are alive the armed vehicle never gets a neutral tick,
every deadline is run or counted, and the vehicle keeps station. The default-suite run is short
and armed from the start; the slow one is the acceptance run (armed in POSHOLD by a ground station
for 25 s: misses ≤ 1 %, drift ≤ 5 cm). Their numbers are printed for ``docs/benchmarks.md``.
"""

import json
import os
import time
from pathlib import Path

import numpy as np
import pytest

from mavlink_gcs import HOST, Gcs, free_udp_port
from rov_hil_app.jobs.sil import SilOptions, process_cpus, run_sil
from rov_hil.runtime.timeseries import read_csv
from rov_hil_app.jobs.simulate import acceptance_exit_code

POSHOLD = 16
needs_root = pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO and mlockall need root (or rtprio limits)")


def steal_s(cpu: int) -> float:
    """[s] time the hypervisor has taken ``cpu`` away from this (virtual) machine so far (/proc/stat)."""
    for line in Path("/proc/stat").read_text().splitlines():
        f = line.split()
        if f[0] == f"cpu{cpu}":
            return int(f[8]) / os.sysconf("SC_CLK_TCK") if len(f) > 8 else 0.0
    return 0.0


def granted(summary: dict) -> None:
    """Every real-time setting of both processes was applied (the premise of these tests)."""
    for group in ("process_settings", "realtime_settings"):
        for node, rep in summary[group].items():
            assert rep and not rep["refused"], (group, node, rep)
    assert summary["recorder_settings"] and not summary["recorder_settings"]["refused"]


@needs_root
def test_armed_station_keeping_on_a_busy_host_never_goes_neutral(tmp_path, busy_cpus):
    busy_cpus(os.cpu_count() or 2)
    s = run_sil(SilOptions(scenario="station-keeping", duration=6.0, seed=3, realtime=True), tmp_path)
    granted(s)
    loop = s["loop"]
    print(f"busy host, 6 s armed: misses {loop['overruns']}/{loop['deadlines']} ({loop['deadline_miss_pct']:.3f} %), "
          f"lateness p99 {1e3 * loop['lateness_p99_s']:.3f} ms, compute p99 {1e3 * loop['compute_p99_s']:.3f} ms, "
          f"degraded ticks {s['counters']['degraded_ticks']}")
    # every deadline run or counted (a stall over the last deadline ends the run at a later one)
    assert loop["ticks"] + loop["skipped"] == loop["deadlines"] >= 1201
    assert s["neutral_while_armed"] == 0 and s["counters"]["unhealthy_ticks"] == 0  # sensors alive: never neutral
    ts = read_csv(tmp_path / "timeseries.csv")
    assert np.all(ts["armed"] == 1) and np.all(ts["health"] != 2)
    drift = np.sqrt(ts["x"] ** 2 + ts["y"] ** 2 + ts["z"] ** 2)
    assert drift.max() <= 0.05, drift.max()  # station kept (started at the origin)


@pytest.mark.slow
@needs_root
def test_poshold_from_a_ground_station_on_a_busy_host(tmp_path, busy_cpus, mavutil, rov_hil_cli):
    """25 s armed in POSHOLD, two busy processes: 0 neutral ticks, misses ≤ 1 %, drift ≤ 5 cm.

    Misses are counted against the stack after the deadlines the hypervisor took (its steal time
    on the control node's CPU): the raw count is printed beside it."""
    busy_cpus(2)
    cpu = process_cpus(True)[0][0]  # the control node's CPU
    stolen0 = steal_s(cpu)
    port = free_udp_port()
    out = tmp_path / "run"
    proc = rov_hil_cli("sil", "--realtime", "--scenario", "station-keeping", "--duration", 34, "--no-plots",
                       "--gcs", f"udpin:{HOST}:{port}", "--out", out)
    gcs = Gcs(mavutil, port)
    try:
        assert gcs.wait(lambda g: g.received("HEARTBEAT"), 60.0), "the vehicle never sent a heartbeat"
        time.sleep(1.0)
        gcs.set_mode(POSHOLD)
        armed = False
        for _ in range(20):  # arming waits for an ok estimate; a ground station asks again
            gcs.arm()
            armed = gcs.wait(lambda g: any(h.base_mode & 128 for h in g.received("HEARTBEAT")[-3:]), 1.0)
            if armed:
                break
        assert armed, [m.text for m in gcs.received("STATUSTEXT")][-5:]
        time.sleep(25.0)
        gcs.arm(0)
        time.sleep(1.0)
        stdout, _ = proc.communicate(timeout=120)
    finally:
        gcs.close()
    stolen = steal_s(cpu) - stolen0
    s = json.loads((out / "summary.json").read_text())
    assert proc.returncode == acceptance_exit_code(s["acceptance"]), stdout  # 1 when a timing check failed
    granted(s)
    ts = read_csv(out / "timeseries.csv")
    on = np.flatnonzero(ts["armed"] == 1)
    first, last = on[0], on[-1]
    span = slice(first, last + 1)
    p = np.column_stack([ts["x"], ts["y"], ts["z"]])
    drift = float(np.linalg.norm(p[span] - p[first], axis=1).max())
    loop = s["loop"]
    print(f"busy host, POSHOLD {ts['t'][last] - ts['t'][first]:.1f} s: neutral ticks while armed "
          f"{s['neutral_while_armed']}, misses {loop['overruns']}/{loop['deadlines']} "
          f"({loop['deadline_miss_pct']:.3f} %), lateness p99 {1e3 * loop['lateness_p99_s']:.3f} ms, "
          f"compute p99 {1e3 * loop['compute_p99_s']:.3f} ms, drift {100 * drift:.2f} cm, "
          f"degraded ticks {s['counters']['degraded_ticks']}, CPU {cpu} taken by the hypervisor {stolen:.2f} s")
    assert ts["t"][last] - ts["t"][first] >= 24.0
    assert s["neutral_while_armed"] == 0 and np.all(ts["armed"][span] == 1)
    assert drift <= 0.05
    # ≤ 1 % of the deadlines missed by the stack; on a virtual machine whose host enforces a CPU
    # quota, the time the host took the control node's CPU away is not the stack's (both reported)
    lost_to_host = int(stolen / (1.0 / 200.0))
    assert loop["overruns"] - lost_to_host <= 0.01 * loop["deadlines"], (loop["overruns"], lost_to_host)
