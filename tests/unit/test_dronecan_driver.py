"""DroneCanDriver against the simulated DroneCAN devices on python-can's virtual bus (one process)."""

import math
import uuid
from pathlib import Path

import can
import numpy as np
import pytest

from drivers.can import codec, reference
from drivers.can.candump import read_transfers
from drivers.can.config import CanBusConfig
from drivers.can.driver import DroneCanDriver, counts_to_angles
from drivers.factory import load_bus_config, make_thruster_bus
from drivers.failures import BusUnavailable
from firmware_sim.bus.can_vehicle import SENSOR_NODE_IDS, SimulatedCanVehicle
from firmware_sim.devices.arm_encoder import angles_to_counts
from rov_hil.allocation.thruster_map import int14_to_normalized, normalized_to_int14
from rov_hil.contract.messages import ArmJoints, DepthSample, ImuSample, ThrusterCommand, ThrusterStatus, decode
from rov_hil.errors import ConfigError

DT = 0.005  # [s] 200 Hz loop
JOINTS = np.array([0.1, -0.2, 3.1, -3.1, 0.0, 1.0])
GYRO = np.array([0.1, -0.2, 0.3])
ACCEL = np.array([0.05, -0.02, -9.81])


@pytest.fixture
def pair(tmp_path):
    """A driver and the simulated vehicle on a fresh virtual channel."""
    channel = f"test-{uuid.uuid4().hex}"
    sim = SimulatedCanVehicle.on_python_can("virtual", channel, can_log=tmp_path / "bus.log")
    drv = DroneCanDriver(CanBusConfig(**SENSOR_NODE_IDS, interface="virtual", channel=channel, timestamp_source="bus"))
    drv.configure()
    drv.activate()
    yield drv, sim
    drv.shutdown()
    sim.close()


def run(drv, sim, ticks, t0=0.0, cmd=None, sensors=True, write=True):
    """Lockstep ticks: sensors → driver read → driver write → sim step. Returns payloads by type."""
    got = {}
    for k in range(ticks):
        t = t0 + k * DT
        if sensors:
            sim.publish_sensors(t, [ArmJoints(joints=JOINTS), ImuSample(gyro=GYRO, accel=ACCEL), DepthSample(depth=2.5)])
        for p in drv.read(t):
            got.setdefault(type(p), []).append(p)
        if write and cmd is not None:
            drv.write(t, cmd)
        sim.step(t)
    return got


def command(x, armed=1):
    return ThrusterCommand(armed=armed, normalized=np.asarray(x, dtype=float))


def test_sensors_reach_the_contract(pair):
    drv, sim = pair
    got = run(drv, sim, 50, cmd=command(np.zeros(8)))
    assert len(got[ArmJoints]) == 50 and len(got[ImuSample]) == 50 and len(got[DepthSample]) == 50
    arm = got[ArmJoints][-1]
    assert np.max(np.abs(arm.joints - JOINTS)) <= math.pi / 16384 + 1e-12  # half an encoder count
    imu = got[ImuSample][-1]
    np.testing.assert_allclose(imu.gyro, GYRO, rtol=1e-6)  # float32 integral / interval
    np.testing.assert_allclose(imu.accel, ACCEL, rtol=1e-6)
    assert got[DepthSample][-1].depth == pytest.approx(2.5, abs=1e-5)
    assert imu.t_sample == pytest.approx(49 * DT, abs=1e-6)  # the simulator's time stamp
    for p in (arm, imu, got[DepthSample][-1]):
        assert decode(p.encode()) is not None  # every payload passes the contract's checks
    assert drv.drops.total == 0 and sim.codec.drops.total == 0


@pytest.mark.parametrize("armed", [1, 0])
def test_commands_reach_the_escs(pair, armed):
    drv, sim = pair
    x = np.array([-1.0, -0.5, -0.01, 0.0, 0.001, 0.25, 0.9999, 1.0])
    run(drv, sim, 10, cmd=command(x, armed))
    expected = int14_to_normalized(normalized_to_int14(x)) if armed else np.zeros(8)
    np.testing.assert_array_equal(sim.outputs(), expected)
    assert sim.commands_received == 10


