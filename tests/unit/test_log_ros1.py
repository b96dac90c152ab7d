"""The flight log's ROS 1 records, checked with the MCAP project's ROS 1 decoder (mcap-ros1-support,
what reads a ROS 1 MCAP file in Python): it reads every record's bytes as the values written and
serializes them back to the same bytes; a value that does not fit is refused, never mangled."""

import dataclasses
import enum
import io
import math

import numpy as np
import pytest
from mcap.records import Schema
from mcap_ros1.decoder import DecoderFactory

from rov_hil.contract.messages import CONTRACT_VERSION, ControlStatus, Estimate, Payload, SimTruth, ThrusterCommand
from rov_hil.control.reference import ReferenceSample
from rov_hil.errors import ContractError
from rov_hil.runtime.log_ros1 import Field, Record, parse_schema
from rov_hil.runtime.loop_stats import LoopSample
from rov_hil.runtime.recorder import ENCODERS, RECORDS

TOPIC_OF = {Estimate: "/state/estimate", ControlStatus: "/control/status", ThrusterCommand: "/actuator/thrusters/cmd",
            SimTruth: "/sim/truth", ReferenceSample: "/control/reference", LoopSample: "/control/loop"}


class Mode(enum.IntEnum):
    HOLD = 3


def oracle(record: Record):
    """The decoder mcap-ros1-support builds from ``record``'s schema text: bytes → its message object."""
    schema = Schema(id=1, name=record.name, encoding="ros1msg", data=record.schema_text().encode())
    return DecoderFactory().decoder_for("ros1", schema)


def serialized(msg) -> bytes:
    buf = io.BytesIO()
    msg.serialize(buf)
    return buf.getvalue()


def values_of(t, obj, record):
    """What each field of ``record`` holds for ``obj`` at tick time t (a payload's header as the
    contract encodes it: its version, its type's id, the wrapped seq)."""
    header = {"contract_version": CONTRACT_VERSION, "type_id": getattr(obj, "TYPE_ID", None),
              "seq": getattr(obj, "seq", 0) & 0xFFFFFFFF} if isinstance(obj, Payload) else {}
    return (t, *(header[f.name] if f.name in header else getattr(obj, f.name) for f in record.fields[1:]))


def records(rng):
    """Records as the loop makes them: full-precision floats, zeros, ints, tiny and huge values."""
    for k in range(50):
        t = k / 200.0
        v = rng.standard_normal(24) * 10.0 ** rng.integers(-20, 20, 24)
        yield t, Estimate(seq=k, t_sample=t, t_publish=t + 1e-4, eta=v[:6], nu=v[6:12], sigma_eta=np.abs(v[12:18]),
                          health=k % 3, sensor_flags=k % 8, sensor_age=np.zeros(3))
        yield t, ControlStatus(seq=k, t_sample=t, t_publish=t, mode=3, armed=1, rho=v[:3], s_norm=float(v[3]),
                               tau=v[4:10], unallocated=np.zeros(6), period=0.005, compute=1e-4 * k,
                               overruns=k, ticks=k + 1, failsafe=0)
        yield t, ThrusterCommand(seq=k, t_sample=t, t_publish=t, armed=1, normalized=v[:8], force=-v[8:16])
        yield t, SimTruth(seq=k, t_sample=t, t_publish=t, eta=v[:6], nu=v[6:12], thrust=v[12:20])
        yield t, ReferenceSample(v[:6], v[6:12], v[12:18])
        yield t, LoopSample(k, t, 0.005, 0.0, float(v[0]), 0, k + 1)


def test_every_record_is_read_by_the_mcap_ros1_decoder_as_written_and_serialized_back_the_same(rng):
    decoders = {topic: oracle(rec) for topic, rec in RECORDS.items()}
    seen = set()
    for t, obj in records(rng):
        topic = TOPIC_OF[type(obj)]
        record = RECORDS[topic]
        values = values_of(t, obj, record)
        data = ENCODERS[topic](t, obj)
        msg = decoders[topic](data)
        assert serialized(msg) == data, topic
        row = record.unpack(data)
        for f, v in zip(record.fields, values):
            want = np.asarray(v).tolist()
            assert row[f.name] == want and np.asarray(getattr(msg, f.name)).tolist() == want, (topic, f.name)
        seen.add(topic)
    assert seen == set(RECORDS)


