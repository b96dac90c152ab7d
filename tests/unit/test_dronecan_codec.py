"""The hand codec of drivers.can is byte-identical to the dronecan reference codec."""

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.can import bits, codec, reference
from drivers.can.bits import DecodeError
from drivers.can.crc import base_crc, crc16

dc = reference.dronecan_module()

floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
small_floats = st.floats(min_value=-1e5, max_value=1e5, allow_nan=False)
SETTINGS = settings(max_examples=300, deadline=None)


def same(a, b) -> bool:
    """Equal values, NaN equal to NaN, element-wise for tuples."""
    if isinstance(a, tuple):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    return a == b


def same_message(a: codec.Message, b: codec.Message) -> bool:
    return type(a) is type(b) and all(same(getattr(a, f), getattr(b, f)) for f in a.__dataclass_fields__)


# --- type constants ---------------------------------------------------------------------------
@pytest.mark.parametrize("mtype", list(codec.MESSAGES.values()), ids=lambda m: m.NAME)
def test_type_constants_match_dronecan(mtype):
    t = reference.data_type(mtype.NAME)
    assert t.default_dtid == mtype.DTID
    assert t.get_data_type_signature() == mtype.SIGNATURE
    assert t.base_crc == mtype.BASE_CRC
    assert t.get_max_bitlen() == mtype.MAX_BITS
    assert t.get_min_bitlen() == mtype.MIN_BITS


@pytest.mark.parametrize("mtype", list(codec.MESSAGES.values()), ids=lambda m: m.NAME)
def test_min_payload_is_the_shortest_that_decodes(mtype):
    """The reassembler drops a transfer shorter than min_payload: exactly the ones decode rejects."""
    n = mtype.min_payload()
    mtype.decode(bytes(range(n)))
    if n:
        with pytest.raises(DecodeError):
            mtype.decode(bytes(range(n - 1)))


def test_vendor_type_is_loaded_from_the_repository_dsdl():
    t = reference.data_type("rovhil.ArmJointCounts")
    assert str(reference.dsdl_root()) in t.source_file
    assert (t.default_dtid, t.kind) in dc.DATATYPES and 20000 <= t.default_dtid <= 21000


def test_crc16_ccitt_false_check_value():
    assert crc16(b"123456789") == 0x29B1
    assert base_crc(codec.RawCommand.SIGNATURE) == dc.dsdl.crc16_from_bytes(struct.pack("<Q", codec.RawCommand.SIGNATURE))


# --- float16 ----------------------------------------------------------------------------------
def test_float16_decode_matches_reference_for_every_pattern():
    for h in range(1 << 16):
        ours = bits.float16_value(h)
        ref = dc.transport.f32_from_f16(h)
        assert same(ours, ref), hex(h)


@pytest.mark.parametrize("x", [0.0, -0.0, 1.0, 65504.0, 65519.0, 65520.0, 1e6, -1e6, 2.0**-24, 2.0**-25, 3 * 2.0**-26,
                               2.0**-14, 1.0 + 2.0**-11, 1.0 + 3 * 2.0**-11, math.inf, -math.inf, math.nan, 1e-40])
def test_float16_encode_edge_cases_match_reference(x):
    v = dc.transport.cast(x, reference.data_type("uavcan.equipment.air_data.StaticPressure").fields[1].type)
    assert bits.float16_bits(x) == dc.transport.f16_from_f32(v)


@SETTINGS
@given(floats)
def test_float16_encode_matches_reference(x):
    ftype = reference.data_type("uavcan.equipment.air_data.StaticPressure").fields[1].type
    assert bits.float16_bits(x) == dc.transport.f16_from_f32(dc.transport.cast(x, ftype))


# --- encode: byte identity --------------------------------------------------------------------
int14_lists = st.lists(st.integers(-12000, 12000), min_size=0, max_size=20)


