"""Fuzz: ≥ 100 000 random and mutated frames (CAN) and datagrams (MAVLink) into the drivers.

The drivers must survive, count what they drop, keep sending exactly the thrust commands a clean run
sends, and deliver the genuine traffic again once the garbage stops. The default suite feeds the
frame/byte handlers in-process (seconds); the ``slow`` variants push the same load through the
slcan pseudo-terminal and loopback UDP.
"""

import math
import random
import socket
import time
import uuid
from collections import Counter

import can
import numpy as np
import pytest

import can_forgery as forgery
from drivers.can import can_id, codec
from drivers.can.crc import crc16
from drivers.can.transfer import segment
from drivers.can.config import CanBusConfig
from drivers.can.driver import DroneCanDriver
from drivers.mavlink.thruster_io import MavlinkIoConfig, MavlinkThrusterIO
from firmware_sim.bus.can_vehicle import SENSOR_NODE_IDS, SimulatedCanVehicle
from firmware_sim.bus.mavlink_endpoints import UdpEndpoint
from firmware_sim.devices.mavlink_io_board import MavlinkIoBoard
from rov_hil.contract.messages import ArmJoints, DepthSample, ImuSample, ThrusterCommand, ThrusterStatus, decode

DT = 0.005
FUZZ_FRAMES = 100_000
TICKS = 1000  # fuzzed ticks: 100 injected frames per tick
CLEAN_TICKS = 200  # clean ticks after the fuzz
KNOWN_DTIDS = sorted(codec.MESSAGES)


# --- CAN ----------------------------------------------------------------------------------------
class CaptureAdapter:
    """Adapter stand-in: keeps what the simulated devices send; the host sends nothing."""

    channel = "capture"

    def __init__(self):
        self.sent = []

    def receive(self):
        return []

    def send(self, frames):
        self.sent += frames

    def close(self):
        pass


def mutate(rng: random.Random, can_id: int, data: bytes):
    """One mutation of a genuine frame: bits, bytes, length, tail byte, id fields, or a replay."""
    d = bytearray(data)
    kind = rng.randrange(8)
    if kind == 0 and d:
        for _ in range(rng.randint(1, 3)):
            i = rng.randrange(len(d))
            d[i] ^= 1 << rng.randrange(8)
    elif kind == 1 and d:
        d[rng.randrange(len(d))] = rng.randrange(256)
    elif kind == 2:
        d = d[: rng.randrange(len(d) + 1)]
    elif kind == 3:
        d += bytes(rng.randrange(256) for _ in range(rng.randint(1, 4)))
    elif kind == 4 and d:
        d[-1] ^= rng.choice((0x80, 0x40, 0x20, 0x01, 0x1F, 0xE0))
    elif kind == 5:
        can_id = (can_id & ~0x7F) | rng.randrange(128)
    elif kind == 6:
        can_id = (can_id & ~(0xFFFF << 8)) | (rng.choice(KNOWN_DTIDS) << 8)
    # kind 7: exact replay
    return can_id, bytes(d)


def random_frame(rng: random.Random):
    """A random frame, mostly extended data frames, sometimes every odd kind."""
    r = rng.random()
    flags = {}
    if r < 0.02:
        flags["error"] = True
    elif r < 0.04:
        flags["remote"] = True
    elif r < 0.07:
        flags["extended"] = False
    elif r < 0.08:
        flags["fd"] = True
    n = rng.randint(9, 64) if rng.random() < 0.01 else rng.randint(0, 8)
    can_id = rng.getrandbits(29)
    if rng.random() < 0.2:  # aim at the DTIDs the driver reassembles
        can_id = (can_id & ~(0xFFFF << 8)) | (rng.choice(KNOWN_DTIDS) << 8)
    return can_id, rng.randbytes(n), flags


