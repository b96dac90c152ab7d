"""The Zenoh mailbox without Zenoh: decoding, drop reasons, order, ages, rings, threads."""

import math
import struct
import threading

import numpy as np
import pytest

from rov_hil.contract import keys
from rov_hil.contract.messages import decode
from rov_hil.errors import ContractError
from rov_hil.contract.messages import (
    CONTRACT_VERSION,
    ArmJoints,
    DepthSample,
    ImuSample,
    LeakStatus,
    OperatorRequest,
    SimClock,
    ThrusterStatus,
)
from rov_hil.runtime.inputs import Inputs
from rov_hil.runtime.mailbox import (
    DROP_REASONS,
    Channel,
    Mailbox,
    MailboxFault,
    check_payload,
    vehicle_channels,
)

V = "rov1"


def imu(seq, t, gyro=(0.0, 0.0, 0.0)):
    return ImuSample(seq=seq, t_sample=t, t_publish=t, gyro=np.array(gyro, float), accel=np.array([0.0, 0.0, -9.81]))


def box(**kw):
    return Mailbox(vehicle_channels(V, sensor_max_age=0.1, ring_depth=4, clock=True), **kw)


class FakeSample:
    def __init__(self, key, data, source_info=None):
        self.key_expr = key
        self.payload = FakeBytes(data)
        self.source_info = source_info


class FakeBytes:
    def __init__(self, data):
        self._data = data

    def to_bytes(self):
        return self._data


def test_valid_samples_become_inputs_in_order():
    mb = box()
    for k in range(3):
        assert mb.offer("imu", imu(k, 0.01 * k).encode()) is None
    mb.offer("depth", DepthSample(seq=0, t_sample=0.02, depth=1.5).encode())
    mb.offer("thruster_status", ThrusterStatus(seq=0, t_sample=0.01, healthy_mask=0x7F).encode())
    mb.offer("thruster_status", ThrusterStatus(seq=1, t_sample=0.02, healthy_mask=0x3F).encode())
    mb.offer("operator_requests", OperatorRequest(seq=0, t_sample=0.0, kind=OperatorRequest.ARM).encode())
    got = mb.take_inputs(0.02)
    assert isinstance(got, Inputs)
    assert [s.seq for s in got.imu] == [0, 1, 2]
    assert got.imu[2].t_sample == 0.02
    assert got.depth[0].depth == 1.5
    assert got.thruster_status.healthy_mask == 0x3F  # single-value field: the newest
    assert got.operator_requests[0].kind == OperatorRequest.ARM
    assert got.arm == [] and got.setpoint is None and got.dropped == {}
    again = mb.take_inputs(0.03)
    assert again.imu == [] and again.thruster_status is None  # each sample is handed over once


def test_check_payload_reasons():
    good = imu(1, 0.0).encode()
    assert check_payload(good, ImuSample)[1] is None
    assert check_payload(b"", ImuSample) == (None, "malformed")
    assert check_payload(good[:-1], ImuSample) == (None, "malformed")
    assert check_payload(good + b"\0", ImuSample) == (None, "malformed")
    assert check_payload(bytes([CONTRACT_VERSION + 1]) + good[1:], ImuSample) == (None, "version")
    assert check_payload(DepthSample().encode(), ImuSample) == (None, "wrong_type")
    assert check_payload(imu(1, 0.0, gyro=(0.0, math.nan, 0.0)).encode(), ImuSample) == (None, "non_finite")
    t_inf = bytearray(good)
    struct.pack_into("<d", t_inf, 6, math.inf)  # t_sample sits after u8 u8 u32
    assert check_payload(bytes(t_inf), ImuSample) == (None, "non_finite")


