"""The bus driver node on real Zenoh sessions, against the simulated DroneCAN devices on a virtual bus.

One process: the node's loop runs in a thread with the real :class:`DroneCanDriver` on python-can's
``virtual`` interface; the test plays the control node on a second Zenoh session (commands and its
liveliness token) and steps the simulated devices.
"""

import contextlib
import threading
import time
import uuid
from types import SimpleNamespace

import numpy as np
import pytest

from drivers.can.config import CanBusConfig
from drivers.can.driver import DroneCanDriver
from drivers.node import DriverNode
from firmware_sim.bus.can_vehicle import SENSOR_NODE_IDS, SimulatedCanVehicle
from rov_hil.contract import keys
from rov_hil.contract.messages import ArmJoints, DepthSample, ImuSample, ThrusterCommand, ThrusterStatus, decode
from rov_hil.runtime.liveliness import AliveToken
from rov_hil.runtime.zenoh_session import ContractPublisher, ZenohSettings, free_loopback_port, open_session

VID = "drvtest"
HEADER_SIZE = 22  # version, type_id, seq, t_sample, t_publish (rov_hil.contract.messages)
TIMEOUT = 0.1  # [s] the node's command timeout


@contextlib.contextmanager
def node_rig(key_exprs, **node_kw):
    """A driver node running in a thread on a virtual bus with the simulated devices, a 'control'
    session (the hub) with a command publisher, and what arrived on ``key_exprs``, as
    ``(monotonic time, payload)`` under ``lock``; everything closed at the end."""
    port = free_loopback_port()
    hub = open_session(ZenohSettings.listener(port))
    spoke = open_session(ZenohSettings.connector(port))
    channel = f"drv-{uuid.uuid4().hex}"
    devices = SimulatedCanVehicle.on_python_can("virtual", channel)
    driver = DroneCanDriver(CanBusConfig(**SENSOR_NODE_IDS, interface="virtual", channel=channel, timestamp_source="receive"))
    node = DriverNode(driver, spoke, VID, poll_period=0.001, **node_kw)
    got = []
    lock = threading.Lock()

    def on_sample(sample):
        with lock:
            got.append((time.monotonic(), decode(sample.payload.to_bytes())))

    subs = [hub.declare_subscriber(k, on_sample) for k in key_exprs]
    pub = ContractPublisher(hub, keys.thrusters_cmd(VID), ThrusterCommand)
    thread = threading.Thread(target=node.run, daemon=True)
    try:
        node.configure()
        node.activate()
        thread.start()
        yield SimpleNamespace(node=node, devices=devices, hub=hub, pub=pub, got=got, lock=lock, thread=thread)
    finally:
        node.request_stop()
        if thread.is_alive():
            thread.join(timeout=5)
        node.shutdown()
        pub.close()
        for sub in subs:
            sub.undeclare()
        devices.close()
        spoke.close()
        hub.close()


@pytest.fixture
def rig():
    """The node (running), the devices, the 'control' session, and what arrived on the sensor keys."""
    with node_rig((f"rov/{VID}/sensor/*", keys.thrusters_status(VID)), command_timeout=TIMEOUT,
                  neutral_period=0.01) as r:
        yield r.node, r.devices, r.hub, r.pub, r.got


def step_devices(devices, seconds, every=0.002, command=None, pub=None, sensors=True):
    """Run the devices (and optionally publish a command) for ``seconds`` of wall time; returns the
    number of commands published."""
    end = time.monotonic() + seconds
    n = 0
    while time.monotonic() < end:
        t = time.monotonic()
        if sensors:
            devices.publish_sensors(t, [ArmJoints(joints=np.full(6, 0.1)), ImuSample(gyro=np.zeros(3),
                                        accel=np.array([0.0, 0.0, -9.81])), DepthSample(depth=1.5)])
        if command is not None:
            pub.put(ThrusterCommand(t_sample=t, armed=1, normalized=np.full(8, command), force=np.zeros(8)),
                    t_publish=t)
            n += 1
        devices.step(t)
        time.sleep(every)
    return n


