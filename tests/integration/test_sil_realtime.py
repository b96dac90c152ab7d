"""``rov-hil sil --realtime``: both processes on wall clocks with one epoch, 200 Hz.

The default-suite run is short and asserts what holds on a loaded two-core machine too: the run
completes in real time, every deadline is accounted for, the statistics land in ``summary.json``
and the circle is tracked closely. The acceptance run (60 s: deadline misses ≤ 0.1 %, p99
lateness ≤ 0.5 ms, the paper scenario's circle bounds) is marked slow; ``bench/bench_sil.py`` measures
the same numbers and the latencies.
"""

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from rov_hil_app.cli import main
from rov_hil_app.jobs.simulate import acceptance_exit_code
from rov_hil_app.report.metrics import position_error
from rov_hil.runtime.recorder import read_log
from rov_hil.runtime.timeseries import POSE, read_csv
from rov_hil.runtime.zenoh_session import free_loopback_port
from flight_checks import foxglove_view

LOOP_KEYS = ("ticks", "deadlines", "overruns", "skipped", "miss_ratio", "deadline_miss_pct", "lateness_p50_s",
             "lateness_p99_s", "compute_p50_s", "compute_p99_s", "period_p50_s")


def run(tmp_path, duration, *extra):
    out = tmp_path / "rt"
    code = main(["sil", "--scenario", "circle", "--realtime", "--duration", str(duration), "--seed", "4",
                 "--out", str(out), *extra])
    s = json.loads((out / "summary.json").read_text())
    # 1 when a check failed (on a loaded host: the real-time timing checks), else 0
    assert code == acceptance_exit_code(s["acceptance"])
    return out, s


def test_sil_realtime_short_run(tmp_path):
    duration = 5.0
    started_ns = time.time_ns()
    # a Foxglove client of the control node's live view, connecting while the run starts
    port = free_loopback_port()
    live: dict = {}

    def client():
        try:
            from foxglove_client import receive_with_retry

            live.update(receive_with_retry(f"ws://127.0.0.1:{port}", "/tf/estimate", n=5, timeout=40.0))
        except Exception as exc:  # noqa: BLE001 - reported by the assertion below
            live["error"] = repr(exc)

    th = threading.Thread(target=client, daemon=True)
    th.start()
    out, s = run(tmp_path, duration, "--no-plots", "--foxglove", f"127.0.0.1:{port}")
    th.join(10.0)
    assert s["mode"] == "realtime"
    loop = s["loop"]
    for k in LOOP_KEYS:
        assert loop[k] is not None, k
    n = int(round(duration * 200)) + 1
    # every deadline 0..n-1 was either run or counted as skipped; nothing ran twice (a host stall
    # over the last deadline ends the run at a later one)
    assert loop["deadlines"] >= n and loop["ticks"] + loop["skipped"] == loop["deadlines"]
    assert loop["overruns"] >= loop["skipped"] and s["ticks"] == loop["ticks"]
    assert loop["period_p50_s"] == pytest.approx(0.005, abs=2e-4)
    assert 0.0 <= loop["lateness_p50_s"] < 0.005 and 0.0 < loop["compute_p50_s"] < 0.005
    assert s["wall_time_s"] == pytest.approx(duration, abs=0.5)  # real time, not faster
    for name in ("deadline_misses_le_0.1pct", "lateness_p99_le_0.5ms"):
        assert name in s["acceptance"]
    ts = read_csv(out / "timeseries.csv")
    before = s["timeseries_rows_before_truth"]  # ticks before the first sim/truth write no row
    assert len(ts["t"]) + before == loop["ticks"] and len(ts["t"]) > 0
    k = (ts["t"] - s["phase_s"]) / 0.005  # rows at the deadlines t = phase + k·T, k = 0 .. n-1
    assert np.allclose(k, np.round(k), atol=1e-6) and np.all(np.diff(k) >= 0.5)
    for c in POSE:
        assert not np.isnan(ts[c]).any(), c  # true state from sim/truth on every row, the first included
    # safety on any host: armed from the start, the sensors alive, so never a neutral tick
    assert s["neutral_while_armed"] == 0 and np.all(ts["armed"] == 1) and np.all(ts["health"] != 2)
    # tracked in closed loop across two processes (the reference travels 2.5 m in these 5 s; quiet
    # host: about 2.5 cm at most), with the margin of host stalls (the reference moves 5 cm in each
    # 100 ms a busy host takes a CPU away; measured 6.7 cm in one loaded run)
    assert np.max(position_error(ts)) < 0.15
    # every command the node published reached the simulated ESCs or was counted there (a few may be
    # in flight when the simulator ends); the ESCs never timed out
    sim = s["simulator"]
    dropped = sum(sum(r.values()) for r in sim["dropped_commands"].values())
    assert sim["commands_received"] + dropped >= loop["ticks"] - 5 and sim["esc_stops"] == []
    # nothing malformed: what a host stall costs is counted (samples older than their bound, pushed
    # out of a full ring, or stamped more than the bound after a tick whose read the stall delayed),
    # no more
    reasons = {r for by_reason in s["dropped_inputs"].values() for r in by_reason}
    assert reasons <= {"stale", "overflow", "future"} and s["flight_log_ticks"]["written"] == loop["ticks"]
    lat = s["latency"]["sensor_to_command"]
    assert lat["n"] == loop["ticks"] and 0.0 < lat["p50_s"] < 0.005
    # each tick started on the IMU sample due at its deadline or at the 1.5 ms bound, never later
    # (how many waited out the bound depends on the host's load: bench/bench_sil.py measures it)
    trig = s["trigger"]
    assert trig["channel"] == "imu" and trig["triggered"] + trig["timeouts"] == loop["ticks"]
    assert trig["triggered"] > 0 and s["phase_s"] == 0.0
    assert 0.0 < loop["wait_p50_s"] <= trig["timeout_s"] and loop["wait_max_s"] <= trig["timeout_s"] + 1e-9
    # the flight log holds each command as published: its wall publication time after its tick time
    log = read_log(out / "flight.mcap")
    age = log.column("/actuator/thrusters/cmd", "t_publish") - log.column("/actuator/thrusters/cmd", "t_sample")
    assert np.all(age > 0.0) and np.median(age) < 0.005
    # on the wall clock: Foxglove's channels, log times the wall clock's; the loop's time is t_tick
    foxglove_view(out / "flight.mcap", started_ns)
    assert np.array_equal(log.column("/control/loop", "t_tick"), log.column("/control/loop", "t"))
    # the live view served the pose to a real client while the loop ran, and never failed a message
    assert "error" not in live, live.get("error")
    assert live["channels"]["/tf/estimate"]["schemaName"] == "foxglove.FrameTransform"
    assert "/control/status" in live["channels"] and len(live["messages"]) == 5
    assert all(tf["child_frame_id"] == "base_link" and started_ns <= t for t, tf in live["messages"])
    assert s["live_view"]["published"] > 0 and s["live_view"]["errors"] == 0