def test_the_schema_text_is_read_back_as_the_record():
    for rec in RECORDS.values():
        again = parse_schema(rec.name, rec.schema_text())
        assert again == rec and again.size == rec.size and again.doc == rec.doc and rec.doc
        assert again.describe()["properties"]["t_tick"]["type"] == "float64"
    text = RECORDS["/state/estimate"].schema_text()
    assert "float64[6] eta  # [m, rad] x, y, z, φ, θ, ψ in NED" in text.splitlines()
    assert text.splitlines()[0].startswith("# Estimator output: pose, body velocity")
    for bad in ("float64[] x", "string name", "geometry_msgs/Pose pose", "uint8 A=1", "float64[0] x", "float64",
                "bool flag", "float64[99999999999999999999] x", "float64[4097] x", "float64 été"):
        with pytest.raises(ValueError):
            parse_schema("t/T", bad)
    assert parse_schema("t/T", "float64[4096] x").size == 4096 * 8


def test_non_finite_numbers_are_kept_and_read_back_as_none():
    rec = RECORDS["/control/loop"]
    data = rec.pack((0.0, 0, 0.0, math.nan, math.inf, -math.inf, 0, 1, 0.0))
    assert data is not None
    msg = oracle(rec)(data)  # kept in the message as they were
    assert math.isnan(msg.period) and msg.lateness == math.inf and msg.compute == -math.inf
    row = rec.unpack(data)  # read_log's rows have them as a JSON log did
    assert row["period"] is None and row["lateness"] is None and row["compute"] is None
    assert row["index"] == 0 and row["ticks"] == 1
    with pytest.raises(ValueError, match="bytes"):
        rec.unpack(data[:-1])


@pytest.mark.parametrize("odd, fits", [
    ({"s_norm": np.float64(0.25)}, True), ({"mode": np.int64(2)}, True), ({"armed": True}, True),
    ({"mode": Mode.HOLD}, True), ({"tau": np.arange(6)}, True), ({"tau": [0.5] * 6}, True),
    ({"tau": np.float32([0.1] * 6)}, True), ({"s_norm": 10**30}, True), ({"s_norm": 1e308}, True),
    ({"seq": -1}, True), ({"tau": np.zeros((2, 3))}, True),  # the contract's rules: seq wraps, arrays by size
    ({"tau": np.zeros(5)}, False), ({"tau": None}, False), ({"mode": 256}, False), ({"mode": -1}, False),
    ({"mode": 2.5}, False), ({"s_norm": None}, False), ({"s_norm": "x"}, False),
    ({"rho": np.array(["a", "b", "c"])}, False),
])
def test_a_payload_is_logged_as_the_contract_encodes_it_or_refused_as_the_contract_refuses_it(odd, fits):
    """The log's bytes of a payload are t_tick and the payload's own encoding (what goes on the wire);
    what that encoding refuses, the log refuses, and the decoder reads what the odd values stand for."""
    record = RECORDS["/control/status"]
    status = dataclasses.replace(ControlStatus(seq=1, t_sample=0.5, t_publish=0.5, rho=np.ones(3), tau=np.ones(6)),
                                 **odd)
    try:
        wire = status.encode()
    except ContractError:
        wire = None
    assert (wire is not None) == fits
    if not fits:
        with pytest.raises(ContractError):
            ENCODERS["/control/status"](0.5, status)
        return
    data = ENCODERS["/control/status"](0.5, status)
    assert data[8:] == wire and len(data) == record.size
    msg = oracle(record)(data)
    for f, v in zip(record.fields, values_of(0.5, status, record)):
        want = (np.asarray(v, dtype=float).ravel().tolist() if f.count
                else (float(v) if f.type == "float64" else int(v)))
        assert np.asarray(getattr(msg, f.name)).tolist() == want, f.name


@pytest.mark.parametrize("odd, fits", [
    ({"period": np.float64(0.005)}, True), ({"index": np.int64(7)}, True), ({"ticks": 2**64 - 1}, True),
    ({"index": 2.5}, False), ({"period": None}, False), ({"ticks": -1}, False), ({"ticks": 2**64}, False),
    ({"compute": "x"}, False), ({"wait": [0.0]}, False),
])
def test_a_record_value_that_does_not_fit_its_field_is_refused_never_mangled(odd, fits):
    record = RECORDS["/control/loop"]
    loop = dataclasses.replace(LoopSample(3, 0.015, 0.005, 1e-5, 2e-4, 0, 4), **odd)
    data = ENCODERS["/control/loop"](0.015, loop)
    assert (data is not None) == fits
    if fits:
        msg = oracle(record)(data)
        for f, v in zip(record.fields, values_of(0.015, loop, record)):
            assert getattr(msg, f.name) == (float(v) if f.type == "float64" else int(v)), f.name


def test_field_names_and_types_are_checked():
    with pytest.raises(ValueError, match="type"):
        Field("x", "float128")
    with pytest.raises(ValueError, match="ROS 1 field name"):
        Field("not a name", "float64")
    assert Record("t/T", (Field("a", "uint8"), Field("b", "float32", 2))).size == 9