def test_leak_status_on_its_key_strictly_decoded():
    wet = LeakStatus(seq=3, t_sample=0.4, t_publish=0.4, wet_mask=0b10)
    back = decode(wet.encode(), LeakStatus)
    assert back == wet and back.wet and not LeakStatus().wet
    assert keys.key_for(LeakStatus, V) == keys.sensor_leak(V) == "rov/rov1/sensor/leak"
    data = wet.encode()
    with pytest.raises(ContractError, match="size"):
        decode(data + b"\0", LeakStatus)
    with pytest.raises(ContractError, match="version"):
        decode(bytes([CONTRACT_VERSION + 1]) + data[1:], LeakStatus)
    assert check_payload(data[:-1], LeakStatus) == (None, "malformed")
    assert check_payload(DepthSample().encode(), LeakStatus) == (None, "wrong_type")
    mb = box()
    assert mb.offer_key(keys.sensor_leak(V), data) is None
    assert mb.offer_key(keys.sensor_leak(V), DepthSample(seq=4, t_sample=0.5).encode()) == "wrong_type"
    got = mb.take_inputs(0.45)
    assert got.leak == [wet] and got.dropped == {"wrong_type": 1}
    mb.offer_key(keys.sensor_leak(V), LeakStatus(seq=4, t_sample=0.6, wet_mask=1).encode())
    assert mb.take_inputs(0.8).dropped == {"stale": 1}  # the sensors' age bound holds for it too


def test_every_reason_is_counted_and_nothing_raises():
    mb = box(resync_after=10)  # three order rejections in a row would otherwise start a new stream
    assert mb.offer("imu", imu(10, 1.00).encode()) is None
    cases = [
        (b"\x01", "malformed"),
        (bytes([9]) + imu(11, 1.01).encode()[1:], "version"),
        (ArmJoints(seq=11, t_sample=1.01).encode(), "wrong_type"),
        (imu(11, 1.01, gyro=(math.inf, 0.0, 0.0)).encode(), "non_finite"),
        (imu(10, 1.00).encode(), "duplicate"),
        (imu(11, 0.99).encode(), "out_of_order"),  # seq forward, t_sample backward
    ]
    for data, reason in cases:
        assert mb.offer("imu", data) == reason
    assert mb.offer("imu", imu(9, 1.02).encode()) == "out_of_order"  # seq backward
    got = mb.take_inputs(1.0)
    assert [s.seq for s in got.imu] == [10]
    assert got.dropped == {"malformed": 1, "version": 1, "wrong_type": 1, "non_finite": 1,
                           "duplicate": 1, "out_of_order": 2}
    assert set(got.dropped) <= set(DROP_REASONS)
    assert mb.dropped()["imu"]["out_of_order"] == 2
    assert mb.take_dropped() == {}  # per-take counts were handed over with the Inputs


def test_stale_and_future_are_judged_at_take_time():
    mb = box()
    mb.offer("imu", imu(0, 0.70).encode())  # 0.3 s old at t = 1.0 > 0.1 s
    mb.offer("imu", imu(1, 0.95).encode())  # 0.05 s old: kept
    mb.offer("imu", imu(2, 1.05).encode())  # 0.05 s ahead: kept (≤ max_future)
    mb.offer("imu", imu(3, 1.20).encode())  # 0.2 s ahead: another time base
    got = mb.take_inputs(1.0)
    assert [s.seq for s in got.imu] == [1, 2]
    assert got.dropped == {"stale": 1, "future": 1}


def test_operator_keys_have_no_age_check():
    mb = box()
    mb.offer("operator_requests", OperatorRequest(seq=0, t_sample=-1e6, kind=2).encode())
    assert len(mb.take_inputs(1e6).operator_requests) == 1


def test_ring_keeps_newest_and_counts_overflow():
    mb = box()  # ring_depth 4
    for k in range(7):
        mb.offer("imu", imu(k, 0.001 * k).encode())
    got = mb.take_inputs(0.01)
    assert [s.seq for s in got.imu] == [3, 4, 5, 6]
    assert got.dropped == {"overflow": 3}


def test_latest_value_slot_replaces_without_counting():
    mb = box()
    for k in range(5):
        mb.offer("thruster_status", ThrusterStatus(seq=k, t_sample=0.001 * k).encode())
    got = mb.take_inputs(0.01)
    assert got.thruster_status.seq == 4 and got.dropped == {}