@SETTINGS
@given(int14_lists)
def test_raw_command_bytes_identical_and_round_trip(cmd):
    msg = codec.RawCommand(tuple(cmd))
    assert msg.encode() == reference.encode(msg)
    back = codec.RawCommand.decode(msg.encode())
    expected = tuple(max(-8192, min(8191, c)) for c in cmd)
    assert back.cmd == expected
    assert tuple(reference.decode(1030, msg.encode()).cmd) == expected


esc_status = st.builds(codec.EscStatus, st.integers(-5, 2**33), floats, floats, floats, st.integers(-2**18, 2**18),
                       st.integers(-3, 140), st.integers(0, 40))
node_status = st.builds(codec.NodeStatus, st.integers(-1, 2**33), st.integers(0, 4), st.integers(0, 8),
                        st.integers(0, 8), st.integers(-1, 70000))
time_sync = st.builds(codec.GlobalTimeSync, st.integers(0, 2**60))
vec3 = st.tuples(floats, floats, floats)
raw_imu = st.builds(codec.RawImu, st.integers(0, 2**60), floats, vec3, vec3, vec3, vec3,
                    st.lists(floats, max_size=36).map(tuple))
static_pressure = st.builds(codec.StaticPressure, floats, floats)
arm_counts = st.builds(codec.ArmJointCounts, st.integers(0, 2**60), st.integers(-1, 300),
                       st.lists(st.integers(-100, 20000), max_size=8).map(tuple))


@SETTINGS
@given(st.one_of(esc_status, node_status, time_sync, raw_imu, static_pressure, arm_counts))
def test_message_bytes_identical_to_dronecan(msg):
    assert msg.encode() == reference.encode(msg)


@SETTINGS
@given(st.one_of(esc_status, node_status, time_sync, raw_imu, static_pressure, arm_counts))
def test_decode_agrees_with_dronecan(msg):
    payload = msg.encode()
    ours = type(msg).decode(payload)
    ref = reference.from_reference(reference.decode(msg.DTID, payload))
    assert same_message(ours, ref)


def test_arrays_beyond_their_capacity_are_cut_as_dronecan_cuts_them():
    # dronecan refuses to build such a message; its serializer keeps the first max_size items
    assert codec.RawCommand(tuple(range(25))).encode() == codec.RawCommand(tuple(range(20))).encode()
    assert codec.ArmJointCounts(0, 0, (1,) * 9).encode() == codec.ArmJointCounts(0, 0, (1,) * 8).encode()


def test_round_trip_of_in_range_values_is_exact():
    msg = codec.EscStatus(error_count=7, voltage=16.0, current=-2.5, temperature=300.0, rpm=-131072,
                          power_rating_pct=127, esc_index=31)
    assert codec.EscStatus.decode(msg.encode()) == msg
    arm = codec.ArmJointCounts(timestamp_usec=2**56 - 1, fault_mask=0x21, count=(0, 1, 8191, 8192, 16383, 42))
    assert codec.ArmJointCounts.decode(arm.encode()) == arm
    assert len(arm.encode()) == 19


# --- decode of arbitrary payloads -------------------------------------------------------------
@settings(max_examples=400, deadline=None)
@given(st.sampled_from(sorted(codec.MESSAGES)), st.data())
def test_decode_of_random_payload_matches_dronecan_or_both_reject(dtid, data):
    mtype = codec.MESSAGES[dtid]
    payload = data.draw(st.binary(min_size=0, max_size=mtype.max_payload()))
    try:
        ref = reference.from_reference(reference.decode(dtid, payload))
    except (ValueError, IndexError):
        ref = None
    try:
        ours = mtype.decode(payload)
    except DecodeError:
        ours = None
    assert (ours is None) == (ref is None)
    if ours is not None:
        assert same_message(ours, ref)


def test_short_payload_raises_decode_error():
    with pytest.raises(DecodeError, match="payload ends at bit 48"):
        codec.EscStatus.decode(bytes(6))
    with pytest.raises(DecodeError):
        codec.RawCommand.decode(bytes(3))  # 24 bits: one int14 and 10 bits that are neither padding nor a value