class CanRun:
    """Driver fed in-process by the simulated devices, with optional fuzz between genuine frames."""

    def __init__(self):
        self.channel = f"fuzz-{uuid.uuid4().hex}"
        self.adapter = CaptureAdapter()
        self.sim = SimulatedCanVehicle(self.adapter)
        self.drv = DroneCanDriver(CanBusConfig(**SENSOR_NODE_IDS, interface="virtual", channel=self.channel, timestamp_source="bus"))
        self.drv.configure()
        self.drv.activate()
        self.listener = can.Bus(interface="virtual", channel=self.channel)
        self.commands = []
        self.payloads = []

    def tick(self, k, fuzz=()):
        t = k * DT
        q = 0.5 * math.sin(0.01 * k)
        self.sim.publish_sensors(t, [ArmJoints(joints=np.full(6, q)), ImuSample(gyro=np.full(3, q), accel=np.full(3, -q)),
                                     DepthSample(depth=1.0 + q)])
        self.sim.step(t)
        genuine, self.adapter.sent = self.adapter.sent, []
        frames = [(i, d, {}) for i, d in genuine]
        if fuzz:
            merged = []
            fz = list(fuzz)
            step = max(1, len(fz) // (len(frames) + 1))
            for j, f in enumerate(frames):
                merged += fz[j * step:(j + 1) * step]
                merged.append(f)
            merged += fz[len(frames) * step:]
            frames = merged
        for can_id, data, flags in frames:
            self.drv.ingest(t, can_id, data, **flags)
        out = self.drv.read(t)
        self.payloads.append((k, out))
        self.drv.write(t, ThrusterCommand(armed=1, normalized=np.linspace(-q, q, 8)))
        while (m := self.listener.recv(timeout=0)) is not None:
            if (m.arbitration_id >> 8) & 0xFFFF == codec.RawCommand.DTID:
                self.commands.append((m.arbitration_id, bytes(m.data)))
        return genuine

    def close(self):
        self.listener.shutdown()
        self.drv.shutdown()


def _values(payloads):
    """Comparable content of one tick's payloads."""
    out = []
    for p in payloads:
        if isinstance(p, ArmJoints):
            out.append(("arm", p.t_sample, tuple(p.joints)))
        elif isinstance(p, ImuSample):
            out.append(("imu", p.t_sample, tuple(p.gyro), tuple(p.accel)))
        elif isinstance(p, DepthSample):
            out.append(("depth", p.t_sample, p.depth))
        elif isinstance(p, ThrusterStatus):
            out.append(("status", p.healthy_mask))
    return sorted(out)


def test_can_driver_survives_100k_random_and_mutated_frames():
    rng = random.Random(20240917)
    clean, fuzzed = CanRun(), CanRun()
    try:
        pool = []
        injected = 0
        for k in range(TICKS):
            clean.tick(k)
            batch = []
            for _ in range(FUZZ_FRAMES // TICKS):
                if pool and rng.random() < 0.5:
                    can_id, data = mutate(rng, *rng.choice(pool))
                    batch.append((can_id, data, {}))
                else:
                    batch.append(random_frame(rng))
            injected += len(batch)
            genuine = fuzzed.tick(k, batch)
            pool = (pool + genuine)[-200:]
        for k in range(TICKS, TICKS + CLEAN_TICKS):
            clean.tick(k)
            fuzzed.tick(k)
        d = fuzzed.drv
        assert injected == FUZZ_FRAMES
        assert d.frames_rx == clean.drv.frames_rx + FUZZ_FRAMES
        # counted, by every reason the fuzz can reach
        for reason in ("unknown_dtid", "crc", "toggle", "transfer_id", "missing_start", "truncated", "duplicate",
                       "decode", "standard_id", "remote_frame", "empty", "oversize", "anonymous", "service_frame",
                       "fd_frame", "foreign_command", "short_frame", "too_short", "conflict", "foreign_sensor",
                       "timeout"):
            assert d.drops[reason] > 0, reason
        assert d.drops["error_frame"] + d.drops["bus_off"] > 0
        assert d.drops.total >= 0.9 * FUZZ_FRAMES
        assert clean.drv.drops.total == 0
        # thrust commands unaffected: the very same frames, byte for byte
        assert len(fuzzed.commands) == 3 * (TICKS + CLEAN_TICKS)
        assert fuzzed.commands == clean.commands
        # every payload that came out is a valid contract payload
        for _, out in fuzzed.payloads:
            for p in out:
                decode(p.encode())
                if isinstance(p, ArmJoints):
                    assert np.all(np.abs(p.joints) <= math.pi)
        # after the garbage stops, the genuine traffic comes through exactly as in the clean run
        tail = range(TICKS + CLEAN_TICKS // 2, TICKS + CLEAN_TICKS)
        assert [_values(fuzzed.payloads[k][1]) for k in tail] == [_values(clean.payloads[k][1]) for k in tail]
        assert d.health_mask((TICKS + CLEAN_TICKS - 1) * DT) == 0xFF
    finally:
        clean.close()
        fuzzed.close()


@pytest.mark.slow
def test_can_fuzz_through_the_slcan_pty():
    """100 000 random and mutated frames injected on the simulated bus and read through python-can's slcan."""
    rng = random.Random(7)
    sim = SimulatedCanVehicle.on_pty()
    drv = DroneCanDriver(CanBusConfig(**SENSOR_NODE_IDS, interface="slcan", channel=sim.channel, timestamp_source="bus",
                                      max_frames_per_read=2000, options={"sleep_after_open": 0.0, "timeout": 0.0}))
    x = np.array([0.1, -0.2, 0.3, -0.4, 0.5, -0.6, 0.7, -0.8])
    arms = []
    try:
        drv.configure()
        drv.activate()
        injected = 0
        t_end = time.monotonic() + 600.0  # bound
        k = 0
        while (injected < FUZZ_FRAMES or k < 400) and time.monotonic() < t_end:
            t = k * DT
            sim.publish_sensors(t, [ArmJoints(joints=np.full(6, 0.25)), DepthSample(depth=1.0)])
            if injected < FUZZ_FRAMES:
                # mutations of frames the devices would send (generated, not sent), and random frames;
                # classic frames only: slcan carries no error, remote-only or FD frames here
                pool = sim.imu.sample(t, np.zeros(3), np.zeros(3)) + sim.escs[0].codec.frames(
                    codec.EscStatus(esc_index=rng.randrange(8)), k, 20, 16)
                batch = []
                for _ in range(100):
                    if rng.random() < 0.5:
                        batch.append(mutate(rng, *rng.choice(pool)))
                    else:
                        can_id, data, _ = random_frame(rng)
                        batch.append((can_id, data))
                batch = [(i, d) for i, d in batch if len(d) <= 8]
                sim.inject(t, batch)
                injected += len(batch)
            arms += [p for p in drv.read(t) if isinstance(p, ArmJoints)]
            drv.write(t, ThrusterCommand(armed=1, normalized=x))
            n = sim.step(t)
            deadline = time.monotonic() + 2.0
            while not n and time.monotonic() < deadline:
                time.sleep(0.0002)
                n = sim.step(t)
            assert n == 1, f"command of tick {k} lost"
            np.testing.assert_allclose(sim.outputs(t), np.round(x * 8191) / 8191, atol=1e-12)
            k += 1
        assert injected >= FUZZ_FRAMES
        assert drv.drops.total > 0.5 * FUZZ_FRAMES
        assert {round(a.t_sample / DT) for a in arms} >= set(range(k - 100, k - 1))  # genuine samples flow again
        assert drv.health_mask((k - 1) * DT) == 0xFF
    finally:
        drv.shutdown()
        sim.close()


# --- forged frames in a genuine sender's name ---------------------------------------------------
FORGED_TRANSFERS = 1500  # genuine transfers per part in the default suite (~ 20 000 frames in all)
SLOW_FRAMES = 1_000_000


def _genuine(rng: random.Random, n: int):
    """``n`` genuine transfers of the simulated IMU (RawIMU, 7-8 frames) and arm (ArmJointCounts, 3
    frames), in random order: (key, message type, transfer id, payload, frames); message i is stamped
    i ms, so every sample is told apart by its time."""
    tids = {}
    for i in range(n):
        if rng.random() < 0.5:
            mtype, source = codec.RawImu, SENSOR_NODE_IDS["imu_node_id"]
            msg = codec.RawImu(timestamp_usec=1000 * (i + 1), integration_interval=0.005,
                               rate_gyro_integral=tuple(rng.uniform(-0.01, 0.01) for _ in range(3)),
                               accelerometer_integral=tuple(rng.uniform(-0.06, 0.06) for _ in range(3)),
                               covariance=tuple(rng.uniform(-1, 1) for _ in range(rng.randrange(4))))
        else:
            mtype, source = codec.ArmJointCounts, SENSOR_NODE_IDS["arm_node_id"]
            msg = codec.ArmJointCounts(timestamp_usec=1000 * (i + 1), count=tuple(rng.randrange(16384) for _ in range(6)))
        tid = tids.get(mtype.DTID, 0)
        tids[mtype.DTID] = (tid + 1) & 31
        payload = msg.encode()
        yield (mtype.DTID, source), mtype, tid, payload, segment(payload, tid, mtype.BASE_CRC)


def _assembled_from(frames: list[bytes], payload: bytes, base_crc: int) -> bool:
    """Whether ``payload`` and its CRC are the data of some of ``frames``, in bus order, with the start,
    toggle and end bits and one transfer id of a transfer: one that the forged frames made."""
    crc = crc16(payload, base_crc)
    stream = bytes((crc & 0xFF, crc >> 8)) + payload
    chunks = [stream[i:i + 7] for i in range(0, len(stream), 7)]
    for s, start in enumerate(frames):
        if (start[-1] & 0xE0) != 0x80 or start[:-1] != chunks[0]:
            continue
        want = 1
        for f in frames[s + 1:]:
            last = want == len(chunks) - 1
            if (f[:-1] == chunks[want] and (f[-1] & 0x1F) == (start[-1] & 0x1F)
                    and (f[-1] & 0xE0) == (0x40 if last else 0) | (0x20 if want % 2 else 0)):
                if last:
                    return True
                want += 1
    return False


class ForgedRun:
    """The drivers' receive path (ingest, read) for genuine sensor transfers, with forged frames in the
    genuine sender's name between their frames (``fuzzed``) and without (``clean``)."""

    def __init__(self):
        self.clean = DroneCanDriver(CanBusConfig(**SENSOR_NODE_IDS, interface="virtual",
                                                 channel=f"forged-{uuid.uuid4().hex}", timestamp_source="bus"))
        self.fuzzed = DroneCanDriver(CanBusConfig(**SENSOR_NODE_IDS, interface="virtual",
                                                  channel=f"forged-{uuid.uuid4().hex}", timestamp_source="bus"))
        for d in (self.clean, self.fuzzed):
            d.configure()
            d.activate()
        self.delivered = []  # every payload the fuzzed driver's reassembler completed
        push = self.fuzzed._reassembler.push

        def spy(*args):
            p = push(*args)
            if p is not None:
                self.delivered.append(p)
            return p

        self.fuzzed._reassembler.push = spy
        self.frames = 0
        self.out_clean, self.out_fuzzed = [], []
        self.t = 0.0

    def transfer(self, key, tid, frames, bus_frames) -> tuple[int, int]:
        """Feed one genuine transfer (and, to the fuzzed driver, its forged frames too); returns
        (payloads delivered, drops counted) while the genuine end frame was fed."""
        self.t += 0.001
        cid = can_id.message_id(16, key[0], key[1])
        for f in frames:
            self.clean.ingest(self.t, cid, f)
        end, result = frames[-1], (0, 0)
        for f in bus_frames:
            n0, d0 = len(self.delivered), self.fuzzed.drops.total
            self.fuzzed.ingest(self.t, cid, f)
            if f is end:
                result = len(self.delivered) - n0, self.fuzzed.drops.total - d0
        self.frames += len(bus_frames)
        self.out_clean.append(_values(self.clean.read(self.t)))
        self.out_fuzzed.append(_values(self.fuzzed.read(self.t)))
        return result

    def close(self):
        for d in (self.clean, self.fuzzed):
            d.shutdown()


def forged_fuzz(n_single: int, n_multi: int, seed: int) -> dict:
    """Part 1: one forged frame (or none) per genuine transfer, never one that makes a rival transfer
    with a valid CRC: every genuine transfer is delivered, every forged frame counted exactly once, for
    the reason tests/can_forgery.py gives. Part 2: up to four forged frames per transfer: every genuine
    transfer is delivered unchanged or counted as dropped at its end frame; nothing else is delivered
    but transfers the received frames really make with a valid CRC (1 in 65 536 random arrangements)."""
    rng = random.Random(seed)
    run = ForgedRun()
    stats = Counter()
    try:
        expected = Counter()
        prev = {}
        for key, mtype, tid, payload, frames in _genuine(rng, n_single):
            lo, hi = mtype.min_payload(), mtype.max_payload()
            forged = []
            if rng.random() < 0.7:
                f = forgery.forged_frame(rng, len(frames), tid)
                while forgery.forms_a_valid_transfer(frames, f, mtype.BASE_CRC, lo, hi):
                    stats["rerolled"] += 1
                    f = forgery.forged_frame(rng, len(frames), tid)
                forged.append(f)
                expected[forgery.expected_drop(f, tid, prev.get(key), lo, hi)] += 1
            n_out = len(run.delivered)
            run.transfer(key, tid, frames, forgery.interleave(frames, forged))
            assert run.delivered[n_out:] == [payload], (key, tid, forged)
            prev[key] = tid
            stats["forged_single"] += len(forged)
        assert run.fuzzed.drops == expected, (dict(run.fuzzed.drops), dict(expected))
        assert run.out_fuzzed == run.out_clean  # the driver's samples: the same as without the forged frames
        assert run.clean.drops.total == 0
        before = dict(run.fuzzed.drops)
        for key, mtype, tid, payload, frames in _genuine(rng, n_multi):
            forged = [forgery.forged_frame(rng, len(frames), tid) for _ in range(rng.randrange(5))]
            bus = forgery.interleave(frames, forged)
            n_out = len(run.delivered)
            got, counted = run.transfer(key, tid, frames, bus)
            for p in run.delivered[n_out:]:
                if p == payload:
                    stats["delivered"] += 1
                else:  # a forged transfer: only one the frames on the bus really make
                    assert _assembled_from(bus, p, mtype.BASE_CRC), (key, tid, forged, p)
                    stats["crc_valid_forgeries"] += 1
            if payload not in run.delivered[n_out:]:
                stats["lost"] += 1
                assert counted >= 1 or stats["crc_valid_forgeries"], (key, tid, forged)  # counted at its end
            stats["forged_multi"] += len(forged)
        stats["transfers"] = n_single + n_multi
        stats["frames"] = run.frames
        stats.update({f"drop.{k}": v for k, v in run.fuzzed.drops.since(before).items()})
        # every sample out of the fuzzed driver is the clean driver's sample of the same time, except
        # those of a forged transfer that happened to check
        clean = {v for tick in run.out_clean for v in tick}
        wrong = [v for tick in run.out_fuzzed for v in tick if v not in clean]
        assert len(wrong) <= stats["crc_valid_forgeries"], wrong[:3]
        return dict(stats)
    finally:
        run.close()


def test_genuine_transfers_survive_forged_frames_in_their_senders_name():
    s = forged_fuzz(FORGED_TRANSFERS, FORGED_TRANSFERS, seed=77)
    assert s["frames"] >= 18_000
    assert s.get("crc_valid_forgeries", 0) == 0 and s.get("rerolled", 0) == 0
    assert s["forged_single"] >= 0.6 * FORGED_TRANSFERS and s["forged_multi"] >= 1.8 * FORGED_TRANSFERS
    # up to four forged frames a transfer: most genuine transfers still come through, none wrong
    assert s["delivered"] + s.get("lost", 0) == FORGED_TRANSFERS
    assert s["delivered"] >= 0.9 * FORGED_TRANSFERS, s


@pytest.mark.slow
def test_a_million_frames_of_genuine_and_forged_transfers():
    """≥ 10⁶ frames through the driver's receive path, seeded; bounded by the frame count."""
    per_part = 80_000  # ~ 6.7 frames a transfer with its forged ones
    s = forged_fuzz(per_part, per_part, seed=2026)
    assert s["frames"] >= SLOW_FRAMES, s
    assert s["delivered"] + s.get("lost", 0) == per_part
    assert s["delivered"] >= 0.9 * per_part, s
    # random forged frames make a valid rival transfer 1 time in 65 536 rival arrangements at most
    assert s.get("crc_valid_forgeries", 0) <= 1e-4 * s["forged_multi"], s


# --- MAVLink ------------------------------------------------------------------------------------
class CaptureLink:
    """Link stand-in for the driver (datagram mode): nothing to receive, sends kept."""

    def __init__(self, datagrams=True):
        self.datagrams = datagrams
        self.sent = []

    def receive(self, max_bytes):
        return []

    def write(self, data):
        self.sent.append(bytes(data))
        return True

    def close(self):
        pass


class CaptureEndpoint:
    datagrams = True

    def __init__(self):
        self.sent = []
        self.inbox = []

    def receive(self):
        out, self.inbox = self.inbox, []
        return out

    def write(self, data):
        self.sent.append(bytes(data))

    def close(self):
        pass


def mutate_bytes(rng: random.Random, packet: bytes) -> bytes:
    d = bytearray(packet)
    kind = rng.randrange(5)
    if kind == 0:
        for _ in range(rng.randint(1, 3)):
            i = rng.randrange(len(d))
            d[i] ^= 1 << rng.randrange(8)
    elif kind == 1:
        d = d[: rng.randrange(len(d))]
    elif kind == 2:
        d += rng.randbytes(rng.randint(1, 40))
    elif kind == 3:
        d[rng.randrange(len(d))] = rng.randrange(256)
    else:
        i = rng.randrange(len(d))
        d = d[i:] + d[:i]
    return bytes(d)


class MavRun:
    def __init__(self, datagrams=True):
        self.link = CaptureLink(datagrams)
        self.drv = MavlinkThrusterIO(MavlinkIoConfig(mode="rc_override"), link=self.link)
        self.drv.configure()
        self.drv.activate()
        self.ep = CaptureEndpoint()
        self.board = MavlinkIoBoard(self.ep)
        self.status = []

    def tick(self, k, fuzz=()):
        t = k * DT
        self.board.step(t)
        genuine, self.ep.sent = self.ep.sent, []
        chunks = list(genuine)
        for i, f in enumerate(fuzz):
            chunks.insert(min(len(chunks), i % (len(genuine) + 1)), f)
        if not self.link.datagrams:
            chunks = [b"".join(chunks)] if chunks else []
        for c in chunks:
            self.drv.ingest_bytes(t, c)
        self.status += [p.healthy_mask for p in self.drv.read(t)]
        q = 0.5 * math.sin(0.01 * k)
        self.drv.write(t, ThrusterCommand(armed=1, normalized=np.linspace(-q, q, 8)))
        sent, self.link.sent = self.link.sent, []
        self.board_inbox(sent)
        return genuine, sent

    def board_inbox(self, sent):
        self.ep.inbox += sent


def test_mavlink_driver_survives_100k_random_and_mutated_datagrams():
    rng = random.Random(99)
    clean, fuzzed = MavRun(), MavRun()
    sent_clean, sent_fuzzed = [], []
    pool = []
    injected = 0
    for k in range(TICKS):
        sent_clean += clean.tick(k)[1]
        batch = []
        for _ in range(FUZZ_FRAMES // TICKS):
            if pool and rng.random() < 0.5:
                batch.append(mutate_bytes(rng, rng.choice(pool)))
            else:
                batch.append(rng.randbytes(rng.randint(1, 300)))
        injected += len(batch)
        genuine, sent = fuzzed.tick(k, batch)
        sent_fuzzed += sent
        pool = (pool + genuine)[-50:] or pool
    for k in range(TICKS, TICKS + CLEAN_TICKS):
        sent_clean += clean.tick(k)[1]
        sent_fuzzed += fuzzed.tick(k)[1]
    d = fuzzed.drv
    assert injected == FUZZ_FRAMES
    for reason in ("bad_prefix", "crc", "partial"):
        assert d.drops[reason] > 0, reason
    assert d.drops.total >= 0.9 * FUZZ_FRAMES
    assert clean.drv.drops.total == 0
    assert sent_fuzzed == sent_clean  # commands and heartbeats unaffected, byte for byte
    assert d.packets_rx >= clean.drv.packets_rx  # every genuine board packet parsed (replays are valid packets too)
    np.testing.assert_array_equal(d.feedback.pwm, clean.drv.feedback.pwm)
    assert fuzzed.status[-1] == 0xFF


def test_mavlink_stream_link_loses_no_packet_to_random_bytes():
    """On a serial stream garbage runs straight into the packets around it; the framer must find them all."""
    rng = random.Random(5)
    clean, fuzzed = MavRun(datagrams=False), MavRun(datagrams=False)
    for k in range(400):
        clean.tick(k)
        fuzzed.tick(k, [rng.randbytes(rng.randint(1, 300)) for _ in range(20)] if k < 300 else ())
    assert fuzzed.drv.drops["bad_prefix"] > 0 and fuzzed.drv.drops["crc"] > 0
    assert fuzzed.drv.packets_rx == clean.drv.packets_rx
    np.testing.assert_array_equal(fuzzed.drv.feedback.pwm, clean.drv.feedback.pwm)
    assert fuzzed.status == clean.status


def test_board_survives_random_datagrams_and_follows_every_genuine_command():
    rng = random.Random(11)
    run = MavRun()
    for k in range(300):
        t = k * DT
        run.ep.inbox += [rng.randbytes(rng.randint(1, 300)) for _ in range(30)]
        run.tick(k)
        run.board.step(t + DT / 2)
        q = 0.5 * math.sin(0.01 * k)
        np.testing.assert_allclose(run.board.outputs(t + DT / 2), np.round(1500 + 400 * np.linspace(-q, q, 8)) / 400
                                   - 1500 / 400, atol=1e-12)
    assert run.board.drops.total > 0
    assert run.board.commands_received == 300


@pytest.mark.slow
def test_mavlink_fuzz_over_loopback_udp():
    """100 000 random datagrams from a rogue loopback socket while the driver commands the board."""
    rng = random.Random(3)
    ep = UdpEndpoint()
    board = MavlinkIoBoard(ep)
    drv = MavlinkThrusterIO(MavlinkIoConfig(url=ep.url, mode="actuator_control"))
    rogue = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    x = np.linspace(-0.9, 0.9, 8)
    try:
        drv.configure()
        drv.activate()
        sent = 0
        k = 0
        t_end = time.monotonic() + 600.0  # bound
        while (sent < FUZZ_FRAMES or k < 200) and time.monotonic() < t_end:
            t = k * DT
            drv.read(t)
            drv.write(t, ThrusterCommand(armed=1, normalized=x))
            assert board.step(t) == 1
            np.testing.assert_allclose(board.outputs(t), x, atol=1e-7)
            if sent < FUZZ_FRAMES:
                for _ in range(100):
                    rogue.sendto(rng.randbytes(rng.randint(1, 300)), drv.local_address)
                    sent += 1
            k += 1
        assert sent >= FUZZ_FRAMES
        assert drv.drops.total > 0.5 * FUZZ_FRAMES
        assert drv.health_mask((k - 1) * DT) == 0xFF
    finally:
        rogue.close()
        drv.shutdown()
        ep.close()
