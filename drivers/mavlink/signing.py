"""MAVLink 2 message signing that authenticates a packet before it trusts its timestamp."""

from __future__ import annotations

import hashlib
import hmac

from pymavlink.dialects.v20 import ardupilotmega as mavlink

SIGNING_WINDOW = 6_000_000  # [10 µs] a new signing stream may lag our timestamp by 60 s
REPLAY_SPAN = 100_000  # [10 µs] a timestamp at most 1 s behind its stream's last is a replay, further: behind


class SecureMAVLink(mavlink.MAVLink):
    """pymavlink's MAVLink 2 codec with a signature check that authenticates before it trusts.

    pymavlink records a stream's timestamp before comparing the signature, so one forged packet
    with a far-future timestamp would make every later genuine packet of that stream look like a
    replay. Here the HMAC (SHA-256 of key ‖ packet, first 6 bytes) is checked first; only then the
    timestamp must increase per (link id, sysid, compid) stream, and a new stream may lag our
    timestamp by at most 60 s (MAVLink 2 signing rules).

    A rejected timestamp within 1 s of the stream's last is a replay (or a duplicate); one further
    back, or a new stream beyond the 60 s window, is *behind*: a ground station whose clock is
    late. Its system id goes to :attr:`behind` for the link to tell it (once per poll it is read).
    """

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.bad_signatures = 0
        self.replays = 0
        self.stale = 0  # timestamps behind (counted apart from replays)
        self.behind: list[int] = []  # system ids of packets behind, since the link last took them

    def check_signature(self, msgbuf, srcSystem, srcComponent):
        key = self.signing.secret_key
        sig = hashlib.sha256(bytes(key) + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(sig, bytes(msgbuf[-6:])):
            self.bad_signatures += 1
            return False
        link_id = msgbuf[-13]
        stamp = int.from_bytes(bytes(msgbuf[-12:-6]), "little")
        stream = (link_id, srcSystem, srcComponent)
        last = self.signing.stream_timestamps.get(stream)
        if (last is not None and stamp <= last) or (last is None and stamp + SIGNING_WINDOW < self.signing.timestamp):
            if last is not None and last - stamp <= REPLAY_SPAN:
                self.replays += 1
            else:
                self.stale += 1
                self.behind.append(srcSystem)
            return False
        self.signing.stream_timestamps[stream] = stamp
        self.signing.timestamp = max(self.signing.timestamp, stamp)
        return True