def test_bad_command_sends_zeros_and_is_counted(pair):
    drv, sim = pair
    run(drv, sim, 3, cmd=command(np.full(8, 0.5)))
    run(drv, sim, 3, t0=0.1, cmd=command([0.5] * 7 + [math.nan]))
    np.testing.assert_array_equal(sim.outputs(), np.zeros(8))
    assert drv.drops["bad_command"] == 3


def test_inactive_driver_sends_no_commands_and_deactivate_sends_zeros(pair):
    drv, sim = pair
    run(drv, sim, 5, cmd=command(np.full(8, 0.3)))
    assert np.all(sim.outputs() == pytest.approx(0.3, abs=1e-4))
    drv.deactivate()
    run(drv, sim, 5, t0=0.05, cmd=command(np.full(8, 0.3)))
    assert sim.commands_received == 6  # five while active and the zero command of deactivate
    np.testing.assert_array_equal(sim.outputs(), np.zeros(8))


def test_esc_stops_on_command_timeout(pair):
    drv, sim = pair
    run(drv, sim, 20, cmd=command(np.full(8, 0.5)))
    t_last = 19 * DT
    timeout = sim.escs[0].command_timeout_s
    run(drv, sim, 30, t0=20 * DT, write=False)  # the controller stops writing
    assert np.all(sim.outputs(t_last + timeout - 1e-3) > 0.49)
    np.testing.assert_array_equal(sim.outputs(t_last + timeout + 1e-3), np.zeros(8))


def _mask_history(got):
    return [(s.t_sample, s.healthy_mask) for s in got.get(ThrusterStatus, [])]


def test_all_escs_healthy_once_reporting(pair):
    drv, sim = pair
    got = run(drv, sim, 60, cmd=command(np.full(8, 0.2)))
    hist = _mask_history(got)
    assert hist[0] == (0.0, 0)  # nothing is healthy before it has reported
    assert hist[-1][1] == 0xFF
    last = got[ThrusterStatus][-1]
    np.testing.assert_allclose(last.rpm, np.round(int14_to_normalized(normalized_to_int14(0.2)) * 3533.0))
    assert np.all(last.temperature == 300.0)


@pytest.mark.parametrize("fault", ["silent", "powered", "health"])
def test_esc_that_stops_reporting_is_failed_within_its_timeout(pair, fault):
    drv, sim = pair
    run(drv, sim, 100, cmd=command(np.full(8, 0.2)))
    assert drv.health_mask(99 * DT) == 0xFF
    t_fault = 100 * DT
    if fault == "health":
        sim.escs[3].health = codec.NodeStatus.HEALTH_ERROR
        sim.escs[3].heartbeat_period_s = DT  # the node announces the error on its next heartbeat
    elif fault == "silent":
        sim.escs[3].silent = True  # works, but its frames no longer reach the bus
    else:
        sim.escs[3].powered = False
    got = run(drv, sim, 100, t0=t_fault, cmd=command(np.full(8, 0.2)))
    hist = _mask_history(got)
    t_failed = next(t for t, m in hist if m == 0xFF & ~(1 << 3))
    limit = drv.config.esc_status_timeout_s + 2 * DT if fault != "health" else 2 * DT
    assert t_failed - t_fault <= limit
    assert all(m in (0xFF, 0xF7) for _, m in hist)  # the other seven stay healthy
    assert hist[-1][1] == 0xF7


def test_node_status_timeout_fails_an_esc_whose_status_continues(pair):
    drv, sim = pair
    sim.escs[5].heartbeat_period_s = 1e9  # one NodeStatus at boot, then none
    run(drv, sim, 100, cmd=command(np.zeros(8)))
    assert drv.health_mask(99 * DT) == 0xFF
    t = 3.0 + 10 * DT
    run(drv, sim, 10, t0=t - 10 * DT, cmd=command(np.zeros(8)))
    assert drv.health_mask(t) == 0xFF & ~(1 << 5)