def test_sequence_wraps_at_2_32():
    mb = box()
    assert mb.offer("imu", imu(2**32 - 2, 0.0).encode()) is None
    assert mb.offer("imu", imu(2**32 - 1, 0.001).encode()) is None
    assert mb.offer("imu", imu(0, 0.002).encode()) is None
    assert mb.offer("imu", imu(1, 0.003).encode()) is None
    assert mb.offer("imu", imu(2**32 - 1, 0.004).encode()) == "out_of_order"


def test_restarted_publisher_is_resynchronised():
    mb = box(resync_after=3)
    for k in range(100, 104):
        mb.offer("imu", imu(k, 10.0 + 0.01 * k).encode())
    mb.take_inputs(11.04)
    # the publisher restarts: seq and time from zero
    assert mb.offer("imu", imu(0, 0.00).encode()) == "out_of_order"
    assert mb.offer("imu", imu(1, 0.01).encode()) == "out_of_order"
    assert mb.offer("imu", imu(2, 0.02).encode()) is None  # third in a row: a new stream
    assert mb.offer("imu", imu(3, 0.03).encode()) is None
    assert mb.resyncs["imu"] == 1
    got = mb.take_inputs(0.03)
    assert [s.seq for s in got.imu] == [2, 3]
    assert got.dropped == {"out_of_order": 2}


def test_sequence_numbers_are_scoped_to_the_publishing_session():
    """The measured defect: one sample from another publisher with a seq far ahead made the mailbox drop
    the genuine stream behind it as out of order (1436 commands) until its resync. Order is now
    checked per source; a restarted publisher (a new session) is a new stream at once."""
    mb = box(resync_after=3)
    genuine, forged, restarted = ("zid-a", 1), ("zid-b", 1), ("zid-c", 1)
    assert mb.offer("imu", imu(10, 0.010).encode(), genuine) is None
    assert mb.offer("imu", imu(2**31 - 1 + 10, 1e6).encode(), forged) is None  # the jump: its own stream
    assert mb.offer("imu", imu(2**31 - 1 + 10, 1e6).encode(), None) is None  # no source info: one more stream
    for k in range(11, 2000):  # the genuine stream goes on: nothing dropped
        assert mb.offer("imu", imu(k, k / 1000.0).encode(), genuine) is None
    assert mb.offer("imu", imu(0, 0.0).encode(), restarted) is None  # a new session starts from 0 at once
    assert mb.offer("imu", imu(1999, 1.999).encode(), genuine) == "duplicate"  # still checked per stream
    assert mb.offer("imu", imu(1, 2.0).encode(), forged) == "out_of_order"
    dropped = mb.dropped()["imu"]
    assert not mb.resyncs and dropped.pop("overflow") > 0 and dropped == {"duplicate": 1, "out_of_order": 1}


def test_the_sources_followed_per_key_are_bounded():
    from rov_hil.runtime.mailbox import MAX_STREAMS

    mb = box()
    for i in range(3 * MAX_STREAMS):  # a flood of made-up sources
        assert mb.offer("imu", imu(1000, 1.0).encode(), (f"zid-{i}", 0)) is None
    assert len(mb._slots["imu"].streams) == MAX_STREAMS
    # the oldest source was forgotten: its next sample starts a new stream instead of being judged
    assert mb.offer("imu", imu(5, 0.5).encode(), ("zid-0", 0)) is None
    assert mb.offer("imu", imu(5, 0.5).encode(), (f"zid-{3 * MAX_STREAMS - 1}", 0)) == "out_of_order"


def test_the_zenoh_source_info_names_the_stream():
    from types import SimpleNamespace

    from rov_hil.runtime.mailbox import sample_source

    info = SimpleNamespace(source_id=SimpleNamespace(zid="a1b2", eid=7), source_sn=3)
    assert sample_source(FakeSample("k", b"", info)) == ("a1b2", 7)
    assert sample_source(FakeSample("k", b"")) is None


