"""Child process of the cross-process CAN test: the simulated vehicle on an emulated slcan pty.

Usage: python sim_can_process.py LINK_PATH TICKS [CODEC]

Lockstep at a nominal 200 Hz of simulated time: publish the sensors of tick k, then wait for the
controller's RawCommand before moving to tick k + 1 (the way SITL lockstep works), so CPU load on the
machine cannot change the result. After the last tick it publishes one more sample (the controller's
cue to deactivate), takes the deactivation's zero command, waits until the host closes the adapter
and only then unplugs it. Every wait is bounded in wall-clock time. At the end it prints one JSON
line with what it saw. LINK_PATH appears (a symlink to the pty) once the adapter is ready.
"""

import json
import sys
import time

import numpy as np

from firmware_sim.bus.can_vehicle import SimulatedCanVehicle
from rov_hil.contract.messages import ArmJoints, DepthSample, ImuSample

JOINTS = [0.3, -0.4, 1.2, -2.0, 0.0, 2.9]
DT = 0.005  # [s] simulated time per tick
WAIT_S = 5.0  # [s] wall-clock bound on waiting for one command


def wait_command(sim, t: float) -> int:
    wait_until = time.monotonic() + WAIT_S
    got = sim.step(t)
    while not got and time.monotonic() < wait_until:
        time.sleep(0.0002)
        got = sim.step(t)
    return got


def publish(sim, t: float) -> None:
    sim.publish_sensors(t, [ArmJoints(joints=np.array(JOINTS)),
                            ImuSample(gyro=np.array([0.01, 0.02, 0.03]), accel=np.array([0.0, 0.0, -9.81])),
                            DepthSample(depth=1.5)])


def main() -> None:
    link, ticks = sys.argv[1], int(sys.argv[2])
    codec = sys.argv[3] if len(sys.argv) > 3 else "fast"
    sim = SimulatedCanVehicle.on_pty(link, codec=codec)
    outputs = []
    completed = 0
    try:
        deadline = time.monotonic() + 10.0
        while not sim.adapter.is_open and time.monotonic() < deadline:  # the driver opens the channel
            sim.step(0.0)
            time.sleep(0.001)
        for k in range(ticks):
            t = k * DT
            publish(sim, t)
            if not wait_command(sim, t):
                break
            outputs.append(sim.outputs(t).tolist())
            completed += 1
        t = ticks * DT
        publish(sim, t)
        wait_command(sim, t)
        final = sim.outputs(t).tolist()
        deadline = time.monotonic() + 10.0
        while sim.adapter.is_open and time.monotonic() < deadline:
            sim.step(t)
            time.sleep(0.001)
        linger = time.monotonic() + 0.3  # the host's last write completes before the adapter goes away
        while time.monotonic() < linger:
            sim.step(t)
            time.sleep(0.001)
        result = {
            "final_outputs": final,
            "closed_by_host": not sim.adapter.is_open,
            "ticks": completed,
            "commands_received": sim.commands_received,
            "distinct_outputs": sorted({tuple(o) for o in outputs}),
            "drops": dict(sim.drops) | {f"codec.{k}": v for k, v in sim.codec.drops.items()}
                     | {f"adapter.{k}": v for k, v in sim.adapter.drops.items() if k != "closed"}
                     | {f"pty.{k}": v for k, v in sim.adapter.link.drops.items()},
        }
    finally:
        sim.close()
    print(json.dumps(result), flush=True)


if __name__ == "__main__":
    main()