def test_can_log_decoded_by_dronecan_matches_commands(pair, tmp_path):
    drv, sim = pair
    rng = np.random.default_rng(1)
    sent = []
    for k in range(40):
        x = rng.uniform(-1, 1, 8)
        run(drv, sim, 1, t0=k * DT, cmd=command(x))
        sent.append((k * DT, tuple(normalized_to_int14(x))))
    sim.close()
    cmds = [tr for tr in read_transfers(tmp_path / "bus.log", dtid=codec.RawCommand.DTID)]
    assert [(tr.t, tuple(tr.message.cmd)) for tr in cmds] == [(pytest.approx(t), c) for t, c in sent]
    assert all(tr.source == drv.config.node_id for tr in cmds)


def test_foreign_and_malformed_frames_are_counted(pair):
    drv, sim = pair
    drv.ingest(0.0, 0x1234, b"\x01", extended=False)
    drv.ingest(0.0, 0x0804060A | 0x80, b"\xc0")
    drv.ingest(0.0, (31 << 24) | (341 << 8), b"\x00" * 7 + b"\xc0")
    drv.ingest(0.0, (16 << 24) | (4242 << 8) | 20, b"\xc0")
    drv.ingest(0.0, (16 << 24) | (1030 << 8) | 42, b"\x00\x00\xc1")
    drv.ingest(0.0, (16 << 24) | (341 << 8) | 10, b"\x00" * 7 + b"\xc2")
    drv.ingest(0.0, 0x20000040, b"", error=True)
    drv.ingest(0.0, 0x123, b"", remote=True)
    drv.ingest(0.0, (16 << 24) | (1028 << 8) | 32, b"")
    assert drv.drops == {"standard_id": 1, "service_frame": 1, "anonymous": 1, "unknown_dtid": 1,
                         "foreign_command": 1, "node_id_conflict": 1, "bus_off": 1, "remote_frame": 1, "empty": 1}


def test_sensor_messages_from_an_unexpected_node_are_dropped():
    """A forged single-frame depth (or IMU) from a node that is not the configured sensor never
    reaches the estimator; the configured node's sample does."""
    from drivers.can import can_id as canid
    from drivers.can.transfer import segment

    drv = DroneCanDriver(CanBusConfig(**SENSOR_NODE_IDS, interface="virtual", channel=f"test-{uuid.uuid4().hex}"))
    frame = segment(codec.StaticPressure(static_pressure=101_325.0 + 1000.0 * 9.81 * 2.0).encode(), 0,
                    codec.StaticPressure.BASE_CRC)
    assert len(frame) == 1
    drv.ingest(0.0, canid.message_id(16, codec.StaticPressure.DTID, 40), frame[0])  # a foreign node
    assert drv.drops == {"foreign_sensor": 1} and drv._pending == []
    drv.ingest(0.001, canid.message_id(16, codec.StaticPressure.DTID, 32), frame[0])
    assert len(drv._pending) == 1 and drv._pending[0].depth == pytest.approx(2.0, rel=1e-4)
    assert drv.drops == {"foreign_sensor": 1}


def test_foreign_sensor_frames_are_dropped_before_reassembly():
    """Every frame of an IMU transfer from another node is counted and leaves no transfer open."""
    from drivers.can import can_id as canid
    from drivers.can.transfer import segment

    drv = DroneCanDriver(CanBusConfig(**SENSOR_NODE_IDS, interface="virtual", channel=f"test-{uuid.uuid4().hex}"))
    frames = segment(codec.RawImu(timestamp_usec=5).encode(), 3, codec.RawImu.BASE_CRC)
    for f in frames:
        drv.ingest(0.0, canid.message_id(16, codec.RawImu.DTID, 41), f)
    assert drv.drops == {"foreign_sensor": len(frames)} and drv._reassembler.in_progress == 0
    for f in frames:
        drv.ingest(0.0, canid.message_id(16, codec.RawImu.DTID, SENSOR_NODE_IDS["imu_node_id"]), f)
    assert [type(p) for p in drv._pending] == [ImuSample] and drv.drops.total == len(frames)