def test_sensors_reach_their_keys_and_commands_reach_the_escs(rig):
    node, devices, hub, pub, got = rig
    step_devices(devices, 0.3)
    assert np.all(devices.outputs() == 0.0)  # no command yet: the node holds the ESCs neutral
    assert node.report.neutral_written > 0
    sent = step_devices(devices, 0.3, command=0.25, pub=pub)
    time.sleep(0.05)
    assert np.allclose(devices.outputs(), 0.25, atol=1e-3)
    kinds = {type(p) for _, p in got}
    assert {ArmJoints, ImuSample, DepthSample, ThrusterStatus} <= kinds
    for t_rx, p in got:
        assert p.t_publish <= t_rx + 1e-3  # stamped on the host's monotonic clock, before it arrived
    r = node.finish_report()
    assert r.commands_received == sent and 1 <= r.commands_written <= sent  # the newest of a burst is written
    assert r.published["ImuSample"] >= 1
    assert r.neutral_events[0][1] == "no_command_yet"


def test_stale_commands_and_a_vanished_control_node_give_neutral(rig):
    node, devices, hub, pub, got = rig
    token = AliveToken(hub, VID, "control")
    step_devices(devices, 0.3, command=0.3, pub=pub)
    assert np.allclose(devices.outputs(), 0.3, atol=1e-3)
    t_stop = time.monotonic()
    step_devices(devices, 2 * TIMEOUT)  # commands stop
    events = node.report.neutral_events
    assert events[-1][1] == "command_timeout" and events[-1][0] - t_stop <= TIMEOUT + 0.05
    assert np.all(devices.outputs() == 0.0)
    step_devices(devices, 0.2, command=0.3, pub=pub)  # commands come back: the ESCs follow them again
    assert np.allclose(devices.outputs(), 0.3, atol=1e-3)
    t_gone = time.monotonic()
    token.close()  # the control node goes; a last command still arrives
    step_devices(devices, 0.3, command=0.3, pub=pub)
    assert node.report.neutral_events[-1][1] == "control_gone"
    assert node.report.neutral_events[-1][0] - t_gone < 0.25
    assert np.all(devices.outputs() == 0.0)  # commands of a node that is gone are not obeyed


def test_malformed_commands_are_counted_and_never_reach_the_bus(rig):
    node, devices, hub, pub, got = rig
    step_devices(devices, 0.2, command=0.2, pub=pub)

    def dropped():  # the malformed ones (a loaded host also drops genuine commands, as out of order)
        by_reason = node.finish_report().dropped_commands.get("command", {})
        return sum(by_reason.get(r, 0) for r in ("malformed", "version", "wrong_type", "non_finite"))

    def bad():
        cmd = ThrusterCommand(t_sample=time.monotonic(), armed=1, normalized=np.full(8, np.nan), force=np.zeros(8))
        pub.put(cmd, t_publish=cmd.t_sample)

    puts = 0
    for put in [lambda j=j: pub.put_raw(j) for j in (b"", b"\x00" * 7, b"\xff" * 300)] + [bad]:
        before = dropped()
        for _ in range(10):  # a real-time key drops rather than blocks on a loaded host: put it again
            put()
            puts += 1
            end = time.monotonic() + 0.5
            while dropped() == before and time.monotonic() < end:
                step_devices(devices, 0.05)
            if dropped() > before:
                break
        assert dropped() > before, "a malformed command was never counted"  # the NaN one too: the contract refuses it
    step_devices(devices, 0.1)
    # each one counted (a put the transport dropped is not)
    assert 4 <= dropped() <= puts, node.finish_report().dropped_commands
    assert np.all(np.abs(devices.outputs()) <= 0.2 + 1e-3)  # never more than the last good command


