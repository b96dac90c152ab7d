"""Multi-frame transfers: segmentation identical to dronecan; CRC, toggle and transfer-id checks."""

import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.can import can_id, codec, reference
from drivers.can.bits import DecodeError
from drivers.can.crc import crc16
from drivers.can.transfer import EOT, Reassembler, segment
from drivers.failures import DropCounter
import can_forgery as forgery

SETTINGS = settings(max_examples=200, deadline=None)
KEY = (codec.EscStatus.DTID, 21)
CRC = codec.EscStatus.BASE_CRC
MAXP = 64


def status_frames(tid=5, esc_index=3):
    msg = codec.EscStatus(error_count=1, voltage=16.0, current=1.5, temperature=300.0, rpm=1200, power_rating_pct=20,
                          esc_index=esc_index)
    return msg.encode(), segment(msg.encode(), tid, CRC)


def feed(r, frames, t=0.0, key=KEY, crc=CRC):
    out = []
    for f in frames:
        p = r.push(t, key, f, crc, MAXP)
        if p is not None:
            out.append(p)
    return out


@SETTINGS
@given(st.lists(st.integers(-8192, 8191), max_size=20), st.integers(0, 31), st.integers(1, 127), st.integers(0, 31))
def test_segmentation_identical_to_dronecan(cmd, tid, source, priority):
    msg = codec.RawCommand(tuple(cmd))
    ours = [(can_id.message_id(priority, msg.DTID, source), f) for f in segment(msg.encode(), tid, msg.BASE_CRC)]
    assert ours == reference.to_frames(msg, tid, source, priority)


@SETTINGS
@given(st.binary(max_size=MAXP), st.integers(0, 31), st.integers(0, 0xFFFF))
def test_reassembly_round_trip(payload, tid, crc):
    drops = DropCounter()
    r = Reassembler(drops)
    assert feed(r, segment(payload, tid, crc), key=(1, 2), crc=crc) == [payload]
    assert drops.total == 0 and r.in_progress == 0


def test_eight_thruster_command_is_a_three_frame_transfer_with_crc():
    payload = codec.RawCommand((8191, -8192, 0, 1, -1, 4000, -4000, 123)).encode()
    frames = segment(payload, 7, codec.RawCommand.BASE_CRC)
    assert len(payload) == 14 and [len(f) for f in frames] == [8, 8, 3]
    tails = [f[-1] for f in frames]
    assert tails == [0x80 | 7, 0x20 | 7, 0x40 | 7]  # SOT / toggle / EOT, same transfer id
    assert frames[0][0] | frames[0][1] << 8 == crc16(payload, codec.RawCommand.BASE_CRC)


def test_every_single_bit_error_is_caught():
    """Each flipped bit makes the transfer fail its checks, or (a tail bit turning the first frame into
    a single-frame transfer, which has no transfer CRC) yields a payload that does not decode."""
    payload, frames = status_frames()
    for fi, frame in enumerate(frames):
        for byte in range(len(frame)):
            for bit in range(8):
                bad = bytearray(frame)
                bad[byte] ^= 1 << bit
                mutated = list(frames)
                mutated[fi] = bytes(bad)
                drops = DropCounter()
                r = Reassembler(drops)
                got = feed(r, mutated)
                r.expire(10.0)
                assert drops.total >= 1, (fi, byte, bit)
                for p in got:
                    with pytest.raises(DecodeError):
                        codec.EscStatus.decode(p)


def test_bad_crc_is_counted():
    payload, frames = status_frames()
    bad = bytearray(frames[1])
    bad[3] ^= 0x10
    drops = DropCounter()
    assert feed(Reassembler(drops), [frames[0], bytes(bad), frames[2]]) == []
    assert drops == {"crc": 1}


def test_duplicated_frame_is_dropped_as_duplicate_and_transfer_survives():
    payload, frames = status_frames()
    drops = DropCounter()
    assert feed(Reassembler(drops), [frames[0], frames[1], frames[1], frames[2]]) == [payload]
    assert drops == {"duplicate": 1}
    drops = DropCounter()
    assert feed(Reassembler(drops), [frames[0], frames[0], frames[1], frames[2]]) == [payload]
    assert drops == {"duplicate": 1}