def test_sensor_node_ids_are_required_in_every_bus_config():
    """No default, no 0 = any node: a bus config names each sensor's node id, 1..127."""
    cfg = CanBusConfig.from_table(load_bus_config("sim_virtual"))
    assert (cfg.arm_node_id, cfg.imu_node_id, cfg.depth_node_id) == (30, 31, 32)  # the simulated nodes
    from firmware_sim.bus import can_vehicle

    assert (can_vehicle.ARM_NODE_ID, can_vehicle.IMU_NODE_ID, can_vehicle.PRESSURE_NODE_ID) == (30, 31, 32)
    assert SENSOR_NODE_IDS == {"arm_node_id": 30, "imu_node_id": 31, "depth_node_id": 32}
    for name in ("vehicle_socketcan", "sim_virtual", "sim_slcan_pty"):
        table = load_bus_config(name)
        for sensor in ("arm", "imu", "depth"):
            sub = {k: v for k, v in table["can"][sensor].items() if k != "node_id"}
            with pytest.raises(ConfigError, match=rf"bus\.can\.{sensor}\.node_id: missing"):
                CanBusConfig.from_table({**table, "can": {**table["can"], sensor: sub}}, name)
            rest = {k: v for k, v in table["can"].items() if k != sensor}
            with pytest.raises(ConfigError, match=rf"bus\.can\.{sensor}: missing table"):
                CanBusConfig.from_table({**table, "can": rest}, name)
            for bad, words in ((0, "must be in 1..127"), (128, "must be in 1..127"), (31.0, "expected an integer"),
                               (True, "expected an integer"), (10, "driver's own node id")):
                sub = {**table["can"][sensor], "node_id": bad}
                with pytest.raises(ConfigError, match=rf"bus\.can\.{sensor}\.node_id: .*{words}"):
                    CanBusConfig.from_table({**table, "can": {**table["can"], sensor: sub}}, name)
    with pytest.raises(TypeError, match="arm_node_id"):
        CanBusConfig(imu_node_id=31, depth_node_id=32)  # the dataclass has no default either
    for bad in (0, 128, -1, 30.0):
        with pytest.raises(ConfigError, match="CanBusConfig.imu_node_id: expected a DroneCAN node id 1..127"):
            CanBusConfig(**{**SENSOR_NODE_IDS, "imu_node_id": bad})
    with pytest.raises(ConfigError, match="depth_node_id: 10 is the driver's own node_id"):
        CanBusConfig(**{**SENSOR_NODE_IDS, "depth_node_id": 10})


def test_raw_command_on_the_bus_is_what_dronecan_decodes(pair):
    drv, sim = pair
    listener = can.Bus(interface="virtual", channel=drv.config.channel)
    try:
        x = np.array([0.1, -0.2, 0.3, -0.4, 0.5, -0.6, 0.7, -0.8])
        drv.write(0.0, command(x))
        frames = []
        while (m := listener.recv(timeout=0)) is not None:
            if (m.arbitration_id >> 8) & 0xFFFF == codec.RawCommand.DTID:
                frames.append((m.arbitration_id, bytes(m.data)))
        assert len(frames) == 3
        tr = reference.decode_frames(frames)
        assert list(tr.payload.cmd) == list(normalized_to_int14(x))
        assert tr.transfer_priority == drv.config.command_priority and tr.source_node_id == drv.config.node_id
    finally:
        listener.shutdown()


def test_encoder_counts_round_trip_within_half_a_count():
    rng = np.random.default_rng(2)
    q = rng.uniform(-math.pi, math.pi, (200, 6))
    zero = (0, 100, 8191, 16383, 5, 12000)
    direction = (1, -1, 1, -1, 1, 1)
    for row in q:
        back = counts_to_angles(angles_to_counts(row, zero, direction), zero, direction)
        err = np.angle(np.exp(1j * (back - row)))
        assert np.max(np.abs(err)) <= math.pi / 16384 + 1e-12
        assert np.all(back > -math.pi) and np.all(back <= math.pi)


def test_vendor_counts_resolve_five_times_finer_than_float16_actuator_status():
    """What the standard actuator.Status (float16 position) would cost near ±π."""
    q = np.linspace(-math.pi, math.pi, 20001)
    err16 = np.abs(q.astype(np.float16).astype(float) - q)
    counts = counts_to_angles(angles_to_counts(q, (0,), (1,)), (0,), (1,))
    err14 = np.abs(np.angle(np.exp(1j * (counts - q))))
    assert err14.max() <= math.pi / 16384 + 1e-12  # 0.19 mrad
    assert err16.max() > 5 * err14.max()  # float16 near π: ~0.98 mrad


