"""Checks on a flight log that hold on a busy host too: they separate what the controller did from
what a stalled host made it do."""

import numpy as np


def steady(log, late_s: float = 0.001) -> np.ndarray:
    """Per tick of the log: True where this tick and the one before it started on time (lateness
    below ``late_s``, no overrun between them) with the same estimate health, so a change of the
    command from one to the other is the controller's own, not the response to a host stall or to an
    estimate that went bad or came back."""
    loop = log.topic("/control/loop")
    late = np.array([r["lateness"] for r in loop], dtype=float) < late_s
    overruns = np.array([r["overruns"] for r in loop], dtype=float)
    health = log.column("/state/estimate", "health")
    out = np.zeros(len(loop), dtype=bool)
    out[1:] = late[1:] & late[:-1] & (np.diff(overruns) == 0) & (health[1:] == health[:-1])
    return out


def foxglove_view(path, started_ns: int) -> dict:
    """What Foxglove finds in a flight log, read with the ``mcap`` package's default reader: the
    schema name of each topic and the log times per topic. Checks what holds for every run: the
    log times are on the wall clock (between ``started_ns``, ``time.time_ns()`` before the run,
    and now), in order per topic, and Foxglove's frame tree and log are there beside our channels."""
    import time

    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        schemas = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        times: dict = {}
        for _, ch, msg in reader.iter_messages(log_time_order=False):
            times.setdefault(ch.topic, []).append(msg.log_time)
    now = time.time_ns()
    assert schemas["/tf/estimate"] == schemas["/tf/world"] == "foxglove.FrameTransform", schemas
    assert schemas["/log"] == "foxglove.Log", schemas
    for topic in ("/tf/world", "/tf/estimate", "/log", "/state/estimate", "/control/status"):
        t = np.array(times[topic])
        assert started_ns <= t[0] and t[-1] <= now, topic  # the wall clock, not the tick time
        assert np.all(np.diff(t) >= 0), topic
    assert len(times["/tf/estimate"]) == len(times["/state/estimate"])
    return {"schemas": schemas, "log_times": times}