def test_callback_never_raises_and_keeps_its_own_bugs_for_the_loop():
    mb = box()
    mb.on_sample(FakeSample(keys.sensor_imu(V), b"\xff" * 3))  # garbage: counted
    mb.on_sample(FakeSample(keys.sensor_imu(V), imu(0, 0.0).encode()))
    mb.on_sample(FakeSample("rov/rov1/state/estimate", b"anything"))  # no channel: ignored
    mb.on_sample(FakeSample("rov/other/sensor/imu", imu(1, 0.0).encode()))  # other vehicle: ignored
    assert mb.ignored == 2
    got = mb.take_inputs(0.0)
    assert len(got.imu) == 1 and got.dropped == {"malformed": 1}  # 3 bytes: shorter than a header
    mb.on_sample(object())  # not a sample at all: a bug in the wiring, not a payload problem
    with pytest.raises(MailboxFault, match="mailbox callback failed"):
        mb.take_inputs(0.0)
    assert mb.take_inputs(0.0).imu == []  # reported once, then the mailbox goes on


def test_wait_returns_on_arrival_or_timeout():
    mb = box()
    assert mb.wait("clock", 0.01) is False
    timer = threading.Timer(0.02, lambda: mb.offer("clock", SimClock(seq=0, t_sample=0.0, tick=0).encode()))
    timer.start()
    try:
        assert mb.wait("clock", 2.0) is True
    finally:
        timer.join()
    assert [c.tick for c in mb.take_channel("clock")] == [0]
    assert mb.take_inputs(0.0).imu == []  # the clock is not an Inputs field and is not taken by it


def test_concurrent_offer_and_take_account_for_every_sample():
    n = 3000
    mb = Mailbox([Channel("imu", keys.sensor_imu(V), ImuSample, depth=16)])
    payloads = [imu(k, 1e-4 * k).encode() for k in range(n)]

    def produce():
        for p in payloads:
            mb.offer("imu", p)

    th = threading.Thread(target=produce)
    th.start()
    taken = []
    overflow = 0
    for _ in range(100000):  # bounded; ends as soon as the producer is done and the ring is empty
        batch = mb.take(1.0)["imu"]
        taken += batch
        overflow += mb.take_dropped().get("overflow", 0)
        if not th.is_alive() and mb.pending("imu") == 0:
            break
    th.join()
    taken += mb.take(1.0)["imu"]
    overflow += mb.take_dropped().get("overflow", 0)
    seqs = [s.seq for s in taken]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    assert len(taken) + overflow == n
    assert mb.accepted["imu"] == n


def test_channel_validation_names_the_field():
    with pytest.raises(ValueError, match="depth 0"):
        Channel("imu", "rov/a/sensor/imu", ImuSample, depth=0)
    with pytest.raises(ValueError, match="max_age"):
        Channel("imu", "rov/a/sensor/imu", ImuSample, max_age=0.0)
    with pytest.raises(ValueError, match="used twice"):
        Mailbox([Channel("imu", "k/a", ImuSample), Channel("imu", "k/b", ImuSample)])


def test_vehicle_channels_are_per_vehicle_and_named_after_inputs():
    a = {c.name: c.key for c in vehicle_channels("alpha", truth=True, clock=True)}
    b = {c.name: c.key for c in vehicle_channels("bravo")}
    assert a["imu"] == "rov/alpha/sensor/imu" and b["imu"] == "rov/bravo/sensor/imu"
    assert not set(a.values()) & set(b.values())
    inputs_fields = set(Inputs.__dataclass_fields__) - {"dropped"}
    assert set(a) - {"clock", "gcs_heartbeat"} <= inputs_fields


def test_gcs_heartbeat_is_timed_by_its_arrival_at_the_loop():
    """The link stamps on its own time base; the loop takes the heartbeat's time from its own clock."""
    from rov_hil.contract.messages import GcsHeartbeat

    mb = Mailbox(vehicle_channels("v"))
    assert mb.take_inputs(1.0).gcs_heartbeat_t is None  # none yet
    mb.offer_key(keys.key_for(GcsHeartbeat, "v"), GcsHeartbeat(seq=1, t_sample=9e5, source=255).encode())
    assert mb.take_inputs(2.5).gcs_heartbeat_t == 2.5
    assert mb.take_inputs(3.0).gcs_heartbeat_t is None  # nothing new since
