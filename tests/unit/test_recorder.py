"""Flight recorder: MCAP round trip, files cut short, kill -9 of a writing process, thread errors."""

import dataclasses
import itertools
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros1.decoder import DecoderFactory

from rov_hil.contract.messages import CONTRACT_VERSION, ControlStatus, Estimate, SimTruth, ThrusterCommand
from rov_hil.control.reference import ReferenceSample
from rov_hil.runtime.inputs import TickOutput
from rov_hil.runtime.loop_stats import LoopSample
from rov_hil.runtime.log_ros1 import parse_schema
from rov_hil.runtime.recorder import RECORDS, TOPICS, FlightRecorder, RecorderError, read_log


def tick_output(k, t):
    s = 0.001 * k
    return TickOutput(
        command=ThrusterCommand(seq=k, t_sample=t, t_publish=t, armed=1,
                                normalized=np.linspace(-1, 1, 8) * s, force=np.arange(8.0) * s),
        estimate=Estimate(seq=k, t_sample=t, t_publish=t, eta=np.array([s, 2 * s, 1.0, 0.0, 0.0, np.pi / 3]),
                          nu=np.full(6, 1.0 / 3.0), sigma_eta=np.full(6, 1e-3), health=0),
        status=ControlStatus(seq=k, t_sample=t, t_publish=t, armed=1, rho=np.array([0.5 + s, 0.01, 0.02]),
                             s_norm=s, tau=np.arange(6.0) + s, ticks=k + 1),
        reference=ReferenceSample(np.full(6, s), np.zeros(6), np.zeros(6)),
        events=["armed"] if k == 0 else [],
    )


EPOCH_NS = 1_765_000_000_123_456_789  # a wall-clock time in December 2025


def stepping_wall_clock(step_ns=5_000_000):
    """A wall clock for tests: EPOCH_NS, then ``step_ns`` more at each reading."""
    return itertools.count(EPOCH_NS, step_ns).__next__