def test_lockstep_the_bus_sync_becomes_sim_clock_after_the_tick_samples():
    """In lockstep the node reads the bus on simulated time, publishes sim/clock after a tick's
    samples (the sync closes them), writes nothing before the answer and stops when control goes."""
    from rov_hil.contract.messages import SimClock

    period = 0.005
    # one wildcard subscriber, as the control node's mailbox: it sees one publisher's samples in order;
    # activate() returns once it matches the node's sim/clock
    with node_rig((keys.vehicle_all(VID),), lockstep_period=period, start_timeout=10.0) as r:
        node, devices, pub, lock, thread = r.node, r.devices, r.pub, r.lock, r.thread
        token = AliveToken(r.hub, VID, "control")

        def payloads():
            with lock:
                return [p for _, p in r.got]

        def clocks():
            return [p for p in payloads() if isinstance(p, SimClock)]

        def commands_at(n):
            """Run the devices once; whether they have received ``n`` commands (what one step
            received is not the condition: it may be an earlier command still in flight)."""
            devices.step(t)
            return devices.commands_received == n

        def wait_for(cond, timeout=5.0):
            end = time.monotonic() + timeout
            while not cond() and time.monotonic() < end:
                time.sleep(0.002)
            assert cond()

        for k in range(3):
            t = k * period
            devices.publish_sensors(t, [ImuSample(gyro=np.zeros(3), accel=np.array([0.0, 0.0, -9.81])),
                                        DepthSample(depth=1.0)])
            devices.step(t)
            devices.publish_time_sync(t)
            wait_for(lambda: len(clocks()) == k + 1)
            time.sleep(0.02)  # nothing is written before the answer: time waits for the control node
            assert devices.commands_received == k
            got = payloads()
            before = got[: got.index(clocks()[k])]
            tick_samples = [p for p in before if isinstance(p, (ImuSample, DepthSample)) and p.t_publish == t]
            assert len(tick_samples) == 2  # the tick's samples, stamped t_k, came before its clock
            assert (clocks()[k].tick, clocks()[k].t_sample, clocks()[k].seq) == (k, t, k)
            pub.put(ThrusterCommand(t_sample=t, armed=1, normalized=np.full(8, 0.2), force=np.zeros(8)),
                    t_publish=t, seq=k)
            if k < 2:
                wait_for(lambda: commands_at(k + 1))
        # a second command right behind the answer (the control node's last tick, then its neutral):
        # both reach the bus, in order, not only the newest
        pub.put(ThrusterCommand(t_sample=t, armed=1, normalized=np.full(8, 0.3), force=np.zeros(8)), t_publish=t)
        wait_for(lambda: commands_at(4))
        assert np.allclose(devices.outputs(2 * period), 0.3, atol=1e-3)
        assert node.report.commands_written == 4
        devices.publish_time_sync(5 * period)  # a tick the node did not expect: counted, followed
        wait_for(lambda: len(clocks()) == 4)
        assert clocks()[-1].tick == 5 and node.report.tick_gaps == 1 and node.report.gaps == [(3, 5)]
        token.close()  # the control node goes: neutral, and the node ends
        thread.join(timeout=5)
        assert not thread.is_alive()
        devices.step(5 * period)
        assert np.all(devices.outputs(5 * period) == 0.0)
        rep = node.finish_report()
        assert rep.stop_reason == "control_gone" and rep.ticks == 4 and rep.neutral_events[-1][1] == "control_gone"


def test_a_disarmed_command_is_neutral_whatever_its_thrust_fields_say(rig):
    """``armed = 0`` ⇒ neutral, and an ``armed`` byte other than 0 or 1 is refused, never taken as armed.
    (Measured before the hub checked who publishes: random right-size command bodies from a third
    session made the simulated thrusters push up to 21 N on a disarmed vehicle.)"""
    node, devices, hub, pub, got = rig
    rng = np.random.default_rng(7)
    end = time.monotonic() + 0.4
    sent = 0
    while time.monotonic() < end:
        t = time.monotonic()
        u = rng.uniform(-1.0, 1.0, 8)
        pub.put(ThrusterCommand(t_sample=t, armed=0, normalized=u, force=40.0 * u), t_publish=t)
        raw = bytearray(ThrusterCommand(seq=10_000 + sent, t_sample=t, t_publish=t, armed=1, normalized=u).encode())
        raw[HEADER_SIZE] = int(rng.integers(2, 256))  # the armed byte: neither 0 nor 1
        pub.put_raw(bytes(raw))
        sent += 1
        devices.step(t)
        assert np.all(devices.outputs() == 0.0)
        time.sleep(0.002)
    time.sleep(0.05)
    devices.step(time.monotonic())
    assert np.all(devices.outputs() == 0.0)
    r = node.finish_report()
    assert r.commands_received >= sent // 2 and r.dropped_commands["command"]["malformed"] >= sent // 2
