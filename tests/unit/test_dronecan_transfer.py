"""Multi-frame transfers: segmentation identical to dronecan; CRC, toggle and transfer-id checks."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.can import can_id, codec, reference
from drivers.can.bits import DecodeError
from drivers.can.crc import crc16
from drivers.can.transfer import Reassembler, segment
from drivers.failures import DropCounter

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


def test_duplicated_frame_is_dropped_by_toggle_and_transfer_survives():
    payload, frames = status_frames()
    drops = DropCounter()
    assert feed(Reassembler(drops), [frames[0], frames[1], frames[1], frames[2]]) == [payload]
    assert drops == {"toggle": 1}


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
    big = segment(bytes(40), 1, CRC)
    assert r.push(0.0, KEY, big[0], CRC, 14) is None
    for f in big[1:]:
        r.push(0.0, KEY, f, CRC, 14)
    assert drops["too_long"] == 1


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