def test_round_trip_is_exact_and_indexed(tmp_path):
    path = tmp_path / "flight.mcap"
    n = 300
    with FlightRecorder(path, metadata={"vehicle": "bluerov2_heavy", "rate_hz": 200},
                        wall_clock=stepping_wall_clock()) as rec:
        for k in range(n):
            t = k / 200.0
            loop = LoopSample(k, t, float("nan") if k == 0 else 0.005, 1e-5 * k, 2e-4, 0, k + 1)
            assert rec.record_tick(t, tick_output(k, t), loop=loop, truth=SimTruth(seq=k, t_sample=t),
                                   dropped={"stale": 1} if k == 7 else {})
    assert rec.written == n and rec.dropped == 0
    log = read_log(path)
    assert log.complete
    # one message per tick on every channel; /tf/world at the first tick and once a (wall) second;
    # /log: the first tick and the event "armed"
    counts = {topic: n for topic in TOPICS} | {"/tf/estimate": n, "/tf/truth": n, "/tf/reference": n,
                                               "/tf/world": 2, "/log": 2}
    assert {topic: len(rows) for topic, rows in log.rows.items()} == counts
    assert log.metadata["rov_hil"] == {"contract_version": str(CONTRACT_VERSION), "vehicle": "bluerov2_heavy", "rate_hz": "200"}
    est = log.column("/state/estimate", "eta")
    expected = np.array([tick_output(k, 0.0).estimate.eta for k in range(n)])
    assert np.array_equal(est, expected)  # binary floats: bit for bit
    rho = log.column("/control/status", "rho")
    assert rho[123, 0] == 0.5 + 0.123
    # log time: the wall clock; the tick time is the field t_tick of every message of our channels
    loop_rows = log.topic("/control/loop")
    assert [r["_log_time"] for r in loop_rows][:3] == [EPOCH_NS, EPOCH_NS + 5_000_000, EPOCH_NS + 10_000_000]
    assert [r["_tick_time"] for r in loop_rows][:3] == [0, 5_000_000, 10_000_000]
    for topic in TOPICS:
        assert [r["t_tick"] for r in log.topic(topic)] == [k / 200.0 for k in range(n)], topic
        assert "t_tick" in log.schemas[topic]["properties"], topic
    assert log.topic("/control/loop")[0]["period"] is None  # NaN: read back as None, as JSON had it
    assert log.topic("/control/loop")[1]["period"] == 0.005
    assert log.topic("/control/health")[7]["dropped"] == {"stale": 1}
    assert log.topic("/control/health")[0]["events"] == ["armed"]
    assert "[m, rad]" in log.schemas["/state/estimate"]["properties"]["eta"]["description"]
    # Foxglove's frame tree: ned → base_link is the estimate, stamped with the log time
    tf = log.topic("/tf/estimate")[10]
    s = 0.001 * 10
    assert tf["timestamp"] == {"sec": (EPOCH_NS + 10 * 5_000_000) // 10**9, "nsec": (EPOCH_NS + 10 * 5_000_000) % 10**9}
    assert (tf["parent_frame_id"], tf["child_frame_id"]) == ("ned", "base_link")
    assert tf["translation"] == {"x": s, "y": 2 * s, "z": 1.0}
    assert tf["rotation"] == pytest.approx({"x": 0.0, "y": 0.0, "z": 0.5, "w": math.sqrt(3) / 2}, abs=1e-15)
    assert log.topic("/tf/world")[0]["child_frame_id"] == "ned"
    assert log.topic("/tf/truth")[0]["child_frame_id"] == "base_link_truth"
    assert log.topic("/tf/reference")[0]["translation"] == {"x": 0.0, "y": 0.0, "z": 0.0}
    events = log.topic("/log")
    assert [(e["level"], e["message"], e["name"]) for e in events] == [
        (2, "t=0.000 s: first tick (vehicle bluerov2_heavy)", "control"), (2, "t=0.000 s: armed", "control")]
    # what Foxglove relies on: ROS 1 and JSON schema channels, its schema names, a chunk index in the summary
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary.chunk_indexes and summary.statistics.message_count == sum(counts.values())
        encodings = {c.topic: (summary.schemas[c.schema_id].encoding, c.message_encoding)
                     for c in summary.channels.values()}
        assert {t for t, e in encodings.items() if e == ("ros1msg", "ros1")} == set(RECORDS)
        assert {t for t, e in encodings.items() if e == ("jsonschema", "json")} == set(encodings) - set(RECORDS)
        names = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        assert names["/tf/estimate"] == names["/tf/world"] == "foxglove.FrameTransform"
        assert names["/log"] == "foxglove.Log"
        assert names["/control/status"] == "rov_hil/ControlStatus"
        schema, _, first = next(iter(reader.iter_messages(topics=["/control/status"])))
        assert parse_schema(schema.name, schema.data.decode()).unpack(first.data)["ticks"] == 1
        assert first.log_time == EPOCH_NS and first.publish_time == 0  # publish time: t_publish
    # the MCAP project's ROS 1 decoder reads every message of our ROS 1 channels as read_log does
    with open(path, "rb") as f:
        decoded = {}
        for _, ch, _, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=list(RECORDS), log_time_order=False):
            decoded.setdefault(ch.topic, []).append({k: (list(v) if isinstance(v, tuple) else v)
                                                     for k, v in ((k, getattr(msg, k)) for k in msg.__slots__)})
    assert set(decoded) == set(RECORDS)
    for topic, rows in decoded.items():
        ours = [{k: v for k, v in r.items() if not k.startswith("_")} for r in log.topic(topic)]
        nan_as_none = [{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()} for r in rows]
        assert nan_as_none == ours, topic


def test_file_cut_anywhere_reads_its_complete_chunks(tmp_path, rng):
    path = tmp_path / "whole.mcap"
    with FlightRecorder(path, flush_period=0.5, compression="none") as rec:
        for k in range(400):
            rec.record_tick(k * 0.005, tick_output(k, k * 0.005))
    data = path.read_bytes()
    whole = read_log(path)
    cut_path = tmp_path / "cut.mcap"
    for cut in sorted(rng.integers(8, len(data) - 1, 12)):
        cut_path.write_bytes(data[:cut])
        log = read_log(cut_path)
        assert not log.complete
        rows = log.topic("/control/status")
        assert rows == whole.topic("/control/status")[: len(rows)]  # a prefix, never garbage


def test_writer_error_is_raised_to_the_loop(tmp_path):
    rec = FlightRecorder(tmp_path / "bad.mcap")
    bad = TickOutput(command=None, estimate=None, status=None)  # not payloads: the writer fails on it
    rec.record_tick(0.0, bad)
    for _ in range(200):  # bounded wait for the thread to stop
        if not rec._thread.is_alive():
            break
        time.sleep(0.01)
    with pytest.raises(RecorderError, match="stopped"):
        rec.record_tick(0.005, tick_output(1, 0.005))
    with pytest.raises(RecorderError, match="stopped"):
        rec.close()


