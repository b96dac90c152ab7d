"""One test body over every hardware backend the control node's loop can drive.

The backends: the in-process simulator (``rov-hil sim``), Zenoh (the control node beside a driver
node or a simulated vehicle; here the simulated vehicle's end of the contract in the same session),
and a bus driver in the control node's own process (the one-process vehicle: DroneCAN on python-can's
virtual bus, the MAVLink I/O board on loopback UDP, each with its simulated firmware). Each case
observes what the vehicle side applies: the simulated thruster bank, the simulated ESC outputs, or
the command the simulated vehicle would apply.
"""

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
import pytest

from drivers.bus_hardware import BusDriverHardware
from rov_hil.config import load_vehicle
from rov_hil.contract.messages import ImuSample, ThrusterCommand, decode
from rov_hil.runtime.inputs import Inputs
from thruster_backends import make_backend

DT = 0.005
HARDWARE = ["inprocess", "zenoh", "bus-can-virtual", "bus-mavlink-udp-actuator"]


@dataclass
class Case:
    hw: object
    applied: Callable[[float], np.ndarray]  # what the vehicle side drives at t, −1..1
    deliver: Callable[[float], None]  # let a command written at t arrive
    quantize: Callable[[np.ndarray], np.ndarray]
    close: Callable[[], None]
    feed: Callable[[float], None] = lambda t: None  # the vehicle side's samples of tick t, where it must be told


def _inprocess():
    from firmware_sim.inprocess import create

    hw = create(load_vehicle(), seed=1, sensors="default")
    return Case(hw, lambda t: np.asarray(hw.thrusters.command, dtype=float), lambda t: None, lambda x: x,
                lambda: None)


def _zenoh():
    from rov_hil.runtime.zenoh_hardware import SimulatorLink, ZenohHardware
    from rov_hil.runtime.zenoh_session import ZenohSettings, open_session

    cm = open_session(ZenohSettings(listen=("tcp/127.0.0.1:0",), connect=()))
    session = cm.__enter__()
    link = SimulatorLink(session, "hwc")
    link.__enter__()
    hw = ZenohHardware(session, "hwc")
    newest = {"cmd": None}

    def deliver(t):
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            got = link.take_commands()
            if got:
                newest["cmd"] = got[-1]
                return
            time.sleep(0.001)

    def applied(t):
        c = newest["cmd"]
        return np.zeros(8) if c is None or not c.armed else np.asarray(c.normalized, dtype=float)

    def close():
        hw.shutdown()
        link.__exit__(None, None, None)
        cm.__exit__(None, None, None)

    def feed(t):
        link.publish(ImuSample(t_sample=t, gyro=np.full(3, 0.01), accel=np.array([0.0, 0.0, -9.81])))

    return Case(hw, applied, deliver, lambda x: x, close, feed)


def _bus(name):
    b = make_backend(name)
    return Case(BusDriverHardware(b.driver), b.sim.outputs, b.deliver, b.quantize, b.close)


@pytest.fixture(params=HARDWARE)
def case(request):
    if request.param == "inprocess":
        c = _inprocess()
    elif request.param == "zenoh":
        c = _zenoh()
    else:
        c = _bus(request.param[4:])
    c.hw.configure()
    c.hw.activate()
    yield c
    c.hw.shutdown()
    c.close()


def step(c, k, cmd):
    t = k * DT
    c.feed(t)
    inputs = c.hw.read(t, DT)
    c.hw.write(t, DT, cmd)
    c.deliver(t)
    return inputs


def test_commands_reach_what_the_vehicle_applies(case):
    rng = np.random.default_rng(3)
    for k in range(20):
        x = rng.uniform(-0.8, 0.8, 8)
        step(case, k, ThrusterCommand(armed=1, normalized=x))
        np.testing.assert_allclose(case.applied(k * DT), case.quantize(x), atol=1e-6, rtol=0)


def test_a_disarmed_command_drives_nothing_whatever_it_carries(case):
    for k in range(5):
        step(case, k, ThrusterCommand(armed=1, normalized=np.full(8, 0.5)))
    for k in range(5, 10):
        step(case, k, ThrusterCommand(armed=0, normalized=np.full(8, 0.5), force=np.full(8, 20.0)))
        np.testing.assert_array_equal(case.applied(k * DT), np.zeros(8))


def test_deactivate_leaves_the_thrusters_neutral(case):
    for k in range(5):
        step(case, k, ThrusterCommand(armed=1, normalized=np.full(8, -0.4)))
    assert np.all(case.applied(4 * DT) < -0.3)
    case.hw.deactivate()
    case.deliver(5 * DT)
    np.testing.assert_array_equal(case.applied(5 * DT), np.zeros(8))


def test_read_returns_contract_valid_inputs(case):
    seen = 0
    for k in range(40):
        inputs = step(case, k, ThrusterCommand(armed=0))
        assert isinstance(inputs, Inputs)
        for p in (*inputs.arm, *inputs.imu, *inputs.depth,
                  *(x for x in (inputs.thruster_status, inputs.truth) if x is not None)):
            assert decode(p.encode()) is not None
            seen += 1
        assert all(isinstance(n, int) and n >= 0 for n in inputs.dropped.values())
    assert seen >= 20  # sensors or truth or ESC status reached the loop on most ticks