def test_foreign_transfer_id_in_continuation_is_dropped_and_transfer_survives():
    payload, frames = status_frames(tid=5)
    _, other = status_frames(tid=6, esc_index=4)
    drops = DropCounter()
    assert feed(Reassembler(drops), [frames[0], other[1], frames[1], frames[2]]) == [payload]
    assert drops == {"transfer_id": 1}


def test_missing_middle_frame_times_out():
    payload, frames = status_frames()
    drops = DropCounter()
    r = Reassembler(drops, timeout_s=0.5)
    assert feed(r, [frames[0], frames[2]]) == []
    assert drops == {"toggle": 1} and r.in_progress == 1
    r.expire(0.4)
    assert r.in_progress == 1
    r.expire(0.6)
    assert drops == {"toggle": 1, "timeout": 1} and r.in_progress == 0


def test_restart_truncates_the_transfer_in_progress():
    payload, frames = status_frames(tid=5)
    payload2, frames2 = status_frames(tid=6, esc_index=4)
    drops = DropCounter()
    assert feed(Reassembler(drops), [frames[0], frames[1], *frames2]) == [payload2]
    assert drops == {"truncated": 1}


def test_continuation_without_start_and_toggled_start_are_dropped():
    payload, frames = status_frames()
    drops = DropCounter()
    r = Reassembler(drops)
    assert feed(r, frames[1:]) == []
    assert drops == {"missing_start": 2}
    bad = bytearray(frames[0])
    bad[-1] |= 0x20
    assert feed(r, [bytes(bad)]) == []
    assert drops["toggle"] == 1


def test_short_non_final_frame_and_oversized_transfer_are_dropped():
    payload, frames = status_frames()
    drops = DropCounter()
    r = Reassembler(drops)
    assert feed(r, [frames[0][:5] + frames[0][-1:]]) == []
    assert drops == {"short_frame": 1}
    big = segment(bytes(range(40)), 1, CRC)
    assert [r.push(0.0, KEY, f, CRC, 14) for f in big] == [None] * 6
    # frames 2 and 4 (toggle 0) fit only past the 14 bytes; 3 (toggle 1) is a rival of frame 1, and
    # the end frame (toggle 1) makes [0, 5] of both, which fails the CRC
    assert drops == {"short_frame": 1, "too_long": 2, "crc": 1}


def test_repeated_transfer_is_a_duplicate_until_the_timeout():
    frame = segment(codec.NodeStatus(uptime_sec=5).encode(), 9, codec.NodeStatus.BASE_CRC)
    assert len(frame) == 1
    drops = DropCounter()
    r = Reassembler(drops, timeout_s=0.5)
    key = (codec.NodeStatus.DTID, 20)
    assert r.push(0.0, key, frame[0], codec.NodeStatus.BASE_CRC, 7) is not None
    assert r.push(0.1, key, frame[0], codec.NodeStatus.BASE_CRC, 7) is None
    assert drops == {"duplicate": 1}
    assert r.push(0.7, key, frame[0], codec.NodeStatus.BASE_CRC, 7) is not None


def test_dronecan_accepts_our_frames_and_rejects_what_we_reject():
    payload, frames = status_frames()
    cid = can_id.message_id(16, codec.EscStatus.DTID, 21)
    transfer = reference.decode_frames([(cid, f) for f in frames])
    assert reference.from_reference(transfer.payload) == codec.EscStatus.decode(payload)
    bad = bytearray(frames[1])
    bad[0] ^= 1
    with pytest.raises(reference.dronecan_module().transport.TransferError, match="CRC"):
        reference.decode_frames([(cid, frames[0]), (cid, bytes(bad)), (cid, frames[2])])


def test_can_id_fields():
    cid = can_id.message_id(8, 1030, 10)
    assert cid == 0x0804060A
    f = can_id.parse(cid)
    assert (f.priority, f.data_type_id, f.source, f.service) == (8, 1030, 10, False)
    svc = can_id.parse((3 << 24) | (1 << 16) | (1 << 15) | (42 << 8) | 0x80 | 10)
    assert svc.service and svc.request and svc.dest == 42 and svc.data_type_id == 1
    assert can_id.parse((31 << 24) | (0x1234 << 10) | (1 << 8)).anonymous
    with pytest.raises(ValueError, match="source=0"):
        can_id.message_id(8, 1030, 0)