def test_factory_and_config_errors():
    assert isinstance(make_thruster_bus(load_bus_config("sim_virtual")), DroneCanDriver)
    table = load_bus_config("sim_virtual")
    with pytest.raises(ConfigError, match="bus.kind"):
        make_thruster_bus({**table, "kind": "carrier-pigeon"})
    bad = {**table, "can": {**table["can"], "timestamp_source": "sundial"}}
    with pytest.raises(ConfigError, match="timestamp_source"):
        make_thruster_bus(bad)
    bad = {**table, "can": {**table["can"], "arm": {"direction": [1, 1, 2, 1, 1, 1]}}}
    with pytest.raises(ConfigError, match="arm.direction"):
        make_thruster_bus(bad)
    bad = {**table, "can": {**table["can"], "node_id": 200}}
    with pytest.raises(ConfigError, match="node_id"):
        make_thruster_bus(bad)


@pytest.mark.parametrize("name", sorted(p.stem for p in (Path(__file__).parents[2] / "config" / "buses").glob("*.toml")))
def test_every_packaged_bus_config_builds_its_driver(name):
    table = load_bus_config(name)
    drv = make_thruster_bus(table)
    assert drv.state == "unconfigured"
    sub = table[table["kind"]]
    key = next(k for k, v in sub.items() if not isinstance(v, dict))
    with pytest.raises(ConfigError, match="unknown key"):
        make_thruster_bus({**table, table["kind"]: {**sub, key + "_typo": sub[key]}})


def test_unopenable_bus_raises_bus_unavailable(tmp_path):
    drv = DroneCanDriver(CanBusConfig(**SENSOR_NODE_IDS, interface="slcan", channel=str(tmp_path / "no-such-port"),
                                      options={"sleep_after_open": 0}))
    with pytest.raises(BusUnavailable, match="no-such-port"):
        drv.configure()
    assert drv.read(0.0) == []  # an unconfigured driver reads nothing and does not raise


def test_write_stays_bounded_when_nobody_reads_the_adapter():
    """A full transmit buffer costs at most send_timeout_s per frame and is counted, never a hang."""
    import time

    from firmware_sim.bus.slcan_adapter import SlcanAdapter

    adapter = SlcanAdapter()  # its pty is never read: the host's output piles up
    drv = DroneCanDriver(CanBusConfig(**SENSOR_NODE_IDS, interface="slcan_bulk", channel=adapter.channel,
                                      options={"sleep_after_open": 0.0, "timeout": 0.0}))
    try:
        drv.configure()
        drv.activate()
        worst = 0.0
        for k in range(3000):
            t0 = time.perf_counter()
            drv.write(k * DT, command(np.full(8, 0.1)))
            worst = max(worst, time.perf_counter() - t0)
            if drv.drops["tx_error"] >= 20:
                break
        assert drv.drops["tx_error"] >= 20
        # three frames, each bounded by send_timeout_s, plus scheduling noise and the 100 ms a busy
        # host can take the CPU away (docs/benchmarks.md): bounded, never a hang
        assert worst < 0.5
    finally:
        drv.shutdown()
        adapter.close()


def test_global_time_sync_becomes_a_sim_clock_at_the_bus_time(pair, tmp_path):
    from rov_hil.contract.messages import SimClock

    drv, sim = pair
    sim.publish_time_sync(2.345)
    syncs = [p for p in drv.read(0.5) if isinstance(p, SimClock)]
    assert len(syncs) == 1 and syncs[0].t_sample == pytest.approx(2.345, abs=1e-9) and syncs[0].t_publish == 0.5
    assert drv.drops.total == 0
    sim.close()  # the log, decoded with the dronecan package: one GlobalTimeSync from the time master
    (tr,) = read_transfers(tmp_path / "bus.log", dtid=codec.GlobalTimeSync.DTID)
    assert tr.message.previous_transmission_timestamp_usec == 2_345_000 and tr.source == 125