def test_a_record_that_does_not_fit_its_schema_goes_to_the_log_as_json_and_the_writer_goes_on(tmp_path):
    """A payload of another shape (five wrench components, an armed flag of 300) cannot be a ROS 1
    message of its channel: its numbers go to /log as a warning with their JSON text, counted."""
    path = tmp_path / "unfit.mcap"
    odd = tick_output(1, 0.005)
    odd.status = dataclasses.replace(odd.status, tau=np.arange(5.0))
    odd.command = dataclasses.replace(odd.command, armed=300)
    odd.reference = "station"  # not a reference sample at all
    wrapped = tick_output(2, 0.01)
    wrapped.estimate = dataclasses.replace(wrapped.estimate, seq=2**32 + 5)  # wraps as on the wire, fits
    with FlightRecorder(path) as rec:
        for k, out in enumerate((tick_output(0, 0.0), odd, wrapped)):
            rec.record_tick(k * 0.005, out)
    assert rec.unfit == 3 and rec.written == 3
    log = read_log(path)
    assert [r["ticks"] for r in log.topic("/control/status")] == [1, 3]  # the odd tick's is in /log
    assert len(log.topic("/actuator/thrusters/cmd")) == 2 and len(log.topic("/state/estimate")) == 3
    assert [r["seq"] for r in log.topic("/state/estimate")] == [0, 1, 5]
    assert len(log.topic("/control/reference")) == 2
    warnings = [r["message"] for r in log.topic("/log") if r["level"] == 3]
    assert len(warnings) == 3
    assert 'does not fit rov_hil/ReferenceSample: {"t_tick":0.005,"value":"station"}' in " ".join(warnings)
    status_text = next(w for w in warnings if "/control/status" in w)
    assert status_text.startswith("t=0.005 s: /control/status does not fit rov_hil/ControlStatus: ")
    assert json.loads(status_text.split(": ", 2)[2])["tau"] == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert any('"armed":300' in w for w in warnings)


def test_full_queue_drops_and_counts_instead_of_blocking(tmp_path):
    gate = threading.Event()

    class SlowRecorder(FlightRecorder):
        def _write_tick(self, item):
            gate.wait(5.0)
            super()._write_tick(item)

    rec = SlowRecorder(tmp_path / "slow.mcap", queue_size=4)
    t0 = time.monotonic()
    results = [rec.record_tick(k * 0.005, tick_output(k, k * 0.005)) for k in range(20)]
    assert time.monotonic() - t0 < 0.5  # never blocked on the stuck writer
    assert results.count(False) == rec.dropped and rec.dropped >= 20 - 4 - 1
    gate.set()
    rec.close()
    assert rec.written == 20 - rec.dropped


def test_a_lossless_recorder_makes_the_loop_wait_instead_of_dropping(tmp_path):
    """Lockstep runs: a writer that falls behind slows the loop down, and every tick is in the log."""
    class SlowRecorder(FlightRecorder):
        def _write_tick(self, item):
            time.sleep(0.002)
            super()._write_tick(item)

    path = tmp_path / "lossless.mcap"
    rec = SlowRecorder(path, queue_size=4, lossless=True)
    results = [rec.record_tick(k * 0.005, tick_output(k, k * 0.005)) for k in range(60)]
    rec.close()
    assert results == [True] * 60 and rec.dropped == 0 and rec.written == 60
    assert rec.waited >= 1  # the queue of 4 was full at least once
    assert [r["ticks"] for r in read_log(path).topic("/control/status")] == list(range(1, 61))


def test_a_lossless_recorder_whose_writer_failed_raises_instead_of_waiting(tmp_path):
    gate = threading.Event()

    class FailingRecorder(FlightRecorder):
        def _write_tick(self, item):
            gate.wait(5.0)
            raise OSError("disk gone")

    rec = FailingRecorder(tmp_path / "f.mcap", queue_size=2, lossless=True)
    t0 = time.monotonic()
    with pytest.raises(RecorderError, match="disk gone"):
        for k in range(10):
            rec.record_tick(k * 0.005, tick_output(k, k * 0.005))
            gate.set()  # the queue is full from the third tick on; the writer fails then
    assert time.monotonic() - t0 < 5.0
    with pytest.raises(RecorderError):
        rec.close()