# --- forged frames (DroneCAN v0 has no authentication: anyone can send in any node's name) ------
IMU = codec.RawImu
IMU_KEY = (IMU.DTID, 31)


def imu_frames(tid=9, stamp=123_456):
    msg = IMU(timestamp_usec=stamp, integration_interval=0.005, rate_gyro_integral=(0.001, -0.002, 0.003),
              accelerometer_integral=(0.01, 0.02, -0.049))
    payload = msg.encode()
    return payload, segment(payload, tid, IMU.BASE_CRC)


def push_all(r, frames, key=IMU_KEY, mtype=IMU, t=0.0):
    out = [r.push(t, key, f, mtype.BASE_CRC, mtype.max_payload(), mtype.min_payload()) for f in frames]
    return [p for p in out if p is not None]


def with_tail(data: bytes, tail: int) -> bytes:
    return data[:-1] + bytes((tail,))


def test_one_forged_frame_with_the_right_toggle_and_transfer_id_does_not_destroy_the_transfer():
    """The forged frame fits where the genuine frame k would; the genuine one follows. Before, the forged
    frame was taken in, the genuine one dropped as a toggle error and the transfer failed its CRC."""
    payload, frames = imu_frames()
    assert len(frames) == 7
    lo, hi = IMU.min_payload(), IMU.max_payload()
    rng = random.Random(1)
    for k in range(1, len(frames)):
        for end in (False, True):
            forged = with_tail(rng.randbytes(8), frames[k][-1] | (EOT if end else 0))
            # before genuine frame k, fitting where it would; and after it, in its place
            for at in (k, k + 1) if k + 1 < len(frames) else (k,):
                reason = forgery.expected_drop(forgery.Forged(at, forged), 9, None, lo, hi)
                # a middle frame is a conflict; an end frame (frame 6's tail has the end bit) fails
                # the CRC, or ends the transfer short of the 47 bytes a RawIMU has at least
                assert reason == ("crc" if k == 6 else "too_short" if end else "conflict"), (k, at, end)
                drops = DropCounter()
                r = Reassembler(drops)
                assert push_all(r, [*frames[:at], forged, *frames[at:]]) == [payload], (k, at, end)
                assert drops == {reason: 1} and r.in_progress == 0, (k, at, end, drops)


def test_a_forged_start_frame_does_not_reset_the_transfer_in_progress():
    payload, frames = imu_frames(tid=9)
    rng = random.Random(2)
    for tid, reason in ((9, "conflict"), (10, "truncated")):
        for k in range(len(frames)):
            drops = DropCounter()
            r = Reassembler(drops)
            forged = with_tail(rng.randbytes(8), 0x80 | tid)
            assert push_all(r, [*frames[:k], forged, *frames[k:]]) == [payload], (tid, k)
            assert drops == {reason: 1} and r.in_progress == 0, (tid, k, drops)


def test_a_forged_single_frame_of_a_type_that_never_fits_in_one_leaves_the_transfer_id_alone():
    """Before, a 7-byte 'RawIMU' single frame with the next transfer id was delivered (and failed to
    decode) and made the genuine transfer with that id a duplicate."""
    payload, frames = imu_frames(tid=9)
    drops = DropCounter()
    r = Reassembler(drops)
    assert push_all(r, [with_tail(bytes(7), 0xC0 | 9), *frames]) == [payload]
    assert drops == {"too_short": 1}


