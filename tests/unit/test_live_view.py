"""Live view: a real WebSocket client gets the channels and the streamed pose; bad addresses are refused."""

import json
import subprocess
import sys
import textwrap
import threading
import time
from importlib.util import find_spec

import pytest

from foxglove_client import receive
from rov_hil.runtime.live_view import LiveView, LiveViewError, parse_address
from rov_hil.runtime.recorder import FOXGLOVE_TOPICS, RECORDS, TOPICS, FlightRecorder
from rov_hil_app.cli import main
from test_recorder import tick_output

needs_sdk = pytest.mark.skipif(find_spec("foxglove") is None or find_spec("websockets") is None,
                               reason="the live view's tests need foxglove-sdk and websockets (the test extra)")


def test_address_parsing():
    assert parse_address("8765") == ("127.0.0.1", 8765)
    assert parse_address("0.0.0.0:9000") == ("0.0.0.0", 9000)
    assert parse_address("[::1]:0") == ("::1", 0)
    for bad in ("", "x", "127.0.0.1:", "70000", ":-1"):
        with pytest.raises(ValueError, match="--foxglove"):
            parse_address(bad)


def test_bad_address_is_a_usage_error_and_a_missing_sdk_a_clear_one(monkeypatch, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["run", "--config", "config/runtime/sil_zenoh.toml", "--foxglove", "localhost:http"])
    assert exc.value.code == 2 and "--foxglove" in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "foxglove", None)  # as if not installed
    with pytest.raises(LiveViewError, match=r"needs the foxglove-sdk package: pip install 'rov_hil\[live\]'"):
        LiveView("127.0.0.1", 0)


@needs_sdk
def test_client_gets_the_channels_and_the_pose_while_the_recorder_runs(tmp_path):
    live = LiveView("127.0.0.1", 0)  # a free port
    assert live.port > 0 and live.url == f"ws://127.0.0.1:{live.port}"
    rec = FlightRecorder(None, live=live, flush_period=0.1)  # no file: the live view only
    stop = threading.Event()

    def loop():  # 200 Hz ticks until the client has what it wants (bounded: 60 s)
        for k in range(12000):
            if stop.is_set():
                break
            rec.record_tick(k * 0.005, tick_output(k, k * 0.005))
            time.sleep(0.005)

    th = threading.Thread(target=loop)
    th.start()
    try:
        got = receive(live.url, "/tf/estimate", n=3, timeout=15.0)
        status = receive(live.url, "/control/status", n=3, timeout=15.0)["messages"]  # ROS 1, by its schema
    finally:
        stop.set()
        th.join(30)
        rec.close()
    assert got["subprotocol"] in ("foxglove.websocket.v1", "foxglove.sdk.v1")
    assert got["server_info"]["name"] == "rov_hil"
    channels = got["channels"]
    assert set(channels) == set(TOPICS) | set(FOXGLOVE_TOPICS)
    assert channels["/tf/estimate"]["schemaName"] == "foxglove.FrameTransform"
    assert channels["/log"]["schemaName"] == "foxglove.Log"
    assert channels["/control/status"]["schemaName"] == "rov_hil/ControlStatus"
    assert {t for t in channels if channels[t]["encoding"] == "ros1"} == set(RECORDS)
    assert {channels[t]["encoding"] for t in set(channels) - set(RECORDS)} == {"json"}
    assert {channels[t]["schemaEncoding"] for t in RECORDS} == {"ros1msg"}
    now = time.time_ns()
    for log_time, tf in got["messages"]:
        assert tf["child_frame_id"] == "base_link" and tf["parent_frame_id"] == "ned"
        assert 0 < now - log_time < 60e9  # the wall clock
        assert tf["timestamp"]["sec"] == log_time // 10**9
    ticks = [m["ticks"] for _, m in status]
    assert ticks == list(range(ticks[0], ticks[0] + 3)) and ticks[0] >= 1  # consecutive ticks, in order
    assert all(m["rho"][0] == 0.5 + 0.001 * (m["ticks"] - 1) for _, m in status)
    assert rec.dropped == 0 and live.published >= 3 and live.errors == 0
    assert rec.live_report()["published"] == live.published


@needs_sdk
def test_port_in_use_is_a_clear_error():
    first = LiveView("127.0.0.1", 0)
    try:
        with pytest.raises(LiveViewError, match="cannot listen"):
            LiveView("127.0.0.1", first.port)
    finally:
        first.close()


SCHEDULING = textwrap.dedent("""
    import json
    import os
    from rov_hil.runtime.live_view import LiveView
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(55))  # as a node's process level
    except PermissionError:
        raise SystemExit(3)
    before = set(os.listdir("/proc/self/task"))
    live = LiveView("127.0.0.1", 0)
    new = set(os.listdir("/proc/self/task")) - before
    print(json.dumps({"new": [os.sched_getscheduler(int(t)) for t in new], "other": os.SCHED_OTHER}))
    live.close()
""")


@needs_sdk
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="per-thread scheduling of Linux")
def test_server_threads_have_normal_scheduling_in_a_real_time_process():
    """A node's threads inherit SCHED_FIFO above its loop; the live view's server threads must not."""
    run = subprocess.run([sys.executable, "-c", SCHEDULING], capture_output=True, text=True, timeout=60)
    if run.returncode == 3:
        pytest.skip("SCHED_FIFO not permitted here")
    assert run.returncode == 0, run.stderr
    got = json.loads(run.stdout)
    assert got["new"] and set(got["new"]) == {got["other"]}, got


class _StuckView:
    """A live view whose every publish waits until released (a server thread stuck on a client)."""

    def __init__(self):
        self.release = threading.Event()
        self.published = 0

    def advertise(self, topic, spec):
        pass

    def publish(self, topic, log_time, data):
        self.release.wait()
        self.published += 1

    def report(self):
        return {"published": self.published}

    def close(self):
        pass


def test_a_stuck_live_view_costs_the_loop_dropped_ticks_never_a_wait():
    """The loop's side is one non-blocking put: with the writer stuck in publish, every record_tick
    returns, the ticks beyond the queue are dropped and counted."""
    live = _StuckView()
    rec = FlightRecorder(None, live=live, queue_size=4, flush_period=0.1)
    results = []
    th = threading.Thread(target=lambda: results.extend(rec.record_tick(k * 0.01, tick_output(k, k * 0.01))
                                                        for k in range(50)))
    th.start()
    th.join(30)  # a guard against a hang, not a measure: the 50 calls return at once
    stuck = th.is_alive()
    live.release.set()
    th.join()
    rec.close()
    assert not stuck and len(results) == 50
    assert rec.dropped == results.count(False) >= 50 - 4 - 1  # the queue, and the tick the writer holds
    assert live.published > 0