def test_settings_are_checked(tmp_path):
    with pytest.raises(ValueError, match="flush_period"):
        FlightRecorder(tmp_path / "x.mcap", flush_period=1.5)
    with pytest.raises(ValueError, match="compression"):
        FlightRecorder(tmp_path / "x.mcap", compression="bz2")


CHILD = textwrap.dedent(
    """
    import sys
    import numpy as np
    from rov_hil.runtime.clock import WallClock
    from rov_hil.runtime.loop_stats import LoopStats
    from rov_hil.runtime.recorder import FlightRecorder
    sys.path.insert(0, sys.argv[2])
    from test_recorder import tick_output

    rec = FlightRecorder(sys.argv[1], flush_period=0.5)
    clock = WallClock(0.005)
    stats = LoopStats(0.005)
    print("ready", flush=True)
    for k in range(4000):  # 20 s at most; the parent kills it long before
        tick = clock.wait()
        rec.record_tick(tick.t, tick_output(k, tick.t), loop=stats.record(tick, 0.0))
    rec.close()
    """
)


def test_kill_9_loses_at_most_the_last_second(tmp_path):
    path = tmp_path / "killed.mcap"
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(path), os.path.dirname(__file__)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "ready"
        time.sleep(2.3)
        killed_at = time.monotonic()  # CLOCK_MONOTONIC is shared by parent and child
        os.kill(child.pid, signal.SIGKILL)
        child.wait(10)
    finally:
        if child.poll() is None:
            os.kill(child.pid, signal.SIGKILL)
            child.wait(10)
        child.stdout.close()
        child.stderr.close()
    assert child.returncode == -signal.SIGKILL
    log = read_log(path)
    assert not log.complete  # the writer never got to close: no summary
    # the mcap package's default reader opens it as it is (so does Foxglove): every message read_log has
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        default = [(ch.topic, m.log_time) for _, ch, m in make_reader(f).iter_messages()]
    assert len(default) == sum(len(rows) for rows in log.rows.values())
    assert [lt for topic, lt in default if topic == "/control/loop"] == [r["_log_time"] for r in log.topic("/control/loop")]
    loop = log.topic("/control/loop")
    ticks = [r["ticks"] for r in loop]
    assert ticks == list(range(1, len(ticks) + 1))  # every tick up to the last flushed one, no hole
    assert all(len(log.topic(t)) == len(loop) for t in ("/state/estimate", "/control/status",
                                                          "/actuator/thrusters/cmd", "/control/health"))
    last_t = loop[-1]["t"]
    assert killed_at - last_t <= 1.0, f"lost {killed_at - last_t:.3f} s before the kill"
    assert len(loop) >= 200  # the child really ran for more than a second


def test_writer_thread_takes_its_own_fifo_priority(tmp_path):
    """The writer thread sets SCHED_FIFO on itself (below the loop's); a refusal is reported, never raised."""
    with FlightRecorder(tmp_path / "f.mcap", fifo_priority=30) as rec:
        assert rec.record_tick(0.0, tick_output(0, 0.0))
    rep = rec.realtime_report
    assert rep is not None and len(rep.applied) + len(rep.refused) == 1
    assert rep.applied == ("SCHED_FIFO 30",) or rep.refused[0].startswith("SCHED_FIFO 30: ")
    with FlightRecorder(tmp_path / "g.mcap") as plain:
        assert plain.realtime_report is None  # nothing asked, nothing done


def test_a_log_from_before_t_tick_reads_its_tick_time_from_the_log_time(tmp_path):
    """Logs written while the log time was the tick time keep working with readers of ``_tick_time``."""
    from mcap.writer import Writer

    path = tmp_path / "old.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema(name="LoopSample", encoding="jsonschema", data=b'{"type":"object"}')
        ch = w.register_channel(topic="/control/loop", message_encoding="json", schema_id=sid)
        for k in range(3):
            w.add_message(ch, log_time=k * 5_000_000, publish_time=k * 5_000_000, data=b'{"ticks":%d}' % (k + 1))
        w.finish()
    assert [(r["_tick_time"], r["_log_time"]) for r in read_log(path).topic("/control/loop")] == [
        (0, 0), (5_000_000, 5_000_000), (10_000_000, 10_000_000)]


