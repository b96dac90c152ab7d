"""Real Zenoh sessions on loopback, multicast scouting off: two processes, lockstep, isolation, drops.

Every session here comes from :class:`ZenohSettings` (peer, 127.0.0.1, no multicast). Child processes
are started with a bounded lifetime and killed by pid in ``finally``.
"""

import json
import math
import os
import signal
import struct
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

import polling

from rov_hil.contract import keys
from rov_hil.contract.messages import ArmJoints, ImuSample, SimTruth, ThrusterCommand
from rov_hil.runtime.liveliness import AliveToken, LivelinessWatcher
from rov_hil.runtime.lockstep import LockstepTimeout
from rov_hil.runtime.mailbox import Mailbox, vehicle_channels
from rov_hil.runtime.zenoh_hardware import SimulatorLink, ZenohHardware
from rov_hil.runtime.zenoh_session import (
    ContractPublisher,
    ZenohSettings,
    free_loopback_port,
    open_session,
    wait_for_peers,
)

VEHICLE = "rov1"


def spawn(code, *args):
    return subprocess.Popen([sys.executable, "-c", code, *map(str, args)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def stop(child):
    """Kill the child by pid if it still runs, reap it and close its pipes."""
    if child.poll() is None:
        os.kill(child.pid, signal.SIGKILL)
    child.wait(10)
    for pipe in (child.stdout, child.stderr):
        if pipe is not None and not pipe.closed:
            pipe.close()


def wait_until(pred, timeout=3.0):
    return polling.wait_until(pred, timeout, poll=0.005)


def cmd(t, force0=0.0, armed=1):
    return ThrusterCommand(t_sample=t, armed=armed, normalized=np.zeros(8), force=np.array([force0] + [0.0] * 7))


SIM_CHILD = textwrap.dedent(
    """
    import json, sys, time
    import numpy as np
    from rov_hil.contract.messages import ArmJoints, ImuSample
    from rov_hil.runtime.liveliness import AliveToken
    from rov_hil.runtime.zenoh_hardware import SimulatorLink
    from rov_hil.runtime.zenoh_session import ZenohSettings, open_session

    port, vehicle, n, dt = int(sys.argv[1]), sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
    with open_session(ZenohSettings.connector(port)) as session, \\
            SimulatorLink(session, vehicle, lockstep=True, lockstep_timeout=10.0) as link, \\
            AliveToken(session, vehicle, "firmware_sim"):
        link.lockstep.wait_ready(20.0)
        wrong, t0 = 0, time.monotonic()
        for k in range(n):
            t = k * dt
            link.publish(ImuSample(t_sample=t, gyro=np.array([float(k), 0.0, 0.0]), accel=np.zeros(3)))
            if k % 4 == 0:
                link.publish(ArmJoints(t_sample=t, joints=np.full(6, float(k))))
            link.lockstep.publish_tick(k, t)
            c = link.lockstep.wait_command(k)
            wrong += (c.force[0] != float(k)) or (c.t_sample != t) or (c.seq != k)
        elapsed = time.monotonic() - t0
        print(json.dumps({"wrong": wrong, "late": link.lockstep.late_commands, "elapsed": elapsed}), flush=True)
    """
)


def test_lockstep_handshake_across_two_processes():
    """The simulator (child) advances only when the control node (here) answered its tick; each answer
    is computed from the sensor sample of that very tick, and the run is faster than real time."""
    n, dt = 400, 0.005
    port = free_loopback_port()
    with open_session(ZenohSettings.listener(port)) as session, \
            ZenohHardware(session, VEHICLE, lockstep_period=dt, lockstep_timeout=10.0, remote_only=True) as hw, \
            AliveToken(session, VEHICLE, "control"):
        hw.activate()
        child = spawn(SIM_CHILD, port, VEHICLE, n, dt)
        try:
            fresh, arm_ok = 0, 0
            for k in range(n):
                tick = hw.clock.wait(timeout=30.0 if k == 0 else 10.0)
                assert (tick.index, tick.t) == (k, k * dt)
                inputs = hw.read(tick.t, tick.dt)
                imu = inputs.imu[-1] if inputs.imu else None
                fresh += imu is not None and imu.t_sample == tick.t and len(inputs.imu) == 1
                arm_ok += [a.t_sample for a in inputs.arm] == ([tick.t] if k % 4 == 0 else [])
                hw.write(tick.t, tick.dt, cmd(tick.t, imu.gyro[0] if imu is not None else -1.0))
            out, err = child.communicate(timeout=30)
        finally:
            stop(child)
    assert child.returncode == 0, err
    result = json.loads(out.strip().splitlines()[-1])
    assert fresh == n and arm_ok == n  # the sensors of tick k were in the mailbox when tick k came
    assert result["wrong"] == 0 and result["late"] == 0
    assert hw.clock.gaps == 0 and hw.mailbox.dropped() == {}
    assert hw.mailbox.ignored == 0  # remote_only: its own commands never came back to it
    assert result["elapsed"] < n * dt, f"{n} lockstep ticks took {result['elapsed']:.3f} s"


def test_follower_times_out_without_a_simulator():
    with open_session(ZenohSettings()) as session, ZenohHardware(session, VEHICLE, lockstep_period=0.01) as hw:
        t0 = time.monotonic()
        with pytest.raises(LockstepTimeout, match="no sim/clock tick"):
            hw.clock.wait(timeout=0.1)
        assert 0.09 < time.monotonic() - t0 < 2.0


def test_two_vehicles_on_one_session_do_not_see_each_other():
    with open_session(ZenohSettings()) as session:
        hws = {v: ZenohHardware(session, v, truth=True) for v in ("alpha", "bravo")}
        sims = {v: SimulatorLink(session, v) for v in ("alpha", "bravo")}
        try:
            for hw in hws.values():
                hw.configure()
                hw.activate()
            assert wait_until(lambda: all(s.outbox.publisher(ImuSample).matched for s in sims.values()))
            for k in range(5):
                hws["alpha"].write(0.01 * k, 0.01, cmd(0.01 * k, force0=1.0))
            hws["bravo"].write(0.0, 0.01, cmd(0.0, force0=2.0))
            sims["alpha"].publish(ImuSample(t_sample=0.0, gyro=np.array([1.0, 0.0, 0.0])))
            sims["alpha"].publish(SimTruth(t_sample=0.0, eta=np.ones(6)))
            sims["bravo"].publish(ImuSample(t_sample=0.0, gyro=np.array([2.0, 0.0, 0.0])))
            assert wait_until(lambda: sims["alpha"].commands.pending("command") == 5
                              and sims["bravo"].commands.pending("command") == 1
                              and hws["alpha"].mailbox.pending("imu") == 1)
            time.sleep(0.1)  # anything misrouted would have arrived by now
            a, b = sims["alpha"].take_commands(), sims["bravo"].take_commands()
            assert [c.force[0] for c in a] == [1.0] * 5 and [c.force[0] for c in b] == [2.0]
            ia, ib = hws["alpha"].read(0.0, 0.01), hws["bravo"].read(0.0, 0.01)
            assert [s.gyro[0] for s in ia.imu] == [1.0] and [s.gyro[0] for s in ib.imu] == [2.0]
            assert ia.truth is not None and ib.truth is None
        finally:
            for x in (*hws.values(), *sims.values()):
                (x.shutdown if isinstance(x, ZenohHardware) else x.close)()


def test_malformed_stale_and_out_of_order_payloads_are_counted_not_raised():
    port = free_loopback_port()
    with open_session(ZenohSettings.listener(port)) as hub, open_session(ZenohSettings.connector(port)) as spoke:
        assert wait_for_peers(spoke, 1, timeout=5.0)
        mb = Mailbox(vehicle_channels(VEHICLE, sensor_max_age=0.1)).subscribe(hub, keys.vehicle_all(VEHICLE))
        with mb, ContractPublisher(spoke, keys.sensor_imu(VEHICLE), ImuSample) as pub:
            assert pub.wait_matched(5.0)
            good = ImuSample(t_sample=1.0, gyro=np.zeros(3), accel=np.zeros(3))
            pub.put(ImuSample(t_sample=0.5), t_publish=0.5, seq=8)  # accepted now, stale at take time
            pub.put(good, t_publish=1.0, seq=10)
            nan = bytearray(ImuSample(seq=11, t_sample=1.0).encode())
            struct.pack_into("<d", nan, 22, math.nan)  # first gyro value
            for raw in (b"junk", bytes([7]) + good.encode()[1:], bytes(nan), ArmJoints(seq=11).encode()):
                pub.put_raw(raw)
            pub.put(good, t_publish=1.0, seq=9)  # seq going backwards
            pub.put(ImuSample(t_sample=1.01), t_publish=1.01, seq=13)
            assert wait_until(lambda: mb.accepted["imu"] == 3 and sum(mb.dropped().get("imu", {}).values()) == 5)
            got = mb.take_inputs(1.01)
        assert [s.seq for s in got.imu] == [10, 13]
        assert got.dropped == {"malformed": 1, "version": 1, "non_finite": 1, "wrong_type": 1,
                               "out_of_order": 1, "stale": 1}


def test_hardware_lifecycle_and_neutral_command_on_deactivate():
    with open_session(ZenohSettings()) as session, SimulatorLink(session, VEHICLE) as sim:
        hw = ZenohHardware(session, VEHICLE)
        with pytest.raises(RuntimeError, match="configure"):
            hw.activate()
        hw.configure()
        with pytest.raises(RuntimeError, match="not active"):
            hw.write(0.0, 0.01, cmd(0.0))
        hw.activate()
        hw.write(0.5, 0.01, cmd(0.5, force0=3.0))
        hw.shutdown()  # deactivates first: one neutral, disarmed command
        assert wait_until(lambda: sim.commands.pending("command") == 2)
        first, last = sim.take_commands()
        assert first.armed == 1 and first.force[0] == 3.0
        assert last.armed == 0 and not last.normalized.any() and last.t_sample == 0.5
        assert last.seq == first.seq + 1  # numbered after the last command: not rejected as old


LIVE_CHILD = textwrap.dedent(
    """
    import sys, time
    from rov_hil.runtime.liveliness import AliveToken
    from rov_hil.runtime.zenoh_session import ZenohSettings, open_session

    with open_session(ZenohSettings.connector(int(sys.argv[1]))) as s, AliveToken(s, sys.argv[2], "firmware_sim"):
        print("ready", flush=True)
        time.sleep(30)  # bounded; the test kills it much earlier
    """
)


def test_liveliness_token_vanishes_when_its_process_is_killed():
    port = free_loopback_port()
    with open_session(ZenohSettings.listener(port)) as session, LivelinessWatcher(session, VEHICLE) as watcher:
        child = spawn(LIVE_CHILD, port, VEHICLE)
        try:
            assert not watcher.gone("firmware_sim")  # never seen yet: not "gone"
            assert child.stdout.readline().strip() == "ready"
            assert watcher.wait_for("firmware_sim", 10.0)
            assert not watcher.gone("firmware_sim")
            t_kill = time.monotonic()
            os.kill(child.pid, signal.SIGKILL)
            assert watcher.wait_gone("firmware_sim", 3.0)
            gone_after = time.monotonic() - t_kill
        finally:
            stop(child)
        assert gone_after < 3.0
        assert [(e.node, e.alive) for e in watcher.events] == [("firmware_sim", True), ("firmware_sim", False)]
        assert watcher.alive() == frozenset() and watcher.gone("firmware_sim") and not watcher.gone("control")