def test_every_single_forged_frame_is_counted_once_and_the_genuine_transfer_delivered():
    """Random forged frames (any tail byte and data, anywhere before the end frame), one per genuine
    transfer of three multi-frame types: the transfer is delivered unchanged and the forged frame
    counted exactly once, for the reason the rules of transfer.py give."""
    rng = random.Random(20260101)
    genuine = {
        codec.EscStatus: lambda i: codec.EscStatus(error_count=i, rpm=i - 500, esc_index=i % 8),
        codec.ArmJointCounts: lambda i: codec.ArmJointCounts(timestamp_usec=i, count=tuple((i * 7 + j) % 16384
                                                                                           for j in range(6))),
        IMU: lambda i: IMU(timestamp_usec=i, rate_gyro_latest=(i * 1e-3, 0.5, -0.25),
                           covariance=tuple(float(j) for j in range(i % 4))),
    }
    rivals = 0
    for mtype, make in genuine.items():
        key = (mtype.DTID, 42)
        lo, hi = mtype.min_payload(), mtype.max_payload()
        drops = DropCounter()
        r = Reassembler(drops)
        counted = DropCounter()
        for i in range(400):
            tid, prev = i & 31, (i - 1) & 31 if i else None
            payload = make(i).encode()
            frames = segment(payload, tid, mtype.BASE_CRC)
            f = forgery.forged_frame(rng, len(frames), tid)
            while forgery.forms_a_valid_transfer(frames, f, mtype.BASE_CRC, lo, hi):
                rivals += 1
                f = forgery.forged_frame(rng, len(frames), tid)
            reason = forgery.expected_drop(f, tid, prev, lo, hi)
            before = dict(drops)
            assert push_all(r, forgery.interleave(frames, [f]), key, mtype, t=i * 0.001) == [payload], (mtype, i, f)
            assert drops.since(before) == {reason: 1}, (mtype, i, f, reason)
            counted.drop(reason)
        assert r.in_progress == 0
        assert len(counted) >= 8, counted  # most reasons were reached
    assert rivals <= 2  # a random frame forms a valid rival transfer 1 time in 65536


def test_what_a_forger_that_computes_the_crc_can_do():
    """The transfer CRC is linear: XOR-ing the CRC polynomial (0x11021) into three bytes of a frame keeps
    the CRC of the whole transfer. A rival frame with a valid CRC beside the genuine one makes the
    transfer ambiguous (dropped, counted); a forged end frame with a valid CRC that arrives first is
    delivered: no receiver can tell it from the genuine sender."""
    payload, frames = imu_frames(tid=4)
    poly = bytes((0x01, 0x10, 0x21))
    rival = bytes(b ^ x for b, x in zip(frames[3], poly + bytes(5)))
    drops = DropCounter()
    r = Reassembler(drops)
    assert push_all(r, [*frames[:4], rival, *frames[4:]]) == []
    assert drops == {"ambiguous": 1} and r.in_progress == 0
    forged_end = bytes(b ^ x for b, x in zip(frames[-1], bytes(4) + poly + bytes(1)))
    drops = DropCounter()
    r = Reassembler(drops)
    got = push_all(r, [*frames[:-1], forged_end, frames[-1]])
    assert len(got) == 1 and got[0] != payload and len(got[0]) == len(payload)
    assert drops == {"missing_start": 1}  # the genuine end frame, after the forged transfer completed


def test_two_forged_frames_that_fit_one_after_the_other_can_destroy_the_transfer_and_are_counted():
    payload, frames = imu_frames(tid=4)
    rng = random.Random(3)
    f1 = with_tail(rng.randbytes(8), frames[1][-1])
    f2 = with_tail(rng.randbytes(8), frames[2][-1])
    drops = DropCounter()
    r = Reassembler(drops)
    assert push_all(r, [frames[0], f1, f2, *frames[1:]]) == []  # never a wrong payload
    assert drops == {"crc": 1}
    r.expire(1.0)
    assert drops == {"crc": 1} and r.in_progress == 0  # the transfer is counted once


def test_a_flood_of_rival_frames_is_bounded():
    """Each rival frame for one place doubles nothing: at most MAX_CANDIDATES ways are kept."""
    payload, frames = imu_frames(tid=4)
    rng = random.Random(4)
    flood = [with_tail(rng.randbytes(8), frames[2][-1]) for _ in range(50)]
    drops = DropCounter()
    r = Reassembler(drops)
    assert push_all(r, [*frames[:3], *flood, *frames[3:]]) == [payload]
    assert drops == {"conflict": 50}