def test_events_of_a_tick_in_failsafe_or_held_neutral_are_warnings(tmp_path):
    path = tmp_path / "f.mcap"
    calm = tick_output(0, 0.0)  # "armed", nothing wrong
    failsafe = dataclasses.replace(tick_output(1, 0.005), events=["failsafe gcs: surface"])
    failsafe.status = dataclasses.replace(failsafe.status, failsafe=1)
    neutral = dataclasses.replace(tick_output(2, 0.01), events=["estimate bad: thrusters neutral"])
    neutral.command = dataclasses.replace(neutral.command, armed=0)
    with FlightRecorder(path) as rec:
        for k, out in enumerate((calm, failsafe, neutral)):
            rec.record_tick(k * 0.005, out)
    assert [(r["level"], r["message"]) for r in read_log(path).topic("/log")] == [
        (2, "t=0.000 s: first tick"), (2, "t=0.000 s: armed"), (3, "t=0.005 s: failsafe gcs: surface"),
        (3, "t=0.010 s: estimate bad: thrusters neutral")]


@pytest.mark.parametrize("case", ["cbor channel", "short ros1 message", "ros1 without its schema", "variable-length array",
                                  "json array", "json schema not json", "t_tick a string"])
def test_a_log_the_reader_cannot_decode_is_a_clear_error(tmp_path, case):
    from mcap.exceptions import McapError
    from mcap.writer import Writer

    from rov_hil.runtime.recorder import LOOP_RECORD

    path = tmp_path / "odd.mcap"
    text = LOOP_RECORD.schema_text().encode()
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        if case == "cbor channel":
            sid, encoding, data = w.register_schema(name="X", encoding="", data=b""), "cbor", b"\xa0"
        elif case == "ros1 without its schema":
            sid, encoding, data = 0, "ros1", b""
        elif case == "variable-length array":
            sid = w.register_schema(name="rov_hil/X", encoding="ros1msg", data=b"float64[] x\n")
            encoding, data = "ros1", b"\0" * 4
        elif case.startswith("json") or case.startswith("t_tick"):
            schema = b"{" if case == "json schema not json" else b'{"type":"object"}'
            sid = w.register_schema(name="LoopSample", encoding="jsonschema", data=schema)
            encoding, data = "json", b"[1]" if case == "json array" else b'{"t_tick":"0.5"}'
        else:
            sid = w.register_schema(name=LOOP_RECORD.name, encoding="ros1msg", data=text)
            encoding, data = "ros1", b"\0" * (LOOP_RECORD.size - 1)
        ch = w.register_channel(topic="/control/loop", message_encoding=encoding, schema_id=sid)
        w.add_message(ch, log_time=0, publish_time=0, data=data)
        w.finish()
    with pytest.raises(McapError, match="/control/loop"):
        read_log(path)


def test_the_health_channel_s_json_is_what_json_writes_whatever_the_values(tmp_path):
    """/control/health goes through the fast JSON layout; values it cannot write (NaN, numpy scalars,
    an array of another length) go through json.dumps instead: the same rows either way."""
    path = tmp_path / "h.mcap"
    odd = [dict(sensor_age=np.array([0.5, np.nan, 1.0])), dict(sensor_age=np.zeros(2)),
           dict(health=np.int64(1)), dict(sensor_age=np.array([1e-300, 1e300, -0.0]))]
    outs = []
    for k, change in enumerate([{}] + odd):
        out = tick_output(k, k * 0.005)
        out.estimate = dataclasses.replace(out.estimate, **change)
        outs.append(out)
    with FlightRecorder(path) as rec:
        for k, out in enumerate(outs):
            rec.record_tick(k * 0.005, out, dropped={"stale": k} if k else {})
    rows = read_log(path).topic("/control/health")
    assert len(rows) == len(outs)
    for k, (row, out) in enumerate(zip(rows, outs)):
        age = [None if math.isnan(a) else a for a in np.asarray(out.estimate.sensor_age, dtype=float).tolist()]
        want = {"t_tick": k * 0.005, "estimate_health": int(out.estimate.health), "sensor_flags": 0,
                "sensor_age": age, "failsafe": 0, "armed": 1, "dropped": {"stale": k} if k else {},
                "events": ["armed"] if k == 0 else []}
        assert {key: v for key, v in row.items() if not key.startswith("_")} == want, k