def test_live_view_on_a_port_in_use_is_one_line_and_exit_2(tmp_path, capsys):
    pytest.importorskip("foxglove")
    from rov_hil.runtime.live_view import LiveView

    taken = LiveView("127.0.0.1", 0)
    try:
        code = main(["sil", "--scenario", "circle", "--realtime", "--duration", "2", "--no-plots",
                     "--foxglove", str(taken.port), "--out", str(tmp_path / "rt")])
    finally:
        taken.close()
    assert code == 2
    assert f"control: rov-hil: the live view cannot listen on 127.0.0.1:{taken.port}" in capsys.readouterr().err


@pytest.mark.slow
def test_sil_realtime_acceptance_60s(tmp_path):
    """The timing acceptance run: 60 s at 200 Hz, misses ≤ 0.1 %, p99 lateness ≤ 0.5 ms, circle within bounds."""
    _, s = run(tmp_path, 60.0)
    failed = {k: c for k, c in s["acceptance"].items() if not c["pass"]}
    assert not failed, failed


def test_vehicle_config_runs_alone_on_the_wall_clock_and_stays_disarmed(tmp_path):
    """``rov-hil run`` with the packaged vehicle-style config (router file, credentials, real-time table and
    log path replaced for the test): 1 s alone on the wall clock, no sensors, no operator — it ticks every
    deadline, never arms, reports the estimate unhealthy and closes its flight log."""
    from rov_hil.config import config_root

    from rov_hil.runtime.zenoh_access import write_credentials

    text = config_root().joinpath("runtime", "vehicle_rov1.toml").read_text()
    access = write_credentials(tmp_path / "credentials", "rov1")["access"]  # as `rov-hil credentials` makes them
    lines = []
    for line in text.splitlines():
        if line.startswith("[runtime.realtime]"):
            break  # the test process's host is not the vehicle: no SCHED_FIFO, pinning, mlockall
        if line.startswith("config_file"):
            line = 'listen = ["tcp/127.0.0.1:0"]'
        elif line.startswith("loopback_only"):
            line = "loopback_only = true"
        elif line.startswith("access = "):
            line = f'access = "{access}"'
        elif line.startswith("path = "):
            line = f'path = "{tmp_path / "flight.mcap"}"'
        elif line.startswith("duration_s"):
            line = "duration_s = 1.0"
        lines.append(line)
    lines += ["[outputs]", f'summary = "{tmp_path / "summary.json"}"']
    cfg = tmp_path / "vehicle.toml"
    cfg.write_text("\n".join(lines) + "\n")
    child = subprocess.Popen([sys.executable, "-m", "rov_hil_app", "-v", "run", "--config", str(cfg),
                              "--log-file", str(tmp_path / "logs" / "control.log")],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    try:
        out, err = child.communicate(timeout=60)
    finally:
        if child.poll() is None:
            os.kill(child.pid, signal.SIGKILL)
            child.communicate(timeout=10)
    assert child.returncode == 0, err
    r = json.loads((tmp_path / "summary.json").read_text())["report"]
    assert r["stop_reason"] == "ticks" and r["ticks"] + r["loop"]["skipped"] == 201
    assert r["neutral_while_armed"] == 0 and r["health_transitions"][-1][1] != 0
    log = read_log(tmp_path / "flight.mcap")
    assert log.complete and len(log.topic("/actuator/thrusters/cmd")) == r["ticks"]
    assert not log.column("/actuator/thrusters/cmd", "armed").any()
    assert (log.column("/control/status", "mode") == 19).all()  # booted in MANUAL, disarmed
    # -v: the library's records at INFO on stderr and, with timestamps, in the --log-file
    logged = (tmp_path / "logs" / "control.log").read_text().splitlines()
    stop = [x for x in logged if "rov_hil.runtime.node: control node rov1/" in x and "stopped: ticks" in x]
    assert len(stop) == 1 and re.match(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{3} INFO ", stop[0])
    assert "INFO rov_hil.runtime.node: control node rov1/" in err
