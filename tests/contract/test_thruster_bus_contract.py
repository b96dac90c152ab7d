"""One test body over every thruster bus backend (the Back2Back pattern of python-can).

CAN: python-can virtual (hand codec and dronecan codec in the simulated firmware), the emulated slcan
adapter on a pty, socketcan vcan0 where the kernel has it. MAVLink: UDP loopback and a serial pty,
each with SET_ACTUATOR_CONTROL_TARGET and RC_CHANNELS_OVERRIDE.
"""

import numpy as np
import pytest

from rov_hil.contract.messages import ArmJoints, DepthSample, ImuSample, ThrusterCommand, ThrusterStatus, decode
from thruster_backends import BACKENDS, make_backend, vcan_available

DT = 0.005


@pytest.fixture(params=BACKENDS)
def backend(request):
    if request.param.endswith("vcan") and not vcan_available():
        pytest.skip("no vcan0 on this kernel")
    b = make_backend(request.param)
    b.driver.configure()
    b.driver.activate()
    yield b
    b.close()


def tick(b, t, cmd, sensors=True):
    if sensors and b.has_sensors:
        b.sim.publish_sensors(t, [ArmJoints(joints=np.full(6, 0.5)), ImuSample(gyro=np.ones(3) * 0.1,
                                  accel=np.array([0.0, 0.0, -9.81])), DepthSample(depth=1.0)])
    payloads = b.driver.read(t)
    if cmd is not None:
        b.driver.write(t, cmd)
        b.deliver(t)
    else:
        b.sim.step(t)
    return payloads


def test_every_command_reaches_the_outputs(backend):
    rng = np.random.default_rng(7)
    for k in range(60):
        x = rng.uniform(-1, 1, 8)
        tick(backend, k * DT, ThrusterCommand(armed=1, normalized=x))
        np.testing.assert_allclose(backend.sim.outputs(k * DT), backend.quantize(x), atol=1e-9, rtol=0)


def test_disarmed_is_neutral(backend):
    x = np.full(8, 0.6)
    for k in range(10):
        tick(backend, k * DT, ThrusterCommand(armed=1, normalized=x))
    for k in range(10, 20):
        tick(backend, k * DT, ThrusterCommand(armed=0, normalized=x))
        np.testing.assert_array_equal(backend.sim.outputs(k * DT), np.zeros(8))


def test_outputs_stop_when_commands_stop(backend):
    x = np.full(8, -0.4)
    for k in range(10):
        tick(backend, k * DT, ThrusterCommand(armed=1, normalized=x))
    t_last = 9 * DT
    tick(backend, t_last + DT, None)
    assert np.allclose(backend.sim.outputs(t_last + backend.command_timeout_s - 1e-3), backend.quantize(x))
    np.testing.assert_array_equal(backend.sim.outputs(t_last + backend.command_timeout_s + 1e-3), np.zeros(8))


def test_feedback_reports_all_thrusters_healthy(backend):
    statuses = []
    for k in range(300):
        statuses += [p for p in tick(backend, k * DT, ThrusterCommand(armed=1, normalized=np.full(8, 0.1)))
                     if isinstance(p, ThrusterStatus)]
        if statuses and statuses[-1].healthy_mask == 0xFF:
            break
    assert statuses[-1].healthy_mask == 0xFF
    for s in statuses:
        assert decode(s.encode()).healthy_mask == s.healthy_mask  # contract-valid payloads


def test_sensors_arrive_where_the_bus_carries_them(backend):
    if not backend.has_sensors:
        pytest.skip("the MAVLink I/O board carries no sensors")
    seen = set()
    for k in range(40):
        for p in tick(backend, k * DT, ThrusterCommand(armed=0)):
            seen.add(type(p))
            assert decode(p.encode()) is not None
    assert {ArmJoints, ImuSample, DepthSample} <= seen


def test_lifecycle(backend):
    d = backend.driver
    d.deactivate()
    d.write(0.0, ThrusterCommand(armed=1, normalized=np.full(8, 0.9)))  # inactive: not sent
    backend.sim.step(0.0)
    assert not np.any(backend.sim.outputs(0.0) > 0.5)
    d.activate()
    tick(backend, DT, ThrusterCommand(armed=1, normalized=np.full(8, 0.9)))
    assert np.all(backend.sim.outputs(DT) > 0.89)
    d.shutdown()
    d.shutdown()
    assert d.read(2 * DT) == []
    assert d.drops.total == 0
