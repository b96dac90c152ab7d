"""The driver and the simulated vehicle in two processes, over python-can's slcan interface on a pty.

Lockstep (sensors of tick k → command of tick k → tick k + 1), so the result does not depend on how
busy the machine is; every wait is bounded.
"""

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from drivers.can.config import CanBusConfig
from drivers.can.driver import DroneCanDriver
from firmware_sim.bus.can_vehicle import SENSOR_NODE_IDS
from rov_hil.allocation.thruster_map import int14_to_normalized, normalized_to_int14
from rov_hil.contract.messages import ArmJoints, DepthSample, ImuSample, ThrusterCommand, ThrusterStatus

CHILD = Path(__file__).with_name("sim_can_process.py")
JOINTS = np.array([0.3, -0.4, 1.2, -2.0, 0.0, 2.9])
TICKS = 300
DT = 0.005
WAIT_S = 5.0  # [s] wall-clock bound on waiting for one tick's sensors


def start_child(link: Path, ticks: int, codec: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    proc = subprocess.Popen([sys.executable, str(CHILD), str(link), str(ticks), codec], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.monotonic() + 20.0
    while not link.is_symlink():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            _, err = proc.communicate(timeout=5)
            pytest.fail(f"simulator process did not come up: {err[-2000:]}")
        time.sleep(0.01)
    return proc


@pytest.mark.parametrize("codec,interface", [("fast", "slcan_bulk"), ("dronecan", "slcan")])
def test_driver_and_simulator_in_two_processes(tmp_path, codec, interface):
    link = tmp_path / "sim-can0"
    proc = start_child(link, TICKS, codec)
    # python-can's own slcan writes through pyserial, which may report a write that took longer than its
    # timeout as failed even when it completed: give it a timeout far above scheduling noise and the
    # 100 ms stalls a busy host can inflict (docs/benchmarks.md)
    send_timeout = 0.5 if interface == "slcan" else 0.0005
    drv = DroneCanDriver(CanBusConfig(**SENSOR_NODE_IDS, interface=interface, channel=str(link), timestamp_source="bus",
                                      send_timeout_s=send_timeout, max_frames_per_read=200,
                                      options={"sleep_after_open": 0.0, "timeout": 0.0}))
    x = np.array([0.1, -0.2, 0.3, -0.4, 0.5, -0.6, 0.7, -0.8])
    cmd = ThrusterCommand(armed=1, normalized=x)
    got: dict[type, list] = {}
    try:
        drv.configure()
        drv.activate()
        for k in range(TICKS):
            t = k * DT
            wait_until = time.monotonic() + WAIT_S
            while True:  # wait for this tick's arm sample (stamped with the simulator's time)
                for p in drv.read(t):
                    got.setdefault(type(p), []).append(p)
                arm = got.get(ArmJoints)
                if (arm and arm[-1].t_sample >= t - 1e-9) or time.monotonic() > wait_until:
                    break
                time.sleep(0.0002)
            drv.write(t, cmd)
        mask = drv.health_mask(TICKS * DT)
        wait_until = time.monotonic() + WAIT_S
        while got[ArmJoints][-1].t_sample < TICKS * DT - 1e-9 and time.monotonic() < wait_until:
            time.sleep(0.0002)  # the simulator's cue that it took the last command
            for p in drv.read(TICKS * DT):
                got.setdefault(type(p), []).append(p)
        drv.deactivate(TICKS * DT)
    finally:
        drv.shutdown()
    drv_drops = dict(drv.drops)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err[-2000:]
    child = json.loads(out.strip().splitlines()[-1])

    expected = int14_to_normalized(normalized_to_int14(x))
    assert child["ticks"] == TICKS and child["commands_received"] == TICKS + 1  # + the deactivation
    assert child["distinct_outputs"] == [pytest.approx(tuple(expected), abs=1e-12)]
    assert child["final_outputs"] == [0.0] * 8 and child["closed_by_host"]
    assert [round(a.t_sample / DT) for a in got[ArmJoints]] == list(range(TICKS + 1))
    assert len(got[ImuSample]) == TICKS + 1 and len(got[DepthSample]) == TICKS + 1
    assert np.max(np.abs(got[ArmJoints][-1].joints - JOINTS)) <= math.pi / 16384 + 1e-12
    np.testing.assert_allclose(got[ImuSample][-1].gyro, [0.01, 0.02, 0.03], rtol=1e-6)
    assert got[DepthSample][-1].depth == pytest.approx(1.5, abs=1e-5)
    assert mask == 0xFF and got[ThrusterStatus][-1].healthy_mask == 0xFF
    assert drv_drops == {}
    assert child["drops"] == {}
